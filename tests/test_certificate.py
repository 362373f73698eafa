"""The stability certificate (handeye_core/certificate.py) against independent checks: the sector
against fal() evaluated by the compiled law, the loop model against the kernel's own small-signal
run, the LMI against the eigenvalues of a linear loop (stable: feasible; unstable: not), the
LADRC's exact range against kernel runs either side of it, and the certified range against the
measured margin on every shipped ADRC preset."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from app.cli import main
from handeye_core import certificate as C
from handeye_core import margins as M
from handeye_core.batch import run_batch
from handeye_core.controllers import law_module
from handeye_core.errors import PresetError
from handeye_core.frequency import nominal_jacobian
from handeye_core.params import Preset
from handeye_core.presets import builtin_names, load_builtin
from handeye_core.sweep import with_values
from handeye_core.trace import INDEX

fal = law_module("adrc").fal  # the compiled law's


@pytest.mark.parametrize("alpha,delta,e_max", [
    (0.5, 0.1, 5.0), (0.1, 8.0, 5.0), (0.1, 8.0, 20.0), (0.9, 10.0, 100.0), (1.0, 3.0, 7.0),
    (0.01733690518032809, 1.932309454718495, 50.0), (0.3, 0.0074, 1.0)])
def test_the_sector_bounds_fal_and_is_tight(alpha, delta, e_max):
    e = np.concatenate([np.linspace(-e_max, e_max, 20001), [delta, -delta, e_max, -e_max]])
    e = e[e != 0.0]
    ratio = np.array([fal(float(v), alpha, delta) for v in e]) / e
    k1, k2 = C.fal_sector(alpha, delta, e_max)
    assert np.all(ratio >= k1 * (1 - 1e-12)) and np.all(ratio <= k2 * (1 + 1e-12))
    assert math.isclose(ratio.min(), k1, rel_tol=1e-9) and math.isclose(ratio.max(), k2,
                                                                          rel_tol=1e-9)


def _small_signal_run(p: Preset, d: np.ndarray, seconds: float) -> np.ndarray:
    """The kernel's image error p - p* per frame, the hand starting at rest d px from a still
    target (a sine of 1e-9 px), noise off."""
    s = p.robot.start_px
    q = with_values(p, {"scenario.kind": "sine", "scenario.sine.amplitude_px": 1e-9,
                        "scenario.sine.frequency_hz": 0.001,
                        "scenario.sine.centre_px": [s[0] - d[0], s[1] - d[1]],
                        "noise.sigma_px": 0.0, "scenario.duration_s": seconds})
    r = run_batch([q], record=[0]).traces[0].data
    return r[:, [INDEX["p_x"], INDEX["p_y"]]] - r[:, [INDEX["p_ref_x"], INDEX["p_ref_y"]]]


def test_the_model_is_the_kernel_loop_in_the_linear_zone():
    """experiment-gains-circle's fal()s are linear within 8 px: a 2 px start is the linear loop,
    which the model's frame map must reproduce frame by frame (the projection's curvature is the
    only difference: a few 1e-4 px)."""
    p = load_builtin("experiment-gains-circle")
    d = np.array([2.0, -1.5])
    got = _small_signal_run(p, d, 0.5)
    model = C.adrc_model(p, 1.0)
    a = C.linear_map(model, model.k2)
    j = nominal_jacobian(p)
    x = model.start @ d
    want = []
    for _ in range(len(got)):
        want.append(j @ x[[8, 10]])
        x = a @ x
    assert np.max(np.abs(np.array(want) - got)) < 2e-3
    assert np.max(np.abs(got[-1])) < 0.5 * np.max(np.abs(d))  # and it did move


def test_in_the_linear_zone_the_lmi_is_feasible_exactly_when_the_eigenvalues_say_stable():
    p = load_builtin("experiment-gains-circle")
    e = 1.0  # under every δ of this preset: each sector is one slope
    stable = C.adrc_model(p, e, 1.0)
    assert np.all(stable.k1 == stable.k2)
    assert np.max(np.abs(np.linalg.eigvals(C.linear_map(stable, stable.k2)))) < 1.0
    got = C.solve(stable)
    assert got.feasible and got.worst_eig < 0
    # a Ĵ 100 times too large: the ESO's Ĵ u term overwhelms its correction at 1 kHz
    bad = C.adrc_model(p, e, 100.0)
    assert np.max(np.abs(np.linalg.eigvals(C.linear_map(bad, bad.k2)))) > 1.0
    assert not C.solve(bad).feasible


@functools.cache
def _certified(name: str, e_px: float) -> C.Certificate:
    """The certificate of a shipped preset at the band e_px (each LMI is solved once for the
    module: square-arm's and experiment-gains-circle's take 20-30 s)."""
    return C.certify(load_builtin(name), e_px)


def test_a_certificate_holds_in_the_kernel_and_wide_sectors_are_refused():
    """The certified factor range's ends, run in the kernel from a start inside the certified
    reach: the error decays. And paper-simulation's ESO fal() (α = 0.1, δ = 0.1 px) over 5 px
    spans slopes 0.24 to 7.9: no quadratic V covers that sector."""
    p = load_builtin("experiment-gains-circle")
    cert = _certified("experiment-gains-circle", 5.0)
    assert cert.kind == "lmi" and cert.jhat_factor is not None and cert.reach_px > 0
    for f in cert.jhat_factor:
        q = with_values(p, {"controller.x.j_hat": p.controller.x.j_hat * f,
                            "controller.y.j_hat": p.controller.y.j_hat * f})
        err = _small_signal_run(q, np.array([0.7, -0.7]) * cert.reach_px, 20.0)
        assert np.max(np.abs(err[-100:])) < 0.1 * np.max(np.abs(err[:10]))
    assert _certified("paper-simulation", 5.0).jhat_factor is None


@pytest.fixture(scope="module")
def measured() -> dict[str, list[float]]:
    """The measured jhat_factor margin of every shipped ADRC preset (the margins' own rule; None
    where the rule cannot be measured)."""
    out = {}
    for name in builtin_names():
        p = load_builtin(name)
        if p.controller.kind == "adrc":
            try:
                r = M.search(p, M.MarginSpec(only=("jhat_factor",)))
            except PresetError:  # paper-experiment: a 10 s step task has no steady window
                out[name] = None
                continue
            out[name] = r.margins["jhat_factor"].value
    return out


def test_the_certified_range_never_claims_more_than_the_measured_one(measured):
    """On every shipped ADRC preset, at the default E (the band, 5 px): the certified Ĵ factor
    range is empty or inside the measured margin; where nothing can be measured, nothing is
    certified either."""
    assert len(measured) >= 6
    for name, got in measured.items():
        cert = _certified(name, M.DEFAULT_BAND_PX)
        if got is None:
            assert cert.jhat_factor is None, name
            continue
        lo, hi = got
        if cert.jhat_factor is not None:
            assert lo <= cert.jhat_factor[0] and cert.jhat_factor[1] <= hi, (name, cert)


def test_other_laws_say_what_they_get():
    assert C.certify(load_builtin("ibvs-circle"), 5.0).kind == "none"
    assert "no certificate" in C.certify(load_builtin("broyden-circle"), 5.0).reason
    lad = C.certify(load_builtin("ladrc-circle"), 5.0)
    assert lad.kind == "exact" and lad.e_px is None


def test_the_ladrcs_exact_range_is_where_the_kernel_loop_stops_decaying():
    """Inside the exact range (its ends pulled in by 10 %) a 1 px start decays in the kernel;
    10 % below the low end it grows. The high end is a slow mode (spectral radius 1 + 5e-6 per
    1 ms frame at 1.1 x: a time constant of minutes) that a run of seconds cannot show, so there
    the kernel is only checked to decay inside, and the radius to pass 1 outside."""
    p = load_builtin("ladrc-circle")
    cert = C.certify(p, 5.0)
    lo, hi = cert.jhat_factor
    c = p.controller.ladrc

    def growth(f: float) -> float:
        q = with_values(p, {"controller.ladrc.x.b0": c.x.b0 * f,
                            "controller.ladrc.y.b0": c.y.b0 * f, "sim.diverge_px": 1e9})
        err = _small_signal_run(q, np.array([1.0, -1.0]), 3.0)
        return float(np.max(np.abs(err[-200:])) / np.max(np.abs(err[:200])))

    assert growth(lo * 1.1) < 1.0 and growth(hi / 1.1) < 1.0
    assert growth(cert.outside[0] / 1.1) > 1.0
    stable, rho = C.ladrc_stable(p, cert.outside[1] * 1.1)
    assert not stable and 1.0 < rho < 1.0 + 1e-4


def test_cli_shows_the_certificate_and_both_ladrc_observers(capsys):
    args = ["ladrc-circle", "--set", "scenario.duration_s=3", "--set", "metrics.settle_s=1.5",
            "--only", "jhat_factor,delay_frames_max"]
    assert main(["margins", *args, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["certificate"]["kind"] == "exact" and len(d["certificate"]["jhat_factor"]) == 2
    assert set(d["discretisations"]) == {"euler", "zoh"}
    assert d["discretisations"]["euler"]["jhat_factor"] == d["jhat_factor"]
    zoh = d["discretisations"]["zoh"]
    # the zoh column is the search of the preset with the zoh observer, nothing else changed
    again = M.search(with_values(load_builtin("ladrc-circle", overrides={
        "scenario.duration_s": 3.0, "metrics.settle_s": 1.5}),
        {"controller.ladrc.discretisation": "zoh"}),
        M.MarginSpec(only=("jhat_factor", "delay_frames_max"))).to_dict()
    assert zoh["jhat_factor"] == again["jhat_factor"]
    assert zoh["delay_frames_max"] == again["delay_frames_max"]
    assert main(["margins", *args]) == 0
    out = capsys.readouterr().out
    assert "certificate" in out and "zoh" in out and "euler (preset)" in out


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e9"])
def test_an_error_range_that_cannot_be_certified_is_one_line_exit_2(value, capsys, monkeypatch):
    monkeypatch.setattr(M, "run_batch", lambda *a, **k: pytest.fail("a run started"))
    assert main(["margins", "paper-simulation", "--certificate-e-px", value]) == 2
    err = capsys.readouterr().err
    assert "--certificate-e-px" in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
