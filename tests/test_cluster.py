"""Dask execution: a LocalCluster (--workers 2) and a real `dask scheduler` with `dask worker`
processes on 127.0.0.1 give the same CSV / tuned preset as in-process; a worker killed mid-study
loses nothing; Ctrl-C on `--workers` stops at once, keeps what finished (marked partial) and
leaves no process behind; every task runs the kernel on one thread; an unreachable scheduler is
one line and exit 2."""

from __future__ import annotations

import csv
import json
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
from app.runtime.cluster import DaskExecutor, open_executor  # noqa: E402
from handeye_core.presets import load_builtin  # noqa: E402
from handeye_core.study import COLUMNS, StudyPreset, StudySpec, run_study, spec_from  # noqa: E402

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


def wait_for_scheduler(address: str, workers: int, timeout_s: float = 60.0) -> None:
    """Wait until the scheduler at ``address`` answers and has ``workers`` workers."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with distributed.Client(address, timeout=5) as c:
                c.wait_for_workers(workers, timeout=max(1, deadline - time.monotonic()))
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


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
        wait_for_scheduler(address, 2)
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


def test_an_image_mode_study_on_a_local_cluster_gives_the_same_csv(tmp_path):
    """Image mode runs in the kernel on the workers as in-process (raster.py, no OpenCV)."""
    image = [*STUDY, "--set", "camera.measure=image"]
    assert main([*image, "--out", str(tmp_path / "here")]) == 0
    assert main([*image, "--out", str(tmp_path / "there"), "--workers", "2",
                 "--chunk-size", "2"]) == 0
    here = (tmp_path / "here" / "robustness.csv").read_text()
    assert here == (tmp_path / "there" / "robustness.csv").read_text()
    assert "lost_frames" in here.splitlines()[0]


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


# numba's pool size and the threads a task gets, on the worker (a lambda is sent by value)
_THREADS = lambda _a: (__import__("numba").config.NUMBA_NUM_THREADS,  # noqa: E731
                       __import__("numba").get_num_threads())


def test_every_task_runs_the_kernel_on_one_thread(scheduler):
    # --workers: the worker processes start with NUMBA_NUM_THREADS=1 (no idle numba pool)...
    with open_executor(workers=1) as ex:
        assert ex.result(ex.submit(_THREADS, None)) == (1, 1)
    # ...and a worker started by hand without it still runs each task on one thread
    client = distributed.Client(scheduler, timeout=10)
    try:
        ex = DaskExecutor(client, "test")
        pool, in_task = ex.result(ex.submit(_THREADS, None))
        assert pool == os.cpu_count() and in_task == 1
    finally:
        client.close()


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc), children first."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(d))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_ctrl_c_with_workers_stops_at_once_keeps_what_finished_and_leaves_no_process(tmp_path):
    out = tmp_path / "study"
    # 225 runs of 120 s (27 M run-steps): far more than runs between two progress lines
    args = ["study", "robustness", "paper-simulation", "--yaw", "-40:40:15", "--pitch",
            "-40:40:15", "--duration", "120", "--set", "metrics.settle_s=1"]
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", *args, "--out", str(out),
                             "--workers", "2", "--chunk-size", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)  # its own process group, as in a terminal
    try:
        err = b""
        while b"/225 runs" not in err.rsplit(b"\r", 1)[-1] or b" 0/225" in err[-40:]:
            ch = proc.stderr.read(1)  # the progress line, until some runs have finished
            assert ch, f"the study ended before any run finished: {err[-500:]!r}"
            err += ch
        below = _descendants(proc.pid)
        workers = [p for p in below if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert len(workers) == 2, "the two worker processes run"
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
        stdout, rest = proc.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = (err + rest).decode()
    assert proc.returncode == 0, err[-2000:]
    assert took < 20, f"Ctrl-C took {took:.1f} s to end the study"
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]
    assert "(stopped: partial)" in err and "not run)" in stdout.decode()
    assert not any(_alive(p) for p in workers), "a worker process outlived the command"
    deadline = time.monotonic() + 10  # multiprocessing's resource tracker ends on its own
    while any(_alive(p) for p in below) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [p for p in below if _alive(p)], "a process of the command is left behind"
    # what finished is kept, marked partial, and each kept row is the whole run in-process
    text = (out / "robustness.csv").read_text()
    lines = text.rstrip("\n").splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    assert lines[-1].startswith("# partial: ") and lines[-1].endswith(" of 225 runs (stopped)")
    with open(out / "robustness.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if not r["preset"].startswith("#")]
    assert 0 < len(rows) < 225 and all(r["status"] != "running" for r in rows)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and summary["rows"] == len(rows)
    first, last = rows[0], rows[-1]
    for r in (first, last):
        pose = [("paper-simulation", load_builtin("paper-simulation",
                                                  overrides={"metrics.settle_s": 1.0}))]
        one, _ = run_study(spec_from(pose, f"{r['yaw_deg']}:{r['yaw_deg']}:1",
                                     f"{r['pitch_deg']}:{r['pitch_deg']}:1", None, 1, 120.0))
        assert one.csv_text().splitlines()[1] == ",".join(
            r[c] for c in COLUMNS), f"the kept row at yaw {r['yaw_deg']} differs"


def _scheduler_tasks(client) -> int:
    return client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))


def test_stop_in_the_dashboard_cancels_on_a_real_cluster_which_then_runs_the_next_job(
        scheduler, dash, client):
    from helpers import press, wait_for

    dc = distributed.Client(scheduler, timeout=10)
    try:
        dc.wait_for_workers(2, timeout=60)
        s = dash.study
        s.executor = DaskExecutor(dc, "the test's cluster")
        # 225 runs of 120 s, about 8 chunks: Stop comes long before the end
        s.names.value, s.yaw.value, s.pitch.value = "live", "-40:40:15", "-40:40:15"
        s.run_length.value = 120.0
        press(s.run_button, client)
        wait_for(lambda: s.progress.value > 0, 120, "the first chunk back from the cluster")
        assert s.job.running and _scheduler_tasks(dc) > 0
        press(s.stop_button, client)
        wait_for(lambda: s.outcome is not None, 60, "the stopped study")
        result = s.outcome.result
        assert result.stopped and 0 < len(result.rows) < 225
        assert "stopped" in s.status.content
        assert result.csv_text().rstrip("\n").splitlines()[-1] == \
            f"# partial: {len(result.rows)} of 225 runs (stopped)"
        # the futures were cancelled: the scheduler forgets every task of the study
        wait_for(lambda: _scheduler_tasks(dc) == 0, 30, "the scheduler to drop the tasks")
        # the finished part is whole runs, the ones in-process gives
        first = result.rows[0]
        one, _ = run_study(spec_from([(first.preset, dash.editor.preset)],
                                     f"{first.pose.yaw_deg}:{first.pose.yaw_deg}:1",
                                     f"{first.pose.pitch_deg}:{first.pose.pitch_deg}:1", None,
                                     1, 120.0))
        assert one.rows[0].as_dict() == first.as_dict()
        # and the cluster is free for the next job, which completes
        s.yaw.value, s.pitch.value, s.run_length.value = "-20:20:3", "0:10:2", 11.0
        press(s.run_button, client)
        wait_for(lambda: s.outcome is not None and not s.job.running, 120, "the next study")
        nxt = s.outcome.result
        assert not nxt.stopped and len(nxt.rows) == 6
        local, _ = run_study(spec_from([(first.preset, dash.editor.preset)], "-20:20:3",
                                       "0:10:2", None, 1, 11.0))
        assert nxt.csv_text() == local.csv_text()
    finally:
        dc.close()
