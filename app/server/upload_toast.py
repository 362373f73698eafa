"""viser's own "File uploaded successfully." toast, removed so the tab sees only our verdict.

viser's client shows that toast (id ``upload-<transfer>``) for every upload, also one we refuse.
:class:`UploadToasts` notes the transfer when it starts and :meth:`UploadToasts.remove` takes that
toast away in the upload callback. viser 1.1 has no public hook for this: the websocket handler
and the message class are internal; without them nothing is removed (the verdict still shows).
"""

from __future__ import annotations

from typing import Any

import viser
from viser import _messages

from app.server.viser_api import require_supported_viser


class UploadToasts:
    """Watches one upload button's transfers; ``remove(event)`` drops the toast of its upload."""

    def __init__(self, gui: viser.GuiApi, button: Any):
        self._toasts: dict[Any, str] = {}  # client id -> viser's own upload toast
        require_supported_viser()
        interface = getattr(gui, "_websock_interface", None)
        if interface is None or not hasattr(_messages, "FileTransferStartUpload"):
            return
        button_uuid = button._impl.uuid

        def started(client_id: Any, message: Any) -> None:
            if message.source_component_uuid == button_uuid:
                self._toasts[client_id] = f"upload-{message.transfer_uuid}"

        interface.register_handler(_messages.FileTransferStartUpload, started)

    def remove(self, event: Any) -> None:
        """Remove viser's toast of the upload ``event`` reports (a GuiEvent of the button)."""
        toast = self._toasts.pop(getattr(event, "client_id", None), None)
        connection = getattr(event.client, "_websock_connection", None)
        if toast is not None and connection is not None:
            connection.queue_message(_messages.RemoveNotificationMessage(toast))
