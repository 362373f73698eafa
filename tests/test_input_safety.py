"""Every bad input path of replay, report, study, sweep, tune, --set
and serve --allow-origin is one line and exit 2 (or its documented code), within 10 s, in a
process bounded to MEMORY_MB of address space (RLIMIT_AS): nothing is built before it is counted.

All the commands run in one child process (tests/bounded_cli.py: the imports are paid once), each
with a 10 s deadline. A full disk and a read-only folder are real tmpfs mounts when the suite may
mount (root); without, those cases are skipped and the full disk is simulated in-process.
"""

from __future__ import annotations

import errno
import json
import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from handeye_core import session as ses
from handeye_core.errors import MAX_VALUE_CHARS
from handeye_core.presets import load_builtin, preset_from_dict, to_dict
from handeye_core.sim import Simulation

from app.cli.args import MAX_LINE_CHARS

ROOT = Path(__file__).resolve().parent.parent
#: The address space every command runs in (2.1-3 GB on these inputs, unbounded).
MEMORY_MB = 1536
DEADLINE_S = 10
SHORT = ["--set", "scenario.duration_s=1", "--set", "metrics.settle_s=0.5"]


def _session_text(steps: int | None = None) -> str:
    """A real, replayable session of 200 steps (``steps``: the header claims that many)."""
    data = to_dict(load_builtin("paper-simulation"))
    data["scenario"]["duration_s"] = 1.0
    preset = preset_from_dict(data)
    rec = ses.SessionRecorder(preset, "probe")
    rec.add_rows(Simulation(preset, record=False).advance(200))
    text = ses.dumps(rec.session())
    return text if steps is None else text.replace("steps = 200", f"steps = {steps}", 1)


def _mount(where: Path, options: str) -> bool:
    where.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                          capture_output=True, timeout=10)
    return proc.returncode == 0


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """The bad-input files, then every case's result ({case id: result dict})."""
    d = tmp_path_factory.mktemp("probe")
    good = d / "good.toml"
    good.write_text(_session_text())
    (d / "huge-steps.toml").write_text(_session_text(999_999_999_999))
    (d / "big.toml").write_bytes(b"#" * 9_000_000)
    (d / "deep.toml").write_text("[session]\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    os.mkfifo(d / "fifo.toml")
    os.symlink("/dev/zero", d / "zero.toml")
    os.symlink("/dev/urandom", d / "urandom.toml")
    (d / "adir.npz").mkdir()
    (d / "adir.viser").mkdir()
    (d / "afile").write_text("x")
    full, ro = d / "full", d / "ro"
    mounted: list[Path] = []
    try:
        yield _run_probe(d, full, ro, mounted)
    finally:
        for m in mounted:
            subprocess.run(["umount", str(m)], timeout=10)


def _run_probe(d: Path, full: Path, ro: Path, mounted: list[Path]) -> dict:
    if _mount(full, "size=64k"):
        mounted.append(full)
        fd = os.open(full / "fill", os.O_WRONLY | os.O_CREAT)  # fill it: writes get ENOSPC
        try:
            while os.write(fd, b"\0" * 4096):
                pass
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
        finally:
            os.close(fd)
    if _mount(ro, "ro,size=64k"):
        mounted.append(ro)
    cases = {cid: [a.format(d=d) for a in argv] for cid, argv, *_ in CASES}
    runnable = {cid: argv for cid, argv in cases.items()
                if not (("{d}/full" in " ".join(_raw(cid)) and full not in mounted)
                        or ("{d}/ro" in " ".join(_raw(cid)) and ro not in mounted))}

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_MB << 20, MEMORY_MB << 20))

    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "bounded_cli.py"),
                           str(DEADLINE_S)], input=json.dumps(list(runnable.values())),
                          capture_output=True, text=True, cwd=d, preexec_fn=limit,
                          timeout=DEADLINE_S * len(runnable) + 120)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    results: dict = dict(zip(runnable, lines))
    results["_stderr"] = proc.stderr[-3000:]
    results["_dir"] = d
    return results


def _raw(cid: str) -> list[str]:
    return next(argv for c, argv, *_ in CASES if c == cid)


BANNERS = ("study robustness:", "[")
SESSION_OUT = ["replay", "{d}/good.toml"]
# (id, argv, text the one line holds, exit code); "{d}" is the cases' folder.
CASES = [
    # replay: what it reads
    ("replay-fifo", ["replay", "{d}/fifo.toml"], "a FIFO, not a session file", 2),
    ("replay-dev-zero", ["replay", "{d}/zero.toml"], "a device, not a session file", 2),
    ("replay-dev-urandom", ["replay", "{d}/urandom.toml"], "a device, not a session file", 2),
    ("replay-9-MB", ["replay", "{d}/big.toml"], "too large for a session", 2),
    ("replay-deep", ["replay", "{d}/deep.toml"], "nested too deeply for a session", 2),
    ("replay-huge-max-steps", ["replay", "{d}/huge-steps.toml", "--max-steps", "999999999999"],
     "GB for its rows", 2),
    # replay: ten bad output paths
    ("replay-out-missing-folder", [*SESSION_OUT, "--out", "{d}/nope/t.npz"], "does not exist", 2),
    ("replay-out-directory", [*SESSION_OUT, "--out", "{d}/adir.npz"], "is a directory", 2),
    ("replay-out-proc", [*SESSION_OUT, "--out", "/proc/t.npz"], "cannot write into /proc", 2),
    ("replay-out-full-disk", [*SESSION_OUT, "--out", "{d}/full/t.npz"],
     "cannot write: No space left on device", 2),
    ("replay-report-file", [*SESSION_OUT, "--report", "{d}/afile"], "exists and is not a folder",
     2),
    ("replay-report-proc", [*SESSION_OUT, "--report", "/proc/r"], "cannot create the folder", 2),
    ("replay-viser-missing-folder", [*SESSION_OUT, "--viser", "{d}/nope/x.viser"],
     "does not exist", 2),
    ("replay-viser-directory", [*SESSION_OUT, "--viser", "{d}/adir.viser"], "is a directory", 2),
    ("replay-viser-proc", [*SESSION_OUT, "--viser", "/proc/x.viser"], "cannot write into /proc",
     2),
    ("replay-viser-read-only", [*SESSION_OUT, "--viser", "{d}/ro/x.viser"],
     "Read-only file system", 2),
    # sweep: sizes counted before the grid is built
    ("sweep-1e8-values", ["sweep", "paper-simulation", "--grid", "controller.x.k0=1:2:100000000",
                          "--out", "{d}/s.csv"], "1e+08 runs exceed the limit", 2),
    ("sweep-1e14-values", ["sweep", "paper-simulation", "--grid",
                           "controller.x.k0=1:2:99999999999999", "--out", "{d}/s.csv"],
     "values on one axis", 2),
    ("sweep-1e9-seeds", ["sweep", "paper-simulation", "--grid", "controller.x.k0=1:2:2",
                         "--seeds", "1000000000", "--out", "{d}/s.csv"], "runs exceed the limit",
     2),
    ("sweep-tiny-dt", ["sweep", "paper-simulation", "--grid", "sim.dt_s=1e-9:1e-9:1",
                       "--out", "{d}/s.csv"], "its longest run", 2),
    # study: counted before its poses are built
    ("study-1e6-poses", ["study", "robustness", "paper-simulation", "--yaw=-40:40:1000",
                         "--pitch=-40:40:1000", "--out", "{d}/st"], "1e+06 runs exceed", 2),
    ("study-1e9-poses", ["study", "robustness", "paper-simulation", "--yaw=-40:40:1000",
                         "--pitch=-40:40:1000", "--distance-mm", "500:3000:1000", "--out",
                         "{d}/st"], "1e+09 runs exceed", 2),
    ("study-out-full-disk", ["study", "robustness", "paper-simulation", "--yaw=0:0:1",
                             "--pitch=0:0:1", "--duration", "1", *SHORT, "--out",
                             "{d}/full/st"], "No space left on device", 2),
    # tune: the generation counted before the population is built; the banner is bounded
    ("tune-popsize-1e5", ["tune", "paper-simulation", "--budget-s", "2", "--popsize", "100000",
                          "--out", "{d}/t.toml"], "runs per generation", 2),
    ("tune-seeds-1e5", ["tune", "paper-simulation", "--seeds", "100000", "--out", "{d}/t.toml"],
     "runs per generation", 2),
    # report: a step bound, and its outputs checked first
    ("report-36000-s", ["report", "--paper", "--duration", "36000", "--out", "{d}/r"],
     "raise it with --max-steps", 2),
    ("report-out-file", ["report", "paper-simulation", "--out", "{d}/afile"],
     "exists and is not a folder", 2),
    ("report-out-proc", ["report", "paper-simulation", "--out", "/proc/r"],
     "cannot create the folder", 2),
    ("report-out-read-only", ["report", "paper-simulation", "--out", "{d}/ro/r"],
     "Read-only file system", 2),
    # --set values are bounded like preset files
    ("set-deep-value", ["run", "paper-simulation", "--set",
                        "controller.x.k0=" + "[" * 100000 + "]" * 100000],
     "nested too deeply", 2),
    # gains that pass each bound but overflowed in packing (omega_o^2, delta^(alpha - 1))
    ("gain-omega-o-1e200", ["run", "ladrc-circle", "--set", "controller.ladrc.x.omega_o=1e200"],
     "controller.ladrc.x.omega_o: must be <= 1e+06", 2),
    ("gain-delta-subnormal", ["export", "paper-simulation", "--lang", "c", "--out", "{d}/ex",
                              "--set", "controller.x.delta0=1e-320", "--set",
                              "controller.x.alpha0=0.01"], "controller.x.delta0: must be >= 1e-09 (got 9.99989e-321)",
     2),
    # an image counted before it is allocated (camera.max_image_mpx raises the bound)
    ("image-size-1e5", ["run", "paper-simulation", "--set", "camera.measure=image", "--set",
                        "camera.image_size_px=[100000,100000]"],
     "is 10,000.0 Mpx, more than camera.max_image_mpx = 16 allows", 2),
    ("image-size-4e4", ["run", "paper-simulation", "--set", "camera.measure=image", "--set",
                        "camera.image_size_px=[40000,40000]"], "more than camera.max_image_mpx",
     2),
    ("image-size-aspect", ["run", "paper-simulation", "--set", "camera.image_size_px=[1,100000]"],
     "width / height must be between 1/16 and 16", 2),
    ("image-size-max-too-high", ["run", "paper-simulation", "--set", "camera.max_image_mpx=1e9"],
     "camera.max_image_mpx: must be <= 400 (got 1000000000.0)", 2),
    ("rig-image-size", ["rig", "--set", "camera.image_size_px=[40000,40000]", "--port", "0"],
     "more than camera.max_image_mpx", 2),
    # the rig's record folder, checked at start
    ("rig-record-dir-read-only", ["rig", "--record-dir", "{d}/ro/rec", "--port", "0"],
     "--record-dir", 2),
    ("rig-record-dir-file", ["rig", "--record-dir", "{d}/afile", "--port", "0"],
     "exists and is not a folder", 2),
    ("rig-record-dir-long", ["rig", "--record-dir", "{d}/" + "a" * 300, "--port", "0"],
     "a name in the path is 300 bytes", 2),
    # a path component over 255 bytes, in every flag that names a path
    *[(f"long-name-{cmd[0]}", [*cmd, "--out", "{d}/" + "a" * 300 + suffix],
       "a name in the path is 30", 2)
      for cmd, suffix in ((["run", "paper-simulation"], ".npz"), (["schema"], ".json"),
                          (["study", "robustness", "paper-simulation"], ""),
                          (["report", "paper-simulation"], ""),
                          (["tune", "paper-simulation"], ".toml"),
                          (["export", "paper-simulation", "--lang", "c"], ""),
                          (["sweep", "paper-simulation", "--grid", "controller.x.k0=1:2:2"],
                           ".csv"))],
    ("long-name-preset", ["run", "{d}/" + "a" * 300 + ".toml"],
     "a name in the path is 305 bytes long; the limit is 255", 2),
    ("long-name-presets-dir", ["run", "paper-simulation", "--presets-dir", "{d}/" + "a" * 300],
     "presets folder", 2),
    ("long-name-serve-presets-dir", ["serve", "--port", "0", "--presets-dir",
                                     "{d}/" + "a" * 300], "--presets-dir", 2),
    ("long-name-validate-presets-dir", ["validate", "--presets-dir", "{d}/" + "a" * 300],
     "--presets-dir", 2),
    ("long-path", ["run", "paper-simulation", "--out", "{d}/" + "a/" * 2100 + "t.npz"],
     "the path is 4,", 2),
    ("export-out-empty", ["export", "paper-simulation", "--lang", "c", "--out", ""],
     "--out '': the path is empty", 2),
    ("export-out-full-disk", ["export", "paper-simulation", "--lang", "c", "--out",
                              "{d}/full/ex"], "cannot write: No space left on device", 2),
    # a grid of absurd angles, before any work
    ("study-yaw-1e308", ["study", "robustness", "paper-simulation", "--yaw=-1e308:1e308:3",
                         "--pitch=0:0:1", "--out", "{d}/st"], "B - A must be finite", 2),
    ("study-yaw-1e300", ["study", "robustness", "paper-simulation", "--yaw=-1e300:1e300:3",
                         "--pitch=0:0:1", "--out", "{d}/st"], "within +-180 deg", 2),
    ("tune-poses-yaw-1e308", ["tune", "--over-poses", "paper-simulation",
                              "--yaw=-1e308:1e308:3", "--out", "{d}/t.toml"],
     "B - A must be finite", 2),
    ("tune-poses-pitch-1e300", ["tune", "--over-poses", "paper-simulation",
                                "--pitch=-1e300:1e300:3", "--out", "{d}/t.toml"],
     "within +-180 deg", 2),
    ("study-distance-1e308", ["study", "robustness", "paper-simulation", "--yaw=0:0:1",
                              "--pitch=0:0:1", "--distance-mm", "1:1e308:2", "--out", "{d}/st"],
     "must be <= 1e+06 mm", 2),
    # the user's words echoed in a refusal are cut to MAX_VALUE_CHARS (80), whoever refuses them
    ("echo-unrecognized", ["run", "paper-simulation", "--grid", "a" * 300],
     "unrecognized arguments: --grid aaaa", 2),
    ("echo-bad-float", ["run", "paper-simulation", "--duration", "a" * 300],
     "--duration", 2),
    ("echo-set-key", ["run", "paper-simulation", "--set", "a" * 300 + "=1"], "aaaa", 2),
    ("echo-set-value", ["run", "paper-simulation", "--set", "scenario.kind=" + "a" * 300],
     "scenario.kind: must be one of", 2),
    ("echo-rig-camera", ["rig", "--camera", "a" * 300, "--port", "0"],
     "expected sim, mujoco, a device index", 2),
    ("echo-rig-robot", ["rig", "--robot", "a" * 300, "--port", "0"],
     "expected sim, mujoco or ur:HOST", 2),
    ("echo-rig-camera-pattern", ["rig", "--camera", "{d}/" + "a" * 300 + "/%04d.png", "--port",
                                 "0"], "OpenCV cannot open it", 2),
    # serve --allow-origin
    ("allow-origin-space", ["serve", "--allow-origin", "http://a b", "--port", "0"],
     "contains spaces", 2),
    ("allow-origin-port", ["serve", "--allow-origin", "http://x.example:99999", "--port", "0"],
     "port must be a number from 1 to 65535", 2),
]


@pytest.mark.parametrize("cid,argv,expected,code", CASES, ids=[c[0] for c in CASES])
def test_each_bad_input_is_one_line_fast_and_bounded(probe, cid, argv, expected, code) -> None:
    if cid not in probe:
        if "{d}/full" in " ".join(argv) or "{d}/ro" in " ".join(argv):
            pytest.skip("needs a tmpfs mount (root)")
        pytest.fail(f"not run; the bounded process said: {probe['_stderr']}")
    r = probe[cid]
    lines = [ln for ln in r["err"].splitlines() if ln.strip() and not ln.startswith("\r")]
    lines = [ln.split("\r")[-1] for ln in lines if ln.split("\r")[-1].strip()]
    lines = [ln for ln in lines if not ln.startswith(BANNERS)]  # a job's banner, if it started
    assert r["rc"] == code, r
    assert len(lines) == 1 and expected in lines[0], r["err"]
    assert "Traceback" not in r["err"] and ".tmp" not in lines[0]
    assert r["s"] < DEADLINE_S
    assert len(lines[0]) <= MAX_LINE_CHARS, len(lines[0])
    if cid.startswith("echo-"):  # the 300 a's echoed at most MAX_VALUE_CHARS long
        assert max(len(run) for run in re.findall("a+", lines[0])) <= MAX_VALUE_CHARS, lines[0]


def test_nothing_half_written_and_no_temporary_left(probe) -> None:
    d = probe["_dir"]
    leftovers = [p for p in d.rglob("*") if p.name.endswith(".tmp")
                 or p.suffix == ".npz" and p.is_file()]
    assert not leftovers
    assert not (d / "s.csv").exists() and not (d / "t.toml").exists()
    assert not (d / "full" / "ex").exists()  # an export that failed leaves no empty folder


def test_a_full_disk_is_one_line_even_without_a_mount(tmp_path, capsys, monkeypatch) -> None:
    """ENOSPC as the writer flushes (what a full disk does), simulated: one line, the user's
    path, no temporary file left."""
    from app.cli.main import main

    session = tmp_path / "s.toml"
    session.write_text(_session_text())
    real_fsync = os.fsync

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    rc = main(["replay", str(session), "--out", str(tmp_path / "t.npz")])
    monkeypatch.setattr(os, "fsync", real_fsync)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and f"--out {tmp_path / 't.npz'}: cannot write: No space" \
        in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_report_shows_progress_per_preset(tmp_path, capsys) -> None:
    pytest.importorskip("matplotlib")
    from app.cli.main import main

    rc = main(["report", "paper-simulation", "ibvs-circle", "--duration", "0.5",
               "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 0
    assert "report: running 1/2: paper-simulation" in err and "report: running 2/2" in err


def test_a_larger_image_is_allowed_by_its_key() -> None:
    """camera.max_image_mpx is the key where a larger sensor is legitimate."""
    data = to_dict(load_builtin("paper-simulation"))
    data["camera"]["image_size_px"] = [5000, 4000]
    with pytest.raises(ValueError, match="more than camera.max_image_mpx = 16"):
        preset_from_dict(data)
    data["camera"]["max_image_mpx"] = 20.0
    assert preset_from_dict(data).camera.image_size_px == (5000, 4000)


def test_ctrl_c_before_a_robust_tune_evaluated_its_base_is_130_not_bad_input(
        tmp_path, capsys, monkeypatch) -> None:
    """Ctrl-C in the moment before the base preset's cost is evaluated is an interrupt (130),
    not bad input (2). The flag is set from the start here, so the stop lands before the base is evaluated."""
    import contextlib

    from app.cli import scaffold
    from app.cli.main import main

    @contextlib.contextmanager
    def pressed():
        yield lambda: True  # Ctrl-C already pressed

    monkeypatch.setattr(scaffold, "ctrl_c_flag", pressed)
    rc = main(["tune", "--over-poses", "paper-simulation", "--yaw=-10:10:2", "--pitch=0:0:1",
               "--budget-s", "30", "--out", str(tmp_path / "t.toml")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("handeye-dash")]
    assert rc == 130 and len(err) == 1 and "stopped before the base preset" in err[0], err
    assert not (tmp_path / "t.toml").exists()
