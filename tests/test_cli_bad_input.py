"""Every bad command-line input gets one clear line and exit 2: no traceback, no hang,
nothing written; jobs too large are refused (or bounded) without memory growing.

The table runs in-process through ``main`` (each case within 10 s); the size cases also run as
real processes, whose peak RSS is read from the kernel with ``os.wait4``.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.cli import main
from app.cli.main import build_parser
from helpers import cpu_s, load_stretch

ROOT = Path(__file__).resolve().parent.parent
SHORT = ["--set", "scenario.duration_s=1"]
TUNE = ["tune", "paper-simulation", "--budget-s", "1", "--duration", "1", "--seeds", "1"]
SWEEP = ["sweep", "paper-simulation", "--grid", "controller.x.k0=40:60:2"]

# (argv, text the one line must hold); "{tmp}" is a fresh folder, "{dir}" a folder holding the
# directories d.csv, d.toml and d.json.
CASES = [
    # finding 4: output paths, for run, sweep, tune and schema
    (["run", "paper-simulation", *SHORT, "--out", "{tmp}/nope/t.csv"], "{tmp}/nope does not exist"),
    (["run", "paper-simulation", *SHORT, "--out", "{dir}/d.csv"], "d.csv: is a directory"),
    (["run", "paper-simulation", *SHORT, "--out", "/proc/t.csv"], "cannot write into /proc"),
    ([*SWEEP, *SHORT, "--out", "{tmp}/nope/s.csv"], "{tmp}/nope does not exist"),
    ([*SWEEP, *SHORT, "--out", "{dir}/d.csv"], "d.csv: is a directory"),
    ([*SWEEP, *SHORT, "--out", "/proc/s.csv"], "cannot write into /proc"),
    ([*TUNE, "--out", "{tmp}/nope/t.toml"], "{tmp}/nope does not exist"),
    ([*TUNE, "--out", "{dir}/d.toml"], "d.toml: is a directory"),
    ([*TUNE, "--out", "/proc/t.toml"], "cannot write into /proc"),
    (["schema", "--out", "{tmp}/nope/s.json"], "{tmp}/nope does not exist"),
    (["schema", "--out", "{dir}/d.json"], "d.json: is a directory"),
    (["schema", "--out", "/proc/s.json"], "cannot write into /proc"),
    # finding 5: hangs
    (["run", "paper-simulation", "--set", "sim.dt_s=1e-9"], "6e+10 integration steps"),
    ([*SWEEP[:2], "--grid", "controller.x.k0=1:2:1000000", "--out", "{tmp}/s.csv"],
     "--max-steps"),
    ([*SWEEP[:2], "--grid", "controller.x.k0=1:2:1000", "--grid", "controller.y.k0=1:2:1000",
      "--out", "{tmp}/s.csv"], "1e+06 runs"),
    ([*TUNE, "--budget-s", "nan", "--out", "{tmp}/t.toml"], "--budget-s: must be a finite number"),
    ([*TUNE, "--budget-s", "inf", "--out", "{tmp}/t.toml"], "--budget-s: must be a finite number"),
    ([*TUNE, "--set", "sim.dt_s=1e-9", "--out", "{tmp}/t.toml"], "each tuning run"),
    # finding 6: nonsense accepted
    ([*TUNE, "--duration", "-5", "--out", "{tmp}/t.toml"], "--duration: must be >= 0"),
    ([*TUNE, "--duration", "nan", "--out", "{tmp}/t.toml"], "--duration: must be a finite number"),
    ([*TUNE, "--w-catch", "nan", "--out", "{tmp}/t.toml"], "--w-catch: must be a finite number"),
    ([*TUNE, "--w-chatter", "-1", "--out", "{tmp}/t.toml"], "--w-chatter: must be >= 0"),
    ([*TUNE, "--w-effort", "inf", "--out", "{tmp}/t.toml"], "--w-effort: must be a finite number"),
    ([*TUNE, "--budget-s", "-1", "--out", "{tmp}/t.toml"], "--budget-s: must be > 0"),
    ([*TUNE, "--seeds", "0", "--out", "{tmp}/t.toml"], "--seeds: must be >= 1"),
    ([*TUNE, "--popsize", "0", "--out", "{tmp}/t.toml"], "--popsize: must be >= 1"),
    (["run", "paper-simulation", "--duration", "-5"], "--duration: must be > 0"),
    (["run", "paper-simulation", "--duration", "inf"], "--duration: must be a finite number"),
    (["run", "paper-simulation", "--max-steps", "nan"], "--max-steps: must be a finite number"),
    ([*SWEEP, "--seeds", "0", "--out", "{tmp}/s.csv"], "--seeds: must be >= 1"),
    ([*SWEEP[:2], "--grid", "noise.seed=0:3:4", "--seeds", "2", "--out", "{tmp}/s.csv"],
     "conflicts with 2 seeds"),
    # serve: arguments that made it hang in viser's port loop
    (["serve", "--port", "70000", "--presets-dir", "{tmp}/p"], "--port: must be <= 65535"),
    (["serve", "--host", "192.0.2.1", "--port", "0", "--presets-dir", "{tmp}/p"],
     "--host 192.0.2.1: cannot listen on this address"),
    (["serve", "--host", "no-such-host.invalid", "--port", "0", "--presets-dir", "{tmp}/p"],
     "not an address or a known host name"),
    (["serve", "--allow-origin", "evil.example", "--port", "0", "--presets-dir", "{tmp}/p"],
     "--allow-origin 'evil.example': an origin is scheme://host[:port]"),
    # the banner comes after the check of the keys
    ([*SWEEP[:2], "--grid", "controller.x.kk=1:2:3", "--out", "{tmp}/s.csv"], "unknown key"),
    # finding 13: a huge echoed value is cut
    (["run", "paper-simulation", "--set",
      "controller.x.k0=[" + ", ".join(str(i) for i in range(30000)) + "]"], "controller.x.k0"),
]


def _ids() -> list[str]:
    return [" ".join(a)[:70] for a, _ in CASES]


@pytest.mark.parametrize("argv,expected", CASES, ids=_ids())
def test_bad_input_gets_one_line_and_exit_2(argv, expected, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "folder"
    for name in ("d.csv", "d.toml", "d.json"):
        (folder / name).mkdir(parents=True)
    fill = {"{tmp}": str(tmp_path), "{dir}": str(folder)}

    def sub(text: str) -> str:
        for k, v in fill.items():
            text = text.replace(k, v)
        return text

    start = time.perf_counter()
    rc = main([sub(a) for a in argv])
    elapsed = time.perf_counter() - start
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err[:2000]
    assert sub(expected) in lines[0]
    assert "Traceback" not in err and ".tmp" not in err
    assert len(lines[0]) <= 300
    assert elapsed < 10.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder"]  # nothing written
    assert sorted(p.name for p in folder.iterdir()) == ["d.csv", "d.json", "d.toml"]
    assert not any(p for d in folder.iterdir() for p in d.iterdir())


def test_many_problems_are_bounded(capsys) -> None:
    """Hundreds of problem lines print as 20 and a count."""
    from app.cli.args import MAX_LINES, print_problems

    print_problems([f"p{i}: bad" for i in range(500)])
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == MAX_LINES + 1 and lines[-1] == f"… and {500 - MAX_LINES} more"
    print_problems([f"p{i}" for i in range(MAX_LINES)] + ["… and 7 more"])  # bounded upstream
    assert capsys.readouterr().err.splitlines()[-1] == "… and 7 more"


def test_tune_gains_take_keys_not_the_preset_and_weights_show_defaults() -> None:
    parser = build_parser()
    args = parser.parse_args(["tune", "--gains", "controller.*.k0,controller.*.b2",
                              "paper-simulation", "--gains", "controller.x.r", "--out", "t.toml"])
    assert args.preset == "paper-simulation"
    assert args.gains == ["controller.*.k0", "controller.*.b2", "controller.x.r"]
    from handeye_core.tune import CostWeights

    helps = parser._subparsers._group_actions[0].choices["tune"].format_help()  # noqa: SLF001
    w = CostWeights()
    for flag, value in (("--w-catch", w.catch), ("--w-chatter", w.chatter),
                        ("--w-effort", w.effort)):
        block = helps.split(f"\n  {flag} W", 1)[1].split("\n  --", 1)[0]
        assert f"(default: {value:g})" in " ".join(block.split())


# -- real processes: time and peak memory ------------------------------------------------------

LIMIT_MB = 500


def _spawn(argv: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "app.cli", *argv], cwd=cwd,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1)) / 1024


def _wait_for_output(proc: subprocess.Popen, text: str, timeout_s: float) -> str:
    """Read proc's stderr until the regular expression ``text`` matches (or fail after timeout_s);
    returns what it read."""
    fd = proc.stderr.fileno()
    os.set_blocking(fd, False)
    seen = b""
    end = time.monotonic() + timeout_s
    while re.search(text.encode(), seen) is None:
        assert proc.poll() is None, seen
        assert time.monotonic() < end, f"no {text!r} after {timeout_s} s: {seen[-500:]!r}"
        try:
            seen += os.read(fd, 65536)
        except BlockingIOError:
            time.sleep(0.05)
    os.set_blocking(fd, True)
    return seen.decode(errors="replace")


def _wait_for_import(proc: subprocess.Popen, timeout_s: float) -> None:
    """Wait until proc has imported the simulation (its RSS is past start-up), at most timeout_s."""
    end = time.monotonic() + timeout_s
    while _rss_mb(proc.pid) < 60 and time.monotonic() < end:
        time.sleep(0.1)


def _hwm_mb(pid: int) -> float:
    """The process's peak resident memory so far (VmHWM), MB; 0 once it has exited.

    Not the rusage of wait4: Linux carries a forked child's high-water mark over from the parent
    (the test process, hundreds of MB into the suite) through exec, so ru_maxrss would measure
    pytest, not the command."""
    try:
        with open(f"/proc/{pid}/status") as f:
            m = re.search(r"VmHWM:\s+(\d+)", f.read())
    except OSError:
        return 0.0
    return int(m.group(1)) / 1024 if m else 0.0


def _reap(proc: subprocess.Popen, timeout_s: float) -> tuple[int, float]:
    """Wait for proc (at most timeout_s); return its exit code and peak RSS in MB (sampled every
    20 ms until it exits: a high-water mark, so only its last moments can escape). Its total CPU
    time (s, all threads, from wait4) is left in ``proc.cpu_s``."""
    end = time.monotonic() + timeout_s
    peak = 0.0
    while time.monotonic() < end:
        peak = max(peak, _hwm_mb(proc.pid))
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            proc.returncode = os.waitstatus_to_exitcode(status)
            proc.cpu_s = usage.ru_utime + usage.ru_stime
            assert peak > 0.0, "the command exited before its memory could be read"
            return proc.returncode, peak
        time.sleep(0.02)
    proc.kill()
    _, status, _ = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    pytest.fail(f"still running after {timeout_s} s")


@pytest.mark.parametrize("argv,expected", [
    (["run", "paper-simulation", "--set", "sim.dt_s=1e-9"], "6e+10 integration steps"),
    (["sweep", "paper-simulation", "--grid", "controller.x.k0=1:2:1000000", "--out", "s.csv"],
     "raise it with --max-steps"),
], ids=["tiny-dt", "huge-sweep"])
def test_huge_jobs_are_refused_at_once_in_little_memory(argv, expected, tmp_path) -> None:
    proc = _spawn(argv, tmp_path)
    rc, peak = _reap(proc, 10.0)
    err = proc.stderr.read()
    assert rc == 2 and expected in err and len(err.strip().splitlines()) == 1, err
    assert peak < LIMIT_MB
    assert not any(tmp_path.iterdir())


def test_an_allowed_million_point_sweep_streams_and_stops_on_ctrl_c(tmp_path) -> None:
    """Past its limit on purpose: memory stays flat, Ctrl-C ends it within 2 s with the finished
    rows written, then a '# partial' line."""
    proc = _spawn(["sweep", "paper-simulation", "--grid", "controller.x.k0=1:100:1000000",
                   "--set", "scenario.duration_s=0.01", "--max-steps", "1e12", "--out", "s.csv"],
                  tmp_path)
    # a thousand runs are done, so start-up (imports, the kernel's compilation) is over
    _wait_for_output(proc, r"\] \d{4,}/1000000 runs", 90.0)
    time.sleep(1.0)
    rss_early = _rss_mb(proc.pid)
    time.sleep(3.0)
    rss_late = _rss_mb(proc.pid)
    stretch = load_stretch()
    cpu_before = cpu_s(proc.pid)
    proc.send_signal(signal.SIGINT)
    t_int = time.monotonic()
    rc, peak = _reap(proc, 10.0 * max(stretch, load_stretch()))
    stopped_in = time.monotonic() - t_int
    assert rc == 0, proc.stderr.read()
    # Within 2 s: the work it does after Ctrl-C (the chunk in flight, the partial line, closing)
    # is under 2 s of CPU however loaded the machine, and the wall time under 2 s times the load
    # (exactly 2 s on a quiet machine; under load the other processes' share stretches it).
    assert proc.cpu_s - cpu_before < 2.0
    assert stopped_in < 2.0 * max(stretch, load_stretch()), (stopped_in, stretch)
    assert peak < LIMIT_MB and rss_late - rss_early < 20.0
    lines = (tmp_path / "s.csv").read_text().splitlines()
    m = re.match(r"# partial: stopped by Ctrl-C after (\d+) of 1000000 runs", lines[-1])
    assert m and int(m.group(1)) == len(lines) - 2 > 0
    assert lines[0].startswith("controller.x.k0,seed,status")
    assert all(",finished," in line for line in lines[1:-1])  # only whole runs are rows
    assert [p.name for p in tmp_path.iterdir()] == ["s.csv"]  # no temporary file left


def test_the_longest_run_does_not_grow_in_memory(tmp_path) -> None:
    """The model's longest run (36 000 s at 1 ms: 36 million steps) is accepted; without --out it
    keeps no trace (which would be gigabytes): its peak memory stays under LIMIT_MB and, over the
    second half of its life (start-up, the imports and loading the kernel, is over by then), flat.
    It ends by itself (about 10 s on a quiet machine) or by Ctrl-C after 60 s."""
    proc = _spawn(["run", "paper-simulation", "--duration", "36000"], tmp_path)
    t0 = time.monotonic()
    samples: list[tuple[float, float]] = []  # (s since start, RSS MB)
    rc = None
    while rc is None and time.monotonic() - t0 < 60.0:
        with open(f"/proc/{proc.pid}/status") as f:  # a zombie (just ended) has no VmRSS line
            m = re.search(r"VmRSS:\s+(\d+)", f.read())
        if m:
            samples.append((time.monotonic() - t0, int(m.group(1)) / 1024))
        time.sleep(0.25)
        pid, status, _ = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            rc = os.waitstatus_to_exitcode(status)
    peak = max(rss for _, rss in samples)
    if rc is None:
        proc.send_signal(signal.SIGINT)
        rc, peak_end = _reap(proc, 10.0 * load_stretch())
        peak = max(peak, peak_end)
        assert rc == 130, proc.stderr.read()
    else:
        assert rc == 0 and "finished" in proc.stdout.read(), proc.stderr.read()
    life = samples[-1][0]
    late = [rss for t, rss in samples if t >= life / 2]
    assert len(late) >= 4, samples
    assert peak < LIMIT_MB and max(late) - min(late) < 20.0, samples
