"""WebSocket streams in crowds: time to start, steady-state lateness, loss and memory per stream
(figures printed next to their targets, not asserted).

The server is ``imutwin serve`` in a subprocess (``--workers N`` passed through: the server
``uvicorn_options(settings)`` builds, guarded protocol and all), with the stream limits raised
for the run through ``IMUTWIN_*``. The clients run in ``--client-procs`` processes of their
own, so the client script is not what limits 1,000 streams; everything is on this machine, on
127.0.0.1. The clients are measuring equipment on the cores they measure (in a deployment
they are on other machines), so each process is one thread running a ``select.epoll`` loop
over non-blocking sockets with our lean WebSocket client (bench/ws_client.py: frames parsed
where they lie as bytes arrive, of a binary frame only its header read; ``stream_clients``).
Against the floor (2 workers, alternating runs, 2026-12-17 07:45-07:49, load 0.6-2.0) it took
16-18 us of CPU per 2,832-byte frame (11-13 us of it user time) where the same client on
asyncio (an ``asyncio.Protocol``) took 34-45 us (20-25 us user) at 300 streams of 15 s, 20
against 41 us at 500 streams of 20 s, 17 against 37 us at 1,000 streams of 15 s (0.34 against
0.74 ms per stream-second: a third of a core for the 1,000-stream target's clients, not three
quarters); the ``websockets`` client took 51-64 us. The floor of such a client, in the same
sitting: a do-nothing epoll loop receiving the same frames 11-12 us, the same loop running
``FrameReader`` 12-14 us; the rest is the kernel's receive. Their CPU is printed beside the
server's. Phases, each printed as it ends:

1. **idle**: ``--idle-starts`` streams started one after another on the idle server: time from
   sending ``start`` to the ``start`` message (target <= 100 ms);
2. **crowd**: ``--crowd`` clients connect, then send ``start`` at the same instant: the same
   time to start, p50/p99/max (target p99 <= 1 s), and every sample of their short streams;
3. **steady state**: ``--clients`` streams of ``--duration`` s (long enough for many
   generation blocks each: 2 048 samples, 2 s at 1 kHz) started together, on a fresh server;
   lateness p50/p99/max over the window in which every stream was open, from ``SETTLE_S``
   after the last start (the crowd's start-up is the time to start's figure; a line of p99
   per tenth of the whole window shows it too), samples lost (over the whole run), server
   CPU (of a core, and per stream-second delivered: the server's CPU time over the run over
   the samples received / 1 kHz, the figure that says how many streams a core holds; it
   counts what skipped frames cost, so a run that loses samples shows it higher), and the
   server's memory per stream (RSS of the server's process tree, median over that
   window, minus its RSS before the streams, divided by the streams);
4. the **floor**: the same clients against a raw ASGI app under uvicorn with the service's
   WebSocket protocol and options (``--workers N`` too) sending a prebuilt binary frame of the
   same size on the same schedule, written the way the engine writes (``send_nowait``): no
   framework, no generation. What uvicorn, the kernel, these clients and this machine allow now; the
   engine's figures are printed as ratios to it (target: p99 <= 2x the floor, zero lost).

Lateness is measured by the client: arrival minus the frame's deadline ``t0 + (first_sample +
n) / rate``, ``t0`` the arrival of the ``start`` message; an arrival is one ``time.monotonic()``
per ``recv``, shared by every message its bytes complete (not when a task got round to the
message: the ``websockets`` client's ``t0`` came late when a crowd started, and its floor
lateness read p50 -15 and -17 ms in two of five runs). Lost: expected minus received (gaps,
and what had not arrived ``RUN_SLACK_S`` after the streams should have ended). The machine's
scheduling noise (how late a 1 ms sleep wakes in a lone thread) and the load average are
printed first and last: on a shared machine they bound every figure.

The target run (issue 10; the lead's command, ~4 minutes on a quiet machine)::

    python bench/bench_streams.py --workers 2 --clients 1000 --duration 60

``--quick`` (200 clients, 20 s, 1 worker) for development; ``--workers 1 --clients K`` to see
what one worker holds (the ``max_streams`` default follows it, docs/api.md).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import multiprocessing as mp
import os
import resource
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
from ws_client import CLOSE_TIMEOUT_S, OP_BINARY, Connection

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_1K: dict[str, Any] = {
    # a typical driver setting: DLPF_CFG 3 (44 Hz), SMPLRT_DIV 0 -> 1 kHz
    "version": 1, "duration_s": 60.0, "seed": 0, "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 0}},
    "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 10.0}},
}
FRAME_SAMPLES = 50  # 50 ms frames at 1 kHz
RUN_SLACK_S = 60.0  # a run ends this long after its streams should have: later samples count as lost
STARTUP_S = 60.0  # a server's start (imports, numba cache, workers) on a busy machine
OPEN_TIMEOUT_S = 60.0  # the TCP connect, then the handshake, each: a crowd connecting to a busy server
RAMP_BATCH, RAMP_S = 50, 0.05  # a client process opens 50 connections per 50 ms: no SYN burst
RECV_BYTES = 262_144  # one recv_into: a few dozen 2.8 kB frames at most under load
TICK_S = 0.1  # the client loop's longest sleep: how often it looks at its deadlines
# One epoll client process holds 500 streams of 20 frames/s at ~0.2 of a core (~21 us a frame),
# far from its own limit; every further process is one more runnable process on the cores the
# server is measured on. Measured (1,000 streams over 2 workers, 40 s, 2026-12-17 10:00-10:20):
# 5 processes (one per 200) took 0.56 ms of client CPU per stream-second and the engine's p99
# was 26-683 ms; 2 processes 0.42-0.46 ms and 14-43 ms; the floor's p99 2.9 and 3.2 ms.
STREAMS_PER_CLIENT_PROC = 500
SETTLE_S = 5.0  # the steady state starts this long after the last stream started (its start-up
# transient shows in the time to start and in the per-tenth p99 line, which cover it)


# ------------------------------------------------------------------------------ the floor

def floor_app() -> Any:
    """No framework, no generation: a raw ASGI app sending a prebuilt binary frame of the
    stream's size on the stream's schedule (one task per connection); ``uvicorn --factory``.
    Each frame is written the way the service's dispatcher writes it, through the server's
    ``imutwin.send_nowait`` (service/ws/protocol.py), and the ASGI way only when that refuses
    (a full socket): the floor's send path is the engine's."""
    sys.path.insert(0, str(ROOT))
    from service.ws.common import SEND_NOWAIT
    from service.ws.frames import HEADER, MAGIC

    async def app(scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] == "lifespan":
            while True:
                m = await receive()
                await send({"type": m["type"] + ".complete"})
                if m["type"] == "lifespan.shutdown":
                    return
        await receive()
        await send({"type": "websocket.accept"})
        nowait = scope["extensions"][SEND_NOWAIT]["send"]
        doc = json.loads((await receive())["text"])
        f = doc["options"]["samples_per_frame"]
        rate = 1000.0  # the bench's scenario
        n_samples = int(doc["scenario"]["duration_s"] * rate)
        body = bytes(f * 7 * 8)  # 7 float64 columns, as the service's si fields
        await send({"type": "websocket.send", "text": json.dumps(
            {"type": "start", "output_rate_hz": rate, "n_samples": n_samples})})
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        for k in range(n_samples // f):
            await asyncio.sleep(max(0.0, t0 + (k + 1) * f / rate - loop.time()))
            frame = HEADER.pack(MAGIC, 1, 0, 32, k, f, k * f, 127, len(body)) + body
            if not nowait(frame):
                await send({"type": "websocket.send", "bytes": frame})
        await send({"type": "websocket.send", "text": '{"type": "end"}'})
        await send({"type": "websocket.close", "code": 1000})

    return app


def serve_floor(port: int, workers: int) -> None:
    """The floor app under uvicorn with the service's WebSocket protocol and options
    (service/ws/server.py ``uvicorn_ws_options``), ``workers`` processes."""
    import uvicorn

    from service.settings import Settings
    from service.ws.server import uvicorn_ws_options

    uvicorn.run("bench_streams:floor_app", factory=True, app_dir=str(ROOT / "bench"), host="127.0.0.1",
                port=port, workers=workers, log_level="warning", **uvicorn_ws_options(Settings()))


def machine_jitter(seconds: float = 5.0) -> str:
    """How late a 1 ms sleep wakes up on this machine now (no network, one thread)."""
    over = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t = time.monotonic()
        time.sleep(0.001)
        over.append(time.monotonic() - t - 0.001)
    o = np.asarray(over) * 1e3
    return (f"a 1 ms sleep overshoots p50 {np.percentile(o, 50):.2f} ms, p99 {np.percentile(o, 99):.1f} ms, "
            f"max {o.max():.0f} ms; {(o > 50).sum()} stalls > 50 ms in {seconds:g} s")


# ----------------------------------------------------------------------------- the servers

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (uvicorn's supervisor and its workers)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            children.setdefault(ppid, []).append(int(d))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


class Server:
    """``imutwin serve`` (impl ``engine``) or the floor app under uvicorn (:func:`serve_floor`),
    ``workers`` processes."""

    def __init__(self, impl: str, workers: int, max_streams: int) -> None:
        self.port = _free_port()
        env = {**os.environ, "PYTHONPATH": str(ROOT), "IMUTWIN_LOG_LEVEL": "warning",
               "IMUTWIN_MAX_STREAMS": str(max_streams), "IMUTWIN_MAX_STREAMS_PER_CLIENT": str(max_streams),
               "IMUTWIN_MAX_CONNECTIONS": str(max_streams + 100), "IMUTWIN_MAX_STREAM_DURATION_S": "3600"}
        w = ["--workers", str(workers)] if workers != 1 else []  # 1: also before `serve --workers` exists
        if impl == "engine":
            cmd = [sys.executable, "-m", "service.cli", "serve", "--port", str(self.port), *w]
        else:
            cmd = [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT / 'bench')!r}); "
                   f"import bench_streams; bench_streams.serve_floor({self.port}, {workers})"]
        self.proc = subprocess.Popen(cmd, env=env, cwd=ROOT)
        deadline = time.monotonic() + STARTUP_S
        path = "/readyz" if impl == "engine" else None
        while not self._up(path):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{impl} server did not start")
            time.sleep(0.2)
        time.sleep(1.0 if workers > 1 else 0.2)  # every worker up (readyz answers from the first)

    def _up(self, path: str | None) -> bool:
        try:
            with socket.create_connection(("127.0.0.1", self.port), timeout=1.0) as s:
                if path is None:
                    return True
                s.sendall(f"GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode())
                return s.recv(64).startswith(b"HTTP/1.1 200")
        except OSError:
            return False

    def rss_bytes(self) -> int:
        total = 0
        for p in _tree(self.proc.pid):
            try:
                with open(f"/proc/{p}/statm") as f:
                    total += int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
            except OSError:
                pass
        return total

    def cpu_s(self) -> float:
        total = 0.0
        for p in _tree(self.proc.pid):
            try:
                with open(f"/proc/{p}/stat") as f:
                    parts = f.read().rsplit(")", 1)[1].split()
                total += (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")
            except OSError:
                pass
        return total

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)


# ----------------------------------------------------------------------------- the clients

@dataclass
class ClientResult:
    t_sent: float = math.nan  # the start message sent
    t_start: float = math.nan  # the start message's answer arrived
    t_end: float = math.nan
    expected: int = 0
    received: int = 0
    gaps: int = 0
    arrivals: Any = None  # (frames,) monotonic arrival times
    lateness: Any = None  # (frames,) seconds
    error: str | None = None


class Recorder:
    """One stream's messages into its ``ClientResult`` (pure: fed ``(opcode, value, arrival)``).

    The first message must be ``start`` (its arrival is ``t0``); a binary frame is read by its
    header only (magic, ``n``, ``first_sample``: service/ws/frames.py HEADER) and counts ``n``
    samples, arriving ``arrival - t0 - (first_sample + n) / rate`` late; ``gap`` messages are
    counted; ``end`` sets ``ended``. ``finish`` stores the arrays and ``t_end``.
    """

    _HDR = struct.Struct("<IIQ")  # seq, n, first_sample at offset 8 (service/ws/frames.py HEADER)

    def __init__(self, res: ClientResult) -> None:
        self.res = res
        self.ended = False
        self._t0 = self._per_s = math.nan
        self._arrivals: list[float] = []
        self._late: list[float] = []

    def message(self, op: int, m: Any, now: float) -> None:
        if op == OP_BINARY and m[:4] == b"IMUF":
            _, k, first = self._HDR.unpack_from(m, 8)
            self.res.received += k
            self._arrivals.append(now)
            self._late.append(now - self._t0 - (first + k) / self._per_s)
            return
        d = json.loads(m)
        if math.isnan(self._t0):
            if d.get("type") != "start":
                raise RuntimeError(f"no start message: {d}")
            self._t0 = self.res.t_start = now
            self.res.expected = d["n_samples"]
            self._per_s = d["output_rate_hz"]
        elif d["type"] == "gap":
            self.res.gaps += 1
        elif d["type"] == "end":
            self.ended = True

    def finish(self, now: float) -> None:
        self.res.t_end = now
        self.res.arrivals = np.asarray(self._arrivals)
        self.res.lateness = np.asarray(self._late, dtype=np.float32)


def stream_clients(url: str, docs: list[dict[str, Any]], conn: Any, timeout_s: float) -> list[ClientResult]:
    """Every doc as one stream from this thread: one ``select.epoll`` loop over non-blocking
    sockets (bench/ws_client.py ``Connection``), no event loop.

    Connect and handshake every stream (``RAMP_BATCH`` new connections per ``RAMP_S``: the
    server never sees one SYN burst; each step within ``OPEN_TIMEOUT_S``; a failure is that
    stream's error), ``conn.send("connected")``, take the go time from ``conn.recv()`` (the
    sockets served meanwhile), send every ``start`` at it. Then: ``recv_into`` one shared
    buffer, one ``time.monotonic()`` per ``recv`` for every message it completes; on ``end`` a
    close, on the server's close an echo (and an error if it came before ``end``), then the
    server's TCP close awaited for ``CLOSE_TIMEOUT_S``; an EOF or reset before ``end`` is an
    error naming it. What arrived ``timeout_s`` after the go time counts; every socket closed.
    """
    u = urlsplit(url)
    host, port, path = u.hostname or "127.0.0.1", u.port or 80, u.path or "/"
    n = len(docs)
    results = [ClientResult() for _ in docs]
    recs = [Recorder(r) for r in results]
    texts = [json.dumps(d) for d in docs]
    conns: dict[int, Connection] = {}  # stream index -> its live connection
    by_fd: dict[int, int] = {}  # socket fd -> stream index
    deadlines: dict[int, float] = {}  # stream index -> when its connect, handshake or close gives up
    opening: set[int] = set()
    buf = bytearray(RECV_BYTES)
    view = memoryview(buf)
    ep = select.epoll()
    pipe_fd = conn.fileno()
    go: list[float] = []

    def drop(i: int, now: float, error: BaseException | None = None) -> None:
        if error is not None and results[i].error is None and not recs[i].ended:
            results[i].error = f"{type(error).__name__}: {error}"
        c = conns.pop(i)
        by_fd.pop(c.fileno(), None)
        ep.unregister(c.fileno())
        c.sock.close()
        opening.discard(i)
        deadlines.pop(i, None)
        recs[i].finish(now)

    def on_event(i: int, now: float) -> None:
        c = conns[i]
        if not c.handshake_sent:  # writable: the connect is done
            c.send_handshake()
            ep.modify(c.fileno(), select.EPOLLIN)
            deadlines[i] = now + OPEN_TIMEOUT_S
            return
        got = c.sock.recv_into(buf)
        if got == 0:
            if recs[i].ended or c.close_received:
                drop(i, now)
                return
            raise ConnectionError("the server closed TCP before the end")
        for op, m in c.receive(view[:got]):
            recs[i].message(op, m, now)
        if c.opened and i in opening:
            opening.discard(i)
            deadlines.pop(i, None)
        if c.close_received and not recs[i].ended and results[i].error is None:
            results[i].error = f"ConnectionError: closed before the end (close code {c.close_code})"
        if (recs[i].ended or c.close_received) and i not in deadlines:
            c.close(1000)  # no-op after an echo; the server now closes TCP
            deadlines[i] = now + CLOSE_TIMEOUT_S

    def pump(timeout: float) -> None:
        for fd, _ in ep.poll(max(0.0, timeout)):
            now = time.monotonic()
            if fd == pipe_fd:
                go.append(conn.recv())
                ep.unregister(pipe_fd)
                continue
            i = by_fd.get(fd)
            if i is None:
                continue  # dropped by an earlier event of this poll
            try:
                on_event(i, now)
            except Exception as exc:  # a broken stream is a figure too
                drop(i, now, exc)
        now = time.monotonic()
        for i in [i for i, t in deadlines.items() if now > t]:
            step = "connect or handshake" if i in opening else "TCP close after the close frames"
            drop(i, now, TimeoutError(f"no {step} in time"))

    try:
        t_next = time.monotonic()
        for k in range(n):
            if k % RAMP_BATCH == 0:
                while time.monotonic() < t_next:
                    pump(t_next - time.monotonic())
                t_next = time.monotonic() + RAMP_S
            now = time.monotonic()
            try:
                c = Connection(host, port, path)
            except OSError as exc:
                results[k].error = f"{type(exc).__name__}: {exc}"
                recs[k].finish(now)
                continue
            conns[k], by_fd[c.fileno()], deadlines[k] = c, k, now + OPEN_TIMEOUT_S
            opening.add(k)
            ep.register(c.fileno(), select.EPOLLOUT)
        while opening:
            pump(TICK_S)
        conn.send("connected")
        ep.register(pipe_fd, select.EPOLLIN)
        while not go:
            pump(TICK_S)
        while time.monotonic() < go[0]:
            pump(go[0] - time.monotonic())
        for i in list(conns):
            results[i].t_sent = time.monotonic()
            try:
                conns[i].send_text(texts[i])
            except OSError as exc:
                drop(i, time.monotonic(), exc)
        t_stop = go[0] + timeout_s
        while conns and time.monotonic() < t_stop:
            pump(min(TICK_S, t_stop - time.monotonic()))
    finally:
        now = time.monotonic()
        for i in list(conns):  # the run's timeout: what arrived by then counts
            drop(i, now)
        ep.close()
    return results


def client_process(url: str, docs: list[dict[str, Any]], conn: Any, timeout_s: float) -> None:
    """One client process: its streams from one thread (``stream_clients``), results sent back."""
    conn.send(stream_clients(url, docs, conn, timeout_s))


def run_clients(url: str, docs: list[dict[str, Any]], procs: int, timeout_s: float) -> list[ClientResult]:
    """Every doc as one stream, spread over ``procs`` processes, all sending ``start`` at once."""
    ctx = mp.get_context("spawn")
    pipes, workers = [], []
    for k in range(procs):
        a, b = ctx.Pipe()
        p = ctx.Process(target=client_process, args=(url, docs[k::procs], b, timeout_s + 30), daemon=True)
        p.start()
        pipes.append(a)
        workers.append(p)
    for a in pipes:
        if a.recv() != "connected":  # pragma: no cover
            raise RuntimeError("a client process failed")
    t_go = time.monotonic() + 0.2
    for a in pipes:
        a.send(t_go)
    out: list[ClientResult] = []
    for a in pipes:
        out += a.recv()
    for p in workers:
        p.join(timeout=30)
    return out


def _children_cpu_s() -> float:
    """User + system CPU of this process's children that have been waited for (the client processes)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _doc(i: int, duration_s: float) -> dict[str, Any]:
    return {"type": "start", "scenario": {**SCENARIO_1K, "seed": i, "duration_s": duration_s},
            "options": {"format": "binary", "samples_per_frame": FRAME_SAMPLES}}


# ---------------------------------------------------------------------------------- phases

def _q(x: Any, q: float) -> float:
    return float(np.percentile(x, q)) if len(x) else math.nan


def starts_ms(results: list[ClientResult]) -> str:
    ok = [r for r in results if not math.isnan(r.t_start)]
    t = np.array([r.t_start - r.t_sent for r in ok]) * 1e3
    fail = f", {len(results) - len(ok)} got no start" if len(ok) < len(results) else ""
    return f"p50 {_q(t, 50):7.1f} ms  p99 {_q(t, 99):7.1f} ms  max {_q(t, 100):7.1f} ms{fail}"


def idle_starts(url: str, n: int) -> list[ClientResult]:
    """``n`` one-second streams, one after another: time to start on an idle server."""
    out = []
    for i in range(n):
        out += run_clients(url, [_doc(10_000 + i, 1.0)], 1, 30.0)
    return out


@dataclass
class Steady:
    label: str
    p50_ms: float
    p99_ms: float
    max_ms: float
    lost: int
    errors: int
    frames: int
    window_s: float
    cpu: float
    cpu_ms_per_stream_s: float  # server CPU over the run / stream-seconds delivered
    client_ms_per_stream_s: float  # the client processes' CPU (their start-up included), the same way
    rss_per_stream: float | None
    starts: str
    notes: list[str] = field(default_factory=list)
    slices: list[str] = field(default_factory=list)  # p99 (ms) per tenth of the all-open window


def steady(impl: str, workers: int, clients: int, duration_s: float, procs: int) -> Steady:
    srv = Server(impl, workers, clients + 10)
    samples: list[tuple[float, int]] = []
    stop = threading.Event()
    try:
        url = f"ws://127.0.0.1:{srv.port}/v1/streams"
        rss0 = srv.rss_bytes()

        def sample_rss() -> None:
            while not stop.wait(1.0):
                samples.append((time.monotonic(), srv.rss_bytes()))

        sampler = threading.Thread(target=sample_rss, daemon=True)
        sampler.start()
        cpu0, t0, client0 = srv.cpu_s(), time.monotonic(), _children_cpu_s()
        results = run_clients(url, [_doc(i, duration_s) for i in range(clients)], procs,
                              duration_s + RUN_SLACK_S)
        cpu_s = srv.cpu_s() - cpu0
        client_s = _children_cpu_s() - client0  # run_clients joined them; the server is not reaped yet
        cpu = cpu_s / (time.monotonic() - t0)
    finally:
        stop.set()
        srv.close()
    ok = [r for r in results if r.error is None and not math.isnan(r.t_start)]
    t_all = max((r.t_start for r in ok), default=math.nan)
    t_first_end = min((r.t_end for r in ok), default=math.nan)
    t_steady = min(t_all + SETTLE_S, t_first_end)  # the crowd's start-up is over
    lat = np.concatenate([r.lateness[(r.arrivals >= t_steady) & (r.arrivals <= t_first_end)] for r in ok]
                         or [np.array([math.nan])])
    arr = np.concatenate([r.arrivals for r in ok] or [np.array([])])
    late_all = np.concatenate([r.lateness for r in ok] or [np.array([], dtype=np.float32)])
    slices = []  # p99 per tenth of the run from the last start: a transient or the steady state?
    span = max(1e-9, t_first_end - t_all)
    for k in range(10):
        sel = (arr >= t_all + k * span / 10) & (arr < t_all + (k + 1) * span / 10)
        slices.append(f"{_q(late_all[sel], 99) * 1e3:.0f}")
    in_window = [b for t, b in samples if t_steady <= t <= t_first_end]
    per = (float(np.median(in_window)) - rss0) / clients if in_window else None
    lost = sum(r.expected - r.received for r in ok) + sum(
        int(duration_s * 1000) for r in results if r not in ok)
    errors = sorted({r.error for r in results if r.error})[:3]
    stream_s = sum(r.received for r in results) / 1000.0  # the scenario's 1 kHz
    return Steady(label=impl, p50_ms=_q(lat, 50) * 1e3, p99_ms=_q(lat, 99) * 1e3, max_ms=_q(lat, 100) * 1e3,
                  lost=lost, errors=len(results) - len(ok), frames=int(lat.size),
                  window_s=max(0.0, t_first_end - t_steady), cpu=cpu,
                  cpu_ms_per_stream_s=1e3 * cpu_s / stream_s if stream_s else math.nan,
                  client_ms_per_stream_s=1e3 * client_s / stream_s if stream_s else math.nan,
                  rss_per_stream=per,
                  starts=starts_ms(results), notes=[str(e) for e in errors], slices=slices)


def show(s: Steady) -> None:
    mem = f"{s.rss_per_stream / 1e3:.0f} kB/stream" if s.rss_per_stream is not None else "n/a"
    err = f", {s.errors} clients failed ({'; '.join(s.notes)})" if s.errors else ""
    print(f"  {s.label:<7} lateness p50 {s.p50_ms:7.1f} ms  p99 {s.p99_ms:7.1f} ms  max {s.max_ms:7.1f} ms  "
          f"lost {s.lost} samples{err}  [{s.frames} frames in a {s.window_s:.1f} s steady all-open window; "
          f"server CPU {100 * s.cpu:.0f} %, {s.cpu_ms_per_stream_s:.2f} ms per stream-second (the clients "
          f"{s.client_ms_per_stream_s:.2f} ms, their processes' start-up included); "
          f"memory {mem}; time to start {s.starts}]", flush=True)
    print(f"          p99 per tenth from the last start to the first end, start-up included (ms): "
          f"{' '.join(s.slices)}", flush=True)


def start_phases(workers: int, idle: int, crowd_n: int, client_procs: int | None) -> None:
    """Phases 1 and 2: time to start on an idle server, then for a crowd starting together."""
    srv = Server("engine", workers, crowd_n + 10)
    try:
        url = f"ws://127.0.0.1:{srv.port}/v1/streams"
        print(f"time to start, idle server, {idle} one by one: "
              f"{starts_ms(idle_starts(url, idle))}  (target <= 100 ms)", flush=True)
        crowd_procs = client_procs or max(1, math.ceil(crowd_n / 100))  # 100 starts each at once
        crowd = run_clients(url, [_doc(i, 3.0) for i in range(crowd_n)], crowd_procs, 3.0 + RUN_SLACK_S)
        lost = sum(r.expected - r.received for r in crowd if r.error is None)
        bad = sum(r.error is not None for r in crowd)
        print(f"time to start, {crowd_n} clients together: {starts_ms(crowd)}  (target p99 <= 1 s); "
              f"their 3 s streams lost {lost} samples, {bad} failed", flush=True)
    finally:
        srv.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=1,
                    help="server worker processes (imutwin serve --workers)")
    ap.add_argument("--clients", type=int, default=1000, help="concurrent streams in the steady state")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per steady-state stream")
    ap.add_argument("--crowd", type=int, default=200, help="clients starting together (time to start)")
    ap.add_argument("--idle-starts", type=int, default=5, help="streams started one by one on an idle server")
    ap.add_argument("--client-procs", type=int, default=None,
                    help=f"client processes (default: one per {STREAMS_PER_CLIENT_PROC} steady streams, "
                         "one per 100 of the crowd)")
    ap.add_argument("--no-floor", action="store_true", help="skip the floor run")
    ap.add_argument("--no-starts", action="store_true", help="skip the idle and crowd time-to-start phases")
    ap.add_argument("--quick", action="store_true", help="200 clients, 20 s streams, a crowd of 100")
    args = ap.parse_args(argv)
    if args.quick:
        args.clients, args.duration, args.crowd = 200, 20.0, 100
    procs = args.client_procs or max(1, math.ceil(args.clients / STREAMS_PER_CLIENT_PROC))
    print(f"bench_streams: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"{args.workers} worker(s), {procs} client processes; 1 kHz chip scenario (DLPF_CFG 3, "
          f"SMPLRT_DIV 0), {FRAME_SAMPLES}-sample binary frames, 7 columns")
    print(f"this machine now: {machine_jitter()}", flush=True)

    if not args.no_starts:
        start_phases(args.workers, args.idle_starts, args.crowd, args.client_procs)

    print(f"steady state: {args.clients} x {args.duration:g} s streams at 1 kHz, started together "
          f"({math.ceil(args.duration * 1000 / 2048)} generation blocks each):", flush=True)
    eng = steady("engine", args.workers, args.clients, args.duration, procs)
    show(eng)
    if not args.no_floor:
        flo = steady("floor", args.workers, args.clients, args.duration, procs)
        show(flo)
        ratio = eng.p99_ms / flo.p99_ms if flo.p99_ms > 0 else math.inf
        ok = ratio <= 2.0 and eng.lost == 0 and not eng.errors
        print(f"summary: engine p99 {eng.p99_ms:.1f} ms = {ratio:.2f}x the floor's {flo.p99_ms:.1f} ms, "
              f"lost {eng.lost}; target <= 2x, zero lost: "
              f"{'MET' if ok else 'NOT MET'}")
        fc = flo.cpu_ms_per_stream_s
        cpu_ratio = eng.cpu_ms_per_stream_s / fc if fc > 0 else math.inf
        print(f"server CPU per stream-second: engine {eng.cpu_ms_per_stream_s:.2f} ms = {cpu_ratio:.2f}x the "
              f"floor's {flo.cpu_ms_per_stream_s:.2f} ms")
    mem_ok = eng.rss_per_stream is not None and eng.rss_per_stream <= 300e3
    print(f"memory per stream: {(eng.rss_per_stream or math.nan) / 1e3:.0f} kB (target <= 300 kB: "
          f"{'MET' if mem_ok else 'NOT MET'})")
    print(f"this machine at the end: {machine_jitter()}; load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
