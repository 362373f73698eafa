"""app/server/wire_guard.py: a websocket client may set a control's value, never detach it."""

from __future__ import annotations

import inspect
import logging
import re
import socket
import threading
import time
from pathlib import Path

import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
import viser
from viser.infra import _infra
from websockets.sync.client import connect

from app.server import wire_guard
from app.server.origin import start_server

PROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture()
def served():
    server = start_server("127.0.0.1", 0, verbose=False)
    yield server
    server.stop()


def _update(uuid: str, updates: dict) -> bytes:
    return msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})


def _tab(server):
    """A websocket client speaking as the page does, once the server counts it as a client
    (viser runs no callback for a message from a client it has not registered yet)."""
    port = server.get_port()
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    ws = connect(f"ws://127.0.0.1:{port}/", sock=sock, origin=f"http://127.0.0.1:{port}",
                 subprotocols=[PROTOCOL], open_timeout=10)
    ws.recv(timeout=10)  # the server's state: the connection is set up
    ws.send(msgspec.msgpack.encode({  # viser registers a client at its first camera message
        "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0],
        "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 800, "image_width": 1280,
        "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]}))
    deadline = time.monotonic() + 10
    while not server.get_clients() and time.monotonic() < deadline:
        time.sleep(0.02)
    return ws


def test_a_client_cannot_detach_a_control_and_is_logged_once(served, caplog) -> None:
    box = served.gui.add_number("k0", initial_value=60.0)
    seen: list[float] = []
    changed = threading.Event()

    @box.on_update
    def _(_event) -> None:
        seen.append(box.value)
        changed.set()

    with caplog.at_level(logging.WARNING, logger="handeye.wire"), _tab(served) as ws:
        ws.send(_update(box._impl.uuid, {"update_cb": []}))
        ws.send(_update(box._impl.uuid, {"update_cb": [], "value": 1.0}))  # refused whole
        ws.send(_update(box._impl.uuid, {"value": 75.0}))  # what the page sends
        assert changed.wait(10), "the value update never reached the callback"
    assert seen == [75.0] and box.value == 75.0  # the callback is still attached
    assert box._impl.update_cb, "the handle's callbacks were replaced from the wire"
    lines = [r.getMessage() for r in caplog.records if r.name == "handeye.wire"]
    assert len(lines) == 1 and "update_cb" in lines[0] and "\n" not in lines[0]


def test_a_tabs_own_dialog_is_guarded_too(served) -> None:
    connected = threading.Event()
    handles = {}

    @served.on_client_connect
    def _(client) -> None:
        handles["button"] = client.gui.add_button("Overwrite")
        handles["client"] = client
        connected.set()

    with _tab(served) as ws:
        assert connected.wait(10)
        button = handles["button"]
        clicked = threading.Event()
        button.on_click(lambda _e: clicked.set())
        ws.send(_update(button._impl.uuid, {"update_cb": []}))
        ws.send(_update(button._impl.uuid, {"value": True}))
        assert clicked.wait(10)
    assert button._impl.update_cb


def test_the_guard_still_fits_viser() -> None:
    """Fails when viser changes what the guard relies on: the fields its page sends in a GUI
    update, and the two dispatch calls the guard wraps."""
    src = Path(viser.__file__).parent / "client" / "src"
    sent: set[str] = set()
    for path in src.rglob("*.tsx"):
        text = path.read_text(encoding="utf-8")
        for m in re.finditer(r'type:\s*"GuiUpdateMessage",\s*uuid:\s*\w+,\s*updates:\s*\{([^}]*)\}',
                             text):
            sent |= {k.strip().split(":")[0] for k in m.group(1).split(",") if k.strip()}
    assert sent and sent <= wire_guard.CLIENT_FIELDS, sent
    dispatch = inspect.getsource(_infra)
    assert "self._handle_incoming_message(client_id, message)" in dispatch
    assert "client_connection._handle_incoming_message(client_id, message)" in dispatch
    assert inspect.iscoroutinefunction(_infra.WebsockMessageHandler._handle_incoming_message)


def _objects(value) -> int:  # noqa: ANN001
    """msgpack objects in ``value`` counted from the Python value (each key and value once)."""
    if isinstance(value, dict):
        return 1 + sum(_objects(k) + _objects(v) for k, v in value.items())
    if isinstance(value, list):
        return 1 + sum(_objects(v) for v in value)
    return 1


_leaves = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats()
           | st.text(max_size=300) | st.binary(max_size=70_000))
_values = st.recursive(_leaves, lambda inner: st.lists(inner, max_size=20)
                       | st.dictionaries(st.text(max_size=5), inner, max_size=20), max_leaves=200)


@settings(max_examples=300, deadline=None)
@given(_values)
def test_the_message_counter_counts_what_msgpack_decodes_to(value) -> None:  # noqa: ANN001
    data = msgspec.msgpack.encode(value)
    n = _objects(value)
    assert wire_guard.msgpack_problem(data, max_items=n) is None
    assert "more than" in wire_guard.msgpack_problem(data, max_items=n - 1)
    if len(data) > 1:
        assert wire_guard.msgpack_problem(data[:-1], max_items=n) is not None


def test_the_counter_refuses_what_is_not_msgpack_at_once() -> None:
    assert "truncated" in wire_guard.msgpack_problem(b"\xdd\xff\xff\xff\xff")  # 4e9 declared
    assert "malformed" in wire_guard.msgpack_problem(b"\xc1")
    assert wire_guard.msgpack_problem("text") is None  # not msgpack: viser refuses it itself


def test_the_page_sends_nothing_near_the_bounds() -> None:
    """viser's page sends an upload in parts of 512 KiB (UploadButton.tsx): one part with its
    fields fits MAX_MESSAGE_BYTES, and its objects MAX_MESSAGE_ITEMS, with room to spare."""
    src = Path(viser.__file__).parent / "client" / "src" / "components" / "UploadButton.tsx"
    m = re.search(r"const chunkSize = (\d+) \* (\d+);", src.read_text(encoding="utf-8"))
    assert m, "viser's page no longer says its upload part size"
    part = int(m.group(1)) * int(m.group(2))
    message = msgspec.msgpack.encode({
        "type": "FileTransferPart", "source_component_uuid": "0" * 36,
        "transfer_uuid": "0" * 36, "part_index": 10**6, "content": b"\0" * part})
    assert len(message) < wire_guard.MAX_MESSAGE_BYTES * 0.6
    assert wire_guard.msgpack_problem(message, max_items=20) is None


def test_every_upload_button_of_the_dashboard_is_bounded(dash) -> None:
    assert wire_guard.unbounded_uploads(dash.server.gui) == []
    added = dash.server.gui.add_upload_button("Unbounded")  # the check can fail
    assert wire_guard.unbounded_uploads(dash.server.gui) == ["Unbounded"]
    added.remove()
