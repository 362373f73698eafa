"""The cluster flags fail fast and keep what finished (app/runtime/cluster.py):

- `--scheduler` at a TCP port that accepts and never answers, or at an HTTP server, is "not a
  Dask scheduler" in one line, exit 2, within 10 s; nothing listening is told apart;
- Ctrl-C while connecting stops the command at once (exit 130);
- a real `dask scheduler` killed mid-study ends the study with one line and exit 1, the finished
  runs written and marked partial, as Ctrl-C writes them.
"""

from __future__ import annotations

import csv
import http.server
import json
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

distributed = pytest.importorskip("distributed")

from app.cli.main import main  # noqa: E402
from helpers import load_stretch  # noqa: E402
from test_cluster import _dask, _free_port, _worker, wait_for_scheduler  # noqa: E402

SWEEP = ["sweep", "paper-simulation", "--grid", "controller.*.k0=30:90:2", "--set",
         "scenario.duration_s=1"]


@pytest.fixture()
def silent():
    """A TCP port that accepts connections and never sends a byte."""
    server = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join(2)
    for s in held:
        s.close()
    server.close()


class _QuietHandler(http.server.BaseHTTPRequestHandler):
    """Answers every GET with a small page; logs nothing; gives up on a silent client after 5 s
    (so closing the server, which joins this thread, cannot hang)."""

    timeout = 5.0

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        self.send_response(200)
        self.send_header("Content-Length", "2")
        self.end_headers()
        self.wfile.write(b"ok")

    def log_message(self, *args) -> None:
        pass


class _QuietServer(http.server.ThreadingHTTPServer):
    """An HTTP server whose handler threads are joined on close and whose failed requests (the
    Dask client hangs up mid-request) print nothing: a traceback from a handler thread still
    running after its test would land in the next test's captured stderr."""

    daemon_threads = False
    block_on_close = True

    def handle_error(self, request, client_address) -> None:
        pass


@pytest.fixture()
def http_server():
    server = _QuietServer(("127.0.0.1", 0), _QuietHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()  # joins the handler threads (block_on_close)
    thread.join(2)


def _one_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines()
           if ln.strip() and not ln.startswith("sweep ")]
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("which,expected", [
    ("silent", "not a Dask scheduler (it accepts connections but sent no Dask handshake"),
    ("http_server", "not a Dask scheduler (an HTTP server answers there)"),
])
def test_a_service_that_is_no_scheduler_is_one_line_within_5_s(request, which, expected,
                                                                 tmp_path, capsys) -> None:
    address = request.getfixturevalue(which)
    t0 = time.monotonic()
    rc = main([*SWEEP, "--out", str(tmp_path / "s.csv"), "--scheduler", address])
    took = time.monotonic() - t0
    line = _one_line(capsys)
    assert rc == 2 and expected in line and address in line, line
    assert took < 5.0 * load_stretch(), f"{took:.1f} s"  # the promise for every device
    assert not any(tmp_path.iterdir())


def test_nothing_listening_is_told_apart(tmp_path, capsys) -> None:
    rc = main([*SWEEP, "--out", str(tmp_path / "s.csv"),
               "--scheduler", f"tcp://127.0.0.1:{_free_port()}"])
    line = _one_line(capsys)
    assert rc == 2 and "cannot reach a Dask scheduler there (nothing listening" in line


def test_ctrl_c_while_connecting_stops_at_once(silent, tmp_path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", *SWEEP, "--out",
                             str(tmp_path / "s.csv"), "--scheduler", silent],
                            stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()  # the banner: the connection starts right after it
        assert first.startswith("sweep "), first
        time.sleep(0.3)  # inside the connection's wait (the handshake's 1 s)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=20)[1]
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, rest
    assert "stopped (Ctrl-C)" in rest and "Traceback" not in rest
    assert took < 2.0, f"Ctrl-C took {took:.1f} s"
    assert not any(tmp_path.iterdir())


def test_a_scheduler_killed_mid_study_keeps_the_finished_runs(tmp_path) -> None:
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    sched = subprocess.Popen(_dask("scheduler", "--host", "127.0.0.1", "--port", str(port),
                                   "--no-dashboard"),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = _worker(address)
    out = tmp_path / "study"
    proc = None
    try:
        wait_for_scheduler(address, 1)
        # 49 runs of 4 s, one per task: many more than finish before the kill
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "study", "robustness",
                                 "paper-simulation", "--yaw", "-20:20:7", "--pitch", "-20:20:7",
                                 "--duration", "4", "--set", "metrics.settle_s=1", "--out",
                                 str(out), "--scheduler", address, "--chunk-size", "1"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        err = b""
        while not any(f" {n}/49 runs".encode() in err.rsplit(b"\r", 1)[-1]
                      for n in range(1, 49)):
            ch = proc.stderr.read(1)  # the progress line, until some runs have finished
            assert ch, f"the study ended before any run finished: {err[-500:]!r}"
            err += ch
        sched.kill()  # the scheduler dies mid-study
        t0 = time.monotonic()
        stdout, rest = proc.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        for p in (proc, worker, sched):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
    text = (err + rest).decode()
    assert proc.returncode == 1, text[-2000:]
    assert took < 30, f"the lost scheduler took {took:.1f} s to end the study"
    assert "Traceback" not in text, text.replace("\r", "\n")[-3000:]
    problems = [ln for ln in text.replace("\r", "\n").splitlines()
                if ln.startswith("handeye-dashboard:")]
    assert len(problems) == 1 and "lost the Dask cluster at" in problems[0], text[-2000:]
    with open(out / "robustness.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if not r["preset"].startswith("#")]
    lines = (out / "robustness.csv").read_text().rstrip("\n").splitlines()
    assert 0 < len(rows) < 49 and all(r["status"] != "running" for r in rows)
    assert lines[-1].startswith("# partial: ") and lines[-1].endswith(" of 49 runs (stopped)")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and summary["rows"] == len(rows)
