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

The same wrap counts uploads as they arrive (:func:`bound_upload`): viser buffers every part of a
transfer until the last, whatever size the client declared, so a staged upload declaring 40 GB
grew the server by the gigabyte. Here a transfer declaring more than its button's limit is refused
before any part is buffered, a part past the limit (or past the declared size) is refused at that
part and viser's partial buffer is dropped, and each button holds at most
MAX_UPLOADS_IN_FLIGHT transfers at once (one per tab: a tab's new upload replaces its last). A
refusal is told in the tab through the button's ``on_refused``.

The size of any one websocket message is bounded where the server is opened
(:data:`MAX_MESSAGE_BYTES`, passed by ``app.server.origin.start_server``), and so is what it
decodes to: 1 MB of empty msgpack maps decodes to a million dicts (ten such messages took the
server from 218 MB to 970 MB, kept), so :class:`BoundedConnection` counts a message's msgpack
objects (:func:`msgpack_problem`, stopping at :data:`MAX_MESSAGE_ITEMS`) before viser decodes
it, and closes a connection that sends more.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import threading
from collections.abc import Callable, Coroutine
from typing import Any

from websockets.asyncio.server import ServerConnection
from websockets.typing import Data

from handeye_core.presets import MAX_BYTES

from app.server.viser_api import require_supported_viser

LOG = logging.getLogger("handeye.wire")

#: The fields of a GUI update viser's page sends (and so a client may set).
CLIENT_FIELDS = frozenset({"value"})

#: The largest websocket message a client may send, bytes (websockets' max_size; viser's own is
#: 50 MB). viser's page sends an upload in parts of 512 KiB and everything else as a few hundred
#: bytes, so a preset file's bound holds every message it sends. A larger frame is refused from
#: its header, before its payload is read, and closes that connection (code 1009); the page
#: reconnects.
MAX_MESSAGE_BYTES = MAX_BYTES
#: Incoming frames buffered per connection before reading pauses (websockets' max_queue).
MAX_QUEUED_MESSAGES = 4
#: Most msgpack objects (values, keys, containers) in one incoming message; viser's page sends at
#: most a few dozen (a camera update is 25, an upload part 6).
MAX_MESSAGE_ITEMS = 10_000
#: Transfers one upload button buffers at once, over all tabs.
MAX_UPLOADS_IN_FLIGHT = 4
#: Smallest mean part a transfer may declare, bytes: bounds the parts viser keeps per transfer.
MIN_MEAN_PART_BYTES = 1024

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


# msgpack's fixed-size types: first byte -> bytes that follow it (the spec's format table).
_FIXED = {0xc0: 0, 0xc2: 0, 0xc3: 0, 0xca: 4, 0xcb: 8, 0xcc: 1, 0xcd: 2, 0xce: 4, 0xcf: 8,
          0xd0: 1, 0xd1: 2, 0xd2: 4, 0xd3: 8, 0xd4: 2, 0xd5: 3, 0xd6: 5, 0xd7: 9, 0xd8: 17}
# Types with a length field: first byte -> (bytes of the length, extra bytes, kind).
_SIZED = {0xc4: (1, 0, "raw"), 0xc5: (2, 0, "raw"), 0xc6: (4, 0, "raw"),
          0xc7: (1, 1, "raw"), 0xc8: (2, 1, "raw"), 0xc9: (4, 1, "raw"),
          0xd9: (1, 0, "raw"), 0xda: (2, 0, "raw"), 0xdb: (4, 0, "raw"),
          0xdc: (2, 0, "array"), 0xdd: (4, 0, "array"), 0xde: (2, 0, "map"), 0xdf: (4, 0, "map")}


def msgpack_problem(data: Data, max_items: int = MAX_MESSAGE_ITEMS) -> str | None:
    """Why ``data`` must not be decoded: more than ``max_items`` msgpack objects, or malformed
    (a container declaring more elements than bytes remain); None when it may be.

    A linear walk that stops at the first object past the budget, so it costs at most
    ``max_items`` steps whatever the message holds.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return None  # text: viser refuses it itself
    view = memoryview(data)
    n, i, pending, items = len(view), 0, 1, 0
    while pending:
        if i >= n:
            return "a truncated msgpack message"
        b = view[i]
        i += 1
        pending -= 1
        items += 1
        if items > max_items:
            return f"a message of more than {max_items:,} msgpack objects"
        if b <= 0x7f or b >= 0xe0:  # fixint
            continue
        if b <= 0x8f:  # fixmap
            pending += 2 * (b & 0x0f)
        elif b <= 0x9f:  # fixarray
            pending += b & 0x0f
        elif b <= 0xbf:  # fixstr
            i += b & 0x1f
        elif b in _FIXED:
            i += _FIXED[b]
        elif b in _SIZED:
            width, extra, kind = _SIZED[b]
            length = int.from_bytes(view[i:i + width], "big")
            i += width + extra
            if kind == "raw":
                i += length
            else:
                pending += length * (2 if kind == "map" else 1)
        else:
            return "a malformed msgpack message"
        if pending > n - i:  # every object takes a byte at least
            return "a truncated msgpack message"
    return None


class BoundedConnection(ServerConnection):
    """A websocket connection whose messages are counted (msgpack_problem) before they reach
    viser; a message over the bound closes the connection with 1009 (message too big)."""

    async def recv(self, decode: bool | None = None) -> Data:  # type: ignore[override]
        data = await super().recv(decode)
        problem = msgpack_problem(data)
        if problem is None:
            return data
        remote = self.remote_address
        LOG.warning("closed the websocket of %s: %s", f"{remote[0]}:{remote[1]}" if remote
                    else "?", problem)
        await self.close(1009, problem[:120])
        return await super().recv(decode)  # raises ConnectionClosed, as viser expects


def mb(size: int) -> str:
    """``size`` bytes as the docs write a limit: 1 MB, 8.39 MB, 40000 MB."""
    return f"{size / 1e6:.3g} MB" if size < 1e9 else f"{size / 1e6:.0f} MB"


@dataclasses.dataclass
class _Bound:
    """One upload button's limit and where its refusals are told."""

    max_bytes: int
    what: str  # "a preset file", for the refusal line
    on_refused: Callable[[Any, str, str], None]  # (client, file name, reason)
    gui_api: Any  # the GuiApi holding viser's buffers of its transfers


@dataclasses.dataclass
class _Transfer:
    """A transfer admitted to a bounded button, counted as its parts arrive."""

    button: str
    client_id: Any
    filename: str
    declared: int  # bytes
    parts: int
    received: int = 0  # bytes
    parts_seen: int = 0


class _Uploads:
    """The bounded upload buttons one websocket handler dispatches, and their transfers."""

    def __init__(self) -> None:
        self.bounds: dict[str, _Bound] = {}  # button uuid -> its bound
        self.transfers: dict[str, _Transfer] = {}  # transfer uuid -> what arrived of it

    def start(self, client_id: Any, message: Any, bound: _Bound) -> str | None:
        """(lock held) Why a transfer may not start; None, and it is counted, if it may."""
        size, parts, button = message.size_bytes, message.part_count, message.source_component_uuid
        if not isinstance(size, int) or not isinstance(parts, int) or size < 0 or parts < 0:
            return "declares no size"
        if size > bound.max_bytes:
            return f"declares {mb(size)}, more than {bound.what} may be ({mb(bound.max_bytes)})"
        if parts > size // MIN_MEAN_PART_BYTES + 1:
            return f"declares {parts:,} parts for {size:,} bytes"
        for transfer_uuid, t in list(self.transfers.items()):
            if t.button == button and t.client_id == client_id:  # a tab's new upload replaces
                self.forget(transfer_uuid, bound)                 # its unfinished one
        busy = sum(1 for t in self.transfers.values() if t.button == button)
        if busy >= MAX_UPLOADS_IN_FLIGHT:
            return f"{busy} other uploads are in progress: try again when they have finished"
        if parts > 0:  # viser finishes an empty file at its start
            self.transfers[message.transfer_uuid] = _Transfer(button, client_id,
                                                              str(message.filename), size, parts)
        return None

    def part(self, message: Any, bound: _Bound) -> str | None:
        """(lock held) Why a part is refused ("" to drop it silently); None once counted."""
        transfer = self.transfers.get(message.transfer_uuid)
        if transfer is None:
            # Refused, replaced or never started: told already (or never announced), and viser
            # must not buffer a part of it.
            self.forget(message.transfer_uuid, bound)
            return ""
        content = message.content
        transfer.received += len(content) if isinstance(content, (bytes, bytearray)) else 0
        transfer.parts_seen += 1
        if transfer.received > transfer.declared:  # admitted: declared <= the limit
            self.forget(message.transfer_uuid, bound)
            return (f"sent more than the {transfer.declared:,} bytes it declared "
                    f"(at most {mb(bound.max_bytes)} for {bound.what})")
        if transfer.parts_seen >= transfer.parts:  # viser completes (or drops) it with this part
            del self.transfers[message.transfer_uuid]
        return None

    def forget(self, transfer_uuid: str, bound: _Bound) -> None:
        """(lock held) Drop a transfer: ours and viser's buffered parts of it."""
        self.transfers.pop(transfer_uuid, None)
        bound.gui_api._current_file_upload_states.pop(transfer_uuid, None)

    def forget_client(self, client_id: Any) -> None:
        """(lock held) Drop a closed tab's transfers (viser drops its buffers itself)."""
        for transfer_uuid in [t for t, x in self.transfers.items() if x.client_id == client_id]:
            del self.transfers[transfer_uuid]


_uploads_lock = threading.Lock()  # every server's event loop and the GUI's threads reach these


def _uploads(handler: Any) -> _Uploads:
    """(lock held) The upload bookkeeping of one websocket handler, created on first use."""
    uploads = handler.__dict__.get("_handeye_uploads")
    if uploads is None:
        uploads = handler._handeye_uploads = _Uploads()
    return uploads


def bound_upload(button: Any, max_bytes: int, what: str,
                 on_refused: Callable[[Any, str, str], None]) -> None:
    """Count every upload to ``button`` (a viser upload button) against ``max_bytes``.

    ``on_refused(client, filename, reason)`` runs in a worker thread for every refusal; the
    reason is one line (``"declares 40000 MB, more than a preset file may be (1 MB)"``).
    """
    gui_api = button._impl.gui_api
    with _uploads_lock:
        _uploads(gui_api._websock_interface).bounds[button._impl.uuid] = _Bound(
            max_bytes, what, on_refused, gui_api)


def unbounded_uploads(gui_api: Any) -> list[str]:
    """Labels of the upload buttons of ``gui_api`` with no bound (tests: there must be none)."""
    from viser import GuiUploadButtonHandle

    with _uploads_lock:
        bounds = _uploads(gui_api._websock_interface).bounds
        return [h.label for uuid, h in gui_api._gui_input_handle_from_uuid.items()
                if isinstance(h, GuiUploadButtonHandle) and uuid not in bounds]


def _upload_refusal(handler: Any, client_id: Any, message: Any
                    ) -> tuple[_Bound, str, str] | None:
    """(bound, file name, reason) when an upload message for a bounded button ``handler``
    dispatches is refused (reason "": dropped silently); None when it is passed on."""
    from viser import _messages

    is_start = isinstance(message, _messages.FileTransferStartUpload)
    if not is_start and not isinstance(message, _messages.FileTransferPart):
        return None
    with _uploads_lock:
        uploads = _uploads(handler)
        bound = uploads.bounds.get(message.source_component_uuid)  # type: ignore[arg-type]
        if bound is None:
            return None
        if is_start:
            reason = uploads.start(client_id, message, bound)
            filename = str(message.filename)
        else:
            transfer = uploads.transfers.get(message.transfer_uuid)
            filename = transfer.filename if transfer is not None else ""
            reason = uploads.part(message, bound)
    return None if reason is None else (bound, filename, reason)


def _tell(bound: _Bound, client: Any, transfer_uuid: str, filename: str, reason: str) -> None:
    """Tell the tab (a worker thread): remove viser's own progress toast, then the refusal."""
    from viser import _messages

    LOG.warning("refused an upload of %r: %s", filename[:80], reason)
    if client is None:
        return
    try:
        client._websock_connection.queue_message(
            _messages.RemoveNotificationMessage(f"upload-{transfer_uuid}"))
        bound.on_refused(client, filename, reason)
    except Exception:  # noqa: BLE001  # a refusal that cannot be told is still a refusal
        LOG.exception("could not tell a tab of a refused upload")


def _guarded(dispatch: Callable[[Any, Any], Coroutine[Any, Any, None]], handler: Any,
             resolve: Callable[[Any], Any]):
    async def handle(client_id: Any, message: Any) -> None:
        reason = refusal(message)
        if reason is not None:
            _log_once(reason)
            return
        refused = _upload_refusal(handler, client_id, message)
        if refused is not None:
            bound, filename, why = refused
            if why:
                asyncio.get_running_loop().run_in_executor(
                    None, _tell, bound, resolve(client_id), message.transfer_uuid, filename, why)
            return
        await dispatch(client_id, message)

    handle.handeye_guarded = True  # type: ignore[attr-defined]
    return handle


def guard_handler(handler: Any, resolve: Callable[[Any], Any] = lambda _cid: None) -> None:
    """Wrap one viser message handler's dispatch (a WebsocketServer or a client connection);
    ``resolve(client_id)`` is the tab (ClientHandle) a refusal is told to."""
    dispatch = getattr(handler, "_handle_incoming_message", None)
    if dispatch is None or not callable(dispatch):
        raise RuntimeError("viser has no _handle_incoming_message on its websocket handlers any "
                           "more: the GUI-update guard cannot be installed; not serving")
    if not getattr(dispatch, "handeye_guarded", False):
        handler._handle_incoming_message = _guarded(dispatch, handler, resolve)


def _forget_client(server: Any, client: Any) -> None:
    with _uploads_lock:
        _uploads(server._websock_server).forget_client(client.client_id)


def install(server: Any) -> None:
    """Guard every GUI update and upload a websocket brings to ``server`` (a viser.ViserServer)."""
    require_supported_viser()
    guard_handler(server._websock_server, lambda cid: server.get_clients().get(cid))
    server.on_client_connect(lambda client: guard_handler(client._websock_connection,
                                                          lambda _cid: client))
    server.on_client_disconnect(lambda client: _forget_client(server, client))
