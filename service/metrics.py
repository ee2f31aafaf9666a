"""Prometheus metrics, hand-written (text exposition format 0.0.4), one registry per app.

Counters are updated from worker threads (blocks are generated off the event loop), so
every update takes a lock. Series:

* ``imutwin_http_requests_total{route, method, status}`` - route is the path template;
  status 499 (nginx's "client closed request") for a client that went away before its
  response was complete, never 500;
* ``imutwin_http_client_disconnects_total{phase}`` - those 499s by when the client left:
  ``request`` (before the response started: mid-upload) or ``response`` (mid-download, or
  dropped for reading nothing within the write timeout);
* ``imutwin_active_batches`` - batch generations running (simulations, validate, analyze);
* ``imutwin_samples_generated_total`` - output samples produced, every path;
* ``imutwin_active_streams`` - open sample streams (fed by the WebSocket side);
* ``imutwin_stream_lateness_seconds`` - how late stream messages leave against the
  simulated clock (histogram, fed by the WebSocket side);
* ``imutwin_stream_samples_skipped_total`` - samples real-time streams skipped because
  their client fell a whole queue behind (policy 'skip');
* ``imutwin_active_devices`` - open register-level device sessions.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Sequence
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


def _escape(v: str) -> str:
    return v.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _labels(names: Sequence[str], values: Sequence[str]) -> str:
    if not names:
        return ""
    return "{" + ",".join(f'{n}="{_escape(v)}"' for n, v in zip(names, values, strict=True)) + "}"


def _num(x: float) -> str:
    if math.isinf(x):
        return "+Inf" if x > 0 else "-Inf"
    return repr(float(x)) if not float(x).is_integer() else str(int(x))


class _Metric:
    kind = ""

    def __init__(self, name: str, doc: str, labels: Sequence[str] = ()) -> None:
        self.name, self.doc, self.label_names = name, doc, tuple(labels)
        self._lock = threading.Lock()

    def header(self) -> list[str]:
        return [f"# HELP {self.name} {self.doc}", f"# TYPE {self.name} {self.kind}"]


class Counter(_Metric):
    kind = "counter"

    def __init__(self, name: str, doc: str, labels: Sequence[str] = ()) -> None:
        super().__init__(name, doc, labels)
        self._values: dict[tuple[str, ...], float] = {} if labels else {(): 0.0}

    def inc(self, amount: float = 1.0, *labels: str) -> None:
        if amount < 0:
            raise ValueError("a counter only goes up")
        with self._lock:
            self._values[labels] = self._values.get(labels, 0.0) + amount

    def value(self, *labels: str) -> float:
        with self._lock:
            return self._values.get(labels, 0.0)

    def render(self) -> list[str]:
        with self._lock:
            items = sorted(self._values.items())
        return self.header() + [f"{self.name}{_labels(self.label_names, k)} {_num(v)}" for k, v in items]


class Gauge(_Metric):
    kind = "gauge"

    def __init__(self, name: str, doc: str) -> None:
        super().__init__(name, doc)
        self._value = 0.0

    def add(self, amount: float) -> None:
        with self._lock:
            self._value += amount

    def set(self, value: float) -> None:
        with self._lock:
            self._value = value

    @property
    def value(self) -> float:
        with self._lock:
            return self._value

    def render(self) -> list[str]:
        return self.header() + [f"{self.name} {_num(self.value)}"]


class Histogram(_Metric):
    kind = "histogram"

    def __init__(self, name: str, doc: str, buckets: Sequence[float]) -> None:
        super().__init__(name, doc)
        self.buckets = tuple(sorted(buckets)) + (math.inf,)
        self._counts = [0] * len(self.buckets)
        self._sum = 0.0

    def observe(self, x: float) -> None:
        with self._lock:
            self._sum += x
            for i, b in enumerate(self.buckets):
                if x <= b:
                    self._counts[i] += 1
                    break

    def bucket_index(self, x: float) -> int:
        """The bucket :meth:`observe` counts ``x`` in (for callers that count in batches)."""
        return bisect.bisect_left(self.buckets, x)

    def add_counts(self, counts: Sequence[int], total: float) -> None:
        """Merge observations counted by the caller: ``counts[i]`` in bucket i, sum ``total``."""
        with self._lock:
            self._sum += total
            for i, c in enumerate(counts):
                self._counts[i] += c

    def render(self) -> list[str]:
        with self._lock:
            counts, total = list(self._counts), self._sum
        lines = self.header()
        acc = 0
        for b, c in zip(self.buckets, counts, strict=True):
            acc += c
            lines.append(f'{self.name}_bucket{{le="{_num(b)}"}} {acc}')
        lines += [f"{self.name}_sum {_num(total)}", f"{self.name}_count {acc}"]
        return lines


class Metrics:
    """The service's registry (one per app, created by the factory)."""

    def __init__(self) -> None:
        self.requests = Counter("imutwin_http_requests_total", "HTTP requests by route, method, status",
                                ("route", "method", "status"))
        self.client_disconnects = Counter(
            "imutwin_http_client_disconnects_total",
            "Clients that went away before their response was complete (counted as status 499)", ("phase",))
        self.samples = Counter("imutwin_samples_generated_total", "Output samples generated")
        self.active_batches = Gauge("imutwin_active_batches", "Batch generations running")
        self.active_streams = Gauge("imutwin_active_streams", "Open sample streams")
        self.stream_lateness = Histogram(
            "imutwin_stream_lateness_seconds", "Lateness of stream messages against the simulated clock",
            (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5))
        self.stream_skipped = Counter("imutwin_stream_samples_skipped_total",
                                      "Samples real-time streams skipped for clients that fell behind")
        self.active_devices = Gauge("imutwin_active_devices", "Open register-level device sessions")

    def render(self) -> str:
        lines: list[str] = []
        for m in (self.requests, self.client_disconnects, self.samples, self.active_batches,
                  self.active_streams, self.stream_lateness,
                  self.stream_skipped, self.active_devices):
            lines += m.render()
        return "\n".join(lines) + "\n"


CLIENT_CLOSED = 499  # nginx's "client closed request": no HTTP status says it


class MetricsMiddleware:
    """Counts every HTTP request by route template (``unmatched`` if no route matched).

    A request whose client disconnected (``http.disconnect`` received) before the response
    body was complete counts as 499, whatever the app did after; one with no response and
    no disconnect is a 500 (an exception the app did not answer)."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status: list[int | None] = [None]
        complete = [False]
        gone = [False]

        async def receive_wrapper() -> Message:
            message = await receive()
            if message["type"] == "http.disconnect" and not complete[0]:
                gone[0] = True
            return message

        async def send_wrapper(message: Message) -> None:
            if message["type"] == "http.response.start":
                status[0] = int(message["status"])
            elif message["type"] == "http.response.body" and not message.get("more_body", False):
                complete[0] = True
            await send(message)

        try:
            await self.app(scope, receive_wrapper, send_wrapper)
        finally:
            route: Any = scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            if gone[0] or status[0] == CLIENT_CLOSED:
                self.metrics.client_disconnects.inc(
                    1.0, "request" if status[0] in (None, CLIENT_CLOSED) else "response")
                code = CLIENT_CLOSED
            else:
                code = 500 if status[0] is None else status[0]
            self.metrics.requests.inc(1.0, path, scope.get("method", ""), str(code))
