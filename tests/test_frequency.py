"""Frequency response (handeye_core.frequency, `bode`): the measured curve of the LADRC's loop
against the analytic discrete loop built with python-control, the harmonic fit against known
signals, and the refusals of what cannot be measured."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main
from handeye_core import frequency as F
from handeye_core import presets

control = pytest.importorskip("control")

#: Small-amplitude cases: the shipped 1 ms circle with either observer, and a 20 ms camera with
#: 2 substeps, a one-frame delay, a velocity lag and the feed-forward, on image y. That loop is
#: lightly damped (its slowest poles -0.69 +- 26i 1/s): it needs 6 s to settle to 0.01 dB.
CASES = [({"controller.ladrc.discretisation": "euler"}, "x", 1.5),
         ({"controller.ladrc.discretisation": "zoh"}, "x", 1.5),
         ({"controller.ladrc.discretisation": "zoh", "camera.frame_period_s": 0.02,
           "controller.substeps": 2, "camera.delay_frames": 1, "robot.lag_tau_s": 0.01,
           "controller.ladrc.feedforward": True}, "y", 6.0)]


@pytest.mark.parametrize("over,axis,settle", CASES,
                         ids=["euler-1ms", "zoh-1ms", "zoh-20ms-delay-lag"])
def test_the_measured_ladrc_loop_is_the_analytic_one(over, axis, settle) -> None:
    """At 1 px the nonlinear loop (the camera's projection, the cross terms of the Jacobian)
    is the LTI one: within 0.2 dB and 2 deg from 0.2 Hz up to a quarter of the frame rate."""
    base = presets.load_builtin("ladrc-circle", overrides=over)
    top = 0.25 / base.frame_dt_s
    req = F.BodeRequest("reference", axis, (1.0,), (0.2, 2.0, top / 4, top), settle_s=settle,
                        periods=2)
    result = F.bode(base, req)
    (curve,) = result.measured
    assert curve.status == ["finished"] * 4
    assert result.max_gain_gap_db < 0.2 and result.max_phase_gap_deg < 2.0
    assert max(curve.distortion) < 1e-2  # nearly linear at 1 px
    assert max(map(abs, curve.gain_db)) > 3.0  # the check covers a real shape, not a flat 0 dB


def test_the_gap_sees_a_wrong_model() -> None:
    """The comparison can fail: the analytic loop of another b0 is off by more than 0.2 dB."""
    base = presets.load_builtin("ladrc-circle")
    req = F.BodeRequest("reference", "x", (1.0,), (2.0, 8.0), settle_s=1.0, periods=2)
    measured = F.measure(base, req)[0]
    other = presets.load_builtin("ladrc-circle", overrides={"controller.ladrc.x.b0": 0.6})
    gain, phase = F.gaps(measured, F.analytic_curve(other, "x", req.freqs_hz))
    assert gain > 0.2 or phase > 2.0


def test_the_analytic_loop_tracks_a_constant_and_its_zoh_poles_are_designed() -> None:
    """Properties of the equations: the ESO's integral action gives unit gain at DC; with the
    exact observer, no delay and the true Jacobian diagonal (b0 = J11, J22 and the cross terms
    removed by a camera looking straight down an axis), the loop's poles are the observer's
    double exp(-omega_o h) and the law's 1 - omega_c h on each axis."""
    base = presets.load_builtin("ladrc-circle", overrides={"controller.ladrc.discretisation":
                                                           "zoh"})
    dc = F.ladrc_loop(base)(1.0)
    np.testing.assert_allclose(dc, np.eye(2), atol=1e-9)
    cam = {"camera.euler_deg": [0.0, 0.0, 0.0], "camera.translation_mm": [0.0, 0.0, 1500.0],
           "robot.axis_map": ["x", "y"], "robot.start_depth_mm": 1500.0}
    straight = presets.load_builtin("ladrc-circle", overrides={
        **cam, "controller.ladrc.discretisation": "zoh"})
    j = F.nominal_jacobian(straight)
    assert abs(j[0, 1]) < 1e-12 and abs(j[1, 0]) < 1e-12
    over = {**cam, "controller.ladrc.discretisation": "zoh", "controller.ladrc.x.b0": j[0, 0],
            "controller.ladrc.y.b0": j[1, 1], "controller.ladrc.y.omega_o": 70.0}
    p = presets.load_builtin("ladrc-circle", overrides=over)
    h = p.frame_dt_s
    got = np.sort_complex(F.ladrc_loop(p).poles())
    want = []
    for g in (p.controller.ladrc.x, p.controller.ladrc.y):
        beta = math.exp(-g.omega_o * h)
        want += [beta, beta, 1.0 - g.omega_c * h]
    got = got[np.abs(got) > 1e-9]  # u and r_prev are not dynamic: poles at 0
    np.testing.assert_allclose(np.sort(got.real), np.sort(want), atol=1e-6)  # double poles


def test_the_harmonic_fit_recovers_a_known_signal() -> None:
    """3 + 2 sin(w t + 0.4) + 0.1 sin(3 w t - 1): phasor 2 e^(0.4 i), a third harmonic of 0.1,
    over whole periods of a 1 kHz sampling."""
    fs, f = 1000.0, 7.0
    t = np.arange(int(4 * fs / f)) / fs + 12.3
    w = 2 * np.pi * f * t
    x = 3.0 + 2.0 * np.sin(w + 0.4) + 0.1 * np.sin(3 * w - 1.0)
    x1, harm = F.fit_harmonics(t, x, f, fs)
    phasor = 2.0 * np.exp(1j * 0.4)  # a sin + b cos: a = 2 cos 0.4, b = 2 sin 0.4
    assert abs(x1 - phasor) < 1e-9
    np.testing.assert_allclose(harm, [0.0, 0.1, 0.0, 0.0], atol=1e-9)


def test_the_cli_writes_json_and_figures(tmp_path, capsys) -> None:
    pytest.importorskip("matplotlib")
    code = main(["bode", "ladrc-circle", "--input", "reference", "--freqs", "1:250:2",
                 "--amplitude-px", "1", "--settle-s", "1", "--periods", "2", "--json",
                 "--out", str(tmp_path)])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["measured"][0]["freqs_hz"] == [1.0, 250.0]
    assert len(data["analytic"]["gain_db"]) == 2
    assert data["max_gain_gap_db"] < 0.2 and data["max_phase_gap_deg"] < 2.0
    assert data["margins"]["phase_margin_deg"] > 30.0
    assert json.loads((tmp_path / "bode.json").read_text()) == data
    assert (tmp_path / "bode.png").stat().st_size > 0 and (tmp_path / "bode.svg").exists()


@pytest.mark.parametrize("argv,line", [
    (["--freqs", "1:251:3"], "251 Hz cannot be measured"),
    (["--freqs", "0:10:3"], "need 0 < F0 <= F1"),
    (["--freqs", "1:10"], "expected F0:F1:N"),
    (["--set", "camera.frame_period_s=0.02", "--freqs", "1:13:2"], "at most a quarter of the "
     "frame rate, 12.5 Hz"),
    (["--amplitude-px", "0"], "--amplitude-px: must be > 0"),
    (["--amplitude-px", "1e9"], "must be > 0 px and at most sim.diverge_px"),
    (["--freqs", "1e-9:1:3"], "integration steps"),
    (["--freqs", "0.001:0.002:1000"], "recorded frames"),
], ids=["above-fs/4", "zero", "form", "slow-camera", "amp-0", "amp-huge", "steps", "rows"])
def test_what_cannot_be_measured_is_one_line_before_any_run(argv, line, capsys,
                                                            monkeypatch) -> None:
    def no_run(*_a, **_k):
        raise AssertionError("a run started")

    monkeypatch.setattr(F, "run_batch", no_run)
    assert main(["bode", "ladrc-circle", "--input", "reference", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and line in err[0], err


@pytest.mark.parametrize("over,axis,settle", [CASES[0], CASES[2]],
                         ids=["euler-1ms", "zoh-20ms-delay-lag"])
def test_the_measured_disturbance_response_is_the_analytic_one(over, axis, settle) -> None:
    """A 1 mm/s velocity sine on the hand (an input [[disturbance]] run by the kernel) against
    python-control's loop from the hand's displacement to the image: within 0.2 dB and 2 deg up
    to a quarter of the frame rate, in px per mm/s."""
    base = presets.load_builtin("ladrc-circle", overrides=over)
    top = 0.25 / base.frame_dt_s
    req = F.BodeRequest("disturbance", axis, (1.0,), (0.2, 2.0, top / 4, top), settle_s=settle,
                        periods=2)
    result = F.bode(base, req)
    (curve,) = result.measured
    assert curve.status == ["finished"] * 4 and curve.unit == "mm_s"
    assert result.max_gain_gap_db < 0.2 and result.max_phase_gap_deg < 2.0
    assert max(curve.distortion) < 1e-2
    assert np.ptp(curve.gain_db) > 3.0  # a real shape
    assert result.to_dict()["gain_unit"] == "px/(mm/s)"
    assert "amplitude_mm_s" in result.to_dict()["measured"][0]


def test_the_analytic_disturbance_loop_rejects_a_constant_velocity() -> None:
    """A property of the equations: the ESO's estimate of the total disturbance cancels a
    constant push on the hand, so the loop's DC gain from it to the image is 0 while the open
    hand's is not (it integrates the push)."""
    for disc in ("euler", "zoh"):
        p = presets.load_builtin("ladrc-circle",
                                 overrides={"controller.ladrc.discretisation": disc})
        dc = F.ladrc_loop(p, input="disturbance")(1.0 + 0j)
        np.testing.assert_allclose(dc, np.zeros((2, 2)), atol=1e-9)
        low = F.analytic_curve(p, "x", [1e-3, 1e-2], "disturbance").gain_db
        assert low[1] - low[0] == pytest.approx(20.0, abs=0.1)  # a zero at DC: +20 dB/decade


def test_the_disturbance_member_is_an_input_sine_on_the_driven_robot_axis() -> None:
    """The run of one frequency: the target still at the hand's start, one input sine on the
    robot axis robot.axis_map names for the image axis, the preset's own events replaced."""
    base = presets.load_builtin("ladrc-circle")
    req = F.BodeRequest("disturbance", "y", (3.0,), (2.0,))
    m = F.member(base, req, 3.0, 2.0)
    (d,) = m.disturbance
    k = "xyz".index(base.robot.axis_map[1])
    assert d.kind == "input" and d.shape == "sine" and d.frequency_hz == 2.0
    assert d.amplitude_mm_s[k] == 3.0 and sum(map(abs, d.amplitude_mm_s)) == 3.0
    assert m.scenario.kind == "steps" and len(m.scenario.steps.waypoints) == 1
    w = m.scenario.steps.waypoints[0]
    assert (w.x_px, w.y_px) == tuple(base.robot.start_px)


@pytest.mark.parametrize("argv,line", [
    (["--freqs", "1:251:3"], "251 Hz cannot be measured"),
    (["--set", "camera.frame_period_s=0.02", "--freqs", "1:13:2"], "at most a quarter of the "
     "frame rate, 12.5 Hz"),
    (["--amplitude-mm-s", "0"], "--amplitude-mm-s: must be > 0"),
    (["--amplitude-mm-s", "5000"], "must be > 0 mm/s and at most 1000 mm/s"),
    (["--amplitude-px", "3"], "--input disturbance takes --amplitude-mm-s"),
    (["--freqs", "1e-9:1:3"], "integration steps"),
], ids=["above-fs/4", "slow-camera", "amp-0", "amp-huge", "wrong-unit", "steps"])
def test_a_disturbance_that_cannot_be_measured_is_one_line_before_any_run(argv, line, capsys,
                                                                          monkeypatch) -> None:
    def no_run(*_a, **_k):
        raise AssertionError("a run started")

    monkeypatch.setattr(F, "run_batch", no_run)
    assert main(["bode", "ladrc-circle", "--input", "disturbance", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and line in err[0], err


def test_both_observers_side_by_side(tmp_path, capsys) -> None:
    """--both-observers: euler and zoh measured at a 10 ms camera (where they differ), each
    against its own analytic loop, in one JSON and one plot; refused for a non-LADRC preset."""
    pytest.importorskip("matplotlib")
    code = main(["bode", "ladrc-circle", "--input", "disturbance", "--freqs", "5:25:2",
                 "--amplitude-mm-s", "1", "--settle-s", "3", "--periods", "2",
                 "--set", "camera.frame_period_s=0.01", "--both-observers", "--json",
                 "--out", str(tmp_path)])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    euler, zoh = data["observers"]["euler"], data["observers"]["zoh"]
    for d in (euler, zoh):
        assert d["max_gain_gap_db"] < 0.2 and d["max_phase_gap_deg"] < 2.0
    assert abs(euler["analytic"]["gain_db"][0] - zoh["analytic"]["gain_db"][0]) > 0.5
    assert (tmp_path / "bode.png").stat().st_size > 0 and (tmp_path / "bode.svg").exists()
    assert main(["bode", "paper-simulation", "--input", "reference", "--both-observers"]) == 2
    assert "--both-observers is for a LADRC preset" in capsys.readouterr().err


@pytest.mark.parametrize("a,alpha,delta", [(0.05, 0.1, 0.1), (1.0, 0.1, 0.1), (30.0, 0.9, 10.0),
                                           (5.0, 0.5, 0.1), (3.0, 1.0, 1.0)])
def test_fals_describing_function_is_python_controls(a, alpha, delta) -> None:
    """Our N(A) of fal against python-control's describing_function (its own quadrature, hence
    1e-3); inside the linear zone both are the slope delta^(alpha - 1), alpha = 1 is a gain of 1."""
    from handeye_core.frequency import fal, fal_describing_function

    theirs = control.describing_function(lambda e: float(fal(e, alpha, delta)), a)
    theirs = float(np.real(np.ravel(theirs)[0]))
    assert fal_describing_function(a, alpha, delta) == pytest.approx(theirs, rel=1e-3)
    if a <= delta:
        assert fal_describing_function(a, alpha, delta) == pytest.approx(delta ** (alpha - 1))


def test_the_quasi_linear_adrc_at_a_gain_of_one_is_the_linear_loop() -> None:
    """With alpha = 1 every fal is the identity, so the harmonic balance's loop does not depend
    on the amplitude, and it is stable at 1 ms (the paper's gains otherwise)."""
    over = {f"controller.{ax}.{k}": 1.0 for ax in "xy" for k in ("alpha", "alpha1", "alpha2")}
    p = presets.load_builtin("paper-simulation", overrides=over)
    r = F.adrc_chatter_prediction(p, "x", np.geomspace(1e-3, 1e2, 6))
    assert np.ptp(r["spectral_radius"]) < 1e-12 and max(r["spectral_radius"]) < 1.0
    assert r["limit_cycles"] == []


def test_the_bandwidths_are_the_ladrcs_gains_and_the_adrcs_describing_function() -> None:
    """LADRC: ω_o, ω_c as set, ω_o h with h the substep. ADRC: with every α = 1 (fal the
    identity) the ESO is s² + b1 s + b2, whose poles' product is b2 (numpy's eigenvalues) and sum
    b1, and the law's bandwidth |Ĵ| k0, at any amplitude; with the paper's α the ESO's ω_o² / b2
    is python-control's describing function of its fal at that amplitude."""
    lad = presets.load_builtin("ladrc-circle", overrides={"controller.ladrc.y.omega_o": 55.0})
    b = F.bandwidths(lad)
    g = lad.controller.ladrc
    assert b["y"]["omega_o_rad_s"] == 55.0 and b["x"]["omega_c_rad_s"] == g.x.omega_c
    assert b["y"]["omega_o_h"] == pytest.approx(55.0 * lad.frame_dt_s / lad.controller.substeps)
    over = {f"controller.{ax}.{k}": 1.0 for ax in "xy" for k in ("alpha", "alpha1", "alpha2")}
    lin = presets.load_builtin("paper-simulation", overrides=over)
    x = lin.controller.x
    poles = np.linalg.eigvals([[-x.b1, 1.0], [-x.b2, 0.0]])
    for amp in (0.01, 3.0, 50.0):
        d = F.bandwidths(lin, amp)["x"]
        assert d["omega_o_rad_s"] ** 2 == pytest.approx(np.prod(poles).real, rel=1e-9)
        assert 2 * d["zeta_o"] * d["omega_o_rad_s"] == pytest.approx(-np.sum(poles).real)
        assert d["omega_c_rad_s"] == pytest.approx(abs(x.j_hat) * x.k0)
    paper = presets.load_builtin("paper-simulation")
    x = paper.controller.x
    for amp in (0.05, 1.0, 10.0):
        d = F.bandwidths(paper, amp)["x"]
        theirs = control.describing_function(lambda e: float(F.fal(e, x.alpha2, x.delta2)), amp)
        theirs = float(np.real(np.ravel(theirs)[0]))
        assert d["omega_o_rad_s"] ** 2 / x.b2 == pytest.approx(theirs, rel=1e-3)
    assert F.bandwidths(presets.load_builtin("paper-simulation",
                                             overrides={"controller.kind": "ibvs"})) is None
