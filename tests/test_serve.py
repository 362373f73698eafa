"""Tests of app.cli.serve: options, the loopback rule, and a real serve process stopped by Ctrl-C."""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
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


def test_serve_answers_http_warns_off_loopback_and_stops_on_ctrl_c(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--host", "0.0.0.0",
         "--presets-dir", str(tmp_path / "p")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        assert proc.stdout is not None
        for line in proc.stdout:  # the first line names the URL
            m = re.search(r"(http://[\d.]+:\d+)", line)
            if m:
                url = m.group(1)
                break
        assert url, "serve printed no URL"
        with urllib.request.urlopen(url, timeout=20) as resp:
            assert resp.status == 200
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0
        assert "WARNING" in err and "0.0.0.0" in err
        assert (tmp_path / "p").is_dir()  # the presets folder is created on demand
    finally:
        if proc.poll() is None:
            proc.kill()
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
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        line = next((ln for ln in proc.stdout if "handeye dashboard: http" in ln), "")
        assert "preset builtin:paper-simulation" in line, line
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert not stale.exists() and "interrupted save" in err
        assert "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
