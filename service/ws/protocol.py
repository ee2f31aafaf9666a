"""The WebSocket protocol ``imutwin serve`` runs (service/ws/server.py says why and how):
uvicorn's websockets-sansio protocol with per-message deflate only on request, and the
``imutwin.send_nowait`` ASGI scope extension the streams' dispatcher writes through.

A module of its own, importable by name, so that a uvicorn configuration naming it can be
handed to worker processes (bench/bench_streams.py's floor runs under it too); it imports
uvicorn, so only what serves imports it.
"""

from __future__ import annotations

from typing import Any

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.protocol import OPEN

from service.ws.common import SEND_NOWAIT
from service.ws.server import wants_deflate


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
        ``send`` (websockets' frames, extensions and state)."""
        if (self.disconnected or self.close_sent or not self.handshake_complete
                or self.initial_response is not None or not self.writable.is_set()
                or self.conn.state is not OPEN):
            return False
        if isinstance(data, bytes):
            self.conn.send_binary(data)
        else:
            self.conn.send_text(data.encode())
        self.transport.write(b"".join(self.conn.data_to_send()))
        return True
