"""Tests of app.cli.serve: options, the loopback rule, and a real serve process stopped by Ctrl-C."""

from __future__ import annotations

import argparse
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from app.cli import serve as S
from handeye_core.presets import DEFAULT_PRESET

ROOT = Path(__file__).resolve().parent.parent


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    S.add_serve_arguments(p)
    return p.parse_args(list(argv))


def test_defaults_are_local_and_the_paper_preset() -> None:
    a = parse()
    assert a.host == "127.0.0.1" and a.port == 8080 and a.preset == DEFAULT_PRESET
    assert a.presets_dir is None


@pytest.mark.parametrize("host,loop", [("127.0.0.1", True), ("127.1.2.3", True), ("::1", True),
                                       ("localhost", True), ("0.0.0.0", False), ("::", False),
                                       ("192.168.1.5", False), ("example.org", False)])
def test_loopback_rule(host: str, loop: bool) -> None:
    assert S.is_loopback(host) is loop


def test_user_presets_never_go_to_the_repository_folder(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert S.default_presets_dir() == tmp_path / "handeye" / "presets"
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert S.default_presets_dir() == tmp_path / "home" / ".local" / "share" / "handeye" / "presets"
    monkeypatch.setenv("XDG_DATA_HOME", "relative/dir")  # not absolute: ignored (XDG spec)
    assert S.default_presets_dir() == tmp_path / "home" / ".local" / "share" / "handeye" / "presets"
    assert ROOT / "presets" not in S.default_presets_dir().parents


def test_an_unknown_preset_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    args = parse("--preset", "no-such-preset", "--presets-dir", str(tmp_path), "--port", "0")
    assert S.serve(args) == 2
    assert "no-such-preset" in capsys.readouterr().err


#: Generous limits for a child serve on a loaded machine (start-up can load or compile the kernel;
#: measured under load 14: up to 53 s to the URL line, 4 s to stop). They bound a hang; nothing
#: here is a timing check.
START_TIMEOUT_S = 240.0
STOP_TIMEOUT_S = 60.0


def _first_line(proc: subprocess.Popen, text: str) -> str:
    """The first stdout line of ``proc`` containing ``text``; fails, with what the process wrote
    on stderr, if it ends without one or prints none within START_TIMEOUT_S."""
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert proc.stdout is not None
        for ln in proc.stdout:
            if text in ln:
                lines.put(ln)
                return
        lines.put("")

    threading.Thread(target=read, daemon=True).start()
    try:
        line = lines.get(timeout=START_TIMEOUT_S)
    except queue.Empty:
        line = None
    if not line:
        proc.kill()
        proc.wait()
        assert proc.stderr is not None
        err = proc.stderr.read()
        pytest.fail(f"serve printed no {text!r} line "
                    f"({'timed out' if line is None else f'exit {proc.returncode}'}): {err[-2000:]}")
    return line


def _ctrl_c_reaches_it() -> None:
    """In the child before it starts: Ctrl-C's default disposition. A test run started in the
    background by a non-interactive shell inherits SIGINT ignored (as any background job), and
    serve, like any program, then never sees the Ctrl-C this file sends it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _stop(proc: subprocess.Popen) -> str:
    """Ctrl-C the serve process and wait for it; its stderr."""
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=STOP_TIMEOUT_S)
    return err


def test_serve_answers_http_warns_off_loopback_and_stops_on_ctrl_c(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--host", "0.0.0.0",
         "--presets-dir", str(tmp_path / "p")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_ctrl_c_reaches_it)
    try:
        m = re.search(r"(http://[\d.]+:\d+)", _first_line(proc, "handeye dashboard: http"))
        assert m, "serve printed no URL"
        with urllib.request.urlopen(m.group(1), timeout=STOP_TIMEOUT_S) as resp:
            assert resp.status == 200
        err = _stop(proc)
        assert proc.returncode == 0, err
        assert "WARNING" in err and "0.0.0.0" in err
        assert (tmp_path / "p").is_dir()  # the presets folder is created on demand
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _new_group_with_ctrl_c() -> None:
    """In the child before it starts: a process group of its own (a terminal's foreground job),
    with Ctrl-C's default disposition (see :func:`_ctrl_c_reaches_it`)."""
    os.setpgrp()
    _ctrl_c_reaches_it()


def test_a_terminals_ctrl_c_reaching_every_process_stops_serve_without_a_traceback(
        tmp_path: Path) -> None:
    """A terminal's Ctrl-C goes to the whole foreground process group: serve and each of its
    children (the live Bode, margins, certificate and robustness map, the preparation). Serve
    stops them in order; none of them prints a KeyboardInterrupt traceback."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0",
         "--presets-dir", str(tmp_path / "p")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_new_group_with_ctrl_c)
    try:
        _first_line(proc, "handeye dashboard: ready")
        time.sleep(2.0)  # the live views' children are up by now (they start with the page)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=STOP_TIMEOUT_S)
        assert proc.returncode == 0, err
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_bad_entries_in_the_presets_folder_never_stop_serve(tmp_path: Path) -> None:
    """A directory named like the default preset, a FIFO and a stale temporary: serve starts with
    the built-in, lists what it can, and removes the temporary an interrupted save left."""
    folder = tmp_path / "p"
    (folder / "paper-simulation.toml").mkdir(parents=True)
    os.mkfifo(folder / "x.toml")
    stale = folder / ".mine.toml.kcy9ecja.tmp"
    stale.write_text("partial")
    os.utime(stale, (0, 1_000_000))
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--presets-dir", str(folder)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_ctrl_c_reaches_it)
    try:
        line = _first_line(proc, "handeye dashboard: http")
        assert "preset builtin:paper-simulation" in line, line
        err = _stop(proc)  # at once: the Ctrl-C lands right after the URL line
        assert proc.returncode == 0, err
        assert not stale.exists() and "interrupted save" in err
        assert "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.parametrize("when", ["constructing the dashboard", "starting its threads"])
def test_a_ctrl_c_during_start_up_stops_what_started(monkeypatch, tmp_path: Path, when: str):
    """A Ctrl-C that lands while the dashboard starts (or at once after the URL line) stops the
    server and whatever part of the dashboard exists, with status 0, like one while serving.
    (It used to escape before the try: exit 130, the server left running.)"""
    import app.gui.dashboard as D

    stopped: list[str] = []

    class Server:
        def get_port(self) -> int:
            return 1

        def stop(self) -> None:
            stopped.append("server")

    class Dashboard:
        def __init__(self, *args, **kwargs) -> None:
            if when == "constructing the dashboard":
                raise KeyboardInterrupt

        def start(self) -> None:
            raise KeyboardInterrupt

        def stop(self) -> None:
            stopped.append("dashboard")

    monkeypatch.setattr(S, "start_server", lambda *a, **k: Server())
    monkeypatch.setattr(D, "Dashboard", Dashboard)
    before = signal.getsignal(signal.SIGTERM)
    args = parse("--presets-dir", str(tmp_path))
    try:
        code = S._serve(args, None, "paper-simulation", "builtin:paper-simulation", tmp_path, None)
    except KeyboardInterrupt:  # caught here: a Ctrl-C escaping into pytest would stop the run
        pytest.fail("the Ctrl-C escaped serve, leaving the server running")
    assert code == 0
    assert stopped == (["server"] if when == "constructing the dashboard"
                       else ["dashboard", "server"])
    assert signal.getsignal(signal.SIGTERM) is before


_DASHBOARD_IMPORTS = """
import sys, tempfile, viser
from handeye_core import presets
from app.gui.dashboard import Dashboard
server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
d = Dashboard(server, presets.load_builtin("paper-simulation"), "paper-simulation",
              tempfile.mkdtemp(), autoplay=False)
d.start()
d.runner.step_once()
d.runner.tick(0.0)
heavy = ("scipy.optimize", "scipy.spatial", "scipy.sparse", "matplotlib", "dask", "distributed")
print("loaded:", sorted(m for m in sys.modules if m.startswith(heavy)))
d.stop()
server.stop()
"""


def test_the_dashboard_starts_without_the_optimiser_plotting_or_cluster_code():
    """serve's start-up imports what the first page needs: the tune, sweep and study panels load
    scipy.optimize, scipy.spatial (Euler angles of a dragged camera), matplotlib and dask only
    when they are used."""
    proc = subprocess.run([sys.executable, "-c", _DASHBOARD_IMPORTS], capture_output=True,
                          text=True, timeout=START_TIMEOUT_S, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "loaded: []" in proc.stdout.splitlines(), proc.stdout[-1000:]


def test_set_overrides_the_start_preset(monkeypatch, tmp_path: Path, capsys) -> None:
    """serve --set KEY=VALUE opens the preset with the override, as run does."""
    seen = {}

    def fake_serve(args, preset, name, source, presets_dir, executor):
        seen.update(preset=preset, name=name, source=source)
        return 0

    monkeypatch.setattr(S, "_serve", fake_serve)
    args = parse("--preset", "paper-simulation", "--set", "camera.measure=image",
                 "--set", "noise.seed=7", "--presets-dir", str(tmp_path), "--port", "0")
    assert S.serve(args) == 0
    assert seen["preset"].camera.measure == "image" and seen["preset"].noise.seed == 7
    assert seen["name"] == "paper-simulation"
    assert "--set camera.measure=image noise.seed=7" in seen["source"]


@pytest.mark.parametrize("setting,expected", [
    ("camera.measure=camera", "camera.measure"), ("novalue", "--set novalue: must be KEY=VALUE")])
def test_a_bad_set_is_one_line_and_exit_2(tmp_path: Path, capsys, setting, expected) -> None:
    args = parse("--set", setting, "--presets-dir", str(tmp_path), "--port", "0")
    assert S.serve(args) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
