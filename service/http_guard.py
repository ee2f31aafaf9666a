"""The HTTP/1.1 protocol ``imutwin serve`` runs: uvicorn's h11 protocol plus the limits it lacks.

uvicorn (0.57, ``http="h11"``; httptools is not installed and not used) has a keep-alive
timeout and h11's cap on an *incomplete* request head, but:

* no timeout on the request head: a connection that opens and sends nothing, or half a
  head, stays open for ever (2,000 such were all open after 180 s, issue 9);
* h11's cap only applies while the head is incomplete: a 100 KiB head that arrives in one
  read is parsed and served;
* ``limit_concurrency`` answers ``text/plain`` (not problem details), without
  ``Retry-After``, and refuses the Nth connection rather than the (N+1)th;
* no write timeout: a client that stops reading parks its response's ``send`` (and the
  batch producer behind it) until it closes the socket, however long that is.

:func:`guarded_h11_protocol` returns a subclass of uvicorn's ``H11Protocol`` that adds the
four (:class:`HttpLimits`). It hooks only the protocol callbacks asyncio calls
(``connection_made``, ``data_received``, ``pause_writing``/``resume_writing``,
``connection_lost``), h11's public ``their_state`` and uvicorn's ``app``/``connections``
attributes; tests/test_limits_live.py pins each behaviour against the installed uvicorn
through a real socket.
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
from dataclasses import dataclass
from typing import Any

from service.problems import PROBLEM_JSON, ProblemError
from service.settings import Settings

log = logging.getLogger("imutwin")

# h11 ends a head at a blank line, with or without the CR (h11._readers blank_line_regex)
_HEAD_END = re.compile(rb"\n\r?\n")
_TAIL = 2  # bytes of the previous read kept so a terminator split across reads is seen
OVERLOADED_RETRY_AFTER_S = 1


@dataclass(frozen=True)
class HttpLimits:
    """What the protocol enforces per connection (all from :class:`Settings`)."""

    header_timeout_s: float
    write_timeout_s: float
    max_header_bytes: int
    max_connections: int

    @classmethod
    def from_settings(cls, settings: Settings) -> HttpLimits:
        return cls(header_timeout_s=settings.header_timeout_s, write_timeout_s=settings.write_timeout_s,
                   max_header_bytes=settings.max_header_bytes, max_connections=settings.max_connections)


def problem_response(status: int, kind: str, detail: str, retry_after_s: int | None = None) -> bytes:
    """A complete HTTP/1.1 problem response that closes the connection, as raw bytes (for
    refusals made before h11 has a request to answer)."""
    body = json.dumps(ProblemError(status, kind, detail).body()).encode()
    reason = {408: "Request Timeout", 431: "Request Header Fields Too Large",
              503: "Service Unavailable"}.get(status, "Error")
    head = [f"HTTP/1.1 {status} {reason}", f"content-type: {PROBLEM_JSON}", f"content-length: {len(body)}",
            "connection: close"]
    if retry_after_s is not None:
        head.append(f"retry-after: {retry_after_s}")
    return ("\r\n".join(head) + "\r\n\r\n").encode("ascii") + body


def head_bytes_after(seen: int, tail: bytes, data: bytes) -> tuple[int, bool]:
    """Bytes of the request head after ``data`` arrives, and whether the head is complete.

    ``seen`` bytes of head came before, the last of them ``tail``; a complete head counts up
    to and including its blank line (the body that follows in the same read is not head)."""
    m = _HEAD_END.search(tail + data)
    if m is None:
        return seen + len(data), False
    return seen + m.end() - len(tail), True


def _peer(client: tuple[str, int] | None) -> str:
    return f"{client[0]}:{client[1]}" if client else "a client"


def _overloaded_app(max_connections: int) -> Any:
    detail = f"this server has more than {max_connections} open connections; retry later"
    body = json.dumps(ProblemError(503, "overloaded", detail).body()).encode()
    headers = [(b"content-type", PROBLEM_JSON.encode()), (b"content-length", str(len(body)).encode()),
               (b"retry-after", str(OVERLOADED_RETRY_AFTER_S).encode()), (b"connection", b"close")]

    async def app(scope: Any, receive: Any, send: Any) -> None:
        await send({"type": "http.response.start", "status": 503, "headers": headers})
        await send({"type": "http.response.body", "body": body, "more_body": False})

    return app


def guarded_h11_protocol(limits: HttpLimits) -> type[Any]:
    """uvicorn's ``H11Protocol`` with ``limits`` (pass as ``uvicorn.Config(http=...)``)."""
    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    overloaded = _overloaded_app(limits.max_connections)

    class GuardedH11Protocol(H11Protocol):
        """Head timeout and size cap, connection cap, write timeout (see the module)."""

        _head_timer: asyncio.TimerHandle | None = None
        _write_timer: asyncio.TimerHandle | None = None
        _head_seen = 0
        _head_tail = b""

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._start_head()

        def _start_head(self) -> None:
            self._head_seen, self._head_tail = 0, b""
            self._head_timer = self.loop.call_later(limits.header_timeout_s, self._head_timed_out)
            # the connection cap applies to each request as it starts (uvicorn's own test, one later)
            over = len(self.connections) > limits.max_connections
            self.app = overloaded if over else self.config.loaded_app
            if over:
                log.debug("refusing a request: %d connections open (max %d)", len(self.connections),
                          limits.max_connections)

        def _end_head(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _refuse(self, status: int, kind: str, detail: str) -> None:
            self._end_head()
            if not self.transport.is_closing():
                log.info("closing the connection from %s: %s", _peer(self.client), detail)
                self.transport.write(problem_response(status, kind, detail))
                self.transport.close()

        def _head_timed_out(self) -> None:
            self._head_timer = None
            self._refuse(408, "request-timeout",
                         f"the request head did not arrive within {limits.header_timeout_s:g} s")

        def data_received(self, data: bytes) -> None:
            if self._head_timer is None and self.conn.their_state is h11.IDLE:
                self._start_head()  # a new request on a kept-alive connection
            if self._head_timer is not None:
                seen, complete = head_bytes_after(self._head_seen, self._head_tail, data)
                if seen > limits.max_header_bytes:
                    self._refuse(431, "header-too-large",
                                 f"the request head exceeds {limits.max_header_bytes} bytes")
                    return
                self._head_seen, self._head_tail = seen, (self._head_tail + data)[-_TAIL:]
            super().data_received(data)
            if self.conn.their_state is not h11.IDLE:
                self._end_head()  # parsed (or refused by h11, which closed the connection)

        def pause_writing(self) -> None:
            super().pause_writing()
            if self._write_timer is None:
                self._write_timer = self.loop.call_later(limits.write_timeout_s, self._write_timed_out)

        def resume_writing(self) -> None:
            super().resume_writing()
            if self._write_timer is not None:
                self._write_timer.cancel()
                self._write_timer = None

        def _write_timed_out(self) -> None:
            self._write_timer = None
            log.info("aborting the response to %s: it read nothing for %g s", _peer(self.client),
                     limits.write_timeout_s)
            self.transport.abort()  # close() would wait for the buffer to drain, which it never does

        def connection_lost(self, exc: Exception | None) -> None:
            self._end_head()
            if self._write_timer is not None:
                self._write_timer.cancel()
                self._write_timer = None
            super().connection_lost(exc)

    return GuardedH11Protocol


def uvicorn_http_options(settings: Settings) -> dict[str, Any]:
    """The HTTP half of :func:`service.ws.server.uvicorn_options`."""
    return {"http": guarded_h11_protocol(HttpLimits.from_settings(settings)),
            "timeout_keep_alive": settings.keep_alive_timeout_s,
            "h11_max_incomplete_event_size": settings.max_header_bytes,
            "limit_concurrency": None,  # enforced by the protocol, with a problem body and Retry-After
            "proxy_headers": False, "server_header": False, "log_level": settings.log_level}
