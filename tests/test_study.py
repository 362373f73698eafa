"""The robustness study: the pose grid's geometry (checked with independent vector algebra and
OpenCV), the nominal pose is the preset's own run bit for bit, every controller keeps its
nominal-pose model (IBVS its calibration), the CSV / summary / map and the CLI."""

from __future__ import annotations

import csv
import json
import math

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.cli.main import main
from handeye_core.batch import run_batch
from handeye_core.camera import Camera
from handeye_core.presets import PresetError, load_builtin, preset_from_dict
from handeye_core.sim import Simulation
from handeye_core.study import (COLUMNS, Pose, StudyPreset, StudySpec, camera_overrides,
                                hand_problem, moved_camera, parse_range, run_study, study_base,
                                target_problem, view_problem)

SHORT = {"scenario.duration_s": 3.0, "metrics.settle_s": 1.0}


def _preset(name: str, **extra):
    return load_builtin(name, overrides={**SHORT, **extra})


def _unit(v):
    return v / np.linalg.norm(v)


def test_parse_range() -> None:
    assert parse_range("yaw", "-30:30:7").values == (-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0)
    assert parse_range("yaw", "5:9:1").values == (5.0,)
    for bad in ("1:2", "a:b:3", "0:1:0", "nan:1:3"):
        with pytest.raises(PresetError) as refused:
            parse_range("yaw", bad)
        (problem,) = refused.value.found  # a Problem: its field, value and flag, for each caller
        assert (problem.field, problem.value, problem.flag) == ("yaw", bad, "--yaw")


@pytest.mark.parametrize("name", ["paper-simulation", "paper-experiment"])
def test_a_pose_swings_the_camera_about_its_own_axes_around_the_pivot(name) -> None:
    p = load_builtin(name)
    c0 = Camera.from_params(p.camera)
    pivot = c0.centre_mm + p.robot.start_depth_mm * c0.R[2]
    x0, y0, z0 = c0.R  # camera axes in the world
    yaw = moved_camera(p, Pose(25.0, 0.0, p.robot.start_depth_mm))
    # pure yaw: about the camera's own y axis, which stays put; the axis turns 25 deg toward +x
    assert np.allclose(yaw.R[1], y0, atol=1e-12)
    expected_z = math.cos(math.radians(25)) * z0 + math.sin(math.radians(25)) * x0
    assert np.allclose(yaw.R[2], expected_z, atol=1e-12)
    pitch = moved_camera(p, Pose(0.0, 15.0, p.robot.start_depth_mm))
    assert np.allclose(pitch.R[0], x0, atol=1e-12)
    # positive pitch turns the optical axis toward image up (-y)
    assert np.dot(pitch.R[2], -y0) == pytest.approx(math.sin(math.radians(15)), abs=1e-12)
    both = moved_camera(p, Pose(-20.0, 30.0, 900.0))
    for cam, d in ((yaw, p.robot.start_depth_mm), (pitch, p.robot.start_depth_mm), (both, 900.0)):
        # still looking at the pivot, from the given distance along the optical axis
        assert np.allclose(_unit(pivot - cam.centre_mm), cam.R[2], atol=1e-12)
        assert np.linalg.norm(pivot - cam.centre_mm) == pytest.approx(d, rel=1e-12)
        assert np.allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(cam.R) == pytest.approx(1.0)


def test_the_preset_written_for_a_pose_is_that_camera_and_starts_the_hand_where_it_was() -> None:
    p = load_builtin("paper-experiment")  # camera_in_world form, start away from the centre
    pose = Pose(20.0, -10.0, 1700.0)
    q = preset_from_dict(study_base(p, None), "t", camera_overrides(p, pose))
    cam, want = Camera.from_params(q.camera), moved_camera(p, pose)
    assert np.allclose(cam.R, want.R, atol=1e-12) and np.allclose(cam.t, want.t, atol=1e-9)
    start0 = Camera.from_params(p.camera).back_project(p.robot.start_px, p.robot.start_depth_mm)
    start = cam.back_project(q.robot.start_px, q.robot.start_depth_mm)
    assert np.allclose(start, start0, atol=1e-9)
    # OpenCV projects the hand's start with the moved camera to the start_px written
    rvec, _ = cv2.Rodrigues(cam.R)
    K = np.array([[cam.fx, 0, 0], [0, cam.fy, 0], [0, 0, 1.0]])
    px, _ = cv2.projectPoints(start0[None, :], rvec, cam.t, K, None)
    assert np.allclose(px.ravel(), q.robot.start_px, atol=1e-9)


def _close(a, b) -> bool:
    if isinstance(a, list):
        return all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
    return a == b


@pytest.mark.parametrize("name", ["paper-simulation", "ibvs-circle"])
def test_a_zero_offset_reproduces_the_presets_single_run_exactly(name) -> None:
    p = _preset(name)
    spec = StudySpec([StudyPreset(name, p)], (-10.0, 0.0), (0.0,), None, seeds=1, duration_s=None)
    members = [m for *_, m in spec.members()]
    built = [preset_from_dict(m.base, "t", m.overrides) for m in members]
    # the nominal member is the preset itself (IBVS's calibration is the camera it has)...
    assert built[1].camera == p.camera and built[1].robot == p.robot
    # ...so its trajectory is the single run's, bit for bit, inside the study's batch
    batch = run_batch(built, record=[1])
    single = Simulation(p).run()
    assert np.array_equal(batch.traces[1].data, single.trace.data)
    result, _ = run_study(spec)
    rows = {r.pose.yaw_deg: r for r in result.rows}
    got, want = rows[0.0].metrics.to_dict(), single.metrics.to_dict()
    if p.controller.kind == "adrc":
        # the ADRC batch accumulates its metrics online (summation order): equal to rounding
        assert all(_close(got[k], want[k]) for k in want)
    else:
        assert got == want
    assert rows[-10.0].metrics.to_dict() != want  # the grid does move the camera


def test_ibvs_keeps_its_nominal_calibration_while_the_true_camera_moves() -> None:
    p = _preset("ibvs-circle")
    pose = Pose(30.0, 20.0, p.robot.start_depth_mm)
    q = preset_from_dict(study_base(p, None), "t", camera_overrides(p, pose))
    trace = Simulation(q).run().trace
    nominal, true = Camera.from_params(p.camera), Camera.from_params(q.camera)
    k = len(trace) // 2
    W = np.array([trace["w_x"][k], trace["w_y"][k], trace["w_z"][k]])
    used = np.array([[trace["z1_x"][k], trace["z2_x"][k]], [trace["z1_y"][k], trace["z2_y"][k]]])
    cols = [1, 2]  # the driven robot axes y, z

    def fd_jacobian(cam: Camera) -> np.ndarray:  # finite differences of the projection
        h = 1e-4
        J = np.zeros((2, 3))
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            J[:, i] = (cam.project(W + e) - cam.project(W - e)) / (2 * h)
        return J[:, cols]

    assert np.allclose(used, fd_jacobian(nominal), rtol=1e-6, atol=1e-9)
    assert not np.allclose(used, fd_jacobian(true), rtol=1e-2)
    # and the other kinds keep their own fixed models: the study leaves them untouched
    for name, key in (("broyden-circle", "broyden"), ("ladrc-circle", "ladrc")):
        b = _preset(name)
        assert study_base(b, None)["controller"][key] == \
            b.model_dump(mode="json", exclude_none=True)["controller"][key]
    assert "calibration" not in study_base(_preset("paper-simulation"), None)["controller"]["ibvs"]


def test_cli_writes_csv_summary_and_map(tmp_path, capsys) -> None:
    out = tmp_path / "study"
    rc = main(["study", "robustness", "paper-simulation", "ladrc-circle", "--yaw", "-20:20:3",
               "--pitch", "0:0:1", "--duration", "3", "--set", "metrics.settle_s=1",
               "--out", str(out)])
    assert rc == 0
    with open(out / "robustness.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 3 and list(rows[0]) == list(COLUMNS)
    assert [r["yaw_deg"] for r in rows[:3]] == ["-20.0", "0.0", "20.0"]
    summary = json.loads((out / "summary.json").read_text())
    assert [s["preset"] for s in summary["presets"]] == ["paper-simulation", "ladrc-circle"]
    assert summary["presets"][1]["poses"] == 3 and summary["partial"] is False
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("paper-simulation: caught in ") and "/3 poses" in printed[0]
    png = (out / "robustness.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, message", [
    (["--yaw", "1:2"], "--yaw 1:2: must be A:B:N"),
    (["--seeds", "0"], "--seeds 0"),
    (["--distance-mm", "-5:10:2"], "--distance-mm"),
    (["--workers", "0"], "--workers 0"),
    (["--duration", "5"], "runs of 5 s end before metrics.settle_s = 10 s"),  # an empty map
])
def test_cli_bad_study_input_is_one_line_and_exit_2(tmp_path, capsys, args, message) -> None:
    rc = main(["study", "robustness", "paper-simulation", "--out", str(tmp_path / "o"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err


def test_a_stopped_study_keeps_what_finished_marked_partial() -> None:
    p = _preset("paper-simulation")
    spec = StudySpec([StudyPreset("a", p), StudyPreset("b", _preset("ladrc-circle"))],
                     (-10.0, 0.0, 10.0), (0.0,), None, 1, None)
    calls = {"n": 0}

    def progress(fraction: float) -> bool:  # stop once the first preset's chunk is done
        calls["n"] += 1
        return fraction >= 0.5

    result, runs = run_study(spec, progress=progress)
    assert runs.stopped and result.stopped
    text = result.csv_text()
    assert text.rstrip("\n").splitlines()[-1].startswith("# partial: ")
    maps = result.maps()
    assert (maps[1].state == "missing").all() and result.summary()["partial"] is True


def _opencv_sees(R: np.ndarray, t: np.ndarray, fx: float, fy: float, size, W: np.ndarray) -> bool:
    """In front of the camera and inside its image (origin at the centre), by OpenCV."""
    if not (R @ W + t)[2] > 0:
        return False
    rvec, _ = cv2.Rodrigues(R)
    K = np.array([[fx, 0, 0], [0, fy, 0], [0, 0, 1.0]])
    px, _ = cv2.projectPoints(W[None, :], rvec, t, K, None)
    x, y = px.ravel()
    return abs(x) <= size[0] / 2 and abs(y) <= size[1] / 2


def test_a_pose_is_out_of_view_exactly_when_opencv_projects_the_hands_start_outside_the_image():
    p = _preset("paper-simulation", **{"robot.start_px": [200.0, 150.0]})
    c = p.camera
    R0 = Rotation.from_euler(c.euler_seq, c.euler_deg, degrees=True).as_matrix()
    t0 = np.asarray(c.translation_mm)  # world_to_camera: P = R0 W + t0
    d0 = p.robot.start_depth_mm
    start = R0.T @ (np.array([200.0 / c.fx * d0, 150.0 / c.fy * d0, d0]) - t0)
    seen = []
    for d in (700.0, d0, 3000.0):
        for yaw in np.linspace(-80, 80, 9):
            for pitch in np.linspace(-80, 80, 9):
                pose = Pose(float(yaw), float(pitch), d)
                cam = moved_camera(p, pose)
                want = _opencv_sees(cam.R, cam.t, c.fx, c.fy, c.image_size_px, start)
                why = hand_problem(p, pose)
                assert (why == "") == want, (pose, why)
                seen.append(want)
    assert any(seen) and not all(seen), "the grid must hold poses of both kinds"
    assert hand_problem(p, Pose(0.0, 0.0, d0)) == ""  # the preset's own camera sees its start
    # a hand starting on the optical axis at the pivot stays at the image centre for any swing
    centred = _preset("paper-simulation")
    assert all(hand_problem(centred, Pose(y, q, d)) == "" for y in (-80.0, 0.0, 80.0)
               for q in (-80.0, 80.0) for d in (100.0, 5000.0))


def test_a_target_path_leaving_the_image_flags_every_pose():
    half_h = _preset("paper-simulation").camera.image_size_px[1] / 2  # 256 px
    inside = _preset("paper-simulation", **{"scenario.circle.radius_px": half_h - 1})
    outside = _preset("paper-simulation", **{"scenario.circle.radius_px": half_h + 1})
    assert target_problem(inside) == ""
    # p* = centre + r (sin wt, cos wt): at t = 0 the circle is at its lowest, y = r > h / 2
    assert "the target leaves" in target_problem(outside) and "t = 0 s" in target_problem(outside)
    assert all("the target leaves" in view_problem(outside, Pose(y, 0.0, 1500.0))
               for y in (-20.0, 0.0, 20.0))
    # a step whose second waypoint lies off the image, shown at 0.9 s: flagged only if shown
    steps = _preset("paper-experiment", **{"scenario.steps.waypoints": [
        {"t_s": 0.0, "x_px": 10.0, "y_px": 10.0}, {"t_s": 0.9, "x_px": 400.0, "y_px": 0.0}]})
    assert "(400, 0) px" in target_problem(steps) and target_problem(steps, 0.5) == ""


def test_out_of_view_poses_are_flagged_in_the_csv_map_summary_and_line(tmp_path, capsys):
    # The hand starts 200 px right of the centre at the pivot's depth (1500 mm). Moving the camera
    # straight along its axis to D mm from the pivot shows it at 200 * 1500 / D px: at 700 mm that
    # is 429 px, outside the 582 px wide image (half 291); at 1100 mm 273 px, inside.
    p = _preset("paper-simulation", **{"robot.start_px": [200.0, 0.0]})
    dists = (700.0, 1100.0, 1500.0)
    for d in dists:
        x = moved_camera(p, Pose(0.0, 0.0, d)).project(
            Camera.from_params(p.camera).back_project((200.0, 0.0), 1500.0))[0]
        assert x == pytest.approx(200 * 1500 / d, rel=1e-9)
    assert [hand_problem(p, Pose(0.0, 0.0, d)) != "" for d in dists] == [True, False, False]
    spec = StudySpec([StudyPreset("off", p)], (0.0,), (0.0,), dists, 1, None)
    result, _ = run_study(spec)
    rows = {r.pose.distance_mm: r.as_dict() for r in result.rows}
    assert rows[700.0]["in_view"] is False
    assert "the hand starts outside the 582 x 512 px image, at (429, 0) px" in rows[700.0]["problem"]
    assert rows[1100.0]["in_view"] is True and rows[1100.0]["problem"] == ""
    m = result.maps()[0]
    assert list(m.state[:, 0, 0] == "out of view") == [True, False, False]
    assert np.isnan(m.rms[0, 0, 0])
    s = m.summary()
    assert (s["poses"], s["in_view"], s["out_of_view"]) == (3, 2, 1)
    assert s["caught"] + s["diverged"] + s["never_caught"] + s["missing"] == 2  # in view only
    assert m.line().startswith(f"off: caught in {s['caught']}/2 poses in view")
    assert "1 out of view" in m.line()
    # the CLI writes the column, counts them apart and draws the map
    out = tmp_path / "study"
    rc = main(["study", "robustness", "paper-simulation", "--yaw", "0:0:1", "--pitch", "0:0:1",
               "--distance-mm", "700:1500:3", "--duration", "3", "--set", "metrics.settle_s=1",
               "--set", "robot.start_px=[200, 0]", "--out", str(out)])
    assert rc == 0
    with open(out / "robustness.csv", newline="") as f:
        got = list(csv.DictReader(f))
    assert [r["in_view"] for r in got] == ["False", "True", "True"]
    summary = json.loads((out / "summary.json").read_text())["presets"][0]
    assert summary["out_of_view"] == 1 and summary["in_view"] == 2
    assert "1 out of view" in capsys.readouterr().out
    assert (out / "robustness.png").read_bytes()[:4] == b"\x89PNG"
