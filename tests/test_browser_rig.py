"""The rig page in a real browser, used as a user would: Arm, watch the command be clipped and cut
at a workspace face, Record, Stop. The loop runs in its own process on the simulated camera and
arm; the page is served from this process (as serve.py does)."""

from __future__ import annotations

import csv
import threading
import pytest

from devtools.chromium import new_page
from handeye_core.presets import load_builtin
from helpers import browser_marks, wait_for

from app.rig.page import RigPage
from app.rig.proc import RigProcess
from app.server.origin import start_server

pytestmark = browser_marks()


@pytest.fixture()
def rig(tmp_path):
    # The circle needs y up to 300 mm: a face at y = 100 mm cuts it (early in the lap); the
    # catch-up asks for more than 100 mm/s, the speed clip. A long margin: a loaded machine's
    # late frame is not a stop.
    p = load_builtin("paper-simulation", {"camera.frame_period_s": 0.04,
                                          "controller.substeps": 40,
                                          "rig.workspace_max_mm": [500, 100, 500],
                                          "rig.deadline_margin_s": 1.0})
    loop = RigProcess(p, "sim", "sim")
    loop.start()
    server = start_server("127.0.0.1", 0, (), label="t", verbose=False)
    page = RigPage(server, loop, p, "paper-simulation", tmp_path / "recordings")
    quit = threading.Event()

    def redraw():
        while not quit.wait(1.0 / 15.0):
            page.update()

    th = threading.Thread(target=redraw, daemon=True)
    th.start()
    try:
        yield loop, server.get_port(), tmp_path / "recordings"
    finally:
        quit.set()
        th.join(2.0)
        loop.close("test done")
        server.stop()


def _text(tab) -> str:
    return tab.locator("body").inner_text()


def test_arm_clip_face_record_stop_as_a_user(rig, browser, tmp_path):
    """Screenshots of each state land in the test's tmp_path (run with --basetemp to keep them)."""
    loop, port, folder = rig
    shots = tmp_path / "shots"
    tab = new_page(browser, viewport={"width": 1400, "height": 1000})
    try:
        tab.goto(f"http://127.0.0.1:{port}")
        tab.set_default_timeout(60_000)
        arm = tab.get_by_role("button", name="Arm", exact=True)
        arm.wait_for()
        wait_for(lambda: "DISARMED — zero speed" in _text(tab), 30, "the disarmed banner")
        shots.mkdir()
        tab.screenshot(path=str(shots / "rig-disarmed.png"))
        for _ in range(50):  # the first frames may not have the marker yet
            arm.click()
            if wait_for_quiet(lambda: loop.armed, 1.0):
                break
        assert loop.armed
        wait_for(lambda: "ARMED — the arm may move" in _text(tab), 30, "the armed banner")
        wait_for(lambda: "clipped to the 100 mm/s limit" in _text(tab), 30,
                 "the speed clip shown")
        tab.screenshot(path=str(shots / "rig-clipped.png"))
        tab.get_by_role("button", name="Record", exact=True).click()
        wait_for(lambda: "cut at the workspace face y = 100 mm (max)" in _text(tab), 150,
                 "the face shown")
        tab.screenshot(path=str(shots / "rig-face.png"))
        tab.get_by_role("button", name="Stop (zero speed, disarm)", exact=True).click()
        wait_for(lambda: not loop.armed, 10, "Stop to disarm")
        wait_for(lambda: "DISARMED — zero speed" in _text(tab), 30, "the banner back")
        wait_for(lambda: "disarmed by the user" in _text(tab), 30, "the stop listed")
        wait_for(lambda: loop.snapshot()[-1, -1] == 0.0, 10, "a disarmed row")
        wait_for(lambda: "Loop period p50" in _text(tab), 10, "the timing")
        tab.get_by_role("button", name="Stop recording", exact=True).click()
        wait_for(lambda: list(folder.glob("rig-*.session.json")), 10, "the recording written")
        tab.screenshot(path=str(shots / "rig-stopped.png"))
    finally:
        tab.close()
    (trace,) = folder.glob("rig-*.csv")
    rows = list(csv.DictReader(trace.open()))
    armed = [float(r["armed"]) for r in rows]
    # Record was pressed while armed: the file starts armed (not with the disarmed history
    # before it), and ends with the frames after Stop
    assert armed[0] == 1.0 and armed[-1] == 0.0 and 0.0 not in armed[:armed.index(0.0)]


def wait_for_quiet(predicate, timeout_s: float) -> bool:
    try:
        wait_for(predicate, timeout_s)
        return True
    except AssertionError:
        return False
