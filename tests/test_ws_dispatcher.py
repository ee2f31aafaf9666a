"""The stream engine's frame dispatcher (service/ws/engine.py ``Dispatcher``): one timer that
sends every parked stream's due frames through the server's synchronous ``send_nowait``, and
hands a stream back to its own coroutine when that refuses (a full socket).

In-process, on an event loop of the test's own, with the real engine, scenario conversion
and simulation; the socket is the test's :class:`Socket` (the server tests of
test_ws_streams.py run the same engine through uvicorn and service/ws/server.py's protocol).
"""

from __future__ import annotations

import asyncio
import json
import math

from service.metrics import Metrics
from service.settings import Settings
from service.ws.engine import Stream, StreamEngine
from service.ws.messages import parse_start
from service.ws.stream_session import prepare

# ------------------------------------------------------------------------ streams through it

def _doc(seed: int, duration_s: float) -> dict[str, object]:
    # 1 kHz chip (DLPF_CFG 3), 50-sample binary frames: 20 frames a second
    return {"type": "start",
            "scenario": {"version": 1, "duration_s": duration_s, "seed": seed,
                         "sensor": {"chip": {"dlpf_cfg": 3}}},
            "options": {"format": "binary", "samples_per_frame": 50}}


class Socket:
    """A connection as the stream sees it: ``send_nowait`` (the server's synchronous write,
    refused while ``full``) and the ASGI ``send`` (waits until it is not full). Every message
    it took is in ``got``, binary frames by their ``seq``."""

    def __init__(self) -> None:
        self.got: list[int | str] = []
        self.nowait_sends = 0
        self.full: asyncio.Future[None] | None = None  # not None: full until it is done

    def _take(self, data: str | bytes) -> None:
        self.got.append(int.from_bytes(data[8:12], "little") if isinstance(data, bytes) else data)

    def send_nowait(self, data: str | bytes) -> bool:
        if self.full is not None and not self.full.done():
            return False
        self._take(data)
        self.nowait_sends += 1
        return True

    async def send(self, data: str | bytes) -> None:
        if self.full is not None:
            await self.full
        self._take(data)


async def _run_streams(sockets: list[Socket], duration_s: float) -> list[Stream]:
    settings, metrics = Settings(), Metrics()
    engine = StreamEngine(metrics)

    async def one(i: int) -> Stream:
        scenario, options = parse_start(_doc(i, duration_s))
        plan, source, first = await engine.admit(
            lambda: prepare(scenario, options, settings, metrics, engine.scenarios))
        sock = sockets[i]
        stream = Stream(plan, source, sock.send, metrics, engine.request, engine.dispatcher(),
                        sock.send_nowait)
        engine.start(stream, first)
        try:
            assert await stream.run() == "complete"
        finally:
            engine.remove(stream)
        return stream

    return list(await asyncio.gather(*(one(i) for i in range(len(sockets)))))


def test_realtime_streams_are_sent_by_the_dispatcher_in_order_and_complete():
    sockets = [Socket() for _ in range(3)]
    streams = asyncio.run(_run_streams(sockets, 1.5))
    for s, sock in zip(streams, sockets, strict=True):
        assert sock.got == list(range(30))  # 1.5 s of 50 ms frames, none lost, in order
        assert s.samples_sent == 1500 and s.lateness.n == 30
        # a stream parks once its first frame waits for its deadline, and the dispatcher sends
        # from then on: frames sent by the stream's own coroutine are the exceptions (a frame
        # found late after a hand-back on a busy machine)
        assert s.dispatched > 0 and s.dispatched + s.sent_by_run == 30
        assert sock.nowait_sends == s.dispatched


def test_a_full_socket_hands_the_stream_back_to_its_coroutine_and_keeps_the_order():
    """A socket that is full refuses the dispatcher's write: the stream's own coroutine sends
    that frame the ASGI way, which waits for room (uvicorn waits for the transport to drain);
    the other stream goes on meanwhile, and nothing is lost or reordered."""
    sockets = [Socket(), Socket()]

    async def main() -> list[Stream]:
        loop = asyncio.get_running_loop()

        def fill() -> None:  # 0.3 s in, stream 0's socket is full for 0.3 s
            gate = loop.create_future()
            sockets[0].full = gate
            loop.call_later(0.3, gate.set_result, None)

        loop.call_later(0.3, fill)
        return await _run_streams(sockets, 1.5)

    streams = asyncio.run(main())
    assert sockets[0].got == list(range(30)) and sockets[1].got == list(range(30))
    assert sockets[0].full is not None and sockets[0].full.done()
    assert streams[0].samples_sent == streams[1].samples_sent == 1500
    assert streams[0].sent_by_run >= 1  # the refused frame went through the stream's coroutine
    assert sockets[0].nowait_sends < 30 and sockets[0].nowait_sends == streams[0].dispatched


def test_a_stream_without_send_nowait_sends_every_frame_itself():
    """Under an ASGI server without the extension (not service/ws/server.py's protocol) the
    stream does not park: its coroutine sends every frame, on time, nothing lost."""
    async def main() -> tuple[Stream, list[int | str]]:
        settings, metrics = Settings(), Metrics()
        engine = StreamEngine(metrics)
        sock = Socket()
        scenario, options = parse_start(_doc(4, 1.0))
        plan, source, first = await engine.admit(
            lambda: prepare(scenario, options, settings, metrics, engine.scenarios))
        stream = Stream(plan, source, sock.send, metrics, engine.request, engine.dispatcher())
        engine.start(stream, first)
        assert await stream.run() == "complete"
        engine.remove(stream)
        return stream, sock.got

    stream, got = asyncio.run(main())
    assert got == list(range(20)) and stream.dispatched == 0 and stream.sent_by_run == 20


def test_a_pause_hands_the_stream_back_and_nothing_is_sent_while_paused():
    async def main() -> tuple[list[float], float, float]:
        settings, metrics = Settings(), Metrics()
        engine = StreamEngine(metrics)
        loop = asyncio.get_running_loop()
        times: list[float] = []
        texts: list[dict[str, object]] = []

        def send_nowait(data: str | bytes) -> bool:
            if isinstance(data, bytes):
                times.append(loop.time())
            else:
                texts.append(json.loads(data))
            return True

        async def send(data: str | bytes) -> None:
            send_nowait(data)

        scenario, options = parse_start(_doc(1, 1.0))
        plan, source, first = await engine.admit(
            lambda: prepare(scenario, options, settings, metrics, engine.scenarios))
        stream = Stream(plan, source, send, metrics, engine.request, engine.dispatcher(), send_nowait)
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


# ------------------------------------------------------------- where the pump's rounds run

def test_a_round_on_the_event_loop_lets_other_work_run_between_its_jobs(monkeypatch):
    """A pump round on the event loop (engine.INLINE_BLOCK_MAX_S: cheap blocks) runs its jobs
    one after the other and gives the loop back between them (after INLINE_SLICE_S of work,
    here 0: after every job), so the dispatcher's sends are not held for a whole round."""
    from service.ws import engine as eng

    monkeypatch.setattr(eng, "INLINE_SLICE_S", 0.0)

    async def main() -> tuple[list[int], list[int], int]:
        settings, metrics = Settings(), Metrics()
        engine = StreamEngine(metrics)
        streams = []
        for i in range(3):
            scenario, options = parse_start(_doc(i, 30.0))
            plan, source, first = await engine.admit(
                lambda sc=scenario, op=options: prepare(sc, op, settings, metrics, engine.scenarios))
            sock = Socket()
            streams.append(Stream(plan, source, sock.send, metrics, engine.request, engine.dispatcher(),
                                  sock.send_nowait))
            source.generate()  # a block of the steady state (the first one loads the kernels)
        assert engine._on_loop([(s, eng.PREFETCH, 0) for s in streams])
        seen: list[int] = []
        done = False

        async def probe() -> None:  # what the loop sees of the round while it runs
            while not done:
                seen.append(sum(s.source.blocks for s in streams))
                await asyncio.sleep(0)

        task = asyncio.get_running_loop().create_task(probe())
        await asyncio.sleep(0)
        before = sum(s.source.blocks for s in streams)
        results = await engine._work_on_loop([], [(s, eng.PREFETCH, 0) for s in streams])
        done = True
        await task
        return seen, [before, sum(s.source.blocks for s in streams)], len(results)

    seen, (before, after), n = asyncio.run(main())
    assert n == 3 and after == before + 3  # a block for each stream
    assert set(range(before + 1, after)) <= set(seen)  # the loop ran after each of the first two


def test_a_round_with_a_dear_block_goes_to_the_generation_thread(monkeypatch):
    """A stream whose last block took more than INLINE_BLOCK_MAX_S of CPU has its rounds made
    in the generation thread (on the loop, its sends would wait for the whole block); the
    stream is the same either way: every frame, in order."""
    from service.ws import engine as eng

    async def main(limit: float) -> tuple[StreamEngine, Socket]:
        monkeypatch.setattr(eng, "INLINE_BLOCK_MAX_S", limit)
        settings, metrics = Settings(), Metrics()
        engine = StreamEngine(metrics)
        scenario, options = parse_start(_doc(7, 5.0))  # 3 blocks, 100 frames: rounds to make
        plan, source, first = await engine.admit(
            lambda: prepare(scenario, options, settings, metrics, engine.scenarios))
        sock = Socket()
        stream = Stream(plan, source, sock.send, metrics, engine.request, engine.dispatcher(),
                        sock.send_nowait)
        engine.start(stream, first)
        assert await stream.run() == "complete"
        engine.remove(stream)
        return engine, sock

    dear, dear_sock = asyncio.run(main(-1.0))  # every block dearer than the limit
    assert dear.rounds_in_thread > 0 and dear.rounds_on_loop == 0
    cheap, cheap_sock = asyncio.run(main(math.inf))
    assert cheap.rounds_on_loop > 0 and cheap.rounds_in_thread == 0
    assert dear_sock.got == cheap_sock.got == list(range(100))
