"""The websocket accepts only the dashboard's own page: foreign Origin or Host headers get 403."""

from __future__ import annotations

import logging
import socket
import time

import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app.server.origin import OriginGuard, quiet_handshake_noise, split_host, start_server

PROTOCOL = f"viser-v{viser.__version__}"  # the subprotocol viser's own client asks for


@pytest.fixture(scope="module")
def guarded():
    server = start_server("127.0.0.1", 0, allow_origins=["https://proxy.example.org"],
                          verbose=False)
    server.gui.add_number("k0", initial_value=60.0)  # some state for a client to receive
    yield server
    server.stop()


def _open(port: int, origin: str | None, host: str | None = None):
    """A websocket handshake to the server on 127.0.0.1:port with the given headers."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    uri = f"ws://{host or f'127.0.0.1:{port}'}/"
    return connect(uri, sock=sock, origin=origin, subprotocols=[PROTOCOL], open_timeout=10)


def test_the_pages_own_origin_connects_and_receives_state(guarded) -> None:
    port = guarded.get_port()
    for host in (f"127.0.0.1:{port}", f"localhost:{port}"):
        with _open(port, f"http://{host}", host) as ws:
            assert ws.subprotocol == PROTOCOL
            assert len(ws.recv(timeout=10)) > 0  # the server sends its state


@pytest.mark.parametrize("origin,host", [
    ("http://evil.example", None),                          # another site in the user's browser
    ("http://127.0.0.1:1", None),                           # another local port's page
    ("null", None),                                         # a sandboxed frame or file:// page
    ("http://evil.example:{port}", "evil.example:{port}"),  # DNS rebinding: evil.example -> 127.0.0.1
    (None, "evil.example:{port}"),                          # a foreign Host, no Origin
])
def test_a_foreign_origin_or_host_is_refused_with_one_logged_line(guarded, caplog, origin, host):
    port = guarded.get_port()
    origin = origin.format(port=port) if origin else None
    host = host.format(port=port) if host else None
    with caplog.at_level(logging.WARNING, logger="handeye.origin"):
        with pytest.raises(InvalidStatus) as info:
            _open(port, origin, host)
    assert info.value.response.status_code == 403
    lines = [r for r in caplog.records if r.name == "handeye.origin"]
    assert len(lines) == 1 and "refused a websocket" in lines[0].getMessage()
    assert lines[0].exc_info is None and "\n" not in lines[0].getMessage()


def test_allow_origin_admits_a_proxy_page(guarded) -> None:
    port = guarded.get_port()
    with _open(port, "https://proxy.example.org", "proxy.example.org") as ws:
        assert len(ws.recv(timeout=10)) > 0


def test_the_page_itself_is_still_served(guarded) -> None:
    import urllib.request

    with urllib.request.urlopen(f"http://127.0.0.1:{guarded.get_port()}/", timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read().lower()


def test_guard_rules() -> None:
    g = OriginGuard("0.0.0.0")
    assert split_host("[::1]:8080") == ("::1", 8080) and split_host("Example.org") == ("example.org", None)
    assert g.refusal({"Host": "192.168.1.5:80", "Origin": "http://192.168.1.5:80"},
                     ("192.168.1.5", 80)) is None
    assert "not this server" in g.refusal({"Host": "attacker.example:80"}, ("192.168.1.5", 80))
    assert "no Host" in g.refusal({}, ("192.168.1.5", 80))
    with pytest.raises(ValueError):
        OriginGuard("127.0.0.1", ["not-an-origin"])


def test_a_bare_tcp_connect_logs_one_line_without_a_traceback(guarded, caplog) -> None:
    quiet_handshake_noise()
    with caplog.at_level(logging.INFO, logger="websockets.server"):
        socket.create_connection(("127.0.0.1", guarded.get_port()), timeout=5).close()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any(
                "handshake failed" in r.getMessage() for r in caplog.records):
            time.sleep(0.05)
    failed = [r for r in caplog.records if "handshake failed" in r.getMessage()]
    assert len(failed) == 1, [r.getMessage() for r in caplog.records]
    assert failed[0].exc_info is None and failed[0].levelno == logging.INFO
    assert "websocket handshake failed from 127.0.0.1:" in failed[0].getMessage()


@pytest.mark.parametrize("text,normalised", [
    ("https://robots.example.org", "https://robots.example.org"),
    ("HTTPS://Robots.Example.ORG/", "https://robots.example.org"),
    ("http://127.0.0.1:8080", "http://127.0.0.1:8080"),
    ("http://[::1]:8080", "http://[::1]:8080"),
    ("https://x.example:443", "https://x.example"),  # a browser leaves the default port out
])
def test_allow_origin_accepts_well_formed_origins(text, normalised) -> None:
    from app.server.origin import parse_origin

    assert parse_origin(text) == normalised


@pytest.mark.parametrize("text,why", [
    ("http://a b", "spaces"), ("http://x.example:99999", "port"), ("http://x.example:0", "port"),
    ("http://x.example:", "port"), ("http://x.example:8o", "port"), ("ftp://x.example", "scheme"),
    ("evil.example", "scheme"), ("http://", "host name"), ("http://x.example/path", "path"),
    ("http://user@x.example", "user"), ("http://-x.example", "host name"),
    ("http://x_y.example", "host name"), ("http://1.2.3.999", "IPv4"), ("http://[::g]", "IPv6"),
    ("http://::1", "brackets"), (" http://x.example", "spaces"), ("http://x.example?q", "query"),
])
def test_allow_origin_refuses_anything_else_in_one_line(text, why) -> None:
    from app.server.origin import parse_origin

    with pytest.raises(ValueError) as info:
        parse_origin(text)
    assert why in str(info.value) and "\n" not in str(info.value)
