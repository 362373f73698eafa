"""3D recordings (app.gui.recording) and the `replay` command.

The .viser file is decoded the way viser's client does (zstd + msgpack, with viser's own
dependencies) and must name the pinned viser version; the replayed trace is compared with a
Simulation stepped by hand.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import viser

from app.cli.main import main
from app.gui.recording import FPS, decode, record_rows
from handeye_core import session as ses
from handeye_core.presets import load_builtin, preset_from_dict, to_dict
from handeye_core.sim import Simulation
from handeye_core.trace import COLUMNS


def pinned_viser() -> str:
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text(encoding="utf-8")
    return text.split('"viser==', 1)[1].split('"', 1)[0]


def short(seconds: float):
    return preset_from_dict(to_dict(load_builtin("paper-simulation")), "t",
                            {"scenario.duration_s": seconds})


def test_a_recording_is_written_loadable_by_the_pinned_viser_and_small(tmp_path: Path) -> None:
    p = short(8.0)
    result = ses.replay(ses.Session(p, (), 8000))
    path = tmp_path / "run.viser"
    size = record_rows(result.rows, result.run, [(0, p)], path)
    assert path.stat().st_size == size > 0
    data = decode(path.read_bytes())
    assert data["viserVersion"] == viser.__version__ == pinned_viser()
    assert data["durationSeconds"] == pytest.approx(8.0, abs=2.0 / FPS)
    # 25 frames per simulated second, each moving the hand at least
    assert len(data["messages"]) > 8 * FPS
    # Budget: 60 s at 25 Hz under 20 MB; the first frames hold the whole scene once.
    assert size / 8.0 * 60.0 < 20e6
    html = path.with_suffix(".html").read_text(encoding="utf-8")
    assert "window.__VISER_EMBED_DATA__=" in html and len(html) > size


def write_session(tmp_path: Path) -> tuple[Path, ses.Session, np.ndarray]:
    p = short(3.0)
    faster = preset_from_dict(to_dict(p), "t", {"controller.x.k0": 95.0})
    change = ses.Change(step=700, run=0, frame=700, t_s=0.7, kind="set",
                        updates={"controller.x.k0": 95.0})
    reset = ses.Change(step=1200, run=0, frame=1200, t_s=1.2, kind="reset", note="Reset")
    session = ses.Session(p, (change, reset), 1500)
    # Oracle: 700 steps, the gain by hand, 500 steps, a restart (keeps the gain), 300 steps.
    sim = Simulation(p, record=True)
    for _ in range(700):
        sim.step()
    sim.set_params(faster)
    for _ in range(500):
        sim.step()
    first = np.array(sim.rows)
    sim.reset(faster)
    for _ in range(300):
        sim.step()
    expected = np.vstack([first, np.array(sim.rows)])
    path = tmp_path / "s.toml"
    path.write_text(ses.dumps(session), encoding="utf-8")
    return path, session, expected


def test_replay_writes_the_trace_the_report_and_the_recording(tmp_path: Path, capsys) -> None:
    path, _, expected = write_session(tmp_path)
    out = tmp_path / "trace.npz"
    pytest.importorskip("matplotlib")  # the test extra includes the report extra
    assert main(["replay", str(path), "--out", str(out), "--viser", str(tmp_path / "r.viser"),
                 "--report", str(tmp_path / "rep")]) == 0
    text = capsys.readouterr().out
    assert "no digest" in text  # this session file was written by hand, not recorded live
    npz = np.load(out)
    got = np.column_stack([npz[c] for c in COLUMNS])
    np.testing.assert_array_equal(got, expected)
    assert list(npz["run"][[0, 1199, 1200, 1499]]) == [0, 0, 1, 1]
    assert (tmp_path / "rep" / "fig2_image_plane.png").is_file()
    assert decode((tmp_path / "r.viser").read_bytes())["viserVersion"] == viser.__version__


def test_replay_reports_a_digest_mismatch_and_bad_files(tmp_path: Path, capsys) -> None:
    path, session, _ = write_session(tmp_path)
    good = ses.replay(session)
    forged = tmp_path / "forged.toml"
    forged.write_text(ses.dumps(ses.Session(session.start, session.changes, session.steps,
                                            "sha256:" + "0" * 64)), encoding="utf-8")
    assert main(["replay", str(forged)]) == 1
    assert "MISMATCH" in capsys.readouterr().out
    honest = tmp_path / "honest.toml"
    honest.write_text(ses.dumps(ses.Session(session.start, session.changes, session.steps,
                                            good.digest)), encoding="utf-8")
    assert main(["replay", str(honest)]) == 0
    out = capsys.readouterr().out
    assert "exactly" in out
    # The last run's metrics without --report, as compute_metrics gives them for its rows.
    last = good.run == good.run[-1]
    from handeye_core.metrics import compute_metrics
    from handeye_core.trace import Trace

    m = compute_metrics(Trace(good.rows[last]), good.final_preset.metrics,
                        good.status if good.status != "running" else "running")
    line = next(x for x in out.splitlines() if x.startswith("metrics (last run"))
    rms = m.steady_rms_px if m.steady_rms_px[0] is not None else None
    if rms is not None:
        assert f"steady RMS {rms[0]:.3g} / {rms[1]:.3g} px" in line
    assert "effort RMS" in line
    broken = tmp_path / "broken.toml"
    broken.write_text(path.read_text().replace("step = 700", "step = 9999"), encoding="utf-8")
    assert main(["replay", str(broken)]) == 2
    err = capsys.readouterr().err
    assert "broken.toml" in err and "change[0].step" in err and "9999" in err
    assert main(["replay", str(tmp_path / "missing.toml")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_replay_command_runs_as_a_subprocess(tmp_path: Path) -> None:
    path, _, _ = write_session(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "app.cli", "replay", str(path), "--max-steps",
                           "100"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--max-steps 1500" in proc.stderr
