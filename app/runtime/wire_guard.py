"""Only a control's value may be set from the wire: a guard on viser's incoming GUI updates.

viser 1.1.1 applies a ``GuiUpdateMessage`` ``{"uuid": ..., "updates": {NAME: VALUE}}`` from a
websocket by ``setattr`` on the control's state for every NAME it holds, whatever it is. Its own
page only ever sends ``{"value": ...}`` (client/src: Generated.tsx, Button.tsx, ButtonGroup.tsx),
but any same-origin websocket client could send ``{"update_cb": []}`` and detach the dashboard's
callbacks from a control: the box then showed a new value while the simulation kept the old one.

:func:`install` wraps the two places viser dispatches an incoming message
(``WebsocketServer._handle_incoming_message`` for the server's GUI and the connection's own for a
tab's modal dialogs) with :func:`refusal`: a GUI update that names any field other than
CLIENT_FIELDS is dropped whole and logged once per field name. This is the one place that reaches
into viser's internals for it; tests/test_wire_guard.py fails when viser changes either the
dispatch or the fields its page sends.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Coroutine
from typing import Any

LOG = logging.getLogger("handeye.wire")

#: The fields of a GUI update viser's page sends (and so a client may set).
CLIENT_FIELDS = frozenset({"value"})

_logged: set[str] = set()
_logged_lock = threading.Lock()


def refusal(message: Any) -> str | None:
    """Why an incoming message must not be applied; None for anything but a bad GUI update."""
    from viser import _messages

    if not isinstance(message, _messages.GuiUpdateMessage):
        return None
    updates = message.updates
    if not isinstance(updates, dict):
        return "a GUI update whose updates are not a mapping"
    extra = sorted(str(k) for k in updates if k not in CLIENT_FIELDS)
    if not extra:
        return None
    allowed = ", ".join(sorted(CLIENT_FIELDS))
    return f"a GUI update setting {', '.join(extra)[:120]} (only {allowed} may be set)"


def _log_once(reason: str) -> None:
    with _logged_lock:
        if reason in _logged:
            return
        _logged.add(reason)
    LOG.warning("refused %s from a websocket client", reason)


def _guarded(dispatch: Callable[[Any, Any], Coroutine[Any, Any, None]]):
    async def handle(client_id: Any, message: Any) -> None:
        reason = refusal(message)
        if reason is not None:
            _log_once(reason)
            return
        await dispatch(client_id, message)

    handle.handeye_guarded = True  # type: ignore[attr-defined]
    return handle


def guard_handler(handler: Any) -> None:
    """Wrap one viser message handler's dispatch (a WebsocketServer or a client connection)."""
    dispatch = getattr(handler, "_handle_incoming_message", None)
    if dispatch is None or not callable(dispatch):
        raise RuntimeError("viser has no _handle_incoming_message on its websocket handlers any "
                           "more: the GUI-update guard cannot be installed; not serving")
    if not getattr(dispatch, "handeye_guarded", False):
        handler._handle_incoming_message = _guarded(dispatch)


def install(server: Any) -> None:
    """Guard every GUI update a websocket brings to ``server`` (a viser.ViserServer)."""
    guard_handler(server._websock_server)
    server.on_client_connect(lambda client: guard_handler(client._websock_connection))
