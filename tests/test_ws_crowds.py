"""Streams started in crowds, against ``imutwin serve`` in a subprocess (tests/served.py): the
clients (asyncio, in this process) do not share the server's GIL, as real clients do not.

Bounded: one server, 50 streams of 2 s at most, every wait with a timeout. Timing bounds are
generous (a machine shared with other work): they catch admission one stream at a time
behind whole pump rounds (issue 10: p50 31 s for 200 clients), not a scheduling hiccup.
bench/bench_streams.py measures the real figures.
"""

from __future__ import annotations

import asyncio
import json
import statistics
import struct
import time
from collections.abc import Iterator
from typing import Any

import pytest
from websockets.asyncio.client import connect

from tests.served import Served, served

CROWD = 50
SCENARIO: dict[str, Any] = {"version": 1, "duration_s": 2.0, "sensor": {"chip": {"dlpf_cfg": 3}}}  # 1 kHz
RECV_S = 30.0  # one message: far beyond any stall of this machine (seconds at load 7)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    env = {"IMUTWIN_MAX_STREAMS": str(CROWD + 5), "IMUTWIN_MAX_STREAMS_PER_CLIENT": str(CROWD + 5)}
    with served(tmp_path_factory.mktemp("crowds"), env=env) as s:
        yield s


async def _stream(url: str, seed: int, opened: list[int], all_open: asyncio.Event, n: int,
                  go: asyncio.Event) -> dict[str, Any]:
    """One client: connect, wait for ``go``, start, read to the end."""
    async with connect(url, compression=None, open_timeout=RECV_S, close_timeout=5) as ws:
        opened.append(seed)
        if len(opened) == n:
            all_open.set()
        await go.wait()
        t = time.monotonic()
        await ws.send(json.dumps({"type": "start", "scenario": {**SCENARIO, "seed": seed},
                                  "options": {"format": "binary", "samples_per_frame": 50}}))
        st = json.loads(await asyncio.wait_for(ws.recv(), RECV_S))
        t_start = time.monotonic() - t
        samples, others = 0, []
        while True:
            m = await asyncio.wait_for(ws.recv(), RECV_S)
            if isinstance(m, bytes):
                samples += struct.unpack_from("<I", m, 12)[0]  # header field n (service/ws/frames.py)
                continue
            d = json.loads(m)
            if d["type"] == "end":
                break
            others.append(d["type"])
        return {"start": st, "t_start": t_start, "samples": samples, "others": others, "end": d}


async def _crowd(url: str, n: int) -> list[dict[str, Any]]:
    go, all_open, opened = asyncio.Event(), asyncio.Event(), []
    tasks = [asyncio.create_task(_stream(url, i, opened, all_open, n, go)) for i in range(n)]
    await asyncio.wait_for(all_open.wait(), RECV_S)  # every socket open, then all start at once
    go.set()
    return await asyncio.wait_for(asyncio.gather(*tasks), 2 * RECV_S)


def test_an_idle_server_answers_start_within_a_fraction_of_a_second(server):
    # target 100 ms (issue 10; measured 5-12 ms here); the median of five so a stall of this
    # shared machine does not decide it, and 5x the target as the margin for its load (a
    # sanity bound: the bench measures the figure)
    times = [asyncio.run(_crowd(server.ws("/v1/streams"), 1))[0]["t_start"] for _ in range(5)]
    assert statistics.median(times) <= 0.5, times


def test_a_crowd_starting_together_all_get_start_and_every_sample(server):
    results = asyncio.run(_crowd(server.ws("/v1/streams"), CROWD))
    assert len(results) == CROWD
    for r in results:
        assert r["start"]["type"] == "start" and r["start"]["n_samples"] == 2000
        assert r["samples"] == 2000 and "gap" not in r["others"] and r["end"]["reason"] == "complete", r
    # every start within 10 s: each admission is milliseconds of work (bench: p99 0.4-0.9 s for
    # 100-200 at once on 2 busy cores); one at a time behind 32 768-sample first blocks and
    # pump rounds took tens of seconds at 200
    assert max(r["t_start"] for r in results) <= 10.0, sorted(r["t_start"] for r in results)[-5:]
