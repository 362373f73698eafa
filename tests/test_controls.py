"""Labels of the generated controls come from the field's name and its unit in the model."""

from __future__ import annotations

import threading
import time

import pytest

from app.gui.widgets.controls import label_of
from handeye_core.params import ArmParams, CameraParams, CircleParams, NoiseParams, ScenarioParams


@pytest.mark.parametrize("model,name,label", [
    (ScenarioParams, "duration_s", "duration (s)"),
    (CircleParams, "rate_rad_s", "rate (rad/s)"),
    (CameraParams, "delay_frames", "delay (frames)"),
    (ArmParams, "joint_speed_limit_deg_s", "joint speed limit (deg/s)"),
    (NoiseParams, "seed", "seed"),  # unit "1": no unit shown
    (ScenarioParams, "kind", "kind"),
])
def test_label_is_the_name_with_its_model_unit(model, name, label):
    assert label_of(model, name) == label


class _LateExecutor:
    """viser's callback pool, with each callback started ``delay_s`` late (a loaded machine)."""

    def __init__(self, pool, delay_s: float):
        self.pool, self.delay_s = pool, delay_s

    def submit(self, fn, *args):
        from concurrent.futures import Future

        done: Future = Future()

        def later() -> None:
            try:
                done.set_result(fn(*args))
            except Exception as exc:  # noqa: BLE001 - reported through the future
                done.set_exception(exc)

        threading.Timer(self.delay_s, later).start()
        return done


def test_a_confirmation_never_overwrites_an_edit_whose_callback_has_not_run(dash,
                                                                         monkeypatch) -> None:
    """Tab A's edit is applied; tab B's later edit reaches the server but viser's pool runs its
    callback 0.8 s late. Meanwhile A's edit has settled (SETTLE_S), and the render thread's
    confirmations must not send A's value over B's edit, which B would show before its own again
    (the double switch); once B's callback has run, B's value is in use and confirmed."""
    import asyncio

    from viser._messages import GuiUpdateMessage

    from app.gui.widgets.controls import SETTLE_S
    from helpers import RecordingClient, wait_for

    gui = dash.server.gui
    tab = RecordingClient(gui)  # the tab the edits come from (viser 1.1.1 resolves its id)
    monkeypatch.setattr(gui, "_resolve_client", lambda _client_id: tab)
    handle = dash.gains.controls["controller.x.r"].handles[0]

    def edit(value: float) -> None:  # what viser does with a tab's edit, on its event loop
        asyncio.run(gui._handle_gui_updates(0, GuiUpdateMessage(handle._impl.uuid,
                                                                {"value": value})))

    edit(34.0)
    wait_for(lambda: dash.editor.preset.controller.x.r == 34.0, what="A's edit applied")
    pool = gui._thread_executor
    gui._thread_executor = _LateExecutor(pool, 0.8)
    try:
        time.sleep(SETTLE_S)  # A's edit has settled
        edit(84.0)
        end = time.monotonic() + 0.6  # B's callback has not run yet
        while time.monotonic() < end:
            dash.confirm_controls()  # as the render thread does
            assert handle.value == 84.0, "a confirmation overwrote B's edit"
            time.sleep(0.02)
        assert dash.editor.preset.controller.x.r == 34.0  # B's callback is still to come
    finally:
        gui._thread_executor = pool
    wait_for(lambda: dash.editor.preset.controller.x.r == 84.0, what="B's edit applied")
    wait_for(dash.gains.controls["controller.x.r"].confirm, what="the confirmation to every tab")
    assert handle.value == 84.0 == dash.editor.preset.controller.x.r
