"""Rig mode (app/rig): the closed loop on a simulated camera and robot, a recorded video through
cv2.VideoCapture, every safety stop triggered on purpose, and the UR class's base-frame mapping
against a recording fake of ur-rtde (tests/test_rig_ur.py runs it through the real ur-rtde
against a loopback UR controller)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from handeye_core.command import limit

from handeye_core.camera import Camera
from handeye_core.imaging import Renderer
from handeye_core.presets import load_builtin
from handeye_core.trace import INDEX

from app.rig.cameras import SimCamera
from app.rig.devices import open_camera, open_robot
from app.rig.robots import SimRobot
from app.rig.ur import URRobot
from app.rig.loop import RIG_INDEX, RigLoop
from app.rig.safety import Limits
from helpers import ctrl_c_in_the_rig_page, load_stretch, rig_processes_seen

RIG = {"camera.frame_period_s": 0.02, "controller.substeps": 20, "rig.speed_limit_mm_s": 300.0}


def _rig(**overrides):
    p = load_builtin("paper-simulation", {**RIG, **overrides})
    robot = SimRobot(p)
    return p, robot, RigLoop(p, SimCamera(p, robot), robot)


def _run(loop: RigLoop, p, seconds: float, start: int = 0) -> int:
    n = int(round(seconds / p.frame_dt_s))
    for k in range(start, start + n):
        loop.step(k * p.frame_dt_s)
    return start + n


def _reasons(loop: RigLoop) -> list[str]:
    return [s.reason for s in loop.stops.all()]


def test_sim_rig_stays_still_until_armed_then_catches_the_circle():
    p, robot, loop = _rig()
    start = robot.position()
    k = _run(loop, p, 1.0)
    assert np.array_equal(robot.position(), start)  # disarmed: never moved
    assert loop.arm() == ""
    _run(loop, p, 30.0, k)
    rows = loop.snapshot()
    e = np.hypot(rows[:, INDEX["p_x"]] - rows[:, INDEX["p_ref_x"]],
                 rows[:, INDEX["p_y"]] - rows[:, INDEX["p_ref_y"]])
    last = rows[:, 0] > rows[-1, 0] - 5.0
    assert e[last].max() < 3.0  # caught and tracked
    u = rows[:, [INDEX["u_x"], INDEX["u_y"]]]
    assert np.linalg.norm(u, axis=1).max() <= 300.0 + 1e-9  # every command clipped
    det = rows[:, [INDEX["pm_x"], INDEX["pm_y"]]] - rows[:, [INDEX["p_x"], INDEX["p_y"]]]
    assert np.abs(det).max() < 0.3  # the detections are the projection, sub-pixel
    assert loop.armed and _reasons(loop) == []


def _first_try(feed: bool) -> tuple[float, float]:
    """The steady RMS error (px per axis, t >= 10 s after Arm) of 40 s armed on the rig's own
    defaults for paper-simulation (rig_preset: 40 ms frames, 40 substeps, the 100 mm/s clip)."""
    from app.rig.config import rig_preset

    base = load_builtin("paper-simulation", {"controller.feed_applied": feed})
    p, _ = rig_preset(base, base, set(), "sim")
    robot = SimRobot(p)
    loop = RigLoop(p, SimCamera(p, robot), robot)
    k = _run(loop, p, 1.0)
    assert loop.arm() == ""
    _run(loop, p, 40.0, k)
    assert loop.armed and _reasons(loop) == []
    rows = loop.snapshot()
    steady = rows[:, 0] >= k * p.frame_dt_s + 10.0
    ex = rows[steady, INDEX["p_x"]] - rows[steady, INDEX["p_ref_x"]]
    ey = rows[steady, INDEX["p_y"]] - rows[steady, INDEX["p_ref_y"]]
    assert np.linalg.norm(rows[:, [INDEX["u_x"], INDEX["u_y"]]], axis=1).max() <= 100.0 + 1e-9
    return float(np.sqrt(np.mean(ex**2))), float(np.sqrt(np.mean(ey**2)))


def test_the_first_try_on_the_rigs_defaults_catches_and_tracks_the_circle():
    """The target: after Arm, on the rig's default limits (the 100 mm/s clip acts), a
    steady RMS <= 2 px in the rig's own rows; the law fed its own command (no anti-windup) winds
    up on the clip and does not hold it (the 150 -> 49 -> 125 px of the first report)."""
    assert max(_first_try(True)) <= 2.0
    assert max(_first_try(False)) > 2.0


def test_the_rig_command_starts_with_no_flag_runs_at_its_frame_rate_and_ctrl_c_stops_it(
        monkeypatch, tmp_path, capsys):
    """`handeye-dashboard rig --camera sim --robot sim` end to end: the loop's process, the
    simulated arm, the page."""
    from app.cli.main import main
    loops = rig_processes_seen(monkeypatch)
    ctrl_c = ctrl_c_in_the_rig_page(monkeypatch)
    armed = threading.Event()
    refused: list[str] = []

    def interrupt():
        # Every wait is bounded and Ctrl-C always comes (a helper that died waiting would leave
        # the command serving forever); what went wrong is asserted in the test's own thread.
        try:
            end = time.monotonic() + 240.0  # a cold cache compiles first
            while (not loops or len(loops[0].rows) < 25) and time.monotonic() < end:
                threading.Event().wait(0.02)
            while loops and time.monotonic() < end:  # a frame without the marker refuses Arm
                why = loops[0].arm()
                if not why:
                    break
                refused.append(why)
                threading.Event().wait(0.05)
            else:
                return
            first = len(loops[0].rows)
            while len(loops[0].rows) < first + 15 and time.monotonic() < end:
                threading.Event().wait(0.02)
            armed.set()
        finally:
            ctrl_c.set()  # what Ctrl-C does, in the page's loop

    threading.Thread(target=interrupt, daemon=True).start()
    # No preset flag: paper-simulation's camera runs every 1 ms step, the rig derives its frame.
    # The watchdog's deadline has tests of its own (test_rig_process.py); here a late frame on a
    # loaded machine must not stop the armed loop before it has moved.
    args = ["rig", "--camera", "sim", "--robot", "sim", "--port", "0", "--record-dir",
            str(tmp_path), "--set", "rig.deadline_margin_s=1.0"]
    assert main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "camera.frame_period_s = 0.04 s and controller.substeps = 40" in first
    loop = loops[0]
    assert armed.is_set(), \
        f"armed: {loop.armed}; Arm refused: {refused[-3:]}; stops: {_reasons(loop)}"
    assert (loop.preset.camera.frame_period_s, loop.preset.controller.substeps) == (0.04, 40)
    timing = loop.timing()
    assert 0.038 <= timing["period_p50"] < 0.2  # paced at 40 ms frames (slower if loaded)
    assert _reasons(loop)[-1] == "Ctrl-C" and not loop.armed
    assert not loop.child.is_alive()
    assert np.array_equal(loop.sim_arm.sim.command, np.zeros(3))
    rows = loop.snapshot()
    assert np.ptp(rows[:, INDEX["w_y"]]) > 0.0  # armed, the simulated arm moved
    assert set(np.unique(rows[:, RIG_INDEX["armed"]])) == {0.0, 1.0}  # before Arm, and after


def test_a_recorded_video_gives_the_positions_it_was_made_from(tmp_path):
    p = load_builtin("paper-simulation", RIG)
    cam = Camera.from_params(p.camera)
    renderer = Renderer(cam, p.marker)
    truth = [(-120.0 + 12.5 * k, 80.0 - 9.0 * k) for k in range(12)]
    path = str(tmp_path / "hand.avi")
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"FFV1"), 25, (cam.width, cam.height),
                          isColor=False)
    for px in truth:
        out.write(renderer.render(cam.back_project(px, 1500.0))[0])
    out.release()
    robot = SimRobot(p)
    loop = RigLoop(p, open_camera(path, p, robot), robot)
    _run(loop, p, 0.02 * (len(truth) + 2))
    rows = loop.snapshot()
    got = rows[:len(truth), [INDEX["pm_x"], INDEX["pm_y"]]]
    assert np.abs(got - np.array(truth)).max() < 0.25
    assert "the camera has no more frames" in _reasons(loop)


def test_an_image_folder_is_read_in_name_order(tmp_path):
    p = load_builtin("paper-simulation", RIG)
    cam = Camera.from_params(p.camera)
    r = Renderer(cam, p.marker)
    for k, px in enumerate([(10.0, 5.0), (20.0, 5.0)]):
        cv2.imwrite(str(tmp_path / f"f{k:02d}.png"), r.render(cam.back_project(px, 1500.0))[0])
    robot = SimRobot(p)
    loop = RigLoop(p, open_camera(str(tmp_path), p, robot), robot)
    _run(loop, p, 0.06)
    assert loop.snapshot()[:2, INDEX["pm_x"]] == pytest.approx([10.0, 20.0], abs=0.25)


class _Blind:
    """A camera wrapper that shows background only while ``blind`` is set."""

    def __init__(self, inner: SimCamera, background: int):
        self.inner, self.background, self.blind = inner, background, False

    def read(self):
        frame = self.inner.read()
        return np.full_like(frame, self.background) if self.blind else frame

    def close(self):
        pass


def test_lost_detection_beyond_max_lost_frames_stops_and_disarms():
    p = load_builtin("paper-simulation", {**RIG, "camera.max_lost_frames": 3})
    robot = SimRobot(p)
    cam = _Blind(SimCamera(p, robot), p.marker.background)
    loop = RigLoop(p, cam, robot)
    k = _run(loop, p, 0.1)
    assert loop.arm() == ""
    k = _run(loop, p, 0.5, k)
    cam.blind = True
    k = _run(loop, p, 3 * p.frame_dt_s, k)
    assert loop.armed  # 3 lost frames are ridden through on the last measurement
    _run(loop, p, p.frame_dt_s, k)
    assert not loop.armed and "marker lost for 4 frames" in _reasons(loop)[-1]
    assert np.array_equal(robot.command, np.zeros(3))
    assert loop.arm() != ""  # not armed again while the marker is not seen


def test_a_missed_deadline_stops_and_disarms():
    p, robot, loop = _rig()
    k = _run(loop, p, 0.2)
    loop.arm()
    late = k * p.frame_dt_s + p.frame_dt_s + p.rig.deadline_margin_s + 0.01
    loop.step((k - 1) * p.frame_dt_s + 0.001)  # on time
    loop.step(late)
    assert not loop.armed and _reasons(loop)[-1].startswith("deadline missed")
    assert np.array_equal(robot.command, np.zeros(3))


def test_any_exception_in_the_loop_stops_and_disarms():
    p, robot, loop = _rig()
    k = _run(loop, p, 0.2)
    loop.arm()

    def broken():
        raise OSError("encoder read failed")

    robot.position = broken
    loop.step(k * p.frame_dt_s)
    assert not loop.armed
    assert _reasons(loop)[-1] == "exception in the control loop: OSError: encoder read failed"


def test_the_workspace_box_stops_commands_at_its_faces_and_a_hand_outside_stops_the_arm():
    p = load_builtin("paper-simulation", {**RIG, "rig.workspace_min_mm": [-50, -50, -50],
                                          "rig.workspace_max_mm": [50, 50, 50]})
    lim = Limits(p)
    rng = np.random.default_rng(0)
    ix, iy = 1, 2  # paper-simulation's axis_map (y, z)
    for _ in range(200):  # never past a face within the frame, never faster than the limit
        w = rng.uniform(-50, 50, 3)
        u = limit(lim.of(ix, iy, w, 0.02, True), *rng.normal(0, 500, 2))
        v = np.zeros(3)
        v[[ix, iy]] = u
        assert np.linalg.norm(v) <= 300.0 + 1e-9
        assert ((w + v * 0.02 >= -50 - 1e-9) & (w + v * 0.02 <= 50 + 1e-9)).all()
    robot = SimRobot(p)
    loop = RigLoop(p, SimCamera(p, robot), robot)
    k = _run(loop, p, 0.1)
    assert loop.arm() == ""
    k = _run(loop, p, 5.0, k)  # the circle needs more room than the box: the hand waits at a face
    w = robot.position()
    assert loop.armed and lim.inside(w) and np.isclose(np.abs(w).max(), 50.0, atol=1.0)
    robot.plant._s[8:11] = (0.0, 80.0, 0.0)  # pushed out of the box (by hand, say)
    loop.step(k * p.frame_dt_s)
    assert not loop.armed and "left the workspace box" in _reasons(loop)[-1]
    assert loop.arm() == "the hand is outside the workspace box"


def test_the_last_tab_closing_stops_the_arm(tmp_path):
    from app.rig.page import RigPage
    from app.server.origin import start_server

    p, robot, loop = _rig()
    server = start_server("127.0.0.1", 0, (), label="t", verbose=False)
    try:
        page = RigPage(server, loop, p, "t", tmp_path)
        _run(loop, p, 0.1)
        loop.arm()
        page.update()
        assert "ARMED" in page.status.content
        page._on_disconnect(None)  # viser calls this as a tab closes; none is left
        assert not loop.armed and _reasons(loop)[-1] == "the last browser tab closed"
        page.update()
        assert "the last browser tab closed" in page.stops_md.content
    finally:
        server.stop()


class _FakeRtde:
    """A stand-in for ur-rtde's RTDEControlInterface and RTDEReceiveInterface: records calls."""

    def __init__(self, host: str):
        self.host, self.calls = host, []

    def __getattr__(self, name):
        def call(*args):
            self.calls.append((name, args))
            return [0.1, -0.2, 0.3, 0.0, 0.0, 0.0] if name == "getActualTCPPose" else True
        return call


def test_the_ur_robot_speaks_speedL_in_the_base_frame_to_a_stand_in():
    p = load_builtin("paper-simulation", {"arm.base_rpy_deg": [0.0, 0.0, 90.0],
                                          "arm.base_position_mm": [100.0, 0.0, 0.0]})
    ur = URRobot("10.0.0.9", p, control=_FakeRtde, receive=_FakeRtde)
    assert ur.rtde_c.host == "10.0.0.9"
    assert ur.position() == pytest.approx([100.0 + 200.0, 100.0, 300.0])  # Rz(90) then shift
    ur.speed(np.array([0.0, 50.0, 0.0]))  # world +y is base +x under a 90 deg yaw
    name, (xd, acc, t) = ur.rtde_c.calls[-1]
    assert name == "speedL" and xd == pytest.approx([0.05, 0.0, 0.0, 0, 0, 0]) and acc == 0.25
    ur.stop()
    assert ur.rtde_c.calls[-1][0] == "speedStop"
    ur.close()
    assert [c[0] for c in ur.rtde_c.calls[-3:]] == ["speedStop", "stopScript", "disconnect"]


def test_bad_rig_arguments_are_one_line_errors(capsys):
    from app.cli.main import main

    assert main(["rig", "--camera", "/no/such/thing.avi"]) == 2
    assert "--camera" in capsys.readouterr().err
    assert main(["rig", "--robot", "kuka:1.2.3.4"]) == 2
    assert "expected sim, mujoco or ur:HOST" in capsys.readouterr().err
    with pytest.raises(ValueError):
        open_robot("ur:", load_builtin("paper-simulation"))


def test_record_writes_the_rows_the_changes_and_the_stops(tmp_path):
    import csv
    import json

    from app.rig.page import RigPage
    from app.server.origin import start_server

    p, robot, loop = _rig()
    server = start_server("127.0.0.1", 0, (), label="t", verbose=False)
    try:
        page = RigPage(server, loop, p, "t", tmp_path)

        class _Event:
            client = None

        page._on_record(_Event())
        k = _run(loop, p, 0.2)
        loop.arm()
        assert page.editor.change({"controller.x.k0": 75.0}) == []
        _run(loop, p, 0.2, k)
        loop.disarm()
        page.update()
        page._on_record(_Event())
    finally:
        server.stop()
    (trace,) = tmp_path.glob("rig-*.csv")
    rows = list(csv.reader(trace.open()))
    assert rows[0][-1] == "armed" and len(rows) - 1 == len(loop.snapshot())
    session = json.loads(trace.with_suffix(".session.json").read_text())
    assert session["preset"]["controller"]["x"]["k0"] == p.controller.x.k0
    assert [(c["key"], c["new"]) for c in session["changes"]] == [("controller.x.k0", 75.0)]
    assert session["stops"][-1]["reason"] == "disarmed by the user"
    assert loop.law.p[12] == 75.0  # the compiled law's packed k0 (adrc.pack_axis) was swapped


def test_a_sim_robot_command_expires_by_itself():
    """A command that is not renewed holds for rig.command_expiry_s of the robot's time, then the
    hand stands still: it moves v x expiry and no more."""
    p = load_builtin("paper-simulation", {**RIG, "rig.command_expiry_s": 0.2})
    robot = SimRobot(p)
    w0 = robot.position()
    robot.speed(np.array([0.0, 50.0, 0.0]))
    for _ in range(50):  # 1 s in 20 ms ticks, no new command
        robot.tick(0.02)
    assert robot.position() - w0 == pytest.approx([0.0, 50.0 * 0.2, 0.0], abs=1e-6)
    robot.speed(np.array([0.0, 0.0, -40.0]))  # a new command renews it
    robot.tick(0.1)
    assert robot.position()[2] - w0[2] == pytest.approx(-4.0, abs=1e-6)


def test_the_page_sees_when_the_speed_clip_and_a_workspace_face_cut_the_command():
    """What _command reports against what the limits must do: while catching up the law asks
    for more than the limit (applied = the limit, same direction); at the box's face the axis
    pointing out is cut, and the face named is the one the hand nears (within what a command can
    carry it over its life, rig.command_expiry_s, at the speed limit), never passes."""
    p = load_builtin("paper-simulation", {**RIG, "rig.speed_limit_mm_s": 100.0,
                                          "rig.workspace_max_mm": [500, 200, 500]})
    robot = SimRobot(p)
    loop = RigLoop(p, SimCamera(p, robot), robot)
    k = _run(loop, p, 0.1)
    assert loop.arm() == ""
    clipped = []
    faces = []
    for i in range(k, k + int(8.0 / p.frame_dt_s)):
        loop.step(i * p.frame_dt_s)
        info = loop.info
        if info.clipped:
            clipped.append(info)
        if info.faces:
            faces.append((info, robot.position()))
    assert clipped, "the circle's catch-up should ask for more than 100 mm/s"
    for info in clipped:
        assert info.applied_speed == pytest.approx(100.0, rel=1e-6) or info.faces
        c, a = np.array(info.commanded), np.array(info.applied)
        if not info.faces:
            assert c[0] * a[1] - c[1] * a[0] == pytest.approx(0.0, abs=1e-6) and c @ a > 0
    assert faces, "the circle needs y above 200 mm: the face y = 200 must cut"
    for info, w in faces:
        (face,) = info.faces
        assert (face.axis, face.side, face.at_mm) == ("y", "max", 200.0)
        reach = 100.0 * max(p.frame_dt_s, p.rig.command_expiry_s)  # mm, at the speed limit
        assert 200.0 - reach - 1e-6 <= w[1] <= 200.0 + 1e-9
    rows = loop.snapshot()
    law = np.hypot(rows[:, RIG_INDEX["u_law_x"]], rows[:, RIG_INDEX["u_law_y"]])
    assert law.max() > 100.0 and np.hypot(rows[:, INDEX["u_x"]], rows[:, INDEX["u_y"]]).max() \
        <= 100.0 + 1e-9


def _refusal(capsys, *sets: str) -> str:
    from app.cli.main import main

    args = ["rig", "--port", "0"]
    for kv in sets:
        args += ["--set", kv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_a_rig_preset_that_cannot_run_is_one_line_naming_every_key(capsys):
    # too fast a camera: the hint names both keys, and its values run and keep the 1 ms law step
    err = _refusal(capsys, "camera.frame_period_s=0.002")
    assert "camera.frame_period_s=0.04" in err and "controller.substeps=40" in err
    from app.rig.config import rig_preset

    fixed = load_builtin("paper-simulation", {"camera.frame_period_s": 0.04,
                                              "controller.substeps": 40})
    run, _ = rig_preset(fixed)
    assert run.frame_dt_s / run.controller.substeps == pytest.approx(0.001)
    # faster than the arm's own limit is refused, not clipped quietly
    err = _refusal(capsys, "robot.speed_limit_mm_s=50")
    assert "rig.speed_limit_mm_s = 100" in err and "robot.speed_limit_mm_s = 50" in err
    # every problem at once, each with its keys
    err = _refusal(capsys, "robot.speed_limit_mm_s=50", "rig.command_expiry_s=0.05",
                   "rig.workspace_max_mm=[500, -100, 500]")
    for key in ("rig.speed_limit_mm_s", "rig.command_expiry_s", "rig.workspace_max_mm",
                "robot.start_px"):
        assert key in err


def test_a_frame_period_given_alone_keeps_the_presets_law_step():
    from app.rig.config import rig_preset

    base = load_builtin("paper-simulation")
    given = load_builtin("paper-simulation", {"camera.frame_period_s": 0.05})
    run, notes = rig_preset(given, base, {"camera.frame_period_s"})
    assert (run.camera.frame_period_s, run.controller.substeps) == (0.05, 50)
    assert "controller.substeps = 50" in notes[0]
    mine = load_builtin("paper-simulation", {"camera.frame_period_s": 0.05,
                                             "controller.substeps": 5})
    run, _ = rig_preset(mine, base, {"camera.frame_period_s", "controller.substeps"})
    assert run.controller.substeps == 5  # what the user set is never changed


class _Tab:
    """A tab's stand-in: the notifications it was shown, (title, body)."""

    def __init__(self) -> None:
        self.notes: list[tuple[str, str]] = []

    def add_notification(self, title: str, body: str, **_kw) -> None:
        self.notes.append((title, body))


def _tmpfs(where: Path, options: str) -> None:
    import subprocess

    where.mkdir(parents=True, exist_ok=True)
    if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                      capture_output=True, timeout=10).returncode:
        pytest.skip("needs a tmpfs mount (root)")


def _umount(where: Path) -> None:
    import subprocess

    subprocess.run(["umount", str(where)], capture_output=True, timeout=10)


def test_record_into_a_read_only_or_full_folder_is_told_in_the_tab(tmp_path):
    """Record into a read-only folder is said in the tab, with no OSError traceback in the log;
    a disk that fills while recording is the same failure later."""
    from app.rig.page import RigPage
    from app.server.origin import start_server

    ro, full = tmp_path / "ro", tmp_path / "full"
    _tmpfs(ro, "ro,size=64k")
    p, robot, loop = _rig()
    server = start_server("127.0.0.1", 0, (), label="t", verbose=False)
    try:
        _tmpfs(full, "size=16k")
        tab = _Tab()

        class _Event:
            client = tab

        page = RigPage(server, loop, p, "t", ro / "rec")
        page._on_record(_Event())
        assert tab.notes[-1][0] == "Not recording" and "Read-only file system" in tab.notes[-1][1]
        assert page.record_button.label == "Record" and page._writer is None
        page = RigPage(server, loop, p, "t", full)
        server.get_clients = lambda: {0: tab}  # type: ignore[method-assign]  # the tabs told
        page._on_record(_Event())
        assert tab.notes[-1][0] == "Recording"
        k = 0
        for _ in range(40):  # 16 kB of rows fill the disk within a few seconds of frames
            k = _run(loop, p, 0.25, k)
            page.update()
            if page._writer is None:
                break
        assert page._writer is None and page.record_button.label == "Record"
        assert tab.notes[-1][0] == "Recording stopped" and "No space left" in tab.notes[-1][1]
        assert not [f for f in full.iterdir() if f.name.endswith(".tmp")]
    finally:
        server.stop()
        _umount(full)
        _umount(ro)


def test_sigterm_stops_the_rig_with_the_reason_the_docs_give(monkeypatch, tmp_path):
    """docs/images-and-rig.md's stop table: SIGTERM's reason is `SIGTERM`."""
    import os
    import signal

    from app.cli.main import main
    loops = rig_processes_seen(monkeypatch)

    def terminate() -> None:
        end = time.monotonic() + 60.0
        while (not loops or len(loops[0].rows) < 5) and time.monotonic() < end:
            threading.Event().wait(0.02)
        os.kill(os.getpid(), signal.SIGTERM)  # what a service manager sends

    threading.Thread(target=terminate, daemon=True).start()
    assert main(["rig", "--port", "0", "--record-dir", str(tmp_path)]) == 0
    assert _reasons(loops[0])[-1] == "SIGTERM" and not loops[0].child.is_alive()


def _huge_png(path: Path, width: int, height: int) -> None:
    """A PNG whose header says ``width`` x ``height`` grey pixels, with only its first rows of
    data (a decoder allocates the whole image from the header before it reads them)."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    rows = zlib.compress((b"\0" * (width + 1)) * 4)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height,
                                                                       8, 0, 0, 0, 0))
                     + chunk(b"IDAT", rows) + chunk(b"IEND", b""))


def test_a_camera_frame_past_max_image_mpx_is_refused_before_it_is_decoded(tmp_path):
    """A folder of small PNGs that decode to 30000 x 30000 would take the rig to 2.7 GB.
    Here the child's address space is bounded to 1.5 GB: a decode would not fit."""
    import resource
    import subprocess
    import sys

    folder = tmp_path / "frames"
    folder.mkdir()
    _huge_png(folder / "0001.png", 30000, 30000)

    def bound() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (1536 << 20, 1536 << 20))

    root = Path(__file__).resolve().parent.parent
    for camera, said in ((str(folder), "0001.png: its frames are 30000 x 30000 px = 900.0 Mpx, "
                                       "more than camera.max_image_mpx = 16"),
                         ("99", "--camera 99: OpenCV cannot open it")):
        proc = subprocess.run([sys.executable, "-m", "app.cli", "rig", "--camera", camera,
                               "--port", "0", "--record-dir", str(tmp_path / "rec")],
                              capture_output=True, text=True, timeout=120, cwd=root,
                              preexec_fn=bound, env={**__import__("os").environ,
                                                     "PYTHONPATH": str(root)})
        lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("INFO ")]
        assert proc.returncode == 2 and len(lines) == 1 and said in lines[0], proc.stderr
        assert "WARN" not in proc.stderr and "VIDEOIO" not in proc.stderr  # OpenCV's own prints


def test_a_camera_whose_open_hangs_is_refused_at_the_deadline(monkeypatch):
    """Only FFmpeg honours OpenCV's open timeout: a backend whose open blocks (V4L2 on a wedged
    device) is abandoned at OPEN_DEADLINE_S, in one line, whatever the backend does."""
    from app.rig import cameras

    release = threading.Event()

    class Wedged:
        def __init__(self, *args, **kwargs):
            release.wait(30.0)  # bounded, so the abandoned worker ends with the test

        def isOpened(self):
            return False

    monkeypatch.setattr(cv2, "VideoCapture", Wedged)
    monkeypatch.setattr(cameras, "OPEN_DEADLINE_S", 0.3)
    t = time.monotonic()
    try:
        with pytest.raises(RuntimeError, match=r"^--camera 0: OpenCV did not open it within "
                                               r"0.3 s$"):
            cameras.VideoCamera(0, load_builtin("paper-simulation"))
        assert time.monotonic() - t < 0.3 + 1.0 * load_stretch()
    finally:
        release.set()
