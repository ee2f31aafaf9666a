"""The stream engine's frame dispatcher (service/ws/engine.py ``Dispatcher``): one timer that
sends every parked stream's due frames, and the eager stepping of a send that lets it.

In-process, on an event loop of the test's own, with the real engine, scenario conversion
and simulation; the socket is a coroutine of the test's (the server tests of
test_ws_streams.py run the same engine through uvicorn).
"""

from __future__ import annotations

import asyncio
import json

import pytest

from service.metrics import Metrics
from service.settings import Settings
from service.ws.engine import _DONE, Stream, StreamEngine, _finish, _run_eagerly
from service.ws.frames import decode_binary
from service.ws.messages import parse_start
from service.ws.stream_session import prepare

# ----------------------------------------------------------------- stepping a coroutine eagerly


def test_a_coroutine_that_never_waits_finishes_in_the_caller():
    done = []

    async def send() -> None:
        done.append(1)

    assert _run_eagerly(send()) is _DONE and done == [1]


def test_a_coroutine_that_waits_is_finished_by_the_awaiting_task_with_its_result_and_errors():
    async def main() -> list[object]:
        loop = asyncio.get_running_loop()
        gate: asyncio.Future[int] = loop.create_future()
        got: list[object] = []

        async def send() -> None:
            got.append("before")
            got.append(await gate)  # the value the future resolves to reaches the coroutine
            got.append("after")

        coro = send()
        waits_on = _run_eagerly(coro)
        assert waits_on is gate and got == ["before"]
        loop.call_later(0.01, gate.set_result, 7)
        await _finish(coro, waits_on)

        bad: asyncio.Future[int] = loop.create_future()

        async def failing() -> None:
            await bad

        coro2 = failing()
        w2 = _run_eagerly(coro2)
        bad.set_exception(ConnectionError("gone"))
        with pytest.raises(ConnectionError, match="gone"):
            await _finish(coro2, w2)
        return got

    assert asyncio.run(main()) == ["before", 7, "after"]


def test_cancelling_the_finishing_task_cancels_the_coroutine_inside():
    async def main() -> list[str]:
        loop = asyncio.get_running_loop()
        seen: list[str] = []

        async def send() -> None:
            try:
                await loop.create_future()  # never resolved
            finally:
                seen.append("cleaned up")

        coro = send()
        task = asyncio.ensure_future(_finish(coro, _run_eagerly(coro)))
        await asyncio.sleep(0.01)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return seen

    assert asyncio.run(main()) == ["cleaned up"]


# ------------------------------------------------------------------------ streams through it

def _doc(seed: int, duration_s: float) -> dict[str, object]:
    # 1 kHz chip (DLPF_CFG 3), 50-sample binary frames: 20 frames a second
    return {"type": "start",
            "scenario": {"version": 1, "duration_s": duration_s, "seed": seed,
                         "sensor": {"chip": {"dlpf_cfg": 3}}},
            "options": {"format": "binary", "samples_per_frame": 50}}


async def _run_streams(n: int, duration_s: float, send_for) -> list[Stream]:
    settings, metrics = Settings(), Metrics()
    engine = StreamEngine(metrics)

    async def one(i: int) -> Stream:
        scenario, options = parse_start(_doc(i, duration_s))
        plan, source, first = await engine.admit(
            lambda: prepare(scenario, options, settings, metrics, engine.scenarios))
        stream = Stream(plan, source, send_for(i), metrics, engine.request, engine.dispatcher())
        engine.start(stream, first)
        try:
            assert await stream.run() == "complete"
        finally:
            engine.remove(stream)
        return stream

    return list(await asyncio.gather(*(one(i) for i in range(n))))


def test_realtime_streams_are_sent_by_the_dispatcher_in_order_and_complete():
    got: dict[int, list[bytes]] = {}

    def send_for(i: int):
        got[i] = []

        async def send(data: str | bytes) -> None:
            assert isinstance(data, bytes)
            got[i].append(data)
        return send

    streams = asyncio.run(_run_streams(3, 1.5, send_for))
    for i, s in enumerate(streams):
        frames = [decode_binary(b, [{"name": c.name, "dtype": "float64"} for c in s.plan.columns])
                  for b in got[i]]
        assert [f.seq for f in frames] == list(range(30))  # 1.5 s of 50 ms frames, none lost
        assert [f.first_sample for f in frames] == [50 * k for k in range(30)]
        assert s.samples_sent == 1500 and s.lateness.n == 30
        # a stream parks once its first frame waits for its deadline, and the dispatcher sends
        # from then on: frames sent by the stream's own coroutine are the exceptions (a frame
        # found late after a hand-back on a busy machine)
        assert s.dispatched > 0 and s.dispatched + s.sent_by_run == 30


def test_a_send_that_has_to_wait_is_finished_by_the_stream_and_keeps_the_order():
    """A socket that is full makes a send wait (uvicorn waits for the transport to drain):
    the dispatcher hands that stream back to its coroutine, which finishes the send; the other
    streams go on meanwhile and nothing is lost or reordered."""
    got: dict[int, list[int]] = {0: [], 1: []}
    release: dict[str, asyncio.Future[None]] = {}

    def send_for(i: int):
        async def send(data: str | bytes) -> None:
            assert isinstance(data, bytes)
            seq = int.from_bytes(data[8:12], "little")
            if i == 0 and seq == 5:  # stream 0's sixth frame waits 0.3 s for "the socket"
                fut = asyncio.get_running_loop().create_future()
                release["gate"] = fut
                asyncio.get_running_loop().call_later(0.3, fut.set_result, None)
                await fut
            got[i].append(seq)
        return send

    streams = asyncio.run(_run_streams(2, 1.5, send_for))
    assert got[0] == list(range(30)) and got[1] == list(range(30))
    assert release["gate"].done()
    assert streams[0].samples_sent == streams[1].samples_sent == 1500
    assert streams[0].sent_by_run >= 1  # the waiting send was finished by the stream's coroutine


def test_a_pause_hands_the_stream_back_and_nothing_is_sent_while_paused():
    async def main() -> tuple[list[float], float, float]:
        settings, metrics = Settings(), Metrics()
        engine = StreamEngine(metrics)
        loop = asyncio.get_running_loop()
        times: list[float] = []
        texts: list[dict[str, object]] = []

        async def send(data: str | bytes) -> None:
            if isinstance(data, bytes):
                times.append(loop.time())
            else:
                texts.append(json.loads(data))

        scenario, options = parse_start(_doc(1, 1.0))
        plan, source, first = await engine.admit(
            lambda: prepare(scenario, options, settings, metrics, engine.scenarios))
        stream = Stream(plan, source, send, metrics, engine.request, engine.dispatcher())
        engine.start(stream, first)
        task = asyncio.ensure_future(stream.run())
        await asyncio.sleep(0.3)
        await stream.pause()
        paused_at = loop.time()
        await asyncio.sleep(0.4)
        await stream.resume()
        resumed_at = loop.time()
        assert await task == "complete"
        engine.remove(stream)
        assert [t["type"] for t in texts] == ["paused", "resumed"]
        return times, paused_at, resumed_at

    times, paused_at, resumed_at = asyncio.run(main())
    assert len(times) == 20  # 1 s of 50 ms frames, all sent
    # none while paused (a frame may leave in the instant between the pause's call and its
    # reply: the pause message is sent after the flag is set, so allow the reply's own send)
    assert not [t for t in times if paused_at + 0.001 < t < resumed_at - 0.001]
