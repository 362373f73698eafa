"""What the dashboard needs from viser that viser 1.1 offers only privately, and the version check.

Every reach into viser's internals lives in ``app/server/``: here the two hooks of a control
(send its value again; stop viser forwarding a tab's raw edit) and the offline viewer's page
(viser's client with a recording embedded), in ``wire_guard`` the dispatch of
incoming messages, in ``upload_toast`` viser's upload toast, in ``origin`` the way viser opens its
websocket. They were written against viser 1.1.x; :func:`require_supported_viser` refuses any other
series with one line, before a server starts, instead of failing later in a callback.
"""

from __future__ import annotations

import base64
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: The viser series whose private API this package was written against (major, minor).
SUPPORTED_SERIES = (1, 1)


def viser_problem(version: str) -> str | None:
    """Why viser ``version`` (its ``__version__``) cannot serve the dashboard; None when it can."""
    parts = version.split(".")
    try:
        series = (int(parts[0]), int(parts[1]))
    except (IndexError, ValueError):
        series = None
    if series == SUPPORTED_SERIES:
        return None
    want = ".".join(map(str, SUPPORTED_SERIES))
    return (f"viser {version} is installed, but the dashboard uses viser {want}.x's internals "
            f"(app/server/); install it with: pip install 'viser=={want}.1'")


@functools.cache
def require_supported_viser() -> None:
    """Raise RuntimeError (one line) unless the installed viser is of SUPPORTED_SERIES."""
    import viser

    problem = viser_problem(str(getattr(viser, "__version__", "?")))
    if problem is not None:
        raise RuntimeError(problem)


def resend(handle: Any) -> None:
    """Send ``handle``'s value to every tab, even when the server already holds it.

    ``handle.value = v`` is a no-op when v equals the server's value, but a tab may still show
    its own edit that the server did not keep (another tab's edit arrived after it). viser 1.1
    has no public "send again", hence its own update message.
    """
    require_supported_viser()
    from viser._messages import GuiUpdateMessage

    impl = handle._impl
    impl.gui_api._websock_interface.queue_message(GuiUpdateMessage(impl.uuid, {"value": impl.value}))


def set_forwarding(handle: Any, on_arrival: Callable[[], None] | None) -> None:
    """Replace viser's forward of a tab's raw edit of ``handle`` to the other tabs by
    ``on_arrival()`` (None: nothing), run on viser's event loop as each edit arrives.

    ``sync_cb`` is viser 1.1's per-handle forwarding hook (``sync_other_clients`` in
    ``GuiApi._handle_gui_updates``), called right after it stored the edit's value and before it
    hands the callbacks to its pool; viser has no public switch for it.
    """
    require_supported_viser()
    handle._impl.sync_cb = None if on_arrival is None else (lambda _client, _updates: on_arrival())


def viewer_html(recording: bytes, dark_mode: bool = False) -> str:
    """viser's static client with ``recording`` embedded, as ``StateSerializer.as_html`` builds it
    (the client's file in viser's package and the two globals it reads are viser 1.1's own)."""
    require_supported_viser()
    import viser

    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    page = client.read_text(encoding="utf-8")
    data = base64.b64encode(recording).decode("ascii")
    inject = (f'<script>window.__VISER_EMBED_DATA__="{data}";'
              f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};"
              "</script>")
    head_end = page.index("</head>")
    return page[:head_end] + inject + page[head_end:]
