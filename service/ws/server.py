"""How uvicorn runs the service: :func:`uvicorn_options` (``imutwin serve`` and the tests'
live servers both use it, so tests exercise what is served). The HTTP side is
service/http_guard.py (timeouts, caps); the WebSocket side is here: :func:`uvicorn_ws_options`.

Per-message deflate is off unless the client asks for it in the URL (``?deflate=1``).
Browsers offer it on every connection, and compressing every small frame costs the server
far more than sending it (a JSON stream collapses at a fraction of the clients, see
bench/bench_streams.py); uvicorn can only switch it on or off for the whole server, so
:class:`~service.ws.protocol.OptInDeflateProtocol` (uvicorn's websockets-sansio protocol)
drops the offer during the handshake unless the query string opts in.

The same protocol offers the streams' dispatcher a synchronous write: the ASGI scope extension
``imutwin.send_nowait`` (``scope["extensions"]["imutwin.send_nowait"]["send"]``, a function of
one ``bytes`` or ``str`` message returning ``True`` once written, ``False`` - nothing written -
when the connection is not open or the transport is paused for a full socket). The bytes are
the ASGI send's (websockets' frames and extensions, deflate included); what it saves is the
coroutines a message goes through on the ASGI way (service/ws/engine.py, docs/adr/0008,
"Revised (2026-12-17, third)").

Also: the largest incoming message is the service's ``max_message_bytes`` (uvicorn closes
with 1009 above it, before buffering more), and uvicorn's keepalive pings stay on.

Shutdown (:class:`ImutwinServer`, what ``imutwin serve`` runs): SIGTERM (or SIGINT) stops
accepting, then the app's ``drain`` (published in the ASGI lifespan state) ends every
stream and device session with an ``end`` message (reason ``shutdown``) and close 1001,
then uvicorn lets running HTTP requests finish; whatever still runs when
``shutdown_grace_s`` is over is cancelled. uvicorn alone would wait for open WebSockets
before the app hears of the shutdown at all (lifespan shutdown comes last), and for ever
without a graceful timeout. A second signal exits without waiting; a process still alive
``HARD_EXIT_MARGIN_S`` past the grace period (an event loop that no longer runs) dumps its
threads' stacks to stderr and exits with status 1.
"""

from __future__ import annotations

import asyncio
import faulthandler
import os
import signal
import sys
import threading
import time
from types import FrameType
from typing import Any
from urllib.parse import parse_qs

from service.http_guard import uvicorn_http_options
from service.settings import Settings
from service.ws.common import DRAIN_STATE_KEY

HARD_EXIT_MARGIN_S = 5.0  # past the grace period: the event loop is stuck, exit anyway
FORCED_EXIT_S = 2.0  # after a second signal

DEFLATE_PARAM = "deflate"


def wants_deflate(query: str) -> bool:
    """True if the query string opts in to per-message deflate (``deflate=1`` / ``true``)."""
    values = parse_qs(query).get(DEFLATE_PARAM, [])
    return any(v.lower() in ("1", "true", "yes") for v in values)


def _protocol_class() -> type[Any]:
    """:class:`service.ws.protocol.OptInDeflateProtocol` (imported when serving: it imports
    uvicorn)."""
    from service.ws.protocol import OptInDeflateProtocol

    return OptInDeflateProtocol


def uvicorn_ws_options(settings: Settings) -> dict[str, Any]:
    """Keyword arguments for ``uvicorn.run`` / ``uvicorn.Config`` (needs the ``websockets``
    package; without it uvicorn serves no WebSocket at all)."""
    return {"ws": _protocol_class(), "ws_per_message_deflate": True,
            "ws_max_size": settings.max_message_bytes, "ws_ping_interval": 20.0, "ws_ping_timeout": 20.0}


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """Every keyword for ``uvicorn.run`` / ``uvicorn.Config`` but the app, host and port."""
    return {
        **uvicorn_http_options(settings),
        **uvicorn_ws_options(settings),
        "timeout_graceful_shutdown": settings.shutdown_grace_s,  # graceful shutdown (ImutwinServer)
    }


def _hard_exit(why: str) -> None:
    sys.stderr.write(f"imutwin: {why}; the threads' stacks:\n")
    faulthandler.dump_traceback(all_threads=True)
    sys.stderr.flush()
    os._exit(1)


def server_class(supervised: bool = False) -> type[Any]:
    """:class:`ImutwinServer` (uvicorn is imported when serving, not with this module).
    ``supervised``: a worker of ``imutwin serve --workers N`` (service/workers.py), which
    leaves SIGINT to its supervisor: a terminal's Ctrl-C reaches every process of the group,
    and the supervisor answers it with the SIGTERM that drains each worker once."""
    import uvicorn

    class ImutwinServer(uvicorn.Server):
        """uvicorn's server; on shutdown the app's WebSocket sessions end first (module doc)."""

        def __init__(self, config: uvicorn.Config) -> None:
            super().__init__(config)
            self._grace_s = float(config.timeout_graceful_shutdown or 0.0)
            self._deadline: float | None = None

        def _arm(self, after_s: float, why: str) -> None:
            timer = threading.Timer(after_s, _hard_exit, (why,))
            timer.daemon = True
            timer.start()

        def handle_exit(self, sig: int, frame: FrameType | None) -> None:
            if supervised and sig == signal.SIGINT:
                return
            if self.should_exit:  # a second signal: stop waiting
                self.force_exit = True
                self._arm(FORCED_EXIT_S, f"still running {FORCED_EXIT_S:g} s after a second signal")
            else:
                self._deadline = time.monotonic() + self._grace_s
                self._arm(self._grace_s + HARD_EXIT_MARGIN_S,
                          f"still running {self._grace_s + HARD_EXIT_MARGIN_S:g} s after "
                          f"{signal.Signals(sig).name}")
            super().handle_exit(sig, frame)

        async def shutdown(self, sockets: list[Any] | None = None) -> None:
            deadline = self._deadline or time.monotonic() + self._grace_s
            for server in getattr(self, "servers", []):  # stop accepting first (uvicorn does it again)
                server.close()
            drain = self.lifespan.state.get(DRAIN_STATE_KEY)
            if drain is not None and not self.force_exit:
                task = asyncio.ensure_future(drain(max(0.0, deadline - time.monotonic())))
                while not task.done():  # a second signal stops the wait
                    if self.force_exit:
                        task.cancel()
                        break
                    await asyncio.wait({task}, timeout=0.1)
            # uvicorn's own wait for running requests gets what is left of the grace period
            self.config.timeout_graceful_shutdown = max(0.1, deadline - time.monotonic())  # type: ignore[assignment]
            await super().shutdown(sockets)

    return ImutwinServer
