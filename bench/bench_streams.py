"""WebSocket stream speed: many real-time streams on one worker (figures printed, not asserted).

The server (``imutwin``'s app under uvicorn, one worker, the service's WebSocket options)
runs in a subprocess; the clients run in this process (asyncio, the ``websockets`` client,
one connection each), on the same machine. Every figure is printed next to its target and
next to two references measured in the same run:

* the **per-connection baseline**: one task per connection that reads
  ``Simulation.read(samples_per_frame)`` in a worker thread per frame and sleeps to each
  deadline (deadlines from the start, so no drift): the design the issue measured;
* the **floor**: a raw ASGI app (no framework, no generation) sending a prebuilt frame of the
  same size on the same schedule: what uvicorn, the kernel, this client and this machine
  allow now. No design can be much better than the floor.

The machine's own scheduling noise is printed first and last (how late a 1 ms sleep wakes
in a lone thread): on a shared virtual machine, stalls of 100 ms or more every second or
two put a p99 of tens of milliseconds out of reach of anything, and the floor shows it.

Lateness is measured by the client: arrival time minus the frame's deadline, ``t0 +
(first_sample + n) / rate`` with ``t0`` the start message's arrival. The engine also reports
its own view (each stream's ``end`` message: send time against the deadline). Streams start
one after another (the server generates each one's first block before answering), so each
run lasts until every client has started plus a full window, and the figures count only
frames that arrived while every stream was open ("all open"). Lost samples: expected minus received
(gaps, and what had not arrived when the run ended, ``RUN_SLACK_S`` after the streams
should have).

Targets (the WebSocket issue): 500 concurrent 1 kHz streams, frames of at most 50 ms, p99
lateness <= 50 ms and no lost samples; one 8 kHz stream, p99 <= 10 ms. permessage-deflate
collapses JSON streaming (the issue measured p99 5.5 s at 100 clients): shown with
``?deflate=1`` against the default (off).

Run: ``python bench/bench_streams.py`` (about 7 minutes), ``--quick`` (200 clients, 15 s
streams), ``--grid`` (also the issue's per-connection points: 100 and 300 clients of
10-sample frames, 300 and 1000 of 50-sample frames). ``BENCH_GC_FREEZE=1`` runs the servers
with ``gc.freeze()`` after startup (shorter full collections).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from fastapi import WebSocket, WebSocketDisconnect  # module level: FastAPI resolves the annotation here

SCENARIO_1K: dict[str, Any] = {
    # a typical driver setting: DLPF_CFG 3 (44 Hz), SMPLRT_DIV 0 -> 1 kHz
    "version": 1, "duration_s": 30.0, "seed": 0, "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 0}},
    "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 10.0}},
}
SCENARIO_8K: dict[str, Any] = {"version": 1, "duration_s": 8.0, "seed": 0}  # power-on: 8 kHz
RUN_SLACK_S = 60.0  # a run ends this long after its streams should have: later samples count as missing


# --------------------------------------------------------------------------- the servers

def baseline_app() -> Any:
    """One task per connection: sim.read(F) in a worker thread per frame, encode, sleep to
    the deadline, send. Same start message and frame formats as the service."""
    import anyio.to_thread
    import orjson
    from fastapi import FastAPI

    from service.batch import convert
    from service.ws.frames import ColumnBuffer, encode_binary, encode_json, wire_columns
    from service.ws.messages import parse_start
    from sim_core.simulation import Simulation

    app = FastAPI()

    @app.websocket("/v1/streams")
    async def stream(websocket: WebSocket) -> None:
        await websocket.accept()
        scenario, o = parse_start(json.loads(await websocket.receive_text()))
        conv = convert(scenario)
        sim = Simulation(conv.config, seed=conv.seed)
        cols = wire_columns(conv.output, o.format, o.binary_float)
        rate, f = conv.config.output_rate_hz, o.samples_per_frame
        speed = o.speed if o.pace == "realtime" else math.inf
        try:
            await _baseline_stream(websocket, o, sim, cols, rate, f, speed)
        except WebSocketDisconnect:  # the run ended: the client went
            pass

    async def _baseline_stream(websocket: WebSocket, o: Any, sim: Any, cols: Any, rate: float, f: int,
                               speed: float) -> None:
        await websocket.send_text(orjson.dumps({
            "type": "start", "output_rate_hz": rate, "n_samples": sim.n_samples, "samples_per_frame": f,
            "speed": o.speed, "columns": [c.describe() for c in cols]}).decode())
        loop = asyncio.get_running_loop()
        t0, seq, first = loop.time(), 0, 0
        mask = (1 << len(cols)) - 1
        while True:
            block = await anyio.to_thread.run_sync(sim.read, f)
            if block is None:
                break
            buf = ColumnBuffer(cols)
            buf.append(block)
            names = buf.names()
            parts = buf.take(block.n)
            last = first + block.n >= sim.n_samples
            if o.format == "binary":
                await asyncio.sleep(max(0.0, t0 + (first + block.n) / (rate * speed) - loop.time()))
                await websocket.send_bytes(encode_binary(seq, first, parts, block.n, last, mask))
            else:
                text = encode_json(seq, first, parts, names, block.n, last)
                await asyncio.sleep(max(0.0, t0 + (first + block.n) / (rate * speed) - loop.time()))
                await websocket.send_text(text)
            seq, first = seq + 1, first + block.n
        await websocket.send_text(json.dumps({"type": "end"}))
        await websocket.close()

    return app


def floor_app() -> Any:
    """No framework, no generation: a raw ASGI app sending a prebuilt binary frame of the
    right size on the same schedule (one task per connection). What uvicorn, the kernel and
    this client allow on this machine now: the floor every design sits on."""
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
        doc = json.loads((await receive())["text"])
        f = doc["options"]["samples_per_frame"]
        rate = 1000.0 if "sensor" in doc["scenario"] else 8000.0  # the bench's 1 kHz and 8 kHz scenarios
        n_samples = int(doc["scenario"]["duration_s"] * rate)
        body = bytes(f * 7 * 8)
        await send({"type": "websocket.send", "text": json.dumps(
            {"type": "start", "output_rate_hz": rate, "n_samples": n_samples})})
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        for k in range(n_samples // f):
            await asyncio.sleep(max(0.0, t0 + (k + 1) * f / rate - loop.time()))
            head = HEADER.pack(MAGIC, 1, 0, 32, k, f, k * f, 127, len(body))
            await send({"type": "websocket.send", "bytes": head + body})
        await send({"type": "websocket.send", "text": '{"type": "end"}'})
        await send({"type": "websocket.close", "code": 1000})

    return app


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


def serve(impl: str, port: int) -> None:
    import uvicorn

    from service.app import create_app
    from service.settings import Settings
    from service.ws.server import uvicorn_ws_options

    settings = Settings(max_streams=5000, max_streams_per_client=5000, max_stream_duration_s=3600.0,
                        log_level="warning")
    app = create_app(settings) if impl == "engine" else baseline_app() if impl == "baseline" else floor_app()
    if os.environ.get("BENCH_GC_FREEZE"):  # try: everything built so far out of the collector's way
        import gc

        gc.freeze()
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="warning", **uvicorn_ws_options(settings))


class Server:
    def __init__(self, impl: str) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = int(s.getsockname()[1])
        self.proc = subprocess.Popen([sys.executable, __file__, "--serve", impl, "--port", str(self.port)])
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.1)
        raise RuntimeError("server did not start")

    def cpu_s(self) -> float:
        with open(f"/proc/{self.proc.pid}/stat") as f:
            parts = f.read().rsplit(")", 1)[1].split()
        return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")

    def metrics(self) -> str:
        import httpx

        try:
            return httpx.get(f"http://127.0.0.1:{self.port}/metrics", timeout=10).text
        except Exception:
            return ""

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=20)


# ---------------------------------------------------------------------------- the client

@dataclass
class ClientResult:
    t_start: float = math.nan
    t_end: float = math.nan
    expected: int = 0
    received: int = 0
    gaps: int = 0
    arrivals: list[float] = field(default_factory=list)
    lateness: list[float] = field(default_factory=list)
    server_p99: float | None = None  # the end message's lateness_s.p99 (the engine's own view)
    error: str | None = None


async def one_client(url: str, scenario: dict[str, Any], options: dict[str, Any], deflate: bool,
                     res: ClientResult) -> None:
    from websockets.asyncio.client import connect

    try:
        async with connect(url, compression="deflate" if deflate else None, max_size=2**24,
                           ping_interval=None, open_timeout=60, close_timeout=5, max_queue=64) as ws:
            await ws.send(json.dumps({"type": "start", "scenario": scenario, "options": options}))
            st = json.loads(await ws.recv())
            t0 = time.monotonic()
            res.t_start = t0
            res.expected = st["n_samples"]
            per_s = st["output_rate_hz"] * options.get("speed", 1.0)
            hdr = struct.Struct("<IIQ")
            while True:
                m = await ws.recv(decode=False)
                now = time.monotonic()
                if m[:4] == b"IMUF":  # binary frame: header only
                    _, n, first = hdr.unpack_from(m, 8)
                elif m.startswith(b'{"type":"data"'):  # JSON frame: the members before the columns
                    head = json.loads(m[:m.index(b',"last"')] + b"}")
                    first, n = head["first_sample"], head["n"]
                else:
                    d = json.loads(m)
                    if d["type"] == "gap":
                        res.gaps += 1
                        continue
                    if d["type"] == "end":
                        res.server_p99 = (d.get("lateness_s") or {}).get("p99")
                        break
                    continue
                res.received += n
                res.arrivals.append(now)
                res.lateness.append(now - t0 - (first + n) / per_s)
            res.t_end = time.monotonic()
    except Exception as exc:  # a broken run is a figure too
        res.error = f"{type(exc).__name__}: {exc}"
        res.t_end = time.monotonic()
    finally:
        if math.isnan(res.t_end):  # cancelled at the end of the run
            res.t_end = time.monotonic()


@dataclass
class RunResult:
    label: str
    clients: int
    p50_ms: float
    p99_ms: float
    max_ms: float
    lost: int
    errors: int
    frames: int
    window_s: float
    server_cpu: float
    client_cpu: float
    ramp_s: float
    server_p99_bucket: str = ""
    server_p99_ms: float | None = None  # median over streams of each stream's own p99 (engine)


def _hist(text: str) -> dict[float, int]:
    out: dict[float, int] = {}
    for line in text.splitlines():
        if line.startswith('imutwin_stream_lateness_seconds_bucket{le="'):
            le = line.split('"')[1]
            out[math.inf if le == "+Inf" else float(le)] = int(line.split()[-1])
    return out


def run(impl: str, label: str, clients: int, scenario: dict[str, Any], options: dict[str, Any],
        deflate: bool = False) -> RunResult:
    srv = Server(impl)
    try:
        before = _hist(srv.metrics()) if impl == "engine" else {}
        url = f"ws://127.0.0.1:{srv.port}/v1/streams" + ("?deflate=1" if deflate else "")
        results = [ClientResult() for _ in range(clients)]
        cpu0, t_cpu0 = srv.cpu_s(), time.process_time()
        t_wall0 = time.monotonic()

        async def main() -> None:
            tasks = []
            for i, r in enumerate(results):
                doc = {**scenario, "seed": i}
                tasks.append(asyncio.create_task(one_client(url, doc, options, deflate, r)))
                if i % 50 == 49:
                    await asyncio.sleep(0.05)  # connect in a quick ramp, not one SYN burst
            await asyncio.wait_for(asyncio.gather(*tasks), RUN_SLACK_S + scenario["duration_s"])

        try:
            asyncio.run(main())
        except TimeoutError:  # a design that cannot keep up: what arrived by then counts
            pass
        wall = time.monotonic() - t_wall0
        server_cpu = (srv.cpu_s() - cpu0) / wall
        client_cpu = (time.process_time() - t_cpu0) / wall
        after = _hist(srv.metrics()) if impl == "engine" else {}
    finally:
        srv.close()
    ok = [r for r in results if r.error is None and not math.isnan(r.t_start)]
    t_all = max((r.t_start for r in ok), default=math.nan)
    t_first_end = min((r.t_end for r in ok), default=math.nan)
    late = []
    for r in ok:
        arr = np.asarray(r.arrivals)
        late.append(np.asarray(r.lateness)[(arr >= t_all) & (arr <= t_first_end)])
    lat = np.concatenate(late) if late else np.array([])
    if not lat.size:  # no common window (a broken run): every frame
        lat = np.concatenate([np.asarray(r.lateness) for r in ok]) if ok else np.array([math.nan])
    lost = sum(r.expected - r.received for r in ok)
    bucket = ""
    if after:
        diff = {k: after[k] - before.get(k, 0) for k in after}
        total = diff.get(math.inf, 0)
        if total:
            le = next(k for k in sorted(diff) if diff[k] >= 0.99 * total)
            bucket = f"<= {le * 1e3:g} ms" if math.isfinite(le) else "> 2.5 s"
    own = [r.server_p99 for r in ok if r.server_p99 is not None]
    server_p99_ms = float(np.median(own)) * 1e3 if own else None
    return RunResult(server_p99_ms=server_p99_ms, label=label, clients=clients,
                     p50_ms=float(np.percentile(lat, 50)) * 1e3, p99_ms=float(np.percentile(lat, 99)) * 1e3,
                     max_ms=float(np.max(lat)) * 1e3,
                     lost=lost, errors=len(results) - len(ok), frames=int(lat.size),
                     window_s=max(0.0, t_first_end - t_all) if ok else 0.0, server_cpu=server_cpu,
                     client_cpu=client_cpu, ramp_s=t_all - t_wall0 if ok else math.nan,
                     server_p99_bucket=bucket)


def show(r: RunResult, target: str = "") -> None:
    bucket = f", server-side p99 bucket {r.server_p99_bucket}" if r.server_p99_bucket else ""
    if r.server_p99_ms is not None:
        bucket += f", streams' own p99 (median) {r.server_p99_ms:.1f} ms"
    err = f", {r.errors} clients failed" if r.errors else ""
    tail = f"  target: {target}" if target else ""
    print(f"  {r.label:<34} {r.clients:>5} clients: p50 {r.p50_ms:7.1f} ms  p99 {r.p99_ms:8.1f} ms  "
          f"max {r.max_ms:8.1f} ms  lost {r.lost:>7} samples{err}  [{r.frames} frames in a "
          f"{r.window_s:.1f} s all-open window after a {r.ramp_s:.1f} s ramp; CPU server "
          f"{100 * r.server_cpu:.0f} % client {100 * r.client_cpu:.0f} %{bucket}]{tail}", flush=True)


def verdict(r: RunResult, p99_ms: float) -> str:
    ok = r.p99_ms <= p99_ms and r.lost == 0 and r.errors == 0
    return f"{'MET' if ok else 'NOT MET'} (p99 {r.p99_ms:.1f} ms vs {p99_ms:g} ms, lost {r.lost})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--serve", choices=["engine", "baseline", "floor"], help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="200 clients, 15 s streams")
    ap.add_argument("--grid", action="store_true", help="also the issue's baseline points")
    ap.add_argument("--clients", type=int, default=None, help="clients for the main figure (default 500)")
    args = ap.parse_args(argv)
    if args.serve:
        serve(args.serve, args.port)
        return 0
    n = args.clients or (200 if args.quick else 500)
    dur = 15.0 if args.quick else 30.0
    s1k = {**SCENARIO_1K, "duration_s": dur}
    print(f"bench_streams: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; 1 kHz scenario: "
          f"DLPF_CFG 3, SMPLRT_DIV 0, {dur:g} s per stream, fields si (7 columns)")
    print(f"this machine now: {machine_jitter()}")
    figures: list[tuple[str, float, RunResult, RunResult, RunResult]] = []
    for fmt in ("binary", "json"):
        opts = {"format": fmt, "samples_per_frame": 50}
        print(f"{n} x 1 kHz, 50-sample (50 ms) {fmt} frames:")
        floor = run("floor", "floor (prebuilt frames, raw ASGI)", n, s1k, opts) if fmt == "binary" else None
        if floor is not None:
            show(floor)
        base = run("baseline", f"per-connection baseline, {fmt}", n, s1k, opts)
        show(base)
        eng = run("engine", f"engine, {fmt}", n, s1k, opts)
        show(eng, f"p99 <= 50 ms, no loss -> {verdict(eng, 50)}")
        figures.append((f"{n} x 1 kHz, 50 ms {fmt} frames", 50.0, eng, base, floor or figures[-1][4]))
    for spf in (8, 80):
        opts = {"format": "binary", "samples_per_frame": spf}
        print(f"1 x 8 kHz, {spf}-sample ({spf / 8:g} ms) binary frames:")
        floor = run("floor", "floor", 1, SCENARIO_8K, opts)
        show(floor)
        base = run("baseline", "per-connection baseline", 1, SCENARIO_8K, opts)
        show(base)
        eng = run("engine", "engine", 1, SCENARIO_8K, opts)
        show(eng, f"p99 <= 10 ms -> {verdict(eng, 10)}")
        figures.append((f"1 x 8 kHz, {spf / 8:g} ms frames", 10.0, eng, base, floor))
    m = 50 if args.quick else 100
    print(f"permessage-deflate, {m} x 1 kHz, 50 ms JSON frames (the issue: p99 5.5 s at 100 clients):")
    opts = {"format": "json", "samples_per_frame": 50}
    show(run("engine", "engine, deflate off (the default)", m, s1k, opts))
    show(run("engine", "engine, ?deflate=1", m, s1k, opts, deflate=True))
    if args.grid:
        print("the issue's per-connection points (10- and 50-sample binary frames, 1 kHz):")
        for clients, spf in ((100, 10), (300, 10), (300, 50), (1000, 50)):
            opts = {"format": "binary", "samples_per_frame": spf}
            show(run("baseline", f"baseline {spf}-sample", clients, s1k, opts))
            show(run("engine", f"engine {spf}-sample", clients, s1k, opts))
    print("summary (client-side p99 lateness; the baseline and the floor measured in the same run):")
    for what, target, eng, base, floor in figures:
        ok = eng.p99_ms <= target and eng.lost == 0 and not eng.errors
        own = f" (streams' own p99 {eng.server_p99_ms:.1f})" if eng.server_p99_ms is not None else ""
        print(f"  {what:<30} engine {eng.p99_ms:7.1f} ms{own}, lost {eng.lost} | baseline "
              f"{base.p99_ms:7.1f} ms, lost {base.lost} | floor {floor.p99_ms:7.1f} ms | "
              f"target <= {target:g} ms, no loss: {'MET' if ok else 'NOT MET'}")
    print(f"this machine at the end: {machine_jitter()}; load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
