"""What every WebSocket endpoint shares: close codes, handshake checks, message limits and
the ``error`` message.

Before ``accept`` (STYLE.md: validate before accept) an endpoint checks what the handshake
carries - the path, the ``Origin`` and a free slot - and refuses with an HTTP problem
response (RFC 9457; the WebSocket Denial Response extension, which uvicorn offers) so a
client sees the status and the reason. After ``accept`` a bad message is answered with one
``{"type": "error", "problem": {...}}`` text message (the same problem details as the REST
API, pointers into the message) and a close with a named code and the detail as reason.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable, Iterator
from contextlib import contextmanager
from typing import Any

import anyio
import orjson
from starlette import status
from starlette.responses import JSONResponse
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from service.auth import origin_allowed
from service.convert import parse_json
from service.problems import PROBLEM_JSON, ProblemError
from service.settings import Settings

NORMAL = status.WS_1000_NORMAL_CLOSURE
GOING_AWAY = status.WS_1001_GOING_AWAY
POLICY = status.WS_1008_POLICY_VIOLATION
TOO_BIG = status.WS_1009_MESSAGE_TOO_BIG
INTERNAL = status.WS_1011_INTERNAL_ERROR
MAX_REASON_BYTES = 123  # RFC 6455 5.5: a control frame's payload is at most 125 bytes
CONTROL_MESSAGE_BYTES = 4096  # after the first message, client messages are small
START_TIMEOUT_S = 10.0  # the first message must come this soon after accept
STALL_TIMEOUT_S = 15.0  # a client whose socket takes no message for this long is given up
SHUTDOWN_REASON = "the server is shutting down"
DRAIN_STATE_KEY = "imutwin.drain"  # lifespan state: the app's ``async drain(within_s)``


class GoingAway:
    """The app is shutting down: every WebSocket session ends (``end`` with reason
    ``shutdown`` where the session has one, close 1001) and new ones are refused (503).

    :meth:`begin` may be called from any thread (a signal handler, a test's thread); each
    session's :meth:`scope` is cancelled on its own event loop."""

    def __init__(self) -> None:
        self.closing = False
        self.close_within_s = STALL_TIMEOUT_S  # how long a session's last sends may take
        self._scopes: set[tuple[asyncio.AbstractEventLoop, anyio.CancelScope]] = set()

    def begin(self, within_s: float = STALL_TIMEOUT_S) -> None:
        """Shut every session down; their last messages get 80 % of ``within_s`` (a client
        that stopped reading cannot take more), so they end before the caller's deadline."""
        self.close_within_s = min(STALL_TIMEOUT_S, 0.8 * within_s)
        self.closing = True
        for loop, scope in list(self._scopes):
            try:
                loop.call_soon_threadsafe(scope.cancel)
            except RuntimeError:  # pragma: no cover - that loop has closed
                pass

    @contextmanager
    def scope(self) -> Iterator[anyio.CancelScope]:
        """A cancel scope cancelled when the app starts shutting down (at once if it has);
        check ``cancelled_caught`` after it to tell a shutdown from the session's own end."""
        with anyio.CancelScope() as scope:
            entry = (asyncio.get_running_loop(), scope)
            self._scopes.add(entry)
            try:
                if self.closing:
                    scope.cancel()
                yield scope
            finally:
                self._scopes.discard(entry)


class Gone(Exception):
    """The client disconnected (normal; nothing more can be sent)."""


class CloseRequest(Exception):
    """End the session: an optional error message, then a close with ``code`` and ``reason``."""

    def __init__(self, code: int, reason: str, problem: ProblemError | None = None) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason
        self.problem = problem

    @classmethod
    def from_problem(cls, problem: ProblemError, code: int = POLICY) -> CloseRequest:
        return cls(code, problem.detail, problem)


def close_reason(text: str) -> str:
    """``text`` cut to the 123 UTF-8 bytes a close reason may have."""
    raw = text.encode()
    if len(raw) <= MAX_REASON_BYTES:
        return text
    return raw[:MAX_REASON_BYTES - 3].decode(errors="ignore") + "..."


def origin_problem(websocket: WebSocket, settings: Settings) -> ProblemError | None:
    """Browsers send ``Origin``; a page may connect when CORS would let it read an HTTP
    response (service.auth.origin_allowed: its own origin, a listed one, any real origin for
    ``*``; ``null`` only by name). Clients without ``Origin`` (not browsers) may connect."""
    origin = websocket.headers.get("origin")
    if origin is None:
        return None
    allowed = settings.cors_origins
    if origin_allowed(origin, websocket.headers.get("host", ""), allowed):
        return None
    null = " ('*' does not cover 'null': list it by name)" if origin == "null" and "*" in allowed else ""
    return ProblemError(403, "origin-not-allowed",
                        f"pages from {origin[:100]} may not connect; allowed: the service's own origin"
                        + (f" and {', '.join(allowed)}" if allowed else "")
                        + f" (setting IMUTWIN_CORS_ORIGINS){null}")


def shutting_down(going_away: GoingAway) -> ProblemError | None:
    """503 for a handshake that comes while the server shuts down."""
    if not going_away.closing:
        return None
    return ProblemError(503, "not-ready", SHUTDOWN_REASON, headers={"Retry-After": "1"})


async def refuse(websocket: WebSocket, problem: ProblemError) -> None:
    """Refuse the handshake with an HTTP problem response (a plain 403 if the server cannot
    send a response body)."""
    if "websocket.http.response" in websocket.scope.get("extensions", {}):
        body = problem.body(instance=websocket.url.path)
        await websocket.send_denial_response(JSONResponse(body, status_code=problem.status,
                                                          media_type=PROBLEM_JSON,
                                                          headers=problem.headers or None))
    else:  # pragma: no cover - uvicorn supports the extension
        await websocket.close(POLICY)


def error_message(problem: ProblemError, path: str) -> str:
    return orjson.dumps({"type": "error", "problem": problem.body(instance=path)}).decode()


async def close_with(websocket: WebSocket, req: CloseRequest, last: str | None = None,
                     stall_s: float = STALL_TIMEOUT_S) -> None:
    """Send ``last`` (an ``end`` message) or the error message (if any) and close; a client
    already gone is fine. A client that reads nothing blocks these sends too (uvicorn waits
    for its transport to drain, without a timeout): after ``stall_s`` the session ends
    without them, so it never holds its slot for ever."""
    if websocket.application_state != WebSocketState.CONNECTED:
        return
    with anyio.move_on_after(stall_s):
        try:
            if last is None and req.problem is not None:
                last = error_message(req.problem, websocket.url.path)
            if last is not None:
                await websocket.send_text(last)
            await websocket.close(req.code, close_reason(req.reason))
        except (OSError, RuntimeError, WebSocketDisconnect):  # pragma: no cover - the peer went meanwhile
            pass


ShutdownMessage = dict[str, Callable[[], str]]  # "end": the session's end message, once it has one


async def run_session(websocket: WebSocket, session: Awaitable[None], log: logging.Logger, what: str,
                      going_away: GoingAway, farewell: ShutdownMessage) -> None:
    """Run an accepted socket's session: a client that left is normal, a CloseRequest closes
    with its code and problem, anything else is logged and closes with 1011. When the app
    shuts down the session is cancelled wherever it is, then sends ``farewell["end"]()`` (if
    the session set it) and closes with 1001."""
    with going_away.scope() as away:
        try:
            await session
        except Gone:
            return
        except CloseRequest as req:
            await close_with(websocket, req)
            return
        except Exception:
            log.exception("%s failed", what)
            await close_with(websocket, CloseRequest(INTERNAL, "internal error; it has been logged"))
            return
    if away.cancelled_caught:
        end = farewell.get("end")
        await close_with(websocket, CloseRequest(GOING_AWAY, SHUTDOWN_REASON), end() if end else None,
                         going_away.close_within_s)


def _size(message: str | bytes) -> int:
    if isinstance(message, bytes):
        return len(message)
    return len(message) if len(message) * 4 <= CONTROL_MESSAGE_BYTES else len(message.encode())


async def receive(websocket: WebSocket, max_bytes: int) -> str | bytes:
    """The next message (text as ``str``, binary as ``bytes``); :class:`Gone` on disconnect,
    a 1009 :class:`CloseRequest` above ``max_bytes``."""
    msg = await websocket.receive()
    if msg["type"] == "websocket.disconnect":
        raise Gone()
    data: str | bytes | None = msg.get("text")
    if data is None:
        data = msg.get("bytes") or b""
    size = _size(data)
    if size > max_bytes:
        raise CloseRequest(TOO_BIG, f"a message of {size} bytes; this endpoint accepts at most "
                                    f"{max_bytes} here",
                           ProblemError(413, "message-too-large",
                                        f"a message of {size} bytes; at most {max_bytes} accepted here"))
    return data


def parse_object(text: str | bytes, what: str) -> dict[str, Any]:
    """A JSON object (or a 1008 CloseRequest naming ``what`` was expected)."""
    if isinstance(text, bytes):
        raise CloseRequest.from_problem(ProblemError(400, "malformed-message",
                                                     f"{what} must be a JSON text message, not binary"))
    try:
        doc = parse_json(text)
    except ProblemError as exc:
        problem = ProblemError(400, "malformed-json", f"{what}: {exc.detail}")
        raise CloseRequest.from_problem(problem) from None
    if not isinstance(doc, dict):
        problem = ProblemError(400, "malformed-message", f"{what} must be a JSON object")
        raise CloseRequest.from_problem(problem)
    return doc


SEND_NOWAIT = "imutwin.send_nowait"  # the ASGI scope extension of service.ws.server's protocol


class Sender:
    """Sends on one socket (text for ``str``, binary for ``bytes``) and remembers since when
    a send has been waiting: a client that stopped reading blocks sends once the socket
    buffers are full (uvicorn waits for the transport to drain)."""

    def __init__(self, websocket: WebSocket) -> None:
        self.websocket = websocket
        self.blocked_since = 0.0
        self._time = asyncio.get_running_loop().time
        ext = websocket.scope.get("extensions") or {}
        self.nowait: Callable[[str | bytes], bool] | None = (ext.get(SEND_NOWAIT) or {}).get("send")

    async def __call__(self, data: str | bytes) -> None:
        self.blocked_since = self._time()
        try:
            if isinstance(data, bytes):
                await self.websocket.send_bytes(data)
            else:
                await self.websocket.send_text(data)
        except WebSocketDisconnect:
            raise Gone() from None
        finally:
            self.blocked_since = 0.0


async def watchdog(sender: Sender, give_up: Callable[[], None], stall_s: float = STALL_TIMEOUT_S) -> None:
    """Call ``give_up`` once a send has been blocked for ``stall_s`` (then return). The close
    frame could not get through either, so the session just ends and frees what it holds;
    uvicorn keeps the socket until the kernel gives up on the peer."""
    while True:
        await anyio.sleep(min(1.0, stall_s / 4))
        since = sender.blocked_since
        if since and asyncio.get_running_loop().time() - since > stall_s:
            give_up()
            return


async def first_message(websocket: WebSocket, max_bytes: int, what: str) -> str | bytes:
    """The first message within START_TIMEOUT_S (1008 otherwise)."""
    with anyio.move_on_after(START_TIMEOUT_S):
        return await receive(websocket, max_bytes)
    raise CloseRequest(POLICY, f"no {what} within {START_TIMEOUT_S:g} s")
