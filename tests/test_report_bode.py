"""`report --bode`: each preset's Bode plots (reference and disturbance input) in the report, its
curves in bode.json; for the LADRC the measured curves sit on python-control's analytic loop."""

from __future__ import annotations

import json

import pytest

from app.cli import main

pytest.importorskip("matplotlib")
pytest.importorskip("control")


def test_report_bode_draws_both_inputs_and_writes_their_curves(tmp_path, capsys) -> None:
    out = tmp_path / "rep"
    code = main(["report", "ladrc-circle", "--bode", "--out", str(out),
                 "--set", "scenario.duration_s=2", "--set", "camera.frame_period_s=0.01"])
    assert code == 0, capsys.readouterr().err
    page = (out / "index.html").read_text()
    for inp in ("reference", "disturbance"):
        assert (out / f"bode0_{inp}.png").stat().st_size > 0
        assert (out / f"bode0_{inp}.svg").exists()
        assert f"bode0_{inp}.png" in page
    data = json.loads((out / "bode.json").read_text())
    (curves,) = data.values()
    assert curves["disturbance"]["gain_unit"] == "px/(mm/s)"
    assert curves["reference"]["measured"][0]["amplitude_px"] == 5.0
    for inp in ("reference", "disturbance"):
        assert curves[inp]["max_gain_gap_db"] < 0.2 and curves[inp]["max_phase_gap_deg"] < 2.0
        assert max(curves[inp]["measured"][0]["freqs_hz"]) == pytest.approx(25.0)


def test_report_bode_checks_every_preset_before_any_run(tmp_path, capsys, monkeypatch) -> None:
    """A Bode sweep over the size limits is one line, exit 2, before the first preset runs."""
    import app.report.writer as W

    def no_run(*_a, **_k):
        raise AssertionError("a run started")

    monkeypatch.setattr(W, "run_preset", no_run)
    monkeypatch.setattr("app.cli.report.run_preset", no_run)
    code = main(["report", "ladrc-circle", "--bode", "--out", str(tmp_path / "rep"),
                 "--set", "scenario.duration_s=1", "--set", "sim.diverge_px=1"])
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "--amplitude-px 5: must be > 0 px and at most sim.diverge_px" in err
