"""The wire bounded: websocket frames past 1 MB and uploads past their limit, against the real
dashboard served on 127.0.0.1 in a child process (tests/wire_server.py), whose RSS the OS reports.

Frames are written raw on the socket (a header, then the payload streamed in 1 MB pieces of a real
msgpack list of nils), so the test process holds 1 MB whatever the frame declares; an unbounded
server decodes such a list into 8 bytes per element. The run's speed is its simulated time over
the test's own clock.
"""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
import viser
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

ROOT = Path(__file__).resolve().parent.parent
PROTOCOL = f"viser-v{viser.__version__}"
MB = 1_000_000
#: The bounds: server memory flat within 50 MB, the run at real time.
FLAT_MB = 50.0
REAL_TIME = 0.9  # simulated seconds per wall second over the attack, at least
START_TIMEOUT_S = 240.0  # a child on a loaded machine (a bound on a hang, not a timing check)

pytestmark = pytest.mark.slow


class Served:
    """The child server: its pid, port and upload buttons; ``clock()`` its (simulated s, wall s)."""

    def __init__(self) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "wire_server.py")],
                                     cwd=ROOT, env=env, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        threading.Thread(target=self._read, args=(self.proc.stdout, self.lines), daemon=True).start()
        threading.Thread(target=self._read, args=(self.proc.stderr, None), daemon=True).start()
        first = self._line("PORT", START_TIMEOUT_S).split()
        self.port, self.preset_upload, self.session_upload = int(first[1]), first[3], first[5]

    def _read(self, stream, into: queue.Queue[str] | None) -> None:  # noqa: ANN001
        for line in stream:
            if into is not None:
                into.put(line)
            else:
                self.log.append(line)

    def _line(self, prefix: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                break
            if line.startswith(prefix):
                return line
        pytest.fail(f"the server printed no {prefix} line: {''.join(self.log)[-3000:]}")

    def rss_mb(self) -> float:
        """The server process's resident set, MB (from the OS)."""
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024 / MB
        raise AssertionError("no VmRSS")

    def clock(self) -> tuple[float, float]:
        assert self.proc.stdin is not None
        self.proc.stdin.write("t\n")
        self.proc.stdin.flush()
        line = self._line("T ", 30.0)
        return float(line.split()[1]), time.monotonic()

    def stop(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="module")
def served() -> Iterator[Served]:
    server = Served()
    yield server
    server.stop()


class Watch:
    """Samples the server's RSS every 50 ms while an attack runs; its peak over the start."""

    def __init__(self, served: Served):
        self.served = served
        time.sleep(1.0)
        self.start_mb = served.rss_mb()
        self.peak_mb = self.start_mb
        self.sim0 = served.clock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()

    def _sample(self) -> None:
        while not self._done.wait(0.05):
            self.peak_mb = max(self.peak_mb, self.served.rss_mb())

    def finish(self, settle_s: float = 1.0) -> None:
        """Stop sampling (after ``settle_s``) and check memory and speed against the bounds."""
        time.sleep(settle_s)
        self._done.set()
        self._thread.join()
        (t0, w0), (t1, w1) = self.sim0, self.served.clock()
        speed = (t1 - t0) / (w1 - w0)
        grown = self.peak_mb - self.start_mb
        print(f"server RSS {self.start_mb:.0f} MB, peak +{grown:.1f} MB; run at x{speed:.2f}")
        assert grown <= FLAT_MB, f"the server grew {grown:.0f} MB (from {self.start_mb:.0f} MB)"
        assert speed >= REAL_TIME, f"the run played at x{speed:.2f} during the attack"
        assert self.served.proc.poll() is None, "the server died"


def _socket(served: Served, register: bool = False) -> ClientConnection:
    """A websocket to the server speaking as the page does (no pings: frames are written raw on
    its socket); ``register`` makes viser count it as a tab (its first camera message)."""
    sock = socket.create_connection(("127.0.0.1", served.port), timeout=30)
    ws = connect(f"ws://127.0.0.1:{served.port}/", sock=sock,
                 origin=f"http://127.0.0.1:{served.port}", subprotocols=[PROTOCOL],
                 open_timeout=30, ping_interval=None, max_size=None)
    if register:
        ws.send(msgspec.msgpack.encode({
            "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.0, 0.0, 1.0], "fov": 1.0, "near": 0.01, "far": 100.0,
            "image_height": 800, "image_width": 1280, "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0]}))
    return ws


NIL, EMPTY_MAP = b"\xc0", b"\x80"  # msgpack: one byte each, 8 and about 64 decoded


def _raw_list_frame(ws: ClientConnection, size: int, element: bytes = NIL) -> bool:
    """Write one binary frame of ``size`` bytes, a msgpack list of one-byte ``element``s,
    straight on the socket (masked with a zero key, so the payload goes as is); False when the
    server closed it first."""
    header = bytes([0x82, 0x80 | 127]) + size.to_bytes(8, "big") + b"\0\0\0\0"
    payload_head = b"\xdd" + (size - 5).to_bytes(4, "big")  # array32 of size - 5 elements
    chunk = element * MB
    try:
        ws.socket.sendall(header + payload_head)
        left = size - 5
        while left > 0:
            piece = chunk[:min(left, MB)]
            ws.socket.sendall(piece)
            left -= len(piece)
    except OSError:
        return False
    return True


def _notifications(ws: ClientConnection, stop: threading.Event, seen: list[str]) -> None:
    """Collect the titles and bodies of the notifications the server shows this tab."""
    unzip = zstandard.ZstdDecompressor()
    while not stop.is_set():
        try:
            data = ws.recv(timeout=0.2)
        except TimeoutError:
            continue
        except Exception:  # noqa: BLE001  # the connection closed: nothing more to see
            return
        if not isinstance(data, bytes) or len(data) < 16:
            continue
        size = int.from_bytes(data[:8], "little")
        packed = int.from_bytes(data[8:16], "little")
        window = msgspec.msgpack.decode(unzip.decompress(data[16:16 + packed],
                                                         max_output_size=size))
        for message in window.get("messages", ()):
            if message.get("type") in ("NotificationShowMessage", "NotificationUpdateMessage"):
                props = message.get("props", {})
                seen.append(f"{props.get('title', '')}: {props.get('body', '')}")


@pytest.mark.parametrize("size_mb,at_once", [(2, 1), (40, 1), (50, 1), (40, 10)])
def test_a_frame_past_1_mb_costs_the_server_nothing(served: Served, size_mb: int,
                                                   at_once: int) -> None:
    watch = Watch(served)
    sockets = [_socket(served) for _ in range(at_once)]
    threads = [threading.Thread(target=_raw_list_frame, args=(ws, size_mb * MB)) for ws in sockets]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    for ws in sockets:
        assert _close_code(ws) == 1009  # the server closed it: message too big
    watch.finish()


def _close_code(ws: ClientConnection, timeout: float = 15.0) -> int | None:
    """Read until the server closes ``ws``; the code it closed with (None: it did not)."""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
    except ConnectionClosed as exc:
        return exc.rcvd.code if exc.rcvd is not None else None
    except TimeoutError:
        pass
    ws.close()
    return None


@pytest.mark.parametrize("element", [EMPTY_MAP, b"\x90"], ids=["maps", "lists"])
def test_a_message_under_1_mb_that_decodes_to_a_million_objects_is_refused(
        served: Served, element: bytes) -> None:
    """999 kB of empty maps (or lists), ten connections twice: unbounded, these took the server
    from 218 MB to 970 MB, kept, and the run to x0.63."""
    watch = Watch(served)
    for _ in range(2):
        sockets = [_socket(served) for _ in range(10)]
        threads = [threading.Thread(target=_raw_list_frame, args=(ws, 999_000, element))
                   for ws in sockets]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        for ws in sockets:
            assert _close_code(ws) == 1009
    watch.finish()


def test_a_frame_under_the_limit_still_arrives(served: Served) -> None:
    """The page's own uploads are parts of 512 KiB: a message of that size is still read (the
    server answers a later ping on the same connection)."""
    ws = _socket(served)
    assert _raw_list_frame(ws, 600_000)
    ws.ping().wait(15)  # answered: the connection survived its 600 kB message
    ws.close()


def _start(ws: ClientConnection, button: str, size: int, parts: int, name: str) -> str:
    transfer = str(uuid.uuid4())
    ws.send(msgspec.msgpack.encode({
        "type": "FileTransferStartUpload", "source_component_uuid": button,
        "transfer_uuid": transfer, "filename": name, "mime_type": "", "part_count": parts,
        "size_bytes": size}))
    return transfer


PART = b"# " + b"x" * (512 * 1024 - 3) + b"\n"  # the page's part size, 512 KiB


def _parts(ws: ClientConnection, button: str, transfer: str, count: int) -> None:
    for i in range(count):
        ws.send(msgspec.msgpack.encode({
            "type": "FileTransferPart", "source_component_uuid": button,
            "transfer_uuid": transfer, "part_index": i, "content": PART}))


def _upload_attack(served: Served, button: str, declared: int, parts: int, sent: int,
                   name: str) -> list[str]:
    """Start a transfer declaring ``declared`` bytes in ``parts`` parts, send ``sent`` parts of
    512 KiB, and return what the tab was told (memory and speed checked meanwhile)."""
    watch = Watch(served)
    ws = _socket(served, register=True)
    seen: list[str] = []
    stop = threading.Event()
    reader = threading.Thread(target=_notifications, args=(ws, stop, seen), daemon=True)
    reader.start()
    time.sleep(0.5)  # registered as a tab
    transfer = _start(ws, button, declared, parts, name)
    _parts(ws, button, transfer, sent)
    deadline = time.monotonic() + 15
    while not any("refused" in s for s in seen) and time.monotonic() < deadline:
        time.sleep(0.1)
    watch.finish()
    stop.set()
    reader.join(5)
    ws.close()
    return seen


def test_a_staged_40_gb_upload_is_refused_before_any_part(served: Served) -> None:
    """A staged upload: 40 GB declared; 200 parts (100 MB) sent all the same."""
    seen = _upload_attack(served, served.preset_upload, 40_000 * MB, 76_294, 200, "big.toml")
    told = [s for s in seen if s.startswith("Upload refused: big.toml")]
    assert told and "40000 MB" in told[0] and "1 MB" in told[0], seen


def test_an_upload_that_lies_about_its_size_is_cut_at_the_limit(served: Served) -> None:
    """Declares 600 kB in 200 parts (allowed), sends 200 parts of 512 KiB: refused at the part
    that passes the declared size; its buffer is freed and no later part is kept."""
    seen = _upload_attack(served, served.preset_upload, 600_000, 200, 200, "liar.toml")
    told = [s for s in seen if s.startswith("Upload refused: liar.toml")]
    assert told and "600,000 bytes it declared" in told[0], seen


def test_a_session_upload_is_bounded_at_8_mb(served: Served) -> None:
    seen = _upload_attack(served, served.session_upload, 9 * 1024 * 1024, 18, 40, "s.toml")
    told = [s for s in seen if s.startswith("Upload refused: s.toml")]
    assert told and "a session file" in told[0] and "8.39 MB" in told[0], seen
