"""The dashboard: one Runner, one PresetEditor, the GUI panels and the 3D scene on a viser server.

Layout: a panel docked left with the tabs "Live" (image-plane view, metrics, the two charts) and
"Disturbances" (the observer's estimate against the true total disturbance, Kick); the main panel on
the right with the status line and run buttons on top, then tabs Gains / Setup / Presets /
Compare & tune (compared run, sweep heat map, auto-tuning, robustness study; their long work
runs in background job threads, app/jobs.py, in-process or on the Dask cluster ``serve`` was
given: ``executor``). The 3D
scene sits between them. A render thread pulls one RunView at ``render_hz`` and pushes the scene
inside ``server.atomic()``; the charts, metrics and panel image every ``plot_every``-th frame.

A run waits, paused at t = 0, until the first browser tab connects, so the first view shows the
transient from its start; ``autoplay=True`` (``serve --autoplay``) plays from the server's start.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from handeye_core.params import Preset
from handeye_core.scenarios import make_scenario
from handeye_core.status import RunStatus
from handeye_core.trace import INDEX

from app.gui.widgets.notify import notify_all
from app.runtime.editor import PresetEditor
from app.gui.panels.compare import ComparePanel
from app.gui.panels.disturbance import DisturbancePanel
from app.gui.panels.gains import GainsPanel
from app.gui.panels.live import LivePanel
from app.gui.panels.presets import PresetsPanel
from app.gui.panels.bode import BodePanel
from app.gui.panels.margins import MarginsPanel
from app.gui.panels.robustness import RobustnessPanel
from app.gui.panels.run import RunPanel, SetupPanel
from app.gui.panels.study import StudyPanel
from app.gui.panels.session import SessionPanel
from app.gui.panels.sweep import SweepPanel
from app.gui.panels.tune import TunePanel
from app.gui.widgets.controls import Control
from app.gui.widgets.image_view import ImageView
from app.runtime.prepare import Preparation
from app.runtime.runner import Event, Runner, RunView
from app.gui.widgets.scene import SceneView

log = logging.getLogger(__name__)
FRUSTUM_IMAGE = (200, 3)  # the frustum's picture: width px, line px
#: Seconds the first tab is given to come up before the background work starts (the live map's
#: worker, the other kernels' compile): on 2 cores, started at once they slowed its first frames
#: (benchmarks/bench_cold_start.py, warm: 3.8 s to the first moving frame, 3.1 s with them later).
FIRST_VIEW_S = 3.0
#: With ``defer_first_load`` (serve), a first kernel found in numba's cache is loaded only
#: once the first tab has had FIRST_VIEW_S to draw its first view, stepped interpreted meanwhile
#: (the load takes the interpreter lock that view needs), or NO_TAB_LOAD_S after start when no
#: tab has connected.
NO_TAB_LOAD_S = 10.0
LIVE_PANEL_PX, MAIN_PANEL_PX = 420, 400  # the docked panels' widths (the 3D canvas is between)
_P = [INDEX["p_x"], INDEX["p_y"]]
_REF = [INDEX["p_ref_x"], INDEX["p_ref_y"]]
_LOST = INDEX["lost"]
_PM = [INDEX["pm_x"], INDEX["pm_y"]]


def start_px(preset: Preset) -> tuple[tuple[float, float], tuple[float, float]]:
    """(hand, target) in the image at t = 0, before the first step, px."""
    ref = make_scenario(preset.scenario).target(0.0)
    hand = preset.robot.start_px
    return (float(hand[0]), float(hand[1])), (float(ref[0]), float(ref[1]))


def _freeze(value: Any) -> Any:
    """A hashable, comparable copy of a view value (see Dashboard.view_key)."""
    if isinstance(value, np.ndarray):
        return (value.shape, value.dtype.str, hash(value.tobytes()))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return tuple(_freeze(getattr(value, f.name)) for f in dataclasses.fields(value))
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    if isinstance(value, float) and value != value:  # NaN: equal to itself here
        return "nan"
    return value


class Dashboard:
    """Everything the server shows; ``start()`` runs the simulation and render threads."""

    def __init__(self, server: viser.ViserServer, preset: Preset, loaded_name: str,
                 presets_dir: Path, *, render_hz: float = 25.0, plot_every: int = 3,
                 window_s: float = 20.0, autoplay: bool = False, executor: Any = None,
                 live_robustness: bool = False, live_margins: bool = False,
                 live_bode: bool = False,
                 prepare_rest: bool = False, defer_first_load: bool = False):
        self.server = server
        self.render_hz, self.plot_every, self.window_s = render_hz, plot_every, window_s
        self.autoplay = autoplay
        self._first_client = threading.Event()  # set when the first tab connected
        self.first_tab_at: float | None = None  # time.monotonic() of that moment
        # The start preset's kernel is compiled from start() on, in the background (and, with
        # prepare_rest, the other kernels later in a child process): app/runtime/prepare.py.
        # The run does not wait for it: its tracks step interpreted until it is loaded.
        self.preparation = Preparation(preset, rest=prepare_rest, defer_cached=defer_first_load)
        self.runner = Runner(preset, name=loaded_name, prepare=self.preparation.ensure)
        self.preparation.on_failure(self.runner.preparation_failed)  # told, not waited out
        self.editor = PresetEditor(self.runner, preset, loaded_name)
        self._image_views: dict[tuple[int, int], ImageView] = {}  # (width, line px) -> drawer
        image = ImageView(preset.camera.image_size_px).render(None, None)
        self.render_count = 0  # scene pushes so far (the benchmark reads it)
        self._pushed_key: tuple | None = None  # view_key of the last push, and whether it had charts
        self._pushed_plots = False
        self._frustum_generation: int | None = None  # the run whose picture the frustum shows
        self.frustum_every = max(1, int(round(render_hz / 4.0)))  # the frustum's picture at 4 Hz
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at = time.monotonic()  # set again by start()
        self._background_started = False

        gui = server.gui
        gui.configure_theme(titlebar_content=None, control_width="large", show_share_button=False)
        self.live_panel = gui.add_panel()
        with self.live_panel.add_tab("Live", viser.Icon.CHART_LINE) as live_tab:
            self.live = LivePanel(gui, image, container=live_tab, runner=self.runner,
                                  window_s=window_s)
            # Off unless asked (serve turns it on): each map is a worker process's work.
            with gui.add_folder("Robustness", expand_by_default=True):
                self.robustness = RobustnessPanel(gui, self.editor, enabled=live_robustness)
            with gui.add_folder("Margins", expand_by_default=True):
                self.margins = MarginsPanel(gui, self.editor, enabled=live_margins)
            with gui.add_folder("Bode", expand_by_default=True):
                self.bode = BodePanel(gui, self.editor, self.runner, enabled=live_bode)
        with self.live_panel.add_tab("Disturbances", viser.Icon.BOLT):
            self.disturbance = DisturbancePanel(gui, self.editor, self.runner)
        self.live_panel.dock_left()
        self.live_panel.set_width(LIVE_PANEL_PX)
        gui.main_panel.dock_right()
        # A fixed width: left to itself the panel sometimes came up narrower at 1280 px and the
        # tab row wrapped "Compare & tune" to a second line (and the 3D canvas changed size).
        gui.main_panel.set_width(MAIN_PANEL_PX)
        self.run = RunPanel(gui, self.runner, self.preparation)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Gains", viser.Icon.ADJUSTMENTS):
            self.gains = GainsPanel(gui, self.editor)
        with tabs.add_tab("Setup", viser.Icon.SETTINGS):
            self.setup = SetupPanel(gui, self.editor)
        with tabs.add_tab("Presets", viser.Icon.FILE):
            self.presets = PresetsPanel(gui, self.editor, presets_dir)
            with gui.add_folder("Session", expand_by_default=True):
                self.session = SessionPanel(gui, self.editor, self.runner, server,
                                            show_speed=self.run.show_speed)
        with tabs.add_tab("Compare & tune", viser.Icon.SCALE):
            with gui.add_folder("Compare", expand_by_default=True):
                self.compare = ComparePanel(gui, self.editor, self.runner, self.presets,
                                            presets_dir)
            with gui.add_folder("Tune", expand_by_default=True):
                self.tune = TunePanel(gui, self.editor, server, executor,
                                      grid=lambda: (self.robustness.yaw.value,
                                                    self.robustness.pitch.value))
            with gui.add_folder("Sweep heat map", expand_by_default=False):
                self.sweep = SweepPanel(gui, self.editor, server, executor)
            with gui.add_folder("Robustness study", expand_by_default=False):
                self.study = StudyPanel(gui, self.editor, server, presets_dir, executor)
        self.scene = SceneView(server, self.editor,
                               ImageView(preset.camera.image_size_px, *FRUSTUM_IMAGE).render(None, None))
        self.controls: list[Control] = [self.gains.kind, *self.gains.controls.values(),
                                        *self.gains.baseline_controls.values(),
                                        *self.setup.controls.values()]
        self._set_initial_camera(preset)
        self.run.fit_view.on_click(lambda e: self.fit_view(e.client))
        server.on_client_connect(self._on_connect)
        # Every tab's view is framed for its own canvas (and the preset loaded), until moved.
        server.on_client_connect(lambda client: self.scene.follow_canvas(
            client, lambda: self.editor.preset))
        server.on_client_disconnect(lambda client: self.scene.forget_tab(client.client_id))

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        self.started_at = time.monotonic()
        self.preparation.start()
        self.runner.start()
        if self.autoplay:
            self._first_client.set()
            self.runner.play()
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="handeye-render", daemon=True)
        self._thread.start()

    def release_first_load(self) -> bool:
        """(render loop) Let a first kernel found in numba's cache be loaded once the first tab
        has had FIRST_VIEW_S to draw its first view, or NO_TAB_LOAD_S after start when no tab
        has connected. True once released (at once without ``defer_first_load``)."""
        if not self.preparation.waits_for_view:
            return True
        now = time.monotonic()
        if self.first_tab_at is not None:
            due = now - self.first_tab_at >= FIRST_VIEW_S
        else:
            due = now - self.started_at >= NO_TAB_LOAD_S
        if due:
            self.preparation.view_up()
        return due

    def start_background(self) -> bool:
        """(render loop) Start the work the first view does not need, once the live run's kernel
        is ready and the first tab has had FIRST_VIEW_S to come up (or the server, when no tab
        has connected): the map of the start preset (its worker process loads, on a fresh
        install compiles, the batch kernel) and the other kernels' compile. True once started."""
        if self._background_started:
            return True
        since = max(self.started_at, self.first_tab_at or 0.0)
        if (self.preparation.state().phase == "preparing"
                or time.monotonic() - since < FIRST_VIEW_S):
            return False
        self._background_started = True
        self.robustness.request()
        self.margins.request()
        self.bode.request()
        self.preparation.start_rest()
        return True

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            # A loaded machine can take seconds for the last frame; pushing after the server
            # stopped (or exiting mid-frame) must not happen.
            self._thread.join(10.0)
            self._thread = None
        for job in (self.sweep.job, self.tune.job, self.study.job, self.session.job):
            job.stop()
            job.wait(5.0)
        self.preparation.stop()  # first: its ready callbacks would start a map worker again
        self.robustness.close()
        self.margins.close()
        self.bode.close()
        self.runner.stop()

    def _on_connect(self, _client: viser.ClientHandle) -> None:
        """The first tab starts the run (it has waited, paused at t = 0, since start)."""
        if self._first_client.is_set():
            return
        self._first_client.set()
        self.first_tab_at = time.monotonic()
        self.runner.play()

    def _set_initial_camera(self, preset: Preset) -> None:
        """Point new tabs' 3D view (and viser's "Reset view") at the work space: camera, arm, hand
        and target all in sight between the two panels."""
        f = self.scene.framing(preset)
        initial = self.server.initial_camera
        initial.up = (0.0, 0.0, 1.0)
        initial.fov = f.fov
        initial.look_at = f.look_at
        initial.position = f.position
        self.scene.placed(f.position)

    def fit_view(self, client: viser.ClientHandle | None) -> None:
        """The "Fit view" button: frame the on-screen preset's work space in that tab."""
        if client is not None:
            self.scene.fit_view(client, self.editor.preset)

    # -- rendering --------------------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.render_hz
        next_t = time.monotonic()
        failed = False
        while not self._stop.is_set():
            try:
                self.release_first_load()
                self.start_background()
                if self._background_started:
                    self.bode.tick()  # a pin or unpin asks for the pinned curve
                self.run.show_preparation()
                self.render_once(push_plots=self.render_count % self.plot_every == 0,
                                 only_if_changed=True)
                failed = False
            except Exception as exc:  # keep serving; tell the user once per failure streak
                log.exception("render error")
                if not failed:
                    self._broadcast(Event("error", f"Display error: {exc}"))
                failed = True
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell far behind: do not try to catch up
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(max(delay, 0.0))

    def image_of(self, view: RunView, width: int = 400, line_px: int = 2) -> np.ndarray:
        """The image-plane view of ``view``: target, hand, their trails and the error vector."""
        size = tuple(view.preset.camera.image_size_px)
        drawer = self._image_views.get((width, line_px))
        if drawer is None or drawer.image_size_px != size:
            drawer = self._image_views[(width, line_px)] = ImageView(size, width, line_px)
        rows = view.rows
        if len(rows) == 0:  # a run not stepped yet (start, Reset, Load): its start, as it will be
            hand, target = start_px(view.preset)
            return drawer.render(target, hand)
        last = rows[-1]
        compared_hand = compared_trail = ref_hand = ref_trail = None
        if view.compared is not None and len(view.compared.rows):
            compared_trail = view.compared.rows[:, _P]
            compared_hand = tuple(compared_trail[-1])
        ref = view.reference
        if ref is not None and len(ref.rows):
            ref_rows = ref.rows[ref.rows[:, 0] <= last[0] + 1e-9]  # up to the live time
            if len(ref_rows):
                ref_trail = ref_rows[:, _P]
                ref_hand = tuple(ref_trail[-1])
        # image mode's lost frames, where the law was told the hand was (the held measurement)
        lost = rows[rows[:, _LOST] > 0.0][:, _PM] if rows.shape[1] > _LOST else rows[:0, _PM]
        return drawer.render(tuple(last[_REF]), tuple(last[_P]), rows[:, _REF], rows[:, _P],
                             compared_hand, compared_trail, ref_hand, ref_trail,
                             frame=view.camera_frame, detection_px=view.detection_px,
                             lost_px=lost if len(lost) else None)

    @staticmethod
    def view_key(view: RunView) -> tuple:
        """What the pushed scene, charts and status line depend on: equal keys, equal pictures.

        Every field of the view counts (a field added to RunView later counts too): arrays by
        their shape and bytes, dataclasses field by field, presets by value.
        """
        return _freeze(view)

    def render_once(self, push_plots: bool = True, only_if_changed: bool = False) -> RunView:
        """Push one frame of the scene (and the charts when ``push_plots``); returns its view.

        With ``only_if_changed`` (the render loop), nothing is sent when the view is the one
        pushed last, charts included: a finished or paused run costs the browser no traffic.
        """
        view = self.runner.view(self.window_s, max_rows=800)
        key = self.view_key(view)
        if only_if_changed and key == self._pushed_key and self.live.full_dirty:
            push_plots = True  # a pan of the full-run charts: draw it even when nothing else moved
        elif only_if_changed and key == self._pushed_key:
            if self._pushed_plots:
                self.confirm_controls()  # a settled browser edit is confirmed even when paused
                for event in self.runner.pop_events():
                    self._broadcast(event)
                return view
            push_plots = True  # the view stopped changing on a frame without charts: send them
        self._pushed_key, self._pushed_plots = key, push_plots
        # A new run (Reset, Load) gets a fresh picture at once, not up to frustum_every frames on.
        frustum = (self.render_count % self.frustum_every == 0 or len(view.rows) == 0
                   or view.generation != self._frustum_generation)
        self._frustum_generation = view.generation
        with self.server.atomic():
            # The frustum's own picture: small with thick lines, because the 3D view shrinks the
            # texture to ~150 px without mipmaps and thin lines vanish; a few times a second is
            # enough for it.
            self.scene.update(view, self.image_of(view, *FRUSTUM_IMAGE) if frustum else None)
            self.live.update_legend(view, self.scene.reached)
            self.run.update(view)
            self.session.update(view)
            if push_plots:
                self.live.update(view)
                self.live.update_image(self.image_of(view))
                self.disturbance.update(view)
        self.render_count += 1
        self.confirm_controls()
        for event in self.runner.pop_events():
            self._broadcast(event)
        return view

    def confirm_controls(self) -> None:
        """Show every tab the value in use of each control whose browser edits have settled."""
        now = time.monotonic()
        for ctl in self.controls:
            ctl.confirm(now)
        self.compare.confirm(now)

    def _broadcast(self, event: Event) -> None:
        titles = {RunStatus.DIVERGED.word: "Simulation diverged", "error": "Error",
                  RunStatus.FINISHED.word: "Run finished", RunStatus.REACHED.word: "Target reached",
                  RunStatus.LOST.word: "Marker lost"}
        bad = event.kind in (RunStatus.DIVERGED.word, "error", RunStatus.LOST.word)
        notify_all(self.server, titles.get(event.kind, "Simulation"), event.message, ok=not bad,
                   sticky=bad)
