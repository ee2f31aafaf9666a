"""The WebSocket protocol ``imutwin serve`` runs (service/ws/server.py says why and how):
uvicorn's websockets-sansio protocol with per-message deflate only on request, and the
``imutwin.send_nowait`` ASGI scope extension the streams' dispatcher writes through.

A module of its own, importable by name, so that a uvicorn configuration naming it can be
handed to worker processes (bench/bench_streams.py's floor runs under it too); it imports
uvicorn, so only what serves imports it.
"""

from __future__ import annotations

import struct
from typing import Any

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.protocol import OPEN

from service.ws.common import SEND_NOWAIT
from service.ws.server import wants_deflate

_HEAD16 = struct.Struct("!BBH")
_HEAD64 = struct.Struct("!BBQ")
OP_TEXT, OP_BINARY = 0x1, 0x2


def frame_head(opcode: int, length: int) -> bytes:
    """The header of an unmasked, final, uncompressed frame (RFC 6455 section 5.2): what a
    server writes before a whole message's payload when no extension is in use."""
    b0 = 0x80 | opcode
    if length < 126:
        return bytes((b0, length))
    if length < 65536:
        return _HEAD16.pack(b0, 126, length)
    return _HEAD64.pack(b0, 127, length)


class OptInDeflateProtocol(WebSocketsSansIOProtocol):
    """uvicorn's websockets-sansio protocol; deflate only with ``?deflate=1``; ``send_nowait``
    in the scope's extensions."""

    def handle_connect(self, event: Any) -> None:
        _, _, query = event.path.partition("?")
        if not wants_deflate(query):
            self.conn.available_extensions = []
        super().handle_connect(event)
        scope = getattr(self, "scope", None)  # none for a refused handshake
        if scope is not None:
            scope["extensions"][SEND_NOWAIT] = {"send": self.send_nowait}

    def send_nowait(self, data: bytes | str) -> bool:
        """Write one data message now, if nothing stands in the way (an open connection, the
        transport not paused): False otherwise, nothing written, and the ASGI ``send`` (which
        waits for room, or raises for a closed connection) is the way. The same bytes as
        ``send``: websockets' frame when an extension (deflate) is in use, otherwise
        :func:`frame_head` and the payload, the frame websockets writes."""
        if (self.disconnected or self.close_sent or not self.handshake_complete
                or self.initial_response is not None or not self.writable.is_set()
                or self.conn.state is not OPEN):
            return False
        conn = self.conn
        if conn.extensions or conn.writes or conn.expect_continuation_frame:  # websockets frames it
            if isinstance(data, bytes):
                conn.send_binary(data)
            else:
                conn.send_text(data.encode())
            self.transport.write(b"".join(conn.data_to_send()))
            return True
        if isinstance(data, bytes):
            op, payload = OP_BINARY, data
        else:
            op, payload = OP_TEXT, data.encode()
        # the frame websockets would write (tested equal), without its objects and copies
        self.transport.write(frame_head(op, len(payload)) + payload)
        return True
