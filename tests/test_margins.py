"""Margins of the nonlinear loop (handeye_core/margins.py, `margins`): every boundary is checked
on both sides by fresh single runs (the headless `run` path, not the batch the search used),
against the rule written out here again."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main
from handeye_core import margins as M
from handeye_core.metrics import Metrics
from handeye_core.params import Preset
from handeye_core.poses import camera_overrides, moved_camera, nominal_distance
from handeye_core.presets import load_builtin
from handeye_core.sim import Simulation
from handeye_core.sweep import with_values

BAND = 5.0
#: Short runs: the LADRC catches up in 0.3 s, the ADRC in 7.4 s (a steady window after each).
SHORT = {"ladrc-circle": {"scenario.duration_s": 3.0, "metrics.settle_s": 1.5},
         "paper-simulation": {"scenario.duration_s": 10.0, "metrics.settle_s": 8.0},
         "broyden-circle": {"scenario.duration_s": 3.0, "metrics.settle_s": 1.5},
         "ibvs-circle": {"scenario.duration_s": 3.0, "metrics.settle_s": 1.5}}


def short(name: str) -> Preset:
    return load_builtin(name, overrides=SHORT[name])


def holds(m: Metrics, band: float = BAND) -> bool:
    """The rule, written independently of margins.judge."""
    return (m.status in ("finished", "reached") and not m.diverged and m.catch_up_s is not None
            and None not in m.steady_rms_px and max(m.steady_rms_px) <= band)


def fresh(preset: Preset, values: dict) -> Metrics:
    return Simulation(with_values(preset, values), record=False).run().metrics


@pytest.fixture(scope="module")
def ladrc():
    p = short("ladrc-circle")
    return p, M.search(p, M.MarginSpec(band_px=BAND)).to_dict()


@pytest.fixture(scope="module")
def adrc():
    p = short("paper-simulation")
    spec = M.MarginSpec(band_px=BAND, directions=4)
    return p, M.search(p, spec).to_dict()


def _scalar_sets(p: Preset, name: str, value: float) -> dict:
    """The overrides a margin's value means, derived here from the preset and the value."""
    c = p.controller
    if name == "delay_frames_max":
        return {"camera.delay_frames": int(value)}
    if name == "noise_sigma_px_max":
        return {"noise.sigma_px": value}
    if name == "speed_limit_mm_s_min":
        return {"robot.speed_limit_mm_s": value}
    if c.kind == "adrc":
        return {"controller.x.j_hat": c.x.j_hat * value, "controller.y.j_hat": c.y.j_hat * value}
    return {"controller.ladrc.x.b0": c.ladrc.x.b0 * value,
            "controller.ladrc.y.b0": c.ladrc.y.b0 * value}


def _check_scalar(p: Preset, d: dict, name: str) -> int:
    """Both sides of one scalar margin; the number of boundaries checked."""
    det = d["details"][name]
    values = det["value"] if name == "jhat_factor" else [det["value"]]
    outs = det["outside"] if name == "jhat_factor" else [det["outside"]]
    checked = 0
    for value, out in zip(values, outs):
        inside = fresh(p, _scalar_sets(p, name, value))
        assert holds(inside), (name, value, inside)
        if out is not None:  # None: it held to the search's end
            outside = fresh(p, _scalar_sets(p, name, out))
            assert not holds(outside), (name, out, outside)
            checked += 1
    return checked


@pytest.mark.parametrize("which", ["ladrc", "adrc"])
def test_every_scalar_margin_holds_at_its_value_and_fails_just_past(which, request):
    p, d = request.getfixturevalue(which)
    checked = sum(_check_scalar(p, d, name) for name in
                  ("jhat_factor", "delay_frames_max", "noise_sigma_px_max",
                   "speed_limit_mm_s_min"))
    assert checked >= 4  # most margins of these presets end inside their search


@pytest.mark.parametrize("which", ["ladrc", "adrc"])
def test_the_reported_values_are_what_run_set_means(which, request):
    """The JSON's top-level values are the details' values, and each run's overrides are the
    keys each margin is named after, at those values (a speed limit, a delay are set as they are)."""
    p, d = request.getfixturevalue(which)
    for name in M.NAMES:
        assert d[name] == d["details"][name]["value"]
    for name in ("delay_frames_max", "noise_sigma_px_max", "speed_limit_mm_s_min"):
        assert d["details"][name]["set"] == _scalar_sets(p, name, d[name])
    lo, hi = d["jhat_factor"]
    assert lo < 1.0 < hi
    for got, f in zip(d["details"]["jhat_factor"]["set"], (lo, hi)):
        assert got == pytest.approx(_scalar_sets(p, "jhat_factor", f), rel=1e-15)


def _tilt_deg(p: Preset, pose) -> float:
    """The angle between the moved camera's optical axis and the nominal one, deg."""
    nominal = moved_camera(p, M.Pose(0.0, 0.0, nominal_distance(p)))
    cam = moved_camera(p, pose)
    return math.degrees(math.acos(np.clip(float(nominal.R[2] @ cam.R[2]), -1.0, 1.0)))


@pytest.mark.parametrize("which,directions", [("ladrc", 8), ("adrc", 4)])
def test_the_pose_cone_holds_on_its_rim_and_fails_just_past(which, directions, request):
    p, d = request.getfixturevalue(which)
    det = d["details"]["pose_cone_deg"]
    theta, past = det["value"], det["outside"]
    assert past is not None and past == pytest.approx(theta + 0.5)
    for angle, should_hold in ((theta, True), (past, False)):
        poses = M.cone_poses(p, angle, directions)
        azimuths = set()
        for pose in poses:  # the poses are on the cone's rim, at distinct azimuths
            assert _tilt_deg(p, pose) == pytest.approx(angle, abs=1e-9)
            azimuths.add(round(math.degrees(math.atan2(pose.pitch_deg, pose.yaw_deg)), 6))
        assert len(azimuths) == directions or angle == 0.0
        results = [holds(fresh(p, camera_overrides(p, pose))) for pose in poses]
        assert all(results) if should_hold else not all(results), (angle, results)
    failing = det["outside_set"]  # the failing run the search names fails on its own too
    if failing:
        assert not holds(fresh(p, failing))


def test_ibvs_has_no_jhat_factor_and_broyden_scales_its_start_estimate():
    ibvs = M.search(short("ibvs-circle"), M.MarginSpec(only=("jhat_factor",))).to_dict()
    assert ibvs["jhat_factor"] is None
    assert "not applicable" in ibvs["details"]["jhat_factor"]["reason"]
    p = short("broyden-circle")
    d = M.search(p, M.MarginSpec(only=("jhat_factor",))).to_dict()
    lo, hi = d["jhat_factor"]
    j0 = list(p.controller.broyden.j0)
    assert d["details"]["jhat_factor"]["set"][1] == {"controller.broyden.j0":
                                                     [e * hi for e in j0]}
    assert holds(fresh(p, {"controller.broyden.j0": [e * hi for e in j0]}))
    out = d["details"]["jhat_factor"]["outside"][1]
    if out is not None:
        assert not holds(fresh(p, {"controller.broyden.j0": [e * out for e in j0]}))


def test_the_k_section_finds_the_exact_boundary_within_its_worst_case():
    """On a known threshold the bracket ends at it, in at most the rounds and values the plan
    counts (what the job's size is checked against)."""
    for n in (1, 2, 7, 100, 349):
        for k in (1, 2, 4):
            bound_rounds, bound_values = M.worst_case(n, k)
            for threshold in sorted({0, 1, n // 3, n // 2, n - 1, n}):
                axis = M.Axis("x", n, float, lambda i: [{}], "1", "x")
                s = M.Search(axis)
                rounds = values = 0
                while ps := s.next_picks(k):
                    rounds, values = rounds + 1, values + len(ps)
                    s.update({i: M.Verdict(i <= threshold) for i in ps})
                assert s.held == threshold
                assert s.failed == (threshold + 1 if threshold < n else None)
                assert rounds <= bound_rounds and values <= bound_values, (n, k, threshold)


def test_cli_json_margin_is_directly_testable_with_run_set(capsys):
    args = ["ladrc-circle", "--set", "scenario.duration_s=3", "--set", "metrics.settle_s=1.5"]
    assert main(["margins", *args, "--only", "delay_frames_max", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [n for n in M.NAMES if n in d] == ["delay_frames_max"]
    assert d["details"]["delay_frames_max"]["resolution"] == "1 frame"
    for value, ok in ((d["delay_frames_max"], True),
                      (d["details"]["delay_frames_max"]["outside"], False)):
        assert main(["run", *args, "--set", f"camera.delay_frames={value}", "--json"]) in (0, 1)
        m = json.loads(capsys.readouterr().out)
        assert (m["status"] == "finished" and m["catch_up_s"] is not None
                and None not in m["steady_rms_px"] and max(m["steady_rms_px"]) <= BAND) is ok


def test_a_preset_that_does_not_hold_is_one_line_exit_2_before_the_search(capsys, monkeypatch):
    calls = []
    real = M.run_batch
    monkeypatch.setattr(M, "run_batch", lambda ps, **kw: calls.append(len(ps)) or real(ps, **kw))
    assert main(["margins", "ladrc-circle", "--set", "scenario.duration_s=3",
                 "--set", "metrics.settle_s=1.5", "--band-px", "0.5"]) == 2
    err = capsys.readouterr()
    assert err.out == "" and len(err.err.strip().splitlines()) == 1
    assert "does not hold the rule itself" in err.err and "0.5 px" in err.err
    assert calls == [1]  # the preset's own run, nothing of the search


@pytest.mark.parametrize("argv,expected", [
    (["--max-steps", "1000"], "raise it with --max-steps"),
    (["--only", "nope"], "--only nope: each must be one of jhat_factor"),
    (["--set", "scenario.duration_s=5"], "end before metrics.settle_s"),
    (["--band-px", "nan"], "--band-px"),
    (["--candidates", "0"], "--candidates"),
])
def test_bad_or_too_large_searches_are_refused_before_any_run(argv, expected, capsys,
                                                             monkeypatch):
    monkeypatch.setattr(M, "run_batch", lambda *a, **k: pytest.fail("a run started"))
    assert main(["margins", "paper-simulation", *argv]) == 2
    err = capsys.readouterr().err
    assert expected in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_stopped_search_says_so_and_claims_only_what_it_ran():
    """Stopped in its first round (Ctrl-C, a newer change in the dashboard): nothing of that
    round counts, so every margin is still the preset's own value, which holds."""
    p = short("ladrc-circle")
    r = M.search(p, M.MarginSpec(only=("delay_frames_max", "noise_sigma_px_max")),
                 progress=lambda f: True)
    d = r.to_dict()
    assert r.stopped and r.rounds == 1
    assert d["delay_frames_max"] == p.camera.delay_frames
    assert d["noise_sigma_px_max"] == p.noise.sigma_px
    assert d["details"]["delay_frames_max"]["outside"] is None
