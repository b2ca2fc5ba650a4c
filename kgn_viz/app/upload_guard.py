"""Upload size limit at the earliest point viser 1.1 allows, and uploads' bytes released after use.

viser 1.1 has no size option on ``add_upload_button``: it buffers every part of a transfer and
only then calls ``on_upload``. The first message of a transfer (``FileTransferStartUpload``)
declares the file's size, so we put our own handler in front of viser's for that message and
for the parts: a transfer over the limit is never registered (its parts are then dropped by
viser as unknown, nothing is buffered) and a client whose parts outgrow the declared size is
cut off. ``on_refused(client_id, filename, size)`` tells the user. This reaches into viser's
message handlers (``_websock_interface`` / ``_handle_file_transfer_*``): checked against
viser 1.1.1's ``_gui_api.py``; :func:`install` fails loudly if those names change.
"""

from __future__ import annotations

from typing import Callable

from viser import _messages
from viser._gui_handles import UploadedFile


def install(server, max_bytes: int, on_refused: Callable[[int, str, int], None]) -> None:
    gui = server.gui
    ws = gui._websock_interface
    start, part = gui._handle_file_transfer_start, gui._handle_file_transfer_part
    states = gui._current_file_upload_states

    def guarded_start(client_id, message: _messages.FileTransferStartUpload) -> None:
        if message.size_bytes > max_bytes or message.size_bytes < 0:
            on_refused(client_id, message.filename, int(message.size_bytes))
            return  # never registered: viser drops this transfer's parts unbuffered
        start(client_id, message)

    def guarded_part(client_id, message: _messages.FileTransferPart) -> None:
        state = states.get(message.transfer_uuid)
        if state is not None and state["transferred_bytes"] + len(message.content) > max(state["total_bytes"], 0):
            states.pop(message.transfer_uuid, None)  # parts beyond the declared size: a lying client
            on_refused(client_id, state["filename"], state["transferred_bytes"] + len(message.content))
            return
        part(client_id, message)

    ws.unregister_handler(_messages.FileTransferStartUpload, start)
    ws.register_handler(_messages.FileTransferStartUpload, guarded_start)
    ws.unregister_handler(_messages.FileTransferPart, part)
    ws.register_handler(_messages.FileTransferPart, guarded_part)


def release(button) -> None:
    """Drop the last upload's bytes from the button (viser keeps them as its value)."""
    name = getattr(button._impl.value, "name", "")
    button._impl.value = UploadedFile(name=name, content=b"")
