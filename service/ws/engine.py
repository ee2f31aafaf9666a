"""Sample streams: block generation shared by every stream, and a paced sender per stream.

Generation and sending are separate. A stream's :class:`FrameSource` reads whole generation
blocks from its :class:`~sim_core.simulation.Simulation` (``read_block``: the blocks the
batch is made of, so a stream's samples are the batch's, bit for bit), keeps only the
columns it sends and encodes every frame a block completes at once
(:class:`~service.ws.frames.FrameBuffer`).
Running streams are served by the :class:`StreamEngine`'s pump. Each round (at most every
``PUMP_INTERVAL_S``, at once when a queue ran dry) the pump takes the streams that asked
since the last round (every stream, every ``SCAN_INTERVAL_S``), tops up every half-empty
queue, then spends what is left of ``WORK_BUDGET_S`` on blocks in order of need (the next
block of the stream about to run out first). Where a round runs depends on what its blocks
cost: when every stream's cheapest block so far took at most ``INLINE_BLOCK_MAX_S`` of CPU (the
common case: ~0.3 ms for 2,048 samples of a 1 kHz chip), on the event loop itself, between sends,
giving the loop back every ``INLINE_SLICE_S`` of work - no GIL hand-over and no thread
switch, which measured dearer than the work they carried; otherwise in **one** generation
thread per app (an ``anyio`` capacity limiter of 1), which keeps the event loop's share of the
GIL predictable (it yields every ``GIL_YIELD_S`` of work, and sets the switch interval to
``SWITCH_INTERVAL_S`` while it runs: see there) while a long block's compiled kernels run
beside the loop. Either way the compiled kernels do the arithmetic a block at a time.

A new stream is **admitted** beside the pump, in up to ``ADMISSION_THREADS`` threads of its
own: scenario conversion, the first block and the first queue of frames (:func:`admit_stream`)
all happen there, and the stream joins the pump already started. So ``start`` waits for its
own ~2 ms of work and nothing else: not for the pump's round, nor for the other new streams
one at a time (issue 10 measured p50 31 s for 200 clients starting together when the first
blocks, 32 768 samples each, went through the pump; docs/adr/0001-blocks-and-randomness.md,
"Revised"). Two threads because the kernels release the GIL (two cores' worth of first
blocks at once) while the Python parts of admission take turns with the event loop.

Each stream's queue is a bounded deque of encoded frames (``queue_frames``): the pump never
fills it past that, so a client that reads slowly holds at most a queue of frames, one
block's encoded frames and the transport's write buffer (plus what the kernel buffers for the
socket). Frame ``k`` is due at ``t0 + paused + (first_sample + n) / (rate * speed)`` on the
loop's monotonic clock, computed from the stream's start each time (sleeps never accumulate
drift). Each connection has a sender coroutine (:meth:`Stream.run`), but in the common case -
a frame queued, not paused, due before the next heartbeat - it parks and the app's
:class:`Dispatcher` sends: one timer for all parked streams, which at each deadline sends the
due frames of every stream due through the server's synchronous ``send_nowait`` (the
``imutwin.send_nowait`` ASGI scope extension of service/ws/server.py's protocol: a write when
the socket has room, no coroutine), and hands a stream back to its coroutine for everything
else (pause, stop, skips, gaps, heartbeats, a write refused for a full socket - the coroutine
sends that frame the ASGI way, which waits -, errors). A coroutine per stream woken for every
frame cost the event loop 57 us of CPU a frame against 20 us for the same work in lockstep;
with the dispatcher, 34 us (in process, 300 streams, 20 s; docs/adr/0008, "Revised
(2026-12-17, second)"); writing without the ASGI layers (our sender, Starlette's two, uvicorn's
coroutine) took the server's CPU per stream-second down another ~10 % ("Revised (2026-12-17,
third)"). Under an ASGI server without the extension a stream does not park: its coroutine
sends every frame. A real-time
stream that falls ``max_lag_s`` behind (the queue's span, at least ``MIN_LAG_S``) applies its
policy: ``skip`` drops the frames already due (a ``gap`` message names them) and carries on
with the current one; ``close`` ends the stream with 1008.

When to generate ahead: a stream's next block is wanted once it has less data left than
``lead_s`` of its wall-clock consumption, ``lead_s`` being twice the time the generator
needs to make one block for every open stream (measured), at least ``MIN_LEAD_S``. Streams
started together run out of a block together; the lead lets one thread serve them all.
"""

from __future__ import annotations

import asyncio
import bisect
import heapq
import itertools
import logging
import math
import sys
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Coroutine, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import anyio
import anyio.to_thread
import orjson

from service.batch import convert
from service.convert import ConvertedScenario, block_error
from service.memory import release_free_pages
from service.metrics import Metrics
from service.problems import ProblemError, scenario_problem
from service.schemas.scenario import Scenario
from service.ws.common import POLICY, CloseRequest
from service.ws.frames import Frame, FrameBuffer, FrameFormat, WireColumn
from service.ws.messages import StreamOptions, nest_problem
from sim_core.simulation import Simulation

log = logging.getLogger("imutwin.streams")

MIN_LEAD_S = 1.0  # beside the 1 s queue: a 1 kHz stream holds 0-2 s of rows (ADR 0001, "Revised")
MAX_LEAD_S = 120.0
WORK_BUDGET_S = 0.04  # block generation per pump round beyond the first block (about 20 blocks at 1 kHz)
ADMISSION_THREADS = 2  # new streams prepared at once (conversion, first block, first queue)
GIL_YIELD_S = 0.001  # the pump hands the GIL to the event loop after this much work (see _work)
# A round whose streams' blocks each cost at most this much CPU (FrameSource.block_cpu_s, a
# stream's cheapest block so far) runs on the event loop,
# between its sends (StreamEngine._work_on_loop); a dearer one in the generation thread. On
# the loop a round pays no GIL hand-over and no thread switch: measured (in process, 300
# streams of the bench's 1 kHz chip scenario, ~0.25 ms blocks) 55-61 against 67-69 us of
# CPU a frame, and the stream bench's p99 at 1,000 streams over 2 workers 9-16 against 19-43 ms
# (docs/adr/0008, "Revised (2026-12-17, fourth)"). A block is never cut, so the loop's sends
# wait for one block at most: this bounds that wait.
INLINE_BLOCK_MAX_S = 0.002
INLINE_SLICE_S = 0.0005  # a round on the loop lets the due frames go out after this much work
# The interpreter's GIL switch interval while a pump runs (Python's default: 5 ms). Every
# socket send releases the GIL; if the generation thread takes it, the event loop waits
# until that thread releases it (a compiled kernel, a yield) or the interval forces it to:
# up to 5 ms per send, thousands of sends a second. Measured (bench_streams, 400 streams on
# one worker): p99 lateness 610 ms at 5 ms, 13-22 ms once the start-up crowd was over at 0.5 ms.
SWITCH_INTERVAL_S = 0.0005
_switch_users: list[float] = []  # the interval before the first running pump set it, per pump


def _tune_switch_interval(on: bool) -> None:
    """SWITCH_INTERVAL_S while any pump of this process runs; the previous value after the
    last one ends (a process-wide setting: batches and tests without streams never see it)."""
    if on:
        _switch_users.append(sys.getswitchinterval())
        sys.setswitchinterval(SWITCH_INTERVAL_S)
    elif _switch_users:
        before = _switch_users.pop()
        if not _switch_users:
            sys.setswitchinterval(before)
# A crowd's admissions allocate its streams' first blocks and queues in the admission
# threads' heaps; once those are framed and sent (within ~2 s) the pages stay with the
# process, free but fragmented. This long after the last admission, the pump hands them
# back (service.memory.release_free_pages).
TRIM_AFTER_ADMISSIONS_S = 3.0
# Rounds on the event loop allocate blocks in the main heap, among the frames queued for up
# to a second: the freed blocks' pages fragment it and stay. While streams run, the pump hands
# free pages back this often too. Measured (bench_streams, 1,000 streams of 60 s over 2
# workers, rounds on the loop): 376-394 kB per stream without it, 278 kB with it (274 kB with
# every round in the generation thread).
TRIM_INTERVAL_S = 5.0
PUMP_TICK_S = 0.05  # a sender with an empty queue looks again this often
PUMP_INTERVAL_S = 0.02  # pump rounds are at least this far apart, unless a queue ran dry
SCAN_INTERVAL_S = 0.5  # every stream is checked for prefetching this often
MIN_LAG_S = 0.1  # a real-time stream may fall at least this far behind before its policy applies
MAX_PAUSE_S = 600.0  # a stream paused longer than this is closed (1008)
HIST_BATCH = 16  # frames' lateness counted locally before it goes to the shared histogram


# ----------------------------------------------------------------------------- generation

class FrameSource:
    """The generation side of one stream: simulation blocks -> wire columns -> frames.

    Used by one thread at a time (the admission thread that starts it, then the pump's).
    """

    def __init__(self, sim: Simulation, columns: Sequence[WireColumn], fmt: FrameFormat,
                 samples_per_frame: int, on_samples: Callable[[float], None]) -> None:
        self.sim = sim
        self.n_samples = sim.n_samples
        self.buffer = FrameBuffer(columns, fmt, samples_per_frame, self.n_samples)
        self.n_frames = self.buffer.n_frames
        self.next_seq = 0
        self.blocks = 0
        self.block_seconds = 0.0  # wall time of the last generated block (for the engine's lead)
        # the least CPU time any of its blocks took (where the pump makes the next one:
        # INLINE_BLOCK_MAX_S): a block's own cost; one made beside busy threads, or the first
        # with its set-up, measures dearer (2-3x under load, measured), and the latest block's
        # time kept rounds in the thread that inflated it
        self.block_cpu_s = math.inf
        self._on_samples = on_samples

    @property
    def exhausted(self) -> bool:
        return self.next_seq >= self.n_frames

    @property
    def generated_all(self) -> bool:
        return self.sim.done

    def rows_ahead(self) -> int:
        return self.buffer.rows

    def generate(self) -> bool:
        """Append the next generation block (its frames encoded); False when the simulation is over."""
        t, c = time.perf_counter(), time.thread_time()
        block = self.sim.read_block()
        if block is None:
            return False
        self.buffer.append(block)
        self.blocks += 1
        self._on_samples(block.n)
        self.block_seconds = time.perf_counter() - t
        self.block_cpu_s = min(self.block_cpu_s, time.thread_time() - c)
        return True

    def prime(self, max_frames: int) -> list[Frame]:
        """The first block and up to ``max_frames`` first frames (admission); a scenario the
        core refuses at its first block (a ValueError: non-finite samples) is a CloseRequest
        naming the part of the scenario at fault."""
        try:
            self.generate()
        except ValueError as exc:
            problem = nest_problem(scenario_problem(block_error(exc)), "/scenario")
            raise CloseRequest.from_problem(problem) from None
        return self.produce(max_frames, 0)

    def produce(self, max_frames: int, skip_until: int, deadline: float = math.inf) -> list[Frame]:
        """Up to ``max_frames`` next frames; frames numbered below ``skip_until`` are passed
        over and do not count. No new block is started after ``deadline``
        (``time.perf_counter``) once one frame was made or skipped: a stream far behind (a long
        skip) gets the rest in later rounds instead of holding the generation thread - and the
        GIL - for seconds."""
        out: list[Frame] = []
        buffer = self.buffer
        moved = False
        while len(out) < max_frames and not self.exhausted:
            if not buffer.frames:
                if moved and time.perf_counter() > deadline:
                    break
                if not self.generate():  # pragma: no cover - n_frames follows n_samples
                    raise RuntimeError(f"the simulation ended before frame {self.next_seq}")
                continue
            frame = buffer.take()
            self.next_seq = frame[0] + 1
            moved = True
            if frame[0] >= skip_until:
                out.append(frame)
        return out


class ScenarioCache:
    """The conversions of the last ``size`` stream scenarios, by document without the seed.

    A crowd of clients starting the same scenario with their own seeds (a test farm, a
    dashboard's viewers) converts it once: conversion is about a fifth of a stream's
    admission (~0.5 of ~2.5 ms measured) and its result, frozen dataclasses the core never
    mutates, is shared by their simulations (docs/adr/0001-blocks-and-randomness.md,
    "Revised"). The seed is the only part of a scenario its conversion does not depend on
    (``unit_seed`` is part of the key). Documents longer than ``max_key_chars`` as JSON (a
    long recorded trajectory) are converted every time, so the keys stay small. Used from
    the admission threads (a lock around the dictionary).
    """

    def __init__(self, size: int = 32, max_key_chars: int = 65536) -> None:
        self.size, self.max_key_chars = size, max_key_chars
        self._items: OrderedDict[str, ConvertedScenario] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0

    def convert(self, scenario: Scenario) -> ConvertedScenario:
        """``service.batch.convert(scenario)``, from the cache when the rest of it was seen."""
        key = scenario.model_dump_json(exclude={"seed"})
        if len(key) > self.max_key_chars:
            return convert(scenario)
        with self._lock:
            conv = self._items.get(key)
            if conv is not None:
                self._items.move_to_end(key)
                self.hits += 1
        if conv is None:
            conv = convert(scenario)  # outside the lock: the other admission thread goes on
            with self._lock:
                self._items[key] = conv
                while len(self._items) > self.size:
                    self._items.popitem(last=False)
        return conv._replace(seed=scenario.seed)


# ------------------------------------------------------------------------------ statistics

class LatenessStats:
    """Counts of lateness in log-spaced bins (20 per decade, 0.1 ms .. 10 s): p50/p99 to 12 %."""

    EDGES = [1e-4 * 10 ** (i / 20) for i in range(101)]

    def __init__(self) -> None:
        self.counts = [0] * (len(self.EDGES) + 1)
        self.n = 0
        self.max = 0.0

    def observe(self, x: float) -> None:
        self.counts[bisect.bisect_left(self.EDGES, x)] += 1
        self.n += 1
        self.max = max(self.max, x)

    def quantile(self, q: float) -> float:
        if not self.n:
            return 0.0
        target, acc = q * self.n, 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= target:
                return self.EDGES[i] if i < len(self.EDGES) else self.max
        return self.max  # pragma: no cover

    def summary(self) -> dict[str, float] | None:
        if not self.n:
            return None
        return {"p50": round(self.quantile(0.5), 6), "p99": round(self.quantile(0.99), 6),
                "max": round(self.max, 6)}


# ---------------------------------------------------------------------------------- stream

@dataclass(frozen=True)
class StreamPlan:
    """What the start message decided (derived, validated)."""

    stream_id: str
    converted: ConvertedScenario
    options: StreamOptions
    columns: tuple[WireColumn, ...]
    n_samples: int
    rate_hz: float
    n_frames: int
    queue_frames: int
    frame_bytes: int  # estimate

    @property
    def realtime(self) -> bool:
        return self.options.pace == "realtime"

    @property
    def speed(self) -> float:
        return self.options.speed if self.realtime else 1.0

    @property
    def frame_period_s(self) -> float:
        """Stream time per full frame."""
        return self.options.samples_per_frame / self.rate_hz

    @property
    def frame_interval_s(self) -> float:
        """Wall time between full frames (real-time pace)."""
        return self.frame_period_s / self.speed

    @property
    def max_lag_s(self) -> float:
        return max(MIN_LAG_S, self.queue_frames * self.frame_interval_s)


SendFn = Callable[[str | bytes], Coroutine[Any, Any, None]]  # the ASGI way: waits for room, raises Gone


class Stream:
    """The loop side of one stream: the bounded queue, the control state, the sender."""

    def __init__(self, plan: StreamPlan, source: FrameSource, send: SendFn, metrics: Metrics,
                 wake_engine: Callable[[Stream, bool], None], dispatcher: Dispatcher | None = None,
                 send_nowait: Callable[[str | bytes], bool] | None = None) -> None:
        self.plan = plan
        self.source = source
        self.capacity = plan.queue_frames
        self.queue: deque[Frame] = deque()
        self._send_raw = send
        self._metrics = metrics
        self._wake_engine = wake_engine
        self._loop = asyncio.get_running_loop()
        self._lock = asyncio.Lock()
        self._waiter: asyncio.Future[None] | None = None
        # worker <-> loop (plain attributes: ints and bools are read whole)
        self.in_flight = False
        self.skip_until = 0
        self.closed = False
        self.failed: BaseException | None = None
        # control
        self.paused = False
        self.stop_requested = False
        self._paused_at = 0.0
        self.paused_total = 0.0
        self.t0 = 0.0
        self.last_sent = 0.0
        # totals
        self.frames_sent = 0
        self.samples_sent = 0
        self.gaps = 0
        self.samples_skipped = 0
        self._expected_seq = 0  # the next frame the client would get without skips
        self.lateness = LatenessStats()
        self.dispatched = 0  # frames the dispatcher sent
        self.sent_by_run = 0  # frames run() sent itself (the slow paths)
        # the dispatcher's side (see Dispatcher): set by run()
        self._dispatcher = dispatcher
        self._send_nowait = send_nowait
        self._parked: asyncio.Future[None] | None = None
        hist = metrics.stream_lateness
        self._hist = hist
        self._counts, self._late_total, self._batched = [0] * len(hist.buckets), 0.0, 0
        self._per_s = plan.rate_hz * plan.speed
        self._hb = plan.options.heartbeat_s
        self._max_lag = plan.max_lag_s
        self._half = self.capacity // 2

    # --- engine side -------------------------------------------------------------------

    def frames_wanted(self) -> int:
        """Frames to top up now (only when the queue is at most half full)."""
        if self.closed or self.in_flight or self.source.exhausted or self.failed is not None:
            return 0
        if len(self.queue) > self.capacity // 2:
            return 0
        return self.capacity - len(self.queue)

    def time_to_dry_s(self) -> float:
        return len(self.queue) * (self.plan.frame_interval_s if self.plan.realtime else 0.0)

    def data_left_s(self) -> float:
        """Wall time the generated but unframed rows last (real time), for prefetching."""
        if self.source.generated_all:
            return math.inf
        rows = self.source.rows_ahead() + len(self.queue) * self.plan.options.samples_per_frame
        return rows / (self.plan.rate_hz * self.plan.speed)

    def deliver(self, frames: list[Frame], error: BaseException | None) -> None:
        if self.closed:
            return
        if error is not None:
            self.failed = error
        self.queue.extend(frames)
        self._wake_waiter()
        if error is not None:
            self._unpark()

    # --- control (receiver side) -------------------------------------------------------

    def _poke(self) -> None:
        self._wake_waiter()
        self._unpark()

    def _wake_waiter(self) -> None:
        """End :meth:`_sleep_until`'s sleep (new frames, a pause, a stop)."""
        if self._waiter is not None:
            _resolve(self._waiter)

    def _unpark(self, exc: BaseException | None = None) -> None:
        """Hand the stream back from the dispatcher to :meth:`run` (with ``exc`` to raise)."""
        fut, self._parked = self._parked, None
        if fut is not None and not fut.done():
            if exc is None:
                fut.set_result(None)
            else:
                fut.set_exception(exc)

    async def pause(self) -> None:
        if not self.paused:
            self.paused = True
            self._paused_at = self._loop.time()
        await self.send_json({"type": "paused", "seq_next": self._seq_next(),
                              "samples_sent": self.samples_sent})

    async def resume(self) -> None:
        if self.paused:
            self.paused_total += self._loop.time() - self._paused_at
            self.paused = False
            self._poke()
        await self.send_json({"type": "resumed", "seq_next": self._seq_next(),
                              "paused_total_s": round(self.paused_total, 6)})

    def stop(self) -> None:
        self.stop_requested = True
        self._poke()

    def _seq_next(self) -> int:
        return self.queue[0][0] if self.queue else self.source.next_seq

    # --- sending ----------------------------------------------------------------------

    async def send_json(self, obj: dict[str, Any]) -> None:
        text = orjson.dumps(obj).decode()
        async with self._lock:
            await self._send_raw(text)
            self.last_sent = self._loop.time()

    async def _sleep_until(self, when: float) -> None:
        """Sleep until ``when`` (loop clock) or a poke (pause, resume, stop, new frames)."""
        fut: asyncio.Future[None] = self._loop.create_future()
        self._waiter = fut
        handle = self._loop.call_at(when, _resolve, fut)
        try:
            await fut
        finally:
            handle.cancel()
            self._waiter = None

    async def _heartbeat_if_due(self) -> None:
        if self._loop.time() >= self.last_sent + self.plan.options.heartbeat_s:
            await self.send_json({"type": "heartbeat", "seq_next": self._seq_next(),
                                  "samples_sent": self.samples_sent, "paused": self.paused,
                                  "stream_time_s": round(self.samples_sent / self.plan.rate_hz, 9)})

    def deadline(self, frame: Frame) -> float:
        p = self.plan
        return self.t0 + self.paused_total + (frame[1] + frame[2]) / (p.rate_hz * p.speed)

    async def _next_frame(self) -> Frame | None:
        while not self.queue:
            if self.failed is not None:
                raise self.failed
            if self.stop_requested or (not self.in_flight and self.source.exhausted):
                return None
            self._wake_engine(self, True)
            await self._sleep_until(self._loop.time() + min(PUMP_TICK_S, self.plan.options.heartbeat_s))
            await self._heartbeat_if_due()
        return self.queue[0]

    async def _wait_for(self, frame: Frame) -> bool:
        """Until the frame's deadline, while paused, heartbeats; False if stopped."""
        hb = self.plan.options.heartbeat_s
        while not self.stop_requested:
            now = self._loop.time()
            if self.paused:
                held = now - self._paused_at
                if held > MAX_PAUSE_S:  # a paused stream holds a slot: not for ever
                    why = f"paused for more than {MAX_PAUSE_S:g} s"
                    raise CloseRequest(POLICY, why, ProblemError(400, "paused-too-long", why))
                await self._sleep_until(now + min(hb, MAX_PAUSE_S - held + 0.001))
            else:
                due = self.deadline(frame) if self.plan.realtime else now
                if now >= due:
                    return True
                await self._sleep_until(min(due, self.last_sent + hb))
            await self._heartbeat_if_due()
        return False

    async def _report_gap(self, upto_seq: int, upto_sample: int) -> None:
        """Frames ``expected .. upto_seq - 1`` were skipped: say so (one ``gap`` message)."""
        a = self._expected_seq
        if upto_seq <= a:
            return
        first = a * self.plan.options.samples_per_frame
        n = upto_sample - first
        self._expected_seq = upto_seq
        self.gaps += 1
        self.samples_skipped += n
        self._metrics.stream_skipped.inc(n)
        await self.send_json({"type": "gap", "first_seq": a, "last_seq": upto_seq - 1, "first_sample": first,
                              "n_samples": n, "reason": "the client fell more than max_lag_s behind"})

    def _account(self, seq: int, n: int, late: float | None) -> None:
        """Frame ``seq`` (``n`` samples) sent ``late`` s after its deadline (``None``: a stream
        paced ``max``, which has none): lateness (to the app's histogram in batches of
        ``HIST_BATCH``), the stream's totals, and the engine asked for frames once the queue
        is half empty."""
        if late is not None:
            if late < 0.0:
                late = 0.0
            self._counts[bisect.bisect_left(self._hist.buckets, late)] += 1
            self._late_total += late
            self._batched += 1
            if self._batched >= HIST_BATCH:
                self._flush_lateness()
            self.lateness.observe(late)
        self._expected_seq = seq + 1
        self.frames_sent += 1
        self.samples_sent += n
        if len(self.queue) <= self._half:
            self._wake_engine(self, not self.queue)

    def _flush_lateness(self) -> None:
        if self._batched:
            self._hist.add_counts(self._counts, self._late_total)
            self._counts, self._late_total, self._batched = [0] * len(self._hist.buckets), 0.0, 0

    def dispatch(self, now: float) -> float | None:
        """The dispatcher's turn (the common path of :meth:`run`, for a parked stream): send
        every frame at the head of the queue that is due at ``now``, and return when the next
        one is due; or hand the stream back to :meth:`run` (``None``) as soon as anything is
        not the common case: an empty queue, a pause or stop, a skip, a gap to report, a
        frame more than ``max_lag_s`` late, a heartbeat due first, a control message being
        sent, a send that has to wait for the socket, or an error."""
        q = self.queue
        loop = self._loop
        send_nowait = self._send_nowait
        assert send_nowait is not None  # run() parks only with one
        while True:
            if not q or self.paused or self.stop_requested or self.closed or self._lock.locked():
                self._unpark()
                return None
            seq, first, n, payload = q[0]
            due = self.t0 + self.paused_total + (first + n) / self._per_s
            if due > now:
                if due > self.last_sent + self._hb:  # a heartbeat goes first: run()'s slow path
                    self._unpark()
                    return None
                return due
            if seq < self.skip_until or seq != self._expected_seq or now - due > self._max_lag:
                self._unpark()
                return None
            if not send_nowait(payload):  # the socket is full, or closed: run() sends it the ASGI way
                self._unpark()
                return None
            q.popleft()
            now = loop.time()
            self.last_sent = now
            self.dispatched += 1
            self._account(seq, n, now - due)

    async def _park(self, due: float) -> None:
        """Leave the stream's sending to the dispatcher from ``due`` on, until it hands it back."""
        assert self._dispatcher is not None
        fut = self._dispatcher.park(self, due)
        self._parked = fut
        try:
            await fut
        finally:
            self._parked = None

    async def run(self) -> str:
        """Send every frame on schedule; returns the end reason ('complete' or 'stopped').
        Raises :class:`~service.ws.common.CloseRequest` for policy 'close'.

        The common case - a frame queued, not paused, its deadline before the next heartbeat
        - is the dispatcher's (:meth:`dispatch`): this coroutine parks until the dispatcher
        hands the stream back, and takes every other case itself."""
        p = self.plan
        f = p.options.samples_per_frame
        realtime = p.realtime
        per_s = self._per_s
        max_lag = self._max_lag
        hb = self._hb
        loop = self._loop
        q = self.queue
        dispatcher = self._dispatcher if realtime and self._send_nowait is not None else None
        self.t0 = self.last_sent = loop.time()
        try:
            while True:
                frame = q[0] if q else await self._next_frame()
                if frame is None:
                    break
                seq, first, n, payload = frame
                if seq < self.skip_until:
                    q.popleft()
                    continue
                due = 0.0
                if realtime:
                    due = self.t0 + self.paused_total + (first + n) / per_s
                    if not self.paused and loop.time() < due <= self.last_sent + hb:
                        if (dispatcher is not None and seq == self._expected_seq and not self.stop_requested
                                and not self._lock.locked()):
                            await self._park(due)
                            continue  # the dispatcher sent what it could: look again
                        await self._sleep_until(due)
                    due = self.t0 + self.paused_total + (first + n) / per_s
                if self.paused or self.stop_requested or (realtime and loop.time() < due):
                    if not await self._wait_for(frame):
                        break
                    continue  # re-read the queue head: a pause may have let the pump skip it
                if realtime:
                    late = loop.time() - due
                    if late > max_lag:
                        if p.options.policy == "close":
                            why = (f"the client is {late:.3f} s behind; the queue holds {max_lag:.3f} s "
                                   "(policy 'close')")
                            raise CloseRequest(POLICY, why, ProblemError(400, "client-too-slow", why))
                        target = skip_target(seq, loop.time() - self.t0 - self.paused_total, per_s, f,
                                             p.n_frames)
                        if target > seq:
                            self.skip_until = target
                            continue  # the frame (and every other one before skip_until) goes next turn
                        # the last frame is never skipped: it goes now, late (nothing is left to skip;
                        # looping back to it again would spin on the event loop for ever)
                if seq != self._expected_seq:
                    await self._report_gap(seq, first)
                async with self._lock:
                    if self.paused:  # paused while we waited for the lock: send after resume
                        continue
                    q.popleft()
                    await self._send_raw(payload)
                    now = loop.time()
                    self.last_sent = now
                self.sent_by_run += 1
                self._account(seq, n, now - due if realtime else None)
        finally:
            self._flush_lateness()
        if self.stop_requested and self._expected_seq < p.n_frames:
            return "stopped"
        await self._report_gap(p.n_frames, p.n_samples)  # skip_until < n_frames: normally nothing
        return "complete"

    def end_message(self, reason: str) -> dict[str, Any]:
        return {"type": "end", "reason": reason, "stream_id": self.plan.stream_id,
                "n_samples": self.plan.n_samples, "frames_sent": self.frames_sent,
                "samples_sent": self.samples_sent, "gaps": self.gaps, "samples_skipped": self.samples_skipped,
                "elapsed_s": round(self._loop.time() - self.t0, 6),
                "paused_total_s": round(self.paused_total, 6),
                "lateness_s": self.lateness.summary()}


def skip_target(seq: int, elapsed_s: float, samples_per_s: float, samples_per_frame: int,
                n_frames: int) -> int:
    """The first frame a real-time stream sends after falling behind at frame ``seq``,
    ``elapsed_s`` (stream clock, pauses excluded) after its start: the frame due now, and
    never past the last one (which is always sent, so a client sees the stream end). A
    result equal to ``seq`` means there is nothing to skip: send ``seq`` (late)."""
    due_seq = int(elapsed_s * samples_per_s // samples_per_frame) - 1
    return max(seq, min(n_frames - 1, max(seq + 1, due_seq)))


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


class Dispatcher:
    """One timer for every parked stream of an event loop: at each deadline it sends the due
    frames of every stream due, one after the other (:meth:`Stream.dispatch`), so a frame
    costs no task wake-up of its own (a coroutine per stream sleeping to each frame's deadline
    did: measured, see the module doc). Streams are kept in a heap by their next deadline;
    an entry whose stream was handed back since (its park future is done) is dropped when it
    comes up."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._heap: list[tuple[float, int, Stream, asyncio.Future[None]]] = []
        self._order = itertools.count()
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at = math.inf

    def park(self, stream: Stream, due: float) -> asyncio.Future[None]:
        """Take over ``stream`` from ``due`` on; the future is done when it is handed back."""
        fut: asyncio.Future[None] = self._loop.create_future()
        heapq.heappush(self._heap, (due, next(self._order), stream, fut))
        if due < self._timer_at:
            self._arm(due)
        return fut

    def _arm(self, when: float) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._timer_at = when
        self._timer = self._loop.call_at(when, self._run)

    def _run(self) -> None:
        self._timer, self._timer_at = None, math.inf
        heap, loop = self._heap, self._loop
        now = loop.time()
        while heap and heap[0][0] <= now:
            _, _, stream, fut = heapq.heappop(heap)
            if fut.done() or stream._parked is not fut:
                continue
            try:
                nxt = stream.dispatch(now)
            except BaseException as exc:  # a bug: that stream's run() raises it, the others go on
                stream._unpark(exc)
                nxt = None
            if nxt is not None:
                heapq.heappush(heap, (nxt, next(self._order), stream, fut))
            now = loop.time()
        if heap:
            self._arm(heap[0][0])


# ---------------------------------------------------------------------------------- engine

TOPUP, PREFETCH = 0, 2
Job = tuple[Stream, int, int]  # (stream, kind, frames wanted)
Result = tuple[Stream, int, list[Frame], BaseException | None]  # kind -1: postponed


class StreamEngine:
    """Generation for every stream of one app, in one worker thread (see the module doc)."""

    def __init__(self, metrics: Metrics) -> None:
        self.metrics = metrics
        self.scenarios = ScenarioCache()  # conversions shared by a crowd's start messages
        self._streams: set[Stream] = set()
        self._pump: asyncio.Task[None] | None = None
        self._wake: asyncio.Event | None = None
        self._wake_urgent: asyncio.Event | None = None
        self._limiter: anyio.CapacityLimiter | None = None
        self._admission: anyio.CapacityLimiter | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._dispatcher: Dispatcher | None = None
        self._block_s = 0.0  # running mean of a block's generation time
        self._dirty: set[Stream] = set()  # streams that asked for work since the last round
        self._urgent = False  # one of them has an empty queue
        self._admitted = 0  # admissions since the heap was last trimmed
        self._last_admission = 0.0  # loop time
        self._last_trim = 0.0  # loop time of the pump's last release_free_pages
        self.trims = 0
        self.rounds_on_loop = 0  # pump rounds run on the event loop / in the generation thread
        self.rounds_in_thread = 0

    @property
    def active(self) -> int:
        return len(self._streams)

    def _bind(self) -> asyncio.AbstractEventLoop:
        loop = asyncio.get_running_loop()
        if self._loop is not loop:  # a new event loop (tests may start several)
            self._loop = loop
            self._wake = asyncio.Event()
            self._wake_urgent = asyncio.Event()
            self._limiter = anyio.CapacityLimiter(1)
            self._admission = anyio.CapacityLimiter(ADMISSION_THREADS)
            self._dispatcher = Dispatcher(loop)
            self._pump = None
        return loop

    def dispatcher(self) -> Dispatcher:
        """The frame dispatcher of the running event loop (its streams' common-case sends)."""
        self._bind()
        assert self._dispatcher is not None
        return self._dispatcher

    async def admit(self, fn: Callable[[], Any]) -> Any:
        """Run a stream's admission (:func:`admit_stream`: conversion, first block, first
        queue) in one of the admission threads, beside the generation thread."""
        loop = self._bind()
        assert self._admission is not None
        try:
            return await anyio.to_thread.run_sync(fn, limiter=self._admission)
        finally:
            self._admitted += 1
            self._last_admission = loop.time()

    def request(self, stream: Stream, urgent: bool = False) -> None:
        """A stream wants frames (its queue is half empty; ``urgent``: empty)."""
        self._dirty.add(stream)
        if self._wake is not None:
            self._wake.set()
        if urgent:
            self._urgent = True
            if self._wake_urgent is not None:
                self._wake_urgent.set()

    def start(self, stream: Stream, first_frames: list[Frame]) -> None:
        """Register an admitted stream (its first block made, ``first_frames`` queued) with
        the pump, which keeps its queue and blocks coming from now on."""
        loop = self._bind()
        stream.deliver(first_frames, None)
        self._streams.add(stream)
        if self._pump is None or self._pump.done():
            # short from the moment a stream is registered, before its start message leaves
            # (set in the task, it waited for the task's first step); back when the task is done,
            # however it ends (a task cancelled before it ran never reaches a finally)
            _tune_switch_interval(True)
            self._pump = loop.create_task(self._run_pump(), name="imutwin-stream-pump")
            self._pump.add_done_callback(self._pump_ended)
        self.request(stream)

    def _pump_ended(self, task: asyncio.Task[None]) -> None:
        """The switch interval back; a pump that died (a bug) must not leave streams waiting:
        they fail (1011)."""
        _tune_switch_interval(False)
        if task.cancelled() or task.exception() is None:
            return
        exc = task.exception()
        log.error("the stream pump failed", exc_info=exc)
        for s in list(self._streams):
            s.deliver([], RuntimeError("the stream generator failed"))
            s.failed = s.failed or RuntimeError("the stream generator failed")

    def remove(self, stream: Stream) -> None:
        stream.closed = True
        self._streams.discard(stream)
        self._dirty.discard(stream)
        stream.queue.clear()

    def lead_s(self) -> float:
        return min(MAX_LEAD_S, max(MIN_LEAD_S, 2.0 * self._block_s * len(self._streams)))

    def _plan(self, candidates: set[Stream]) -> tuple[list[Job], list[Job]]:
        lead = self.lead_s()
        topups: list[Job] = []
        blocks: list[Job] = []
        for s in candidates:
            if s.closed:
                continue
            if s.in_flight:  # busy in the round that just ended? look again next round
                self._dirty.add(s)
                continue
            want = s.frames_wanted()
            if want:
                topups.append((s, TOPUP, want))
            if not s.source.generated_all and s.data_left_s() < lead:
                blocks.append((s, PREFETCH, 0))
        topups.sort(key=lambda j: j[0].time_to_dry_s())
        blocks.sort(key=lambda j: j[0].data_left_s())
        return topups, blocks

    def _jobs(self, topups: list[Job], blocks: list[Job], topup_budget_s: float) -> Iterator[Result]:
        """One pump round's work, job by job: every top-up (a stream far behind skips through
        blocks for ``topup_budget_s`` at most, the rest in later rounds), then next blocks
        ahead of need, in order of need, for about WORK_BUDGET_S (the rest postponed: kind
        -1). Driven in the generation thread (:meth:`_work`) or on the event loop
        (:meth:`_work_on_loop`)."""
        for s, kind, want in topups:
            if s.closed:  # the client left while the round was planned
                continue
            try:
                deadline = time.perf_counter() + topup_budget_s
                yield s, kind, s.source.produce(want, s.skip_until, deadline), None
            except Exception as exc:  # a bug or a core failure: that stream closes with 1011
                log.exception("stream %s: generation failed", s.plan.stream_id)
                yield s, kind, [], exc
        end = time.perf_counter() + WORK_BUDGET_S
        for i, (s, kind, _) in enumerate(blocks):
            if i and time.perf_counter() > end:
                for later, _, _ in blocks[i:]:  # not this round: the next
                    yield later, -1, [], None
                return
            if s.closed:
                continue
            try:
                s.source.generate()
                self._block_s = (0.8 * self._block_s + 0.2 * s.source.block_seconds if self._block_s
                                 else s.source.block_seconds)
                result: Result = (s, kind, [], None)
            except ValueError as exc:  # the core refused a later block (non-finite samples)
                problem = nest_problem(scenario_problem(block_error(exc)), "/scenario")
                result = (s, kind, [], CloseRequest.from_problem(problem))
            except Exception as exc:
                log.exception("stream %s: generation failed", s.plan.stream_id)
                result = (s, kind, [], exc)
            yield result

    def _work(self, topups: list[Job], blocks: list[Job]) -> list[Result]:
        """A round in the generation thread."""
        out: list[Result] = []
        # the GIL goes back to the event loop after every GIL_YIELD_S of work (no convoy), not
        # after every stream: each hand-over can cost the pump up to the loop's switch interval
        # (5 ms), and 500 streams' top-ups a second would spend seconds a second waiting
        yielded = time.perf_counter()
        for result in self._jobs(topups, blocks, WORK_BUDGET_S):
            out.append(result)
            if time.perf_counter() - yielded >= GIL_YIELD_S:
                time.sleep(0)
                yielded = time.perf_counter()
        return out

    async def _work_on_loop(self, topups: list[Job], blocks: list[Job]) -> list[Result]:
        """A round on the event loop: the due frames go out (the dispatcher's timer, the
        streams' coroutines) after every INLINE_SLICE_S of work, between jobs."""
        out: list[Result] = []
        sliced = time.perf_counter()
        for result in self._jobs(topups, blocks, INLINE_SLICE_S):
            out.append(result)
            if time.perf_counter() - sliced >= INLINE_SLICE_S:
                await asyncio.sleep(0)
                sliced = time.perf_counter()
        return out

    @staticmethod
    def _on_loop(jobs: list[Job]) -> bool:
        """Whether a round's jobs are cheap enough for the event loop: every stream's blocks
        cost at most INLINE_BLOCK_MAX_S of CPU (its cheapest so far; a top-up may have to
        make one)."""
        return all(s.source.block_cpu_s <= INLINE_BLOCK_MAX_S for s, _, _ in jobs)

    async def _run_pump(self) -> None:
        """Rounds at most every PUMP_INTERVAL_S (sooner when a queue ran dry), over the
        streams that asked since the last one, and every SCAN_INTERVAL_S over all of them."""
        assert self._wake is not None and self._wake_urgent is not None and self._loop is not None
        wake, urgent, loop, limiter = self._wake, self._wake_urgent, self._loop, self._limiter
        await self._rounds(wake, urgent, loop, limiter)

    async def _rounds(self, wake: asyncio.Event, urgent: asyncio.Event, loop: asyncio.AbstractEventLoop,
                      limiter: anyio.CapacityLimiter | None) -> None:
        last_scan = -math.inf
        self._last_trim = loop.time()
        while self._streams:
            t_round = loop.time()
            wake.clear()
            urgent.clear()
            if t_round - last_scan >= SCAN_INTERVAL_S:
                candidates, last_scan = set(self._streams), t_round
            else:
                candidates = self._dirty
            self._dirty, self._urgent = set(), False
            topups, blocks = self._plan(candidates)
            jobs = topups + blocks
            if jobs:
                for s, _, _ in jobs:
                    s.in_flight = True
                try:
                    if self._on_loop(jobs):
                        self.rounds_on_loop += 1
                        results = await self._work_on_loop(topups, blocks)
                    else:
                        self.rounds_in_thread += 1
                        results = await anyio.to_thread.run_sync(self._work, topups, blocks, limiter=limiter)
                finally:
                    for s, _, _ in jobs:
                        s.in_flight = False
                for s, kind, frames, err in results:
                    if kind < 0:
                        self._dirty.add(s)
                    else:
                        s.deliver(frames, err)
            if self._urgent:
                continue
            now = loop.time()
            if ((self._admitted and now - self._last_admission > TRIM_AFTER_ADMISSIONS_S)
                    or now - self._last_trim > TRIM_INTERVAL_S):
                self._admitted, self._last_trim = 0, now
                self.trims += 1
                await anyio.to_thread.run_sync(release_free_pages, limiter=limiter)
            pause = t_round + PUMP_INTERVAL_S - loop.time()  # rounds gather requests ...
            if pause > 0:
                with anyio.move_on_after(pause):
                    await urgent.wait()  # ... unless a queue ran dry
            if not (self._dirty or self._urgent or blocks):  # idle: until a request or the next scan
                pause = last_scan + SCAN_INTERVAL_S - loop.time()
                if pause > 0:
                    with anyio.move_on_after(pause):
                        await wake.wait()
