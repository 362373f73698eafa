"""A stand-in browser tab on a websocket: it connects to a viser server as the page does and
counts what it receives (the idle-traffic test and benchmark use it).

It sends the page's own Origin (the dashboard refuses other origins) and viser's subprotocol, and
records ``(time.monotonic(), bytes)`` for every message, in a thread of its own.
"""

from __future__ import annotations

import threading
import time

import viser
from websockets.sync.client import connect


class WebsocketTab:
    """One connected tab counting received bytes; use as a context manager (or start / stop)."""

    def __init__(self, port: int):
        self.port = port
        self.received: list[tuple[float, int]] = []  # (monotonic time, message bytes)
        self.errors: list[Exception] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, name="ws-tab", daemon=True)

    def start(self) -> WebsocketTab:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def __enter__(self) -> WebsocketTab:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        """Still connected, and no error so far."""
        return self._thread.is_alive() and not self.errors

    def bytes_between(self, a: float, b: float) -> int:
        """Bytes received with a <= time < b (monotonic clock)."""
        return sum(n for t, n in self.received if a <= t < b)

    def messages_between(self, a: float, b: float) -> int:
        return sum(1 for t, _ in self.received if a <= t < b)

    def _listen(self) -> None:
        url = f"ws://127.0.0.1:{self.port}/"
        try:
            with connect(url, origin=f"http://127.0.0.1:{self.port}",
                         subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                         ping_interval=None) as ws:
                while not self._stop.is_set():
                    try:
                        msg = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    self.received.append((time.monotonic(), len(msg)))
        except Exception as exc:  # noqa: BLE001  # reported by the caller, not lost in a thread
            self.errors.append(exc)
