"""app/server/viser_api.py: viser's private API is used only under app/server/, behind a check
that the installed viser is of the series it was written against."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import viser

from app.server import viser_api

APP = Path(__file__).resolve().parent.parent / "app"
#: Private viser names: a module of viser's (viser._messages) or an attribute of its objects.
PRIVATE = re.compile(r"viser\._[a-z]|from viser import _[a-z]|\._(impl|websock_\w+|handle_incoming_message"
                     r"|gui_input_handle_from_uuid|current_file_upload_states)\b|"
                     r"\"client\" / \"build\"")


def test_the_installed_viser_is_accepted_and_other_series_refused_in_one_line():
    assert viser_api.viser_problem(viser.__version__) is None  # what the dashboard runs on
    for other in ("1.2.0", "1.0.9", "2.1.1", "0.2.7", "garbage"):
        problem = viser_api.viser_problem(other)
        assert problem is not None and "\n" not in problem
        assert f"viser {other} is installed" in problem and "viser==1.1.1" in problem
    assert viser_api.viser_problem("1.1.0") is None and viser_api.viser_problem("1.1.9") is None


def test_a_server_is_refused_under_another_viser(monkeypatch):
    from app.server.origin import start_server

    monkeypatch.setattr(viser, "__version__", "1.2.0")
    viser_api.require_supported_viser.cache_clear()
    try:
        with pytest.raises(RuntimeError, match=r"viser 1\.2\.0 is installed"):
            start_server("127.0.0.1", 0)
    finally:
        viser_api.require_supported_viser.cache_clear()


def test_the_dashboard_command_says_so_in_one_line_and_exits_2(monkeypatch, capsys):
    from app.cli.main import main

    monkeypatch.setattr(viser, "__version__", "2.0.0")
    viser_api.require_supported_viser.cache_clear()
    try:
        assert main(["serve", "--port", "0"]) == 2
    finally:
        viser_api.require_supported_viser.cache_clear()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "viser 2.0.0 is installed" in err[0]


@pytest.mark.parametrize("path", sorted(APP.rglob("*.py")), ids=lambda p: str(p.relative_to(APP)))
def test_viser_internals_are_reached_only_under_app_server(path):
    if path.parent.name == "server":
        return
    hits = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()
            if PRIVATE.search(line)]
    assert not hits, f"{path.relative_to(APP)} reaches into viser's internals: {hits}"


def test_the_private_pattern_sees_each_spelling():
    """The scan above rests on this pattern: it must match every way the app reached in."""
    for line in ("from viser._messages import GuiUpdateMessage", "from viser import _messages",
                 "handle._impl.sync_cb = None", "gui._websock_interface.queue_message(m)",
                 "server._websock_server", "h._handle_incoming_message = f",
                 'Path(viser.__file__).parent / "client" / "build" / "index.html"'):
        assert PRIVATE.search(line), line
    assert not PRIVATE.search("viser.__version__") and not PRIVATE.search("self._impl_count")
