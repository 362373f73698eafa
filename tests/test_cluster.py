"""Dask execution: a LocalCluster (--workers 2) and a real `dask scheduler` with `dask worker`
processes on 127.0.0.1 give the same CSV / tuned preset as in-process; a worker killed mid-study
loses nothing; an unreachable scheduler is one line and exit 2."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

distributed = pytest.importorskip("distributed")

from app.cli.main import main  # noqa: E402
from app.runtime.cluster import DaskExecutor  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402
from handeye_core.study import StudyPreset, StudySpec, run_study  # noqa: E402

STUDY = ["study", "robustness", "paper-simulation", "ibvs-circle", "--yaw", "-20:20:3",
         "--pitch", "-10:10:2", "--duration", "2", "--set", "metrics.settle_s=1"]
SWEEP = ["sweep", "paper-simulation", "--grid", "controller.*.k0=30:90:4", "--seeds", "2",
         "--set", "scenario.duration_s=2", "--set", "metrics.settle_s=1"]
TUNE = ["tune", "paper-simulation", "--gains", "controller.*.k0,controller.*.b2",
        "--generations", "2", "--budget-s", "600", "--seeds", "1", "--duration", "2",
        "--popsize", "3", "--set", "metrics.settle_s=1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args: str) -> list[str]:
    exe = Path(sys.executable).with_name("dask")
    return [str(exe), *args] if exe.exists() else [sys.executable, "-m", "dask", *args]


def _worker(address: str) -> subprocess.Popen:
    return subprocess.Popen(_dask("worker", address, "--nthreads", "1", "--no-nanny",
                                  "--no-dashboard", "--host", "127.0.0.1"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def scheduler():
    """A real scheduler and two worker processes on 127.0.0.1; yields its address."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen(_dask("scheduler", "--host", "127.0.0.1", "--port", str(port),
                                    "--no-dashboard"),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    procs += [_worker(address), _worker(address)]
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with distributed.Client(address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=max(1, deadline - time.monotonic()))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        for p in procs:  # test processes we started: no graceful shutdown needed
            p.kill()
        for p in procs:
            p.wait(10)


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The in-process results every cluster run must equal."""
    d = tmp_path_factory.mktemp("local")
    assert main([*STUDY, "--out", str(d / "study")]) == 0
    assert main([*SWEEP, "--out", str(d / "sweep.csv")]) == 0
    assert main([*TUNE, "--out", str(d / "tuned.toml")]) == 0
    return d


def _tuned(path: Path) -> dict:
    data = tomllib.loads(path.read_text())
    tuned = data["meta"].pop("tuned")
    for volatile in ("elapsed_s", "stopped", "budget_s"):
        tuned.pop(volatile)
    return {**data, "tuned": tuned}


def test_study_on_a_local_cluster_gives_the_same_csv(local, tmp_path):
    out = tmp_path / "study"
    assert main([*STUDY, "--out", str(out), "--workers", "2", "--chunk-size", "2"]) == 0
    assert (out / "robustness.csv").read_bytes() == \
        (local / "study" / "robustness.csv").read_bytes()


def test_sweep_and_tune_through_a_scheduler_equal_local(local, scheduler, tmp_path):
    assert main([*SWEEP, "--out", str(tmp_path / "sweep.csv"), "--scheduler", scheduler,
                 "--chunk-size", "3"]) == 0
    assert (tmp_path / "sweep.csv").read_bytes() == (local / "sweep.csv").read_bytes()
    assert main([*TUNE, "--out", str(tmp_path / "tuned.toml"), "--scheduler", scheduler,
                 "--chunk-size", "2"]) == 0
    a, b = _tuned(tmp_path / "tuned.toml"), _tuned(local / "tuned.toml")
    assert a == b and a["tuned"]["evaluations"] > 3


def test_a_worker_killed_mid_study_loses_nothing(local, scheduler):
    spare = _worker(scheduler)  # a third worker, the one that dies
    client = distributed.Client(scheduler, timeout=10)
    try:
        client.wait_for_workers(3, timeout=60)
        ex = DaskExecutor(client, "test")
        spare_addr = next(a for a, pid in client.run(os.getpid).items() if pid == spare.pid)
        killed = {}

        def progress(fraction: float) -> bool:
            # kill the spare worker while it holds a chunk (the study is still running)
            if not killed and client.processing(workers=[spare_addr]).get(spare_addr):
                os.kill(spare.pid, signal.SIGKILL)
                killed["at"] = fraction
            return False

        presets = [StudyPreset(n, load_builtin(n, overrides={"metrics.settle_s": 1.0}))
                   for n in ("paper-simulation", "ibvs-circle")]
        spec = StudySpec(presets, (-20.0, 0.0, 20.0), (-10.0, 10.0), None, 1, 2.0)
        result, runs = run_study(spec, ex, progress, chunk=1)
        assert killed and killed["at"] < 1.0, "the worker must die while the study runs"
        assert spare.wait(10) is not None
        assert not runs.stopped and len(result.rows) == spec.runs
        assert result.csv_text() == (local / "study" / "robustness.csv").read_text()
    finally:
        client.close()
        if spare.poll() is None:
            spare.kill()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path):
    port = _free_port()  # nobody listens there
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "app.cli", *SWEEP, "--out",
                           str(tmp_path / "x.csv"), "--scheduler", f"tcp://127.0.0.1:{port}"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert time.monotonic() - t0 < 10
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("handeye-dashboard:")]
    assert len(lines) == 1 and "cannot reach a Dask scheduler" in lines[0]
    assert "Traceback" not in proc.stderr and not (tmp_path / "x.csv").exists()


def test_serve_with_an_unreachable_scheduler_exits_2(capsys):
    rc = main(["serve", "--port", "0", "--scheduler", f"tcp://127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot reach a Dask scheduler" in err
