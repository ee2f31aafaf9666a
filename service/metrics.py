"""Prometheus metrics over ``prometheus_client``, one set per app, exact across workers.

One process (``imutwin serve``, the tests' apps): every :class:`Metrics` renders its own
metrics (each a ``prometheus_client`` metric in no registry: whatever is an attribute of
the object is on ``/metrics``, in the order made). Several worker processes (``imutwin
serve --workers N``, service/workers.py): the supervisor points
``PROMETHEUS_MULTIPROC_DIR`` at a fresh private directory before any worker starts, so
``prometheus_client`` keeps every value in a small memory-mapped file per process there,
and ``/metrics`` (whichever worker answers) renders the merge of all of them
(``MultiProcessCollector``): counters and histograms summed over every worker that ever
ran (a worker that died still counts what it did), gauges summed over the live ones
(``livesum``; the supervisor removes a dead worker's gauges with ``mark_process_dead``).
``prometheus_client`` chooses between the two when it is imported, from that variable: it
is the library's own, documented switch.

The classes here keep the attribute API the rest of the service uses
(``metrics.<name>.inc(amount, *labels)``, Gauge ``.add/.set/.value``, Histogram
``.observe/.add_counts``), so callers never see ``prometheus_client``. Updates are safe from
any thread (blocks are generated off the event loop): ``prometheus_client`` locks each value.
Series:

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
* ``imutwin_active_devices`` - open register-level device sessions;
* ``imutwin_worker_requests`` - HTTP requests each live worker process has answered since it
  started (with several workers one series per worker, labelled ``pid``: how the load spreads;
  one process: no label). A gauge, not a counter: a replaced worker's series goes with it.

``_created`` series are not exported (they would be per process, and the hand-written
registry this replaces never had them).
"""

from __future__ import annotations

import bisect
import math
import os
from collections.abc import Sequence
from typing import Any, Literal

import prometheus_client
from prometheus_client.multiprocess import MultiProcessCollector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"  # what generate_latest writes
MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"  # prometheus_client's switch (read when it is imported)

# How a gauge merges over worker processes (prometheus_client's multiprocess_mode names)
GaugeMode = Literal["livesum", "liveall"]


def multiprocess_dir() -> str | None:
    """The directory ``prometheus_client`` keeps this process's values in, or None when it
    keeps them in memory (one process)."""
    from prometheus_client import values

    # the value class is chosen once, at import: the variable set later changes nothing
    if values.ValueClass is values.MutexValue:
        return None
    return os.environ.get(MULTIPROC_ENV)


def _sample(metric: Any, name: str, labels: dict[str, str]) -> float:
    """The value of one of ``metric``'s own samples (this process's), 0 if it has none yet."""
    for family in metric.collect():
        for s in family.samples:
            if s.name == name and s.labels == labels:
                return float(s.value)
    return 0.0


class _Metric:
    name: str
    label_names: tuple[str, ...]
    _metric: Any

    def render(self) -> list[str]:
        """This process's series as exposition lines."""
        return [line for fam in self._metric.collect() for line in render_family(fam, self.label_names)]


class Counter(_Metric):
    """A counter, optionally labelled: ``inc(amount, *label_values)``."""

    def __init__(self, name: str, doc: str, labels: Sequence[str] = ()) -> None:
        self.name, self.label_names = name, tuple(labels)
        self._metric = prometheus_client.Counter(name, doc, self.label_names, registry=None)

    def _child(self, labels: Sequence[str]) -> Any:
        return self._metric.labels(*labels) if self.label_names else self._metric

    def inc(self, amount: float = 1.0, *labels: str) -> None:
        if amount < 0:
            raise ValueError("a counter only goes up")
        self._child(labels).inc(amount)

    def value(self, *labels: str) -> float:
        """This process's count (``/metrics`` has the service's); 0 for labels never counted."""
        return _sample(self._metric, self.name, dict(zip(self.label_names, labels, strict=True)))


class Gauge(_Metric):
    """A gauge: ``add(delta)``, ``set(value)``; over workers merged by ``mode``."""

    def __init__(self, name: str, doc: str, labels: Sequence[str] = (), mode: GaugeMode = "livesum") -> None:
        self.name, self.label_names = name, tuple(labels)
        self._metric = prometheus_client.Gauge(name, doc, self.label_names, registry=None,
                                               multiprocess_mode=mode)

    def add(self, amount: float) -> None:
        self._metric.inc(amount)

    def set(self, value: float) -> None:
        self._metric.set(value)

    @property
    def value(self) -> float:
        """This process's value (``/metrics`` has the service's)."""
        return _sample(self._metric, self.name, {})


class Histogram(_Metric):
    """A histogram with fixed buckets (``+Inf`` appended): ``observe(x)``, or
    ``add_counts(counts, total)`` for callers that count a block of observations at once."""

    def __init__(self, name: str, doc: str, buckets: Sequence[float]) -> None:
        self.name, self.label_names = name, ()
        self.buckets = tuple(sorted(buckets)) + (float("inf"),)
        self._metric = prometheus_client.Histogram(name, doc, buckets=self.buckets, registry=None)

    def observe(self, x: float) -> None:
        self._metric.observe(x)

    def bucket_index(self, x: float) -> int:
        """The bucket :meth:`observe` counts ``x`` in (for callers that count in batches)."""
        return bisect.bisect_left(self.buckets, x)

    def add_counts(self, counts: Sequence[int], total: float) -> None:
        """Merge observations counted by the caller: ``counts[i]`` in bucket i, sum ``total``.

        prometheus_client has no public call for this; its histogram keeps one value per bucket
        (``_buckets``, not cumulative, what ``observe`` increments) and ``_sum``, both since
        0.4. tests/test_workers.py pins that this equals observing one by one."""
        if len(counts) != len(self.buckets):
            raise ValueError(f"{len(counts)} counts for {len(self.buckets)} buckets")
        self._metric._sum.inc(total)
        for value, c in zip(self._metric._buckets, counts, strict=True):
            if c:
                value.inc(c)


class Metrics:
    """The service's metrics (one per app, created by the factory); :meth:`render` is the
    ``/metrics`` text, this process's alone or every worker's merged (module doc)."""

    def __init__(self) -> None:
        # a process-wide switch of prometheus_client; no series of this service wants it
        prometheus_client.disable_created_metrics()
        self._multiproc = multiprocess_dir()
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
        self.stream_skipped = Counter(
            "imutwin_stream_samples_skipped_total",
            "Samples real-time streams skipped for clients that fell behind")
        self.active_devices = Gauge("imutwin_active_devices", "Open register-level device sessions")
        self.worker_requests = Gauge(
            "imutwin_worker_requests", "HTTP requests this worker process has answered since it started",
            mode="liveall")

    def render(self) -> str:
        if self._multiproc is None:
            families = [fam for m in self._all() for fam in m._metric.collect()]
        else:  # every worker's files, merged (a fresh collector per scrape, as the library documents)
            families = list(MultiProcessCollector(None, path=self._multiproc).collect())
        mine = {m.name: (i, m) for i, m in enumerate(self._all())}
        lines: list[str] = []
        for fam in sorted(families, key=lambda f: mine.get(exposed_name(f), (len(mine), None))[0]):
            known = mine.get(exposed_name(fam))
            lines += render_family(fam, known[1].label_names if known else ())
        return "\n".join(lines) + "\n"

    def _all(self) -> list[_Metric]:
        """Every metric of this object, in the order they were made (what /metrics lists)."""
        return [v for v in vars(self).values() if isinstance(v, _Metric)]


# -- the text exposition (0.0.4), written here rather than by prometheus_client.generate_latest so
# the text stays what it was before the library came in, and what the repo's tools and tests
# parse: labels in their declared order (the library sorts them), integral values as integers
# (it writes 1.0), no _created series.

def _escape(v: str) -> str:
    return v.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _num(x: float) -> str:
    if math.isinf(x):
        return "+Inf" if x > 0 else "-Inf"
    return repr(float(x)) if not float(x).is_integer() else str(int(x))


def exposed_name(family: Any) -> str:
    """The name a family is exposed under (the library keeps counters' without ``_total``)."""
    return str(family.name) + "_total" if family.type == "counter" else str(family.name)


def render_family(family: Any, label_names: Sequence[str] = ()) -> list[str]:
    """One metric family (``prometheus_client.Metric``) as exposition lines; its labels in the
    order of ``label_names`` (then any others: ``le``, ``pid``), samples sorted by them."""
    name = exposed_name(family)
    lines = [f"# HELP {name} {family.documentation}", f"# TYPE {name} {family.type}"]
    rows = []
    for s in family.samples:
        if s.name.endswith("_created"):
            continue
        labels = dict(s.labels)
        if "le" in labels:
            labels["le"] = _num(float(labels["le"]))
        keys = [k for k in label_names if k in labels] + sorted(k for k in labels if k not in label_names)
        # buckets (by bound), then _sum, then _count, as the hand-written registry wrote them
        order = (s.name.endswith("_count"), s.name.endswith("_sum"), float(s.labels.get("le", 0.0)),
                 [labels[k] for k in keys])
        text = ",".join(f'{k}="{_escape(labels[k])}"' for k in keys)
        rows.append((order, f"{s.name}{{{text}}} {_num(s.value)}" if text else f"{s.name} {_num(s.value)}"))
    return lines + [line for _, line in sorted(rows)]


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
            self.metrics.worker_requests.add(1)
