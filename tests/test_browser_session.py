"""Real-browser tests: a tuning session recorded through the browser replays exactly;
its 3D recording opens offline in viser's client; a report page opens from disk.

The live oracle is the runner's own rows (the recorder keeps them all for this test, which it does
not do in normal use); the replay is ``handeye_core.session.replay`` of the downloaded file.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from devtools.chromium import new_page
from handeye_core import presets as store
from handeye_core import session as ses
from helpers import browser_marks, by_id, served_dashboard, show_gains, wait_for
from helpers import mouse_click as press
from helpers import row_input as row_inputs

pytestmark = browser_marks()


def _keep_rows(dash) -> None:
    dash.runner.session.keep_rows = []  # the live rows, to compare the replay with


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory):
    # A long run, so that it never ends (and pauses) while the slow page is driven.
    preset = store.load_builtin("paper-simulation", {"scenario.duration_s": 600.0})
    with served_dashboard(tmp_path_factory.mktemp("presets"), preset, name="paper-simulation",
                          autoplay=False, before_start=_keep_rows) as started:
        yield started


@pytest.fixture(scope="module")
def page(app, open_page):
    _, server = app
    # Narrow: the 3D view between the two panels stays small, so software WebGL leaves the page's
    # main thread free for the GUI on a loaded 2-core machine. Generous timeouts: a loaded 2-core
    # machine stalls the page.
    return open_page(server.get_port(), 1000, 760, timeout_ms=90_000, accept_downloads=True)


def type_into(box, text: str) -> None:
    box.fill(text, force=True)  # force: the panel re-renders while the run goes on
    box.page.keyboard.press("Enter")  # the focus is in the box after fill


def type_until(box_of, text: str, applied, what: str) -> None:
    """Type ``text`` into ``box_of()`` until ``applied()`` holds: once more if the first typing
    has not reached the simulation in 15 s (once, in a slow run, a value filled into a box of a
    folder that had just been opened never reached the server; the session recorded is the same
    either way, as only what reached the server is recorded)."""
    type_into(box_of(), text)
    end = time.monotonic() + 15.0
    while time.monotonic() < end:
        if applied():
            return
        time.sleep(0.02)
    type_into(box_of(), text)
    wait_for(applied, what=what)


def pump_until(page, predicate, timeout_s: float) -> None:
    """Wait for a condition fed by Playwright events: they arrive only inside Playwright calls."""
    end = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < end:
        page.wait_for_timeout(250)


def sim_preset(dash):
    return dash.runner.sim.preset


def test_a_session_recorded_in_the_browser_replays_exactly(app, page, tmp_path) -> None:
    dash, _ = app
    runner = dash.runner
    press(page.get_by_role("button", name="Play", exact=True))  # paused at t = 0 until now
    wait_for(lambda: runner.view().t > 0.3, what="the run to start")
    # 1. a gain
    show_gains(page)
    type_into(by_id(page, dash.gains.controls["controller.x.k0"].handles[0]), "90")
    wait_for(lambda: sim_preset(dash).controller.x.k0 == 90.0, what="k0 = 90 in the sim")
    # 2. the noise
    press(page.get_by_role("tab", name="Setup"))
    press(page.get_by_text("Disturbance", exact=True))
    sigma = dash.setup.controls["noise.sigma_px"].handles[0]
    type_until(lambda: by_id(page, sigma).locator("xpath=following-sibling::div//input"), "0.8",
               lambda: sim_preset(dash).noise.sigma_px == 0.8, "sigma = 0.8 in the sim")
    # 3. the camera pose
    trans = dash.setup.controls["camera.translation_mm"].handles[0]
    type_until(lambda: row_inputs(page, trans).nth(2), "1480",
               lambda: sim_preset(dash).camera.translation_mm[2] == 1480.0, "camera moved")
    # 4. a Reset
    generation = runner.view().generation
    press(page.get_by_role("button", name="Reset", exact=True))
    wait_for(lambda: runner.view().generation > generation, what="the reset")
    wait_for(lambda: runner.view().t > 0.3, what="the run after the reset")
    # 5. a gain after the reset, then Pause
    show_gains(page)
    type_into(by_id(page, dash.gains.controls["controller.x.k0"].handles[0]), "70")
    wait_for(lambda: sim_preset(dash).controller.x.k0 == 70.0, what="k0 = 70 in the sim")
    time.sleep(0.3)
    press(page.get_by_role("button", name="Pause", exact=True))
    wait_for(lambda: not runner.view().playing, what="the pause")

    press(page.get_by_role("tab", name="Presets"))
    with page.expect_download() as info:
        press(page.get_by_role("button", name="Download session", exact=True))
    path = tmp_path / "session.toml"
    info.value.save_as(path)
    session = ses.loads(path.read_text(encoding="utf-8"), path.name)
    kinds = [c.kind for c in session.changes]
    assert kinds.count("set") >= 4 and kinds.count("reset") >= 1
    assert kinds[0] == "play" and kinds[-1] == "pause"
    keys = {k for c in session.changes for k in c.updates}
    assert {"controller.x.k0", "noise.sigma_px", "camera.translation_mm"} <= keys

    result = ses.replay(session)
    live = np.concatenate(runner.session.keep_rows)
    assert result.rows.shape == live.shape and len(live) == session.steps
    np.testing.assert_array_equal(result.rows, live)  # every column, bit for bit
    assert result.matches is True
    app_state["session_path"] = path
    app_state["session"] = session


app_state: dict = {}


def test_export_3d_recording_opens_offline_in_the_pinned_viser_client(app, page, browser,
                                                                      tmp_path) -> None:
    dash, _ = app
    import viser

    from app.gui.recording import decode

    if "session" not in app_state:
        pytest.skip("needs the recorded session of the test before")
    downloads = []
    page.on("download", downloads.append)
    press(page.get_by_role("tab", name="Presets"))
    press(page.get_by_role("button", name="Export 3D recording", exact=True))
    job = dash.session.job
    pump_until(page, lambda: len(downloads) >= 2 or bool(job.error), 150)
    assert not job.error
    assert len(downloads) == 2, f"export downloads: {len(downloads)}, job running: {job.running}"
    files = {}
    for d in downloads:
        target = tmp_path / d.suggested_filename
        d.save_as(target)
        files[target.suffix] = target
    rec = files[".viser"].read_bytes()
    assert 0 < len(rec) < 20e6
    data = decode(rec)
    assert data["viserVersion"] == viser.__version__ == "1.1.1"
    assert len(data["messages"]) > 100 and data["durationSeconds"] > 1.0
    viewer = new_page(browser)
    logs: list[str] = []
    viewer.on("console", lambda m: logs.append(m.text))
    viewer.goto(files[".html"].as_uri())
    pump_until(viewer, lambda: any("loaded! Saved with Viser version: 1.1.1" in m for m in logs),
               90)
    assert any("loaded! Saved with Viser version: 1.1.1" in m for m in logs), logs[:20]
    viewer.close()


def test_uploading_the_session_plays_it_back_to_the_same_rows(app, page) -> None:
    dash, _ = app
    if "session" not in app_state:
        pytest.skip("needs the recorded session of the test before")
    session, path = app_state["session"], app_state["session_path"]
    press(page.get_by_role("tab", name="Presets"))
    dash.runner.set_speed(5.0)
    upload = page.locator(f'[id="file_upload_{dash.session.upload_button._impl.uuid}"]')
    upload.set_input_files(str(path))
    wait_for(lambda: dash.runner.playing_back, what="the playback to start")
    wait_for(lambda: not dash.runner.playing_back and not dash.runner.playing, timeout_s=90,
             what="the playback to end")
    again = dash.runner.session_snapshot()
    assert again.steps == session.steps and again.digest == session.digest
    # The controls follow on the render thread's next frame after the playback's end.
    k0 = dash.gains.controls["controller.x.k0"].handles[0]
    wait_for(lambda: dash.editor.preset.controller.x.k0 == 70.0 and k0.value == 70.0,
             timeout_s=10, what="the controls to show where the playback ended")


def test_a_report_page_opens_from_disk_with_every_figure(browser, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from app.cli.main import main

    assert main(["report", "paper-simulation", "ibvs-circle", "--out", str(tmp_path),
                 "--duration", "5"]) == 0
    pg = browser.new_page()
    pg.goto((tmp_path / "index.html").as_uri())
    imgs = pg.locator("img")
    assert imgs.count() == 3
    pg.wait_for_function("Array.from(document.images).every(i => i.complete)")
    widths = pg.evaluate("Array.from(document.images).map(i => i.naturalWidth)")
    assert all(w > 500 for w in widths), widths
    assert pg.locator("table").first.is_visible()
    pg.close()
