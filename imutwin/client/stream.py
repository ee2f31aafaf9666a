"""``/v1/streams`` over WebSocket (docs/websocket.md): a scenario's samples as numpy blocks.

Protocol, as the client speaks it: connect (subprotocols ``imutwin.v1`` and, with a key,
``bearer.KEY``); send ``{"type": "start", "scenario", "options"}``; the server answers
``start`` (the plan: ``seed``, ``output_rate_hz``, ``n_samples``, ``columns``, ``binary``
layout ...), then data frames (binary or JSON), ``gap``, ``heartbeat``, ``paused``/
``resumed`` (answers to ``pause``/``resume``), and ``end`` then close 1000; a refused
stream gets ``error`` (a problem) then close 1008/1009/1011.

Gaps: a real-time stream with policy ``skip`` whose reader falls a queue behind drops the
frames already due and says so. Each ``gap`` message becomes a :class:`Gap`, appended to
``stream.gaps`` and passed to ``on_gap`` if given; iteration goes on (the next block starts
at a later ``first_sample``: :meth:`Stream.frames` yields it with its position).

Reconnecting: the protocol has no resume. A stream is deterministic for its scenario and
seed (the seed is echoed in ``start``; a scenario without one uses 0), so after a dropped
connection a client starts the same scenario again with ``skip_samples=stream.next_sample``:
the samples it already has are dropped here (the server still generates them; ``pace:
max`` gets past them fastest), the rest are bit for bit the ones the first connection
would have sent.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from websockets.asyncio.client import ClientConnection as AsyncConnection
from websockets.asyncio.client import connect as async_connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from imutwin.client.decode import Frame, decode_binary_frame, decode_json_frame, frame_dtype
from imutwin.client.errors import ImutwinError

SUBPROTOCOL = "imutwin.v1"
MAX_MESSAGE_BYTES = 8 * 1024 * 1024  # the service's frames are at most 4 MiB (service limits)
DEFAULT_RECV_TIMEOUT_S = 60.0  # the server sends a heartbeat at least every heartbeat_s (<= 60 s)


@dataclass(frozen=True)
class Gap:
    """Frames ``first_seq..last_seq`` (samples ``first_sample`` .. ``+ n_samples``) were skipped."""

    first_seq: int
    last_seq: int
    first_sample: int
    n_samples: int


def start_message(scenario: dict[str, Any], options: dict[str, Any]) -> str:
    return json.dumps({"type": "start", "scenario": scenario, "options": options})


def subprotocols(api_key: str | None) -> list[str]:
    """What the client offers: ``imutwin.v1``, and the key as ``bearer.KEY``."""
    return [SUBPROTOCOL] + ([f"bearer.{api_key}"] if api_key else [])


def refusal(exc: InvalidHandshake) -> ImutwinError:
    """The problem the server answered the upgrade with (401, 403, 429 ...), or the handshake
    failure itself."""
    if isinstance(exc, InvalidStatus):
        r = exc.response
        return ImutwinError.from_response(r.status_code, r.reason_phrase, r.headers.get("content-type", ""),
                                          bytes(r.body or b""))
    return ImutwinError.transport("the WebSocket handshake", exc)


class StreamProtocol:
    """The client's state of one stream: what every server message means. Shared by
    :class:`Stream` and :class:`AsyncStream` (which only move the messages)."""

    def __init__(self, on_gap: Callable[[Gap], None] | None, skip_samples: int) -> None:
        if skip_samples < 0:
            raise ValueError(f"skip_samples must be >= 0, got {skip_samples}")
        self.on_gap = on_gap
        self.skip_samples = skip_samples
        self.start: dict[str, Any] = {}
        self.end: dict[str, Any] | None = None
        self.gaps: list[Gap] = []
        self.paused = False
        self.next_sample = 0  # the stream index after the last sample received
        self._dtype: np.dtype[Any] | None = None

    @property
    def dtype(self) -> np.dtype[Any]:
        if self._dtype is None:
            raise RuntimeError("the stream has not started")
        return self._dtype

    def on_start(self, message: str | bytes) -> None:
        doc = self._json(message)
        if doc.get("type") != "start":
            raise ImutwinError(None, None, "unexpected first message", f"expected start, got {doc!r:.200}")
        self.start = doc
        self._dtype = frame_dtype(doc["columns"])

    def on_message(self, message: str | bytes) -> Frame | None:
        """A frame to hand on, or None (a control message, or a frame wholly skipped)."""
        if isinstance(message, bytes):
            return self._frame(decode_binary_frame(message, self.dtype))
        doc = json.loads(message)
        kind = doc.get("type")
        if kind == "data":
            return self._frame(decode_json_frame(doc, self.dtype))
        if kind == "gap":
            gap = Gap(first_seq=int(doc["first_seq"]), last_seq=int(doc["last_seq"]),
                      first_sample=int(doc["first_sample"]), n_samples=int(doc["n_samples"]))
            self.gaps.append(gap)
            if self.on_gap is not None:
                self.on_gap(gap)
        elif kind in ("paused", "resumed"):
            self.paused = kind == "paused"
        elif kind == "end":
            self.end = doc
        elif kind == "error":
            raise ImutwinError.from_problem(doc.get("problem") or {})
        return None  # heartbeat, pong

    def _frame(self, frame: Frame) -> Frame | None:
        self.next_sample = frame.first_sample + frame.n
        cut = self.skip_samples - frame.first_sample
        if cut <= 0:
            return frame
        if cut >= frame.n:
            return None
        return Frame(seq=frame.seq, first_sample=self.skip_samples, last=frame.last, data=frame.data[cut:])

    def dropped(self, exc: BaseException) -> ImutwinError:
        err = ImutwinError.transport("the stream", exc)
        err.detail += (f" (after {self.next_sample} samples; start again with skip_samples="
                       f"{self.next_sample}: docs/client.md)")
        return err

    @staticmethod
    def _json(message: str | bytes) -> dict[str, Any]:
        if isinstance(message, bytes):
            raise ImutwinError(None, None, "unexpected first message", "a binary message before start")
        doc = json.loads(message)
        if doc.get("type") == "error":
            raise ImutwinError.from_problem(doc.get("problem") or {})
        return dict(doc)


def control(kind: str) -> str:
    return json.dumps({"type": kind})


class _Endpoint(StreamProtocol):
    """What both stream classes hold before they connect: the URL, the ``start`` message to
    send, the key and the timeouts."""

    def __init__(self, url: str, scenario: dict[str, Any], options: dict[str, Any], *, api_key: str | None,
                 on_gap: Callable[[Gap], None] | None, skip_samples: int, open_timeout_s: float,
                 recv_timeout_s: float) -> None:
        super().__init__(on_gap, skip_samples)
        self.url = url
        self._first = start_message(scenario, options)
        self._api_key = api_key
        self._open_timeout_s = open_timeout_s
        self._recv_timeout_s = recv_timeout_s


class Stream(_Endpoint):
    """A stream read in this thread: ``with client.stream(...) as s: for block in s: ...``.

    Iterating yields each frame's samples (a structured array, fields as ``start.columns``);
    :meth:`frames` yields :class:`~imutwin.client.decode.Frame` (with ``seq`` and
    ``first_sample``). It ends after ``end`` (``stream.end``: the server's totals). Iterating
    without ``with`` opens the connection and closes it at the end.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._ws: ClientConnection | None = None
        self._stack = ExitStack()

    def open(self) -> Stream:
        """Connect, send ``start`` and read the server's ``start`` (``self.start``)."""
        if self._ws is not None:
            return self
        stack = ExitStack()  # `with connect(...)`: websockets 17.1 warns about connect() used bare
        try:
            conn = connect(self.url, subprotocols=subprotocols(self._api_key),  # type: ignore[arg-type]
                           max_size=MAX_MESSAGE_BYTES, open_timeout=self._open_timeout_s)
            self._ws = stack.enter_context(conn)
        except InvalidHandshake as exc:
            raise refusal(exc) from exc
        except (OSError, TimeoutError) as exc:
            raise ImutwinError.transport(f"connecting to {self.url}", exc) from exc
        self._stack = stack
        try:
            self._ws.send(self._first)
            self.on_start(self._ws.recv(timeout=self._recv_timeout_s))
        except (ConnectionClosed, TimeoutError, OSError) as exc:
            self.close()
            raise ImutwinError.transport("starting the stream", exc) from exc
        except BaseException:
            self.close()
            raise
        return self

    def frames(self) -> Iterator[Frame]:
        self.open()
        assert self._ws is not None
        try:
            while self.end is None:
                try:
                    message = self._ws.recv(timeout=self._recv_timeout_s)
                except (ConnectionClosed, TimeoutError, OSError) as exc:
                    raise self.dropped(exc) from exc
                frame = self.on_message(message)
                if frame is not None:
                    yield frame
        finally:
            self.close()

    def __iter__(self) -> Iterator[NDArray[Any]]:
        for frame in self.frames():
            yield frame.data

    def pause(self) -> None:
        """Ask the server to hold the frames (it answers ``paused``; ``self.paused`` turns True
        when that arrives). A real-time stream's clock stops while paused."""
        self._send(control("pause"))

    def resume(self) -> None:
        self._send(control("resume"))

    def stop(self) -> None:
        """End the stream early: the server sends ``end`` (reason ``stopped``) and iteration ends."""
        self._send(control("stop"))

    def _send(self, text: str) -> None:
        if self._ws is None:
            raise RuntimeError("the stream is not open")
        try:
            self._ws.send(text)
        except (ConnectionClosed, OSError) as exc:
            raise self.dropped(exc) from exc

    def close(self) -> None:
        if self._ws is not None:
            self._ws = None
            self._stack.close()

    def __enter__(self) -> Stream:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()


class AsyncStream(_Endpoint):
    """The same stream for asyncio: ``async with client.stream(...) as s: async for block in
    s: ...``; ``await s.pause()``, ``await s.resume()``, ``await s.stop()``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._ws: AsyncConnection | None = None

    async def open(self) -> AsyncStream:
        if self._ws is not None:
            return self
        try:
            self._ws = await async_connect(self.url, subprotocols=subprotocols(self._api_key),  # type: ignore[arg-type]
                                           max_size=MAX_MESSAGE_BYTES, open_timeout=self._open_timeout_s)
        except InvalidHandshake as exc:
            raise refusal(exc) from exc
        except (OSError, TimeoutError) as exc:
            raise ImutwinError.transport(f"connecting to {self.url}", exc) from exc
        try:
            await self._ws.send(self._first)
            self.on_start(await asyncio.wait_for(self._ws.recv(), self._recv_timeout_s))
        except (ConnectionClosed, TimeoutError, OSError) as exc:
            await self.close()
            raise ImutwinError.transport("starting the stream", exc) from exc
        except BaseException:
            await self.close()
            raise
        return self

    async def frames(self) -> AsyncIterator[Frame]:
        await self.open()
        assert self._ws is not None
        try:
            while self.end is None:
                try:
                    message = await asyncio.wait_for(self._ws.recv(), self._recv_timeout_s)
                except (ConnectionClosed, TimeoutError, OSError) as exc:
                    raise self.dropped(exc) from exc
                frame = self.on_message(message)
                if frame is not None:
                    yield frame
        finally:
            await self.close()

    async def __aiter__(self) -> AsyncIterator[NDArray[Any]]:
        async for frame in self.frames():
            yield frame.data

    async def pause(self) -> None:
        await self._send(control("pause"))

    async def resume(self) -> None:
        await self._send(control("resume"))

    async def stop(self) -> None:
        await self._send(control("stop"))

    async def _send(self, text: str) -> None:
        if self._ws is None:
            raise RuntimeError("the stream is not open")
        try:
            await self._ws.send(text)
        except (ConnectionClosed, OSError) as exc:
            raise self.dropped(exc) from exc

    async def close(self) -> None:
        if self._ws is not None:
            ws, self._ws = self._ws, None
            await ws.close()

    async def __aenter__(self) -> AsyncStream:
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()
