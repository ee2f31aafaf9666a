"""Limits the settings impose: request body size and read time, concurrent batch generations,
concurrent streams (and devices). The connection-level ones (request head, write timeout,
connections) are in service/http_guard.py.

With several worker processes (``imutwin serve --workers N``) the stream and device slots are
the service's (:class:`SlotLimiter` shares them through a file); batch generations
(:class:`BatchGate`) and connections are each worker's own: they bound one process's CPU,
memory and descriptors (docs/api.md, "Limits and security")."""

from __future__ import annotations

import errno
import fcntl
import hashlib
import math
import os
import struct
import sys
import tempfile
import threading
import weakref
from collections import deque
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from pathlib import Path

import anyio
from starlette.requests import Request

from service.metrics import Gauge
from service.problems import ProblemError

# JSON request bodies: application/json only (RFC 8259: UTF-8). Not text/plain, forms or a
# missing type: those a browser posts cross-origin without a CORS preflight. Structured-
# syntax types (application/*+json) are not accepted either: the body is one document kind.
JSON_BODY_TYPES = ("application/json",)


def require_content_type(request: Request, allowed: tuple[str, ...]) -> str:
    """The request's media type (lower case, no parameters) if it is one of ``allowed``,
    else a 415 ``unsupported-media-type`` problem naming what came and what is accepted.

    A ``charset`` parameter, if given, must be ``utf-8`` (the service reads UTF-8 only).
    Requiring a non-"simple" type (not text/plain, form or multipart) also means a browser
    sends a CORS preflight before it posts a body from another origin (defect 8 of issue 9).
    """
    raw = request.headers.get("content-type")
    want = ", ".join(allowed)
    if raw is None or not raw.strip():
        raise ProblemError(415, "unsupported-media-type",
                           f"the request has no Content-Type; send the body as {want}",
                           headers={"Accept-Post": want})
    media, *params = (x.strip() for x in raw.split(";"))
    media = media.lower()
    shown = raw if len(raw) <= 100 else raw[:100] + "..."
    if media not in allowed:
        raise ProblemError(415, "unsupported-media-type",
                           f"Content-Type {shown!r} is not accepted here; send the body as {want}",
                           headers={"Accept-Post": want})
    for p in params:
        k, _, v = p.partition("=")
        if k.strip().lower() == "charset" and v.strip().strip('"').lower() not in ("utf-8", "utf8"):
            raise ProblemError(415, "unsupported-media-type",
                               f"Content-Type {shown!r}: the body must be UTF-8 (charset=utf-8 or none)",
                               headers={"Accept-Post": want})
    return media


async def read_body(request: Request, max_bytes: int, *, timeout_s: float,
                    expected: str = "a scenario document", empty_kind: str = "malformed-json") -> bytes:
    """The request body, or a 413 problem as soon as it passes ``max_bytes``, or a 408 (which
    closes the connection) if it has not all arrived ``timeout_s`` after the call; an empty
    one is a 400 ``empty_kind`` problem asking for ``expected`` (what the endpoint reads).

    A client that disconnects meanwhile raises starlette's ``ClientDisconnect``: the app
    counts it as a 499, not an error (service/app.py)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        raise ProblemError(413, "body-too-large",
                           f"the body has {int(declared)} bytes; this server accepts at most {max_bytes}")
    chunks: list[bytes] = []
    size = 0
    try:
        with anyio.fail_after(timeout_s):
            async for chunk in request.stream():
                size += len(chunk)
                if size > max_bytes:
                    raise ProblemError(413, "body-too-large", f"the body exceeds {max_bytes} bytes")
                chunks.append(chunk)
    except TimeoutError:
        raise ProblemError(408, "request-timeout",
                           f"the body did not arrive within {timeout_s:g} s ({size} bytes came)",
                           headers={"Connection": "close"}) from None
    body = b"".join(chunks)
    if not body.strip():
        raise ProblemError(400, empty_kind, f"the request body is empty; send {expected}")
    return body


# Where a holder's own slots live in a slot file: past every total slot (limit <= 10,000), one run of
# ``per_holder`` bytes per holder, at a 40-bit hash of its name (two of a thousand concurrent holders
# share a run with odds about 5e-7; the largest offset, ~1.1e16, is far inside a 64-bit off_t).
HOLDER_BASE = 1 << 20
HOLDER_HASH_BYTES = 5
_FLOCK = "hhqqixxxx"  # Linux struct flock: l_type, l_whence, l_start, l_len, l_pid (32 bytes)


def holder_offset(holder: str, per_holder: int) -> int:
    """The first byte of ``holder``'s run of ``per_holder`` bytes in a slot file."""
    h = int.from_bytes(hashlib.blake2b(holder.encode("utf-8", "surrogatepass"),
                                       digest_size=HOLDER_HASH_BYTES).digest(), "big")
    return HOLDER_BASE + h * per_holder


class SlotLimiter:
    """At most ``limit`` holders at once, and at most ``per_holder`` of them for any one
    holder (a client: service.auth.client_id); one more is a 429 problem (not a queue).
    ``what`` names the slots (``streams``, ``devices``) and the settings in the messages
    (``IMUTWIN_MAX_STREAMS``, ``IMUTWIN_MAX_STREAMS_PER_CLIENT``).

    A slot is a byte of a slot file, held with a POSIX record lock (``fcntl``): slot ``i``
    of the total is byte ``i``, a holder's own slots are a run of ``per_holder`` bytes at
    :func:`holder_offset`. Every process that opens the same file (``lock_path``: the worker
    processes of ``imutwin serve --workers N``, in the supervisor's run directory) counts
    against the same limits, and the kernel drops a process's locks when it exits, so a
    worker that dies frees its slots with it. Without ``lock_path`` the file is private to
    this limiter (one process). POSIX locks belong to the process, so a process never
    conflicts with itself: the slots this process holds are also kept here (``held``), and
    are never probed again until released.

    Cost: a free slot is usually the first tried (each process's search starts after the
    last slot it took, so its slots lie in runs); a slot another process holds costs two
    ``fcntl`` calls (~1-3 us each) and skips that process's whole run of slots. A refusal
    with every slot held costs two calls per run. ``first``: the slot this process's first
    search starts at (default: its pid, modulo ``limit``)."""

    def __init__(self, limit: int, what: str, gauge: Gauge | None = None,
                 per_holder: int | None = None, lock_path: Path | None = None,
                 first: int | None = None) -> None:
        if not 1 <= limit < HOLDER_BASE:
            raise ValueError(f"limit must be 1..{HOLDER_BASE - 1}, got {limit}")
        self.limit = limit
        self.per_holder = limit if per_holder is None else min(per_holder, limit)
        self.what = what
        self.gauge = gauge
        self._lock = threading.Lock()
        if lock_path is None:
            fd, name = tempfile.mkstemp(prefix=f"imutwin-{what}-", suffix=".slots")
            os.unlink(name)  # the open file is all this process needs
        else:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        self._fd = fd
        # closing any descriptor of the file would drop every lock this process holds on it:
        # this one stays open for the limiter's life
        self._close = weakref.finalize(self, os.close, fd)
        self._mine: set[int] = set()  # offsets this process holds
        self._by_holder: dict[str, list[tuple[int, int]]] = {}  # holder -> (total slot, own slot)
        # where this process's next search starts: by default its pid, so workers start apart
        self._next = (os.getpid() if first is None else first) % limit

    @property
    def held(self) -> int:
        """Slots this process holds (what its shutdown waits for)."""
        with self._lock:
            return sum(len(v) for v in self._by_holder.values())

    def held_by(self, holder: str) -> int:
        """Slots ``holder`` holds in this process."""
        with self._lock:
            return len(self._by_holder.get(holder, ()))

    def _claim(self, base: int, n: int, first: int) -> int | None:
        """Lock a free byte of ``[base, base + n)``, searching from ``base + first`` round to
        it; its offset, or None if every byte is held."""
        for lo, hi in ((first, n), (0, first)):
            pos = lo
            while pos < hi:
                off = base + pos
                if off in self._mine:
                    pos += 1
                    continue
                try:
                    fcntl.lockf(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, off, os.SEEK_SET)
                except OSError as exc:  # EAGAIN or EACCES: another process holds it
                    if exc.errno not in (errno.EAGAIN, errno.EACCES):
                        raise
                    pos = max(pos + 1, self._held_until(off) - base)
                    continue
                self._mine.add(off)
                return off
        return None

    def _held_until(self, off: int) -> int:
        """Where the other process's lock that holds byte ``off`` ends: the kernel keeps one
        record for a process's adjacent bytes, so a worker's run of slots is skipped in one
        call. (Linux's ``struct flock``; elsewhere one byte at a time.)"""
        if sys.platform != "linux":
            return off + 1
        probe = struct.pack(_FLOCK, fcntl.F_WRLCK, os.SEEK_SET, off, 1, 0)
        kind, _, start, length, _ = struct.unpack(_FLOCK, fcntl.fcntl(self._fd, fcntl.F_GETLK, probe))
        if kind == fcntl.F_UNLCK or length <= 0:  # released meanwhile, or (never here) to the end
            return off + 1
        return int(start + length)

    def _unclaim(self, off: int) -> None:
        fcntl.lockf(self._fd, fcntl.LOCK_UN, 1, off, os.SEEK_SET)
        self._mine.discard(off)

    def acquire(self, holder: str) -> None:
        setting = f"IMUTWIN_MAX_{self.what.upper()}"
        with self._lock:
            total = self._claim(0, self.limit, self._next)
            if total is None:
                raise ProblemError(429, f"too-many-{self.what}",
                                   f"{self.limit} {self.what} are open; this server allows {self.limit} "
                                   f"({setting})", headers={"Retry-After": "1"})
            own = self._claim(holder_offset(holder, self.per_holder), self.per_holder, 0)
            if own is None:
                self._unclaim(total)
                raise ProblemError(429, f"too-many-{self.what}",
                                   f"this client ({holder}) has {self.per_holder} {self.what} open; this "
                                   f"server allows {self.per_holder} per client ({setting}_PER_CLIENT), "
                                   f"{self.limit} in all",
                                   headers={"Retry-After": "1"})
            self._next = (total + 1) % self.limit
            self._by_holder.setdefault(holder, []).append((total, own))
        if self.gauge is not None:
            self.gauge.add(1)

    def release(self, holder: str) -> None:
        with self._lock:
            mine = self._by_holder.get(holder)
            if not mine:
                raise RuntimeError(f"release without acquire ({self.what}, {holder})")
            total, own = mine.pop()
            if not mine:
                del self._by_holder[holder]  # no entry per client that ever connected
            self._unclaim(own)
            self._unclaim(total)
        if self.gauge is not None:
            self.gauge.add(-1)

    @contextmanager
    def slot(self, holder: str) -> Iterator[None]:
        self.acquire(holder)
        try:
            yield
        finally:
            self.release(holder)


class BatchGate:
    """At most ``limit`` batch generations at once. One more waits up to ``wait_s`` for a
    slot (first come, first served), then is a 503 ``overloaded`` problem with Retry-After.

    Used from the event loop only (acquire in the route, release when the response ends)."""

    def __init__(self, limit: int, wait_s: float, gauge: Gauge | None = None,
                 on_idle: Callable[[], None] | None = None) -> None:
        self.limit = limit
        self.wait_s = wait_s
        self.gauge = gauge
        self.on_idle = on_idle  # called when the last running batch ends (service/memory.py)
        self._held = 0
        self._waiters: deque[anyio.Event] = deque()

    @property
    def held(self) -> int:
        return self._held

    async def acquire(self) -> None:
        if self._held < self.limit and not self._waiters:
            self._take()
            return
        ready = anyio.Event()
        self._waiters.append(ready)
        try:
            with anyio.move_on_after(self.wait_s):
                await ready.wait()
        except BaseException:  # cancelled while waiting: pass on a slot handed over meanwhile
            if ready.is_set():
                self.release()
            else:
                self._waiters.remove(ready)
            raise
        if ready.is_set():
            return  # release() handed its slot over
        self._waiters.remove(ready)
        raise ProblemError(503, "overloaded",
                           f"{self._held} batch generations are running (this server runs at most "
                           f"{self.limit} at once) and none finished within {self.wait_s:g} s; retry later",
                           headers={"Retry-After": str(max(1, math.ceil(self.wait_s)))})

    def _take(self) -> None:
        self._held += 1
        if self.gauge is not None:
            self.gauge.add(1)

    def release(self) -> None:
        if self._held == 0:
            raise RuntimeError("release without acquire (batches)")
        if self._waiters:
            self._waiters.popleft().set()  # the slot goes to the longest waiter, still held
            return
        self._held -= 1
        if self.gauge is not None:
            self.gauge.add(-1)
        if self._held == 0 and self.on_idle is not None:
            self.on_idle()

    @asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        await self.acquire()
        try:
            yield
        finally:
            self.release()
