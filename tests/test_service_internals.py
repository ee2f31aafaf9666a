"""Pieces of the service on their own: the block prefetcher, negotiation, metrics text."""

from __future__ import annotations

import threading
import time
import weakref

import pytest

from service.metrics import Counter, Histogram, Metrics
from service.negotiation import negotiate
from service.prefetch import Prefetch
from service.problems import ProblemError


def test_prefetch_yields_everything_in_order():
    assert list(Prefetch(iter(range(1000)), depth=3)) == list(range(1000))
    assert list(Prefetch(iter([]))) == []


def test_prefetch_raises_the_producers_error_in_the_consumer():
    def gen():
        yield 1
        raise ValueError("core refused")

    p = Prefetch(gen())
    assert next(p) == 1
    with pytest.raises(ValueError, match="core refused"):
        next(p)
    with pytest.raises(StopIteration):
        next(p)


def test_prefetch_is_bounded_and_stops_on_close():
    produced = []

    def gen():
        for i in range(10_000):
            produced.append(i)
            yield i

    p = Prefetch(gen(), depth=4)
    time.sleep(0.2)
    assert len(produced) <= 4 + 2  # the queue, one waiting to be put, one being made
    assert next(p) == 0
    p.close()
    deadline = time.monotonic() + 2.0
    while any(t.name == "imutwin-prefetch" and t.is_alive() for t in threading.enumerate()):
        assert time.monotonic() < deadline, "the producer did not stop"
        time.sleep(0.02)
    assert len(produced) < 20
    with pytest.raises(StopIteration):
        next(p)


def test_prefetch_close_drops_the_queued_items_and_ends_a_blocked_consumer():
    class Block:  # stands for a block of samples: what must not stay referenced
        pass

    made: list[weakref.ref[Block]] = []
    slow = threading.Event()

    def gen():
        for _ in range(3):
            b = Block()
            made.append(weakref.ref(b))
            yield b
            del b
        slow.wait(10.0)  # the next block takes long...
        yield Block()

    p = Prefetch(gen(), depth=4)
    deadline = time.monotonic() + 5.0
    while len(made) < 3:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    got: list[object] = []
    consumer = threading.Thread(target=lambda: got.extend(p))  # takes 3, then waits in get()
    consumer.start()
    time.sleep(0.2)
    p.close()  # the client went away while the producer computes
    slow.set()
    consumer.join(timeout=5.0)
    assert not consumer.is_alive(), "a consumer waiting for the next block was never woken"
    deadline = time.monotonic() + 5.0
    while p.running:
        assert time.monotonic() < deadline, "the producer did not stop"
        time.sleep(0.01)
    got.clear()
    assert all(r() is None for r in made)  # nothing queued stays alive


def test_prefetch_depth_must_be_positive():
    with pytest.raises(ValueError):
        Prefetch(iter(()), depth=0)


def test_negotiate_q_values_and_order():
    assert negotiate(None, None) == "json"
    assert negotiate("npy", "text/csv") == "npy"
    assert negotiate(None, "text/csv;q=0.2, application/x-ndjson;q=0.8") == "ndjson"
    assert negotiate(None, "text/csv, application/json") == "csv"  # equal q: the first listed
    assert negotiate(None, "application/json;q=0, */*;q=0.1") == "json"
    assert negotiate(None, "text/csv;q=abc, application/x-npy") == "npy"
    with pytest.raises(ProblemError) as e:
        negotiate(None, "image/png, application/json;q=0")
    assert e.value.status == 406


def test_metrics_text_format():
    m = Metrics()
    m.requests.inc(1, "/a", "GET", "200")
    m.samples.inc(1024)
    m.stream_lateness.observe(0.003)
    m.stream_lateness.observe(7.0)
    text = m.render()
    assert 'imutwin_http_requests_total{route="/a",method="GET",status="200"} 1' in text
    assert "imutwin_samples_generated_total 1024" in text
    assert 'imutwin_stream_lateness_seconds_bucket{le="0.001"} 0' in text
    assert 'imutwin_stream_lateness_seconds_bucket{le="0.005"} 1' in text
    assert 'imutwin_stream_lateness_seconds_bucket{le="+Inf"} 2' in text
    assert "imutwin_stream_lateness_seconds_count 2" in text
    assert text.endswith("\n")


def test_metric_labels_are_escaped_and_counters_only_grow():
    c = Counter("x_total", "doc", ("route",))
    c.inc(1, 'a"b\\c')
    assert 'x_total{route="a\\"b\\\\c"} 1' in "\n".join(c.render())
    with pytest.raises(ValueError):
        c.inc(-1, "a")
    h = Histogram("h", "doc", (1.0,))
    assert h.buckets[-1] == float("inf")
