"""How uvicorn runs the service: :func:`uvicorn_options` (``imutwin serve`` and the tests'
live servers both use it, so tests exercise what is served). The HTTP side is
service/http_guard.py (timeouts, caps); the WebSocket side is here: :func:`uvicorn_ws_options`.

Per-message deflate is off unless the client asks for it in the URL (``?deflate=1``).
Browsers offer it on every connection, and compressing every small frame costs the server
far more than sending it (a JSON stream collapses at a fraction of the clients, see
bench/bench_streams.py); uvicorn can only switch it on or off for the whole server, so
:class:`OptInDeflateProtocol` (uvicorn's websockets-sansio protocol) drops the offer during
the handshake unless the query string opts in.

Also: the largest incoming message is the service's ``max_message_bytes`` (uvicorn closes
with 1009 above it, before buffering more), and uvicorn's keepalive pings stay on.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import parse_qs

from service.http_guard import uvicorn_http_options
from service.settings import Settings

DEFLATE_PARAM = "deflate"


def wants_deflate(query: str) -> bool:
    """True if the query string opts in to per-message deflate (``deflate=1`` / ``true``)."""
    values = parse_qs(query).get(DEFLATE_PARAM, [])
    return any(v.lower() in ("1", "true", "yes") for v in values)


def _protocol_class() -> type[Any]:
    from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol

    class OptInDeflateProtocol(WebSocketsSansIOProtocol):
        """uvicorn's websockets-sansio protocol; deflate only with ``?deflate=1``."""

        def handle_connect(self, event: Any) -> None:
            _, _, query = event.path.partition("?")
            if not wants_deflate(query):
                self.conn.available_extensions = []
            super().handle_connect(event)

    return OptInDeflateProtocol


def uvicorn_ws_options(settings: Settings) -> dict[str, Any]:
    """Keyword arguments for ``uvicorn.run`` / ``uvicorn.Config`` (needs the ``websockets``
    package; without it uvicorn serves no WebSocket at all)."""
    return {"ws": _protocol_class(), "ws_per_message_deflate": True,
            "ws_max_size": settings.max_message_bytes, "ws_ping_interval": 20.0, "ws_ping_timeout": 20.0}


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """Every keyword for ``uvicorn.run`` / ``uvicorn.Config`` but the app, host and port."""
    return {**uvicorn_http_options(settings), **uvicorn_ws_options(settings)}
