"""Only the dashboard's own page may open its websocket: an Origin and Host check at the handshake.

A browser sends ``Origin`` (the page that opens the socket) and ``Host`` (the name it connected
to) with every websocket handshake. Binding to 127.0.0.1 does not stop another site open in the
user's browser from connecting, nor a DNS-rebound name; this check does. A handshake is accepted
when:

- ``Host`` names the address the server serves: its bound address, ``localhost`` for a loopback
  server, the ``--host`` name, this machine's host names for a wildcard bind, or the host of an
  ``--allow-origin``; with the bound port (or no port, behind a proxy on :80/:443);
- ``Origin`` is absent (not a browser: a browser always sends it), or is ``http://`` + that Host,
  or is one of ``allow_origins`` (``--allow-origin https://tools.example.org``, for a proxy).

Anything else gets HTTP 403 and one logged line naming the reason.

viser 1.1.1 opens its server with ``websockets.asyncio.server.serve(..., process_request=...)``
and offers no hook of its own; :func:`start_server` wraps that process_request with the check,
by handing viser, only while it starts, a ``serve`` that adds the wrap. If viser ever starts its
server another way, the check cannot be installed and start_server refuses to run unguarded.

The same wrap bounds every websocket message: viser asks websockets for 50 MB messages (for
``client.get_render``, which the dashboard never calls); here ``max_size`` is
``wire_guard.MAX_MESSAGE_BYTES`` (1 MB) and ``max_queue`` ``wire_guard.MAX_QUEUED_MESSAGES``, so a
client's frame past 1 MB is refused from its header and closes only that connection; its
connections are ``wire_guard.BoundedConnection``, which count a message's msgpack objects before
viser decodes it.
"""

from __future__ import annotations

import http
import ipaddress
import logging
import re
import socket
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any
from urllib.parse import urlsplit

from app.server import wire_guard
from app.server.viser_api import require_supported_viser

LOG = logging.getLogger("handeye.origin")

_START_LOCK = threading.Lock()


def _norm_host(host: str) -> str:
    host = host.strip().lower().rstrip(".")
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def split_host(value: str) -> tuple[str, int | None]:
    """``"127.0.0.1:8080"`` -> ("127.0.0.1", 8080); ``"[::1]:80"`` -> ("::1", 80); no port: None."""
    value = value.strip()
    if value.startswith("["):
        host, _, rest = value[1:].partition("]")
        port = rest[1:] if rest.startswith(":") else ""
    elif value.count(":") == 1:
        host, _, port = value.partition(":")
    else:
        host, port = value, ""
    try:
        return _norm_host(host), int(port) if port else None
    except ValueError:
        return _norm_host(host), -1  # a port that is no number never matches


def normalise_origin(origin: str) -> str:
    """An origin as compared: lower-case scheme://host[:port] with no path or trailing slash."""
    parts = urlsplit(origin.strip())
    if not parts.scheme or not parts.netloc:
        raise ValueError(f"{origin!r}: an origin is scheme://host[:port], e.g. https://example.org")
    return f"{parts.scheme.lower()}://{parts.netloc.lower()}"


_LABEL = re.compile(r"^(?!-)[a-z0-9-]{1,63}(?<!-)$")
ORIGIN_SCHEMES = ("http", "https")


def _host_problem(host: str) -> str | None:
    """Why ``host`` (lower-case, brackets removed) is not a host name or an IP address."""
    if ":" in host:
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            return f"{host!r} is not an IPv6 address"
        return None
    labels = host.split(".")
    if len(host) > 253 or not all(_LABEL.match(label) for label in labels):
        return f"{host!r} is not a host name: letters, digits and '-' between dots"
    if labels[-1].isdigit():  # all-numeric: it must then be a dotted IPv4 address
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return f"{host!r} is not an IPv4 address"
    return None


def parse_origin(text: str) -> str:
    """A well-formed origin given by the user (``--allow-origin``), normalised; ValueError with
    one line otherwise.

    An origin is ``http`` or ``https`` :// a host name, an IPv4 address or a bracketed IPv6 address,
    and an optional port from 1 to 65535; no user, path (a lone ``/`` is allowed), query or
    fragment, and no spaces.
    """
    def bad(why: str) -> ValueError:
        return ValueError(f"{text[:80]!r}: an origin is scheme://host[:port] with scheme http or "
                          f"https, e.g. https://robots.example.org ({why})")

    if not text or text != text.strip() or any(c.isspace() or ord(c) < 32 for c in text):
        raise bad("it contains spaces or control characters")
    scheme, sep, rest = text.partition("://")
    if not sep or scheme.lower() not in ORIGIN_SCHEMES:
        raise bad("the scheme must be http or https")
    netloc = rest[:-1] if rest.endswith("/") else rest
    if not netloc:
        raise bad("no host name")
    if any(c in netloc for c in "/?#@\\"):
        raise bad("no user, path, query or fragment")
    if netloc.startswith("["):
        host, close, port = netloc[1:].partition("]")
        if not close or (port and not port.startswith(":")):
            raise bad("a bracketed IPv6 host must end with ']'")
        port = port[1:]
    else:
        host, _, port = netloc.partition(":")
        if ":" in port:
            raise bad("put an IPv6 host in brackets, e.g. http://[::1]:8080")
    host = host.lower().rstrip(".") if not netloc.startswith("[") else host.lower()
    problem = _host_problem(host)
    if problem:
        raise bad(problem)
    if netloc.endswith(":") or port and not (port.isascii() and port.isdigit()
                                             and 1 <= int(port) <= 65535):
        raise bad("the port must be a number from 1 to 65535")
    shown_host = f"[{host}]" if ":" in host else host
    scheme = scheme.lower()
    default = {"http": 80, "https": 443}[scheme]  # a browser leaves the default port out
    return f"{scheme}://{shown_host}" + (f":{int(port)}" if port and int(port) != default else "")


class OriginGuard:
    """Decides whether a websocket handshake comes from the dashboard's own page."""

    def __init__(self, host: str, allow_origins: Iterable[str] = ()):
        self.host = _norm_host(host)
        self.allow_origins = {parse_origin(o) for o in allow_origins}
        self.installed = False  # set once the check wraps viser's process_request

    def _names(self, local_host: str) -> set[str]:
        """Host names that denote this server (the address a connection arrived on, local_host)."""
        names = {self.host, _norm_host(local_host)}
        loopback = local_host.startswith("127.") or local_host in ("::1", "::ffff:127.0.0.1")
        if loopback or self.host in ("localhost", "127.0.0.1", "::1"):
            names |= {"localhost", "127.0.0.1", "::1"}
        if self.host in ("0.0.0.0", "::", ""):  # a wildcard bind: the machine's own names too
            for name in (socket.gethostname(), socket.getfqdn()):
                names.add(_norm_host(name))
        names |= {split_host(urlsplit(o).netloc)[0] for o in self.allow_origins}
        names.discard("0.0.0.0")
        names.discard("::")
        return names

    def refusal(self, headers: Any, local: tuple[Any, ...] | None) -> str | None:
        """Why a handshake with these headers, arriving on local (host, port), is refused; None
        when it is accepted."""
        local_host, local_port = (str(local[0]), int(local[1])) if local else ("", None)
        host_header = headers.get("Host")
        if not host_header:
            return "no Host header"
        name, port = split_host(host_header)
        if name not in self._names(local_host):
            return f"Host {host_header[:80]!r} is not this server"
        if port is not None and port != local_port and not self.allow_origins:
            return f"Host {host_header[:80]!r} names another port than {local_port}"
        origin = headers.get("Origin")
        if origin is None:
            return None
        try:
            normalised = normalise_origin(origin)
        except ValueError:
            return f"Origin {origin[:80]!r} is not an origin"
        if normalised in self.allow_origins or normalised == f"http://{host_header.strip().lower()}":
            return None
        return f"Origin {origin[:80]!r} is not this dashboard's page (see --allow-origin)"

    def wrap(self, inner: Callable[..., Any] | None) -> Callable[..., Any]:
        """A websockets process_request that refuses foreign handshakes, else calls ``inner``."""
        self.installed = True

        def process_request(connection: Any, request: Any) -> Any:
            if request.headers.get("Upgrade", "").lower() == "websocket":
                reason = self.refusal(request.headers, connection.local_address)
                if reason is not None:
                    remote = connection.remote_address
                    who = f"{remote[0]}:{remote[1]}" if remote else "?"
                    LOG.warning("refused a websocket from %s: %s", who, reason)
                    return connection.respond(http.HTTPStatus.FORBIDDEN,
                                              f"Forbidden: {reason}\n")
            return inner(connection, request) if inner is not None else None

        return process_request


def start_server(host: str, port: int, allow_origins: Sequence[str] = (), **kwargs: Any):
    """A started ``viser.ViserServer`` whose websocket accepts only its own page (OriginGuard)."""
    import viser
    import websockets.asyncio.server as ws_server

    require_supported_viser()
    guard = OriginGuard(host, allow_origins)
    real_serve = ws_server.serve

    def guarded_serve(*args: Any, **kw: Any) -> Any:
        kw["process_request"] = guard.wrap(kw.get("process_request"))
        kw["max_size"] = wire_guard.MAX_MESSAGE_BYTES
        kw["max_queue"] = wire_guard.MAX_QUEUED_MESSAGES
        kw["create_connection"] = wire_guard.BoundedConnection  # counts what a message decodes to
        return real_serve(*args, **kw)

    with _START_LOCK:  # viser calls serve in its own thread, before ViserServer() returns
        ws_server.serve = guarded_serve
        try:
            server = viser.ViserServer(host=host, port=port, **kwargs)
        finally:
            ws_server.serve = real_serve
    if not guard.installed:
        server.stop()
        raise RuntimeError("viser did not start its websocket through websockets.asyncio.server."
                           "serve, so the Origin check could not be installed; not serving")
    try:
        wire_guard.install(server)  # only a control's value may be set from a websocket
    except RuntimeError:
        server.stop()
        raise
    server.origin_guard = guard  # type: ignore[attr-defined]  # for tests and logs
    return server


class HandshakeNoise(logging.Filter):
    """One line, no traceback, for a handshake that fails before any request (a bare TCP connect,
    a port scan, a half-closed socket): websockets logs it with three chained tracebacks. Drops
    websockets' own "connection rejected (403 ...)" line after an OriginGuard refusal."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.getMessage() == "opening handshake failed" and record.exc_info:
            exc = record.exc_info[1]
            cause = exc.__cause__ or exc.__context__ or exc
            conn = getattr(record, "websocket", None)
            remote = getattr(conn, "remote_address", None)
            who = f" from {remote[0]}:{remote[1]}" if remote else ""
            record.msg = f"websocket handshake failed{who}: {type(cause).__name__}: {cause}"
            record.args = ()
            record.exc_info = None
            record.exc_text = None
            record.levelno, record.levelname = logging.INFO, "INFO"
        # A refusal by OriginGuard was logged by it, with its reason: one line, not two.
        return not record.getMessage().startswith("connection rejected (403")


def quiet_handshake_noise() -> None:
    """Install HandshakeNoise on websockets' server logger (once), ahead of viser's own filter
    (which, once a page was served, drops these records whole; before that they pass with their
    tracebacks)."""
    logger = logging.getLogger("websockets.server")
    if not any(isinstance(f, HandshakeNoise) for f in logger.filters):
        logger.filters.insert(0, HandshakeNoise())
