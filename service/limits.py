"""Limits the settings impose: request body size, concurrent streams (and devices)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from starlette.requests import Request

from service.metrics import Gauge
from service.problems import ProblemError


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


async def read_body(request: Request, max_bytes: int) -> bytes:
    """The request body, or a 413 problem as soon as it passes ``max_bytes``."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > max_bytes:
        raise ProblemError(413, "body-too-large",
                           f"the body has {int(declared)} bytes; this server accepts at most {max_bytes}")
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > max_bytes:
            raise ProblemError(413, "body-too-large", f"the body exceeds {max_bytes} bytes")
        chunks.append(chunk)
    body = b"".join(chunks)
    if not body.strip():
        raise ProblemError(400, "malformed-json", "the request body is empty; send a scenario document")
    return body


class SlotLimiter:
    """At most ``limit`` holders at once; one more is a 429 problem (not a queue)."""

    def __init__(self, limit: int, what: str, gauge: Gauge | None = None) -> None:
        self.limit = limit
        self.what = what
        self.gauge = gauge
        self._lock = threading.Lock()
        self._held = 0

    @property
    def held(self) -> int:
        with self._lock:
            return self._held

    def acquire(self) -> None:
        with self._lock:
            if self._held >= self.limit:
                raise ProblemError(429, f"too-many-{self.what}",
                                   f"{self._held} {self.what} are open; this server allows {self.limit}",
                                   headers={"Retry-After": "1"})
            self._held += 1
        if self.gauge is not None:
            self.gauge.add(1)

    def release(self) -> None:
        with self._lock:
            if self._held == 0:
                raise RuntimeError(f"release without acquire ({self.what})")
            self._held -= 1
        if self.gauge is not None:
            self.gauge.add(-1)

    @contextmanager
    def slot(self) -> Iterator[None]:
        self.acquire()
        try:
            yield
        finally:
            self.release()
