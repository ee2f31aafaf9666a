"""Soak: well-behaved clients beside hostile and careless ones, against one real server.

Not a test: it prints figures next to the hardening issue's targets and exits 0 either way
(``--strict`` makes a missed target exit 1). Everything runs on loopback (127.0.0.1), each
loop is bounded in count and time and the script stops by itself.

The server is ``imutwin serve`` itself (``python -m service.cli serve``) in a subprocess,
with the settings given in the environment (per-client slots raised: every client here has
the address 127.0.0.1). Two phases of ``--seconds`` each, then ``--settle`` seconds idle:

1. **clean**: the good clients only - REST batches, scenario validations, real-time 1 kHz
   streams (lateness measured by the client: arrival minus the frame's deadline) and
   register-level device sessions. This is the baseline, and what "before" means for RSS,
   threads and open file descriptors (the server is warm by then: scipy imported, caches
   built).
2. **hostile**: the same good clients, plus: uploads cut off mid-body, batch downloads that
   are never read (small receive buffer) and then reset, half-sent request heads held open,
   streams dropped without a close frame, streams that are never read, device sessions
   dropped, and garbage bodies (bad JSON, wrong content types, binary noise).

Printed: RSS, threads and fds of the server process at start / peak / end (after the settle
time), every status the clients saw, the 5xx count from the server's own ``/metrics``, and the
good clients' p99 in each phase with their ratio. Targets: RSS at the end within 20 % of the
clean phase's, threads and fds back to it, no 5xx, and the good clients' p99 under hostile
load within 2x of the clean phase's.

Run: ``python bench/soak.py`` (2 x 60 s + settle), ``--seconds 20`` for a short one.
The machine's own scheduling noise is printed first and last (a 1 ms sleep's overshoot).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import re
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
from bench_service import wait_ready  # one readiness wait for the benches' servers (this folder)
from bench_streams import machine_jitter  # the same floor figure as the stream bench (this folder)

from service.ws.frames import HEADER  # the binary frame header (docs/websocket.md)

HOST = "127.0.0.1"
GOOD_BATCH: dict[str, Any] = {"version": 1, "duration_s": 2.0, "seed": 1,
                              "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 9}},  # 100 Hz
                              "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 30.0}}}
BIG_BATCH: dict[str, Any] = {"version": 1, "duration_s": 120.0, "seed": 2,
                             "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 0}},  # 1 kHz: 120 k rows
                             "output": {"fields": ["si", "truth"]}}
STREAM_SCENARIO: dict[str, Any] = {"version": 1, "duration_s": 3.0, "seed": 3,
                                   "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 0}}}
STREAM_OPTIONS: dict[str, Any] = {"format": "binary", "samples_per_frame": 50, "pace": "realtime"}
FIVE_XX = re.compile(r'imutwin_http_requests_total\{route="([^"]*)",method="(\w*)",status="(5\d\d)"\} (\S+)')
SERVER_ENV = {  # every client here is 127.0.0.1: the per-client share must not be what limits the soak
    "IMUTWIN_MAX_STREAMS": "64", "IMUTWIN_MAX_DEVICES": "64",
    "IMUTWIN_MAX_STREAMS_PER_CLIENT": "64", "IMUTWIN_MAX_DEVICES_PER_CLIENT": "64",
    "IMUTWIN_LOG_LEVEL": "warning",
}


# ------------------------------------------------------------------------------ the server

def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


@dataclass
class Sample:
    rss_mb: float
    threads: int
    fds: int


class Server:
    """``imutwin serve`` in a subprocess, watched through /proc."""

    def __init__(self, env: dict[str, str]) -> None:
        self.port = free_port()
        self.url = f"http://{HOST}:{self.port}"
        full = {**os.environ, **SERVER_ENV, **env}
        self.log = tempfile.TemporaryFile(mode="w+")  # the server's log, summarised at the end
        self.proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--host", HOST,
                                      "--port", str(self.port)], env=full, stdout=self.log, stderr=self.log)
        wait_ready(self.proc, f"{self.url}/readyz", 60)

    def sample(self) -> Sample:
        pid = self.proc.pid
        with open(f"/proc/{pid}/status") as f:
            status = f.read()
        rss = int(re.search(r"VmRSS:\s+(\d+)", status).group(1)) / 1024  # type: ignore[union-attr]
        threads = int(re.search(r"Threads:\s+(\d+)", status).group(1))  # type: ignore[union-attr]
        return Sample(rss, threads, len(os.listdir(f"/proc/{pid}/fd")))

    def five_xx(self) -> dict[str, float]:
        text = httpx.get(f"{self.url}/metrics", timeout=10).text
        out: dict[str, float] = {}
        for line in text.splitlines():
            m = FIVE_XX.match(line)
            if m:
                out[f"{m.group(2)} {m.group(1)} {m.group(3)}"] = float(m.group(4))
        return out

    def log_summary(self) -> str:
        self.log.seek(0)
        lines = self.log.read().splitlines()
        tracebacks = sum(1 for ln in lines if ln.startswith("Traceback"))
        return f"server log: {len(lines)} lines, {tracebacks} tracebacks"

    def close(self) -> float:
        """SIGTERM; the seconds it took to exit (killed after 30 s)."""
        t = time.monotonic()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return float("inf")
        return time.monotonic() - t


# ------------------------------------------------------------------------------ the clients

@dataclass
class Tally:
    statuses: Counter[str] = field(default_factory=Counter)
    rest_s: list[float] = field(default_factory=list)  # good REST requests' latency
    lateness_s: list[float] = field(default_factory=list)  # good streams' frame lateness
    device_s: list[float] = field(default_factory=list)  # good device round trips
    errors: Counter[str] = field(default_factory=Counter)

    def see(self, who: str, what: str) -> None:
        self.statuses[f"{who}: {what}"] += 1


async def loop_until(end: float, fn: Callable[[], Awaitable[None]], tally: Tally, who: str) -> None:
    while time.monotonic() < end:
        try:
            await asyncio.wait_for(fn(), timeout=60)
        except Exception as exc:  # noqa: BLE001 - a client's failure is a figure, not a crash
            tally.errors[f"{who}: {type(exc).__name__}"] += 1
            await asyncio.sleep(0.2)


async def good_rest(url: str, tally: Tally, http: httpx.AsyncClient) -> None:
    t = time.monotonic()
    r = await http.post(f"{url}/v1/simulations", json=GOOD_BATCH, headers={"Accept": "application/x-npy"})
    tally.rest_s.append(time.monotonic() - t)
    tally.see("good batch", str(r.status_code))
    t = time.monotonic()
    r = await http.post(f"{url}/v1/scenarios/validate", json=GOOD_BATCH)
    tally.rest_s.append(time.monotonic() - t)
    tally.see("good validate", str(r.status_code))


async def good_stream(url: str, tally: Tally) -> None:
    from websockets.asyncio.client import connect

    async with connect(url.replace("http", "ws") + "/v1/streams", compression=None, max_size=2**22) as ws:
        await ws.send(json.dumps({"type": "start", "scenario": STREAM_SCENARIO, "options": STREAM_OPTIONS}))
        loop = asyncio.get_running_loop()
        start = json.loads(await ws.recv())
        if start.get("type") != "start":
            tally.see("good stream", f"refused {start.get('problem', {}).get('status')}")
            await asyncio.sleep(0.5)
            return
        t0, rate = loop.time(), float(start["output_rate_hz"])
        async for msg in ws:
            if isinstance(msg, bytes):
                _, _, _, _, _, n, first, _, _ = HEADER.unpack_from(msg, 0)
                tally.lateness_s.append(max(0.0, loop.time() - t0 - (first + n) / rate))
            else:
                m = json.loads(msg)
                if m["type"] == "end":
                    tally.see("good stream", f"end {m['reason']}")
                elif m["type"] in ("gap", "error"):
                    tally.see("good stream", m["type"])


async def good_device(url: str, tally: Tally) -> None:
    from websockets.asyncio.client import connect

    async with connect(url.replace("http", "ws") + "/v1/devices/mpu6050", compression=None) as dev:
        await dev.send(json.dumps({"type": "open", "clock": "simulated"}))
        ready = json.loads(await dev.recv())
        if ready.get("type") != "ready":
            tally.see("good device", f"refused {ready.get('problem', {}).get('status')}")
            await asyncio.sleep(0.5)
            return
        for req in ({"op": "write", "reg": 0x6B, "data": [0]}, {"op": "advance", "seconds": 0.01},
                    {"op": "read", "reg": 0x3B, "n": 14}, {"op": "read", "reg": 0x75, "n": 1}):
            t = time.monotonic()
            await dev.send(json.dumps(req))
            reply = json.loads(await dev.recv())
            tally.device_s.append(time.monotonic() - t)
            if "op" not in reply:
                tally.see("good device", reply.get("type", "?"))
        tally.see("good device", "done")


def _head(path: str, length: int, ctype: str = "application/json", extra: str = "") -> bytes:
    return (f"POST {path} HTTP/1.1\r\nHost: {HOST}\r\nContent-Type: {ctype}\r\n"
            f"Content-Length: {length}\r\n{extra}\r\n").encode()


async def _raw(port: int, rcvbuf: int | None = None) -> tuple[asyncio.StreamReader, asyncio.StreamWriter]:
    sock = socket.socket()
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, (HOST, port))
    return await asyncio.open_connection(sock=sock)


def _reset(writer: asyncio.StreamWriter) -> None:
    """Close with a TCP reset (SO_LINGER 0): the client vanished."""
    sock = writer.get_extra_info("socket")
    if sock is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    writer.close()


async def bad_cut_upload(port: int, tally: Tally) -> None:
    _, w = await _raw(port)
    w.write(_head("/v1/simulations", 100_000) + b'{"version": 1, "duration_s": ')
    await w.drain()
    await asyncio.sleep(0.2)
    _reset(w)
    tally.see("cut upload", "sent")


async def bad_stalled_download(port: int, tally: Tally) -> None:
    body = json.dumps(BIG_BATCH).encode()
    _, w = await _raw(port, rcvbuf=4096)
    w.write(_head("/v1/simulations", len(body), extra="Accept: text/csv\r\n") + body)
    await w.drain()
    await asyncio.sleep(5.0)  # never read
    _reset(w)
    tally.see("stalled download", "reset")


async def bad_half_open(port: int, tally: Tally) -> None:
    _, w = await _raw(port)
    w.write(f"POST /v1/simulations HTTP/1.1\r\nHost: {HOST}\r\nContent-Ty".encode())
    await w.drain()
    await asyncio.sleep(10.0)
    w.close()
    tally.see("half-open head", "closed")


async def bad_stream_drop(url: str, tally: Tally) -> None:
    from websockets.asyncio.client import connect

    ws = await connect(url.replace("http", "ws") + "/v1/streams", compression=None, max_size=2**22)
    await ws.send(json.dumps({"type": "start", "scenario": STREAM_SCENARIO, "options": STREAM_OPTIONS}))
    await asyncio.sleep(0.5)
    ws.transport.abort()  # no close frame
    tally.see("dropped stream", "aborted")


async def bad_stream_never_read(url: str, tally: Tally) -> None:
    from websockets.asyncio.client import connect

    scen = {**STREAM_SCENARIO, "duration_s": 60.0}
    ws = await connect(url.replace("http", "ws") + "/v1/streams", compression=None, max_size=2**22,
                       max_queue=1)
    ws.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    await ws.send(json.dumps({"type": "start", "scenario": scen,
                              "options": {"format": "json", "samples_per_frame": 1000, "pace": "max"}}))
    ws.transport.pause_reading()
    await asyncio.sleep(6.0)
    ws.transport.abort()
    tally.see("unread stream", "aborted")


async def bad_device_drop(url: str, tally: Tally) -> None:
    from websockets.asyncio.client import connect

    dev = await connect(url.replace("http", "ws") + "/v1/devices/mpu6050", compression=None)
    await dev.send(json.dumps({"type": "open", "clock": "realtime"}))
    await asyncio.sleep(0.3)
    dev.transport.abort()
    tally.see("dropped device", "aborted")


GARBAGE: list[tuple[str, str, bytes]] = [
    ("/v1/simulations", "application/json", b'{"version": 1, "duration_s": 1e999}'),
    ("/v1/simulations", "application/json", b"[" * 5000),
    ("/v1/simulations", "text/plain", json.dumps(GOOD_BATCH).encode()),
    ("/v1/scenarios/validate", "application/json", b"\xff\xfe{\x00}\x00"),
    ("/v1/scenarios/validate", "application/json", b'{"version": 1, "duration_s": 1, "seed": 1, "x": 1}'),
    ("/v1/recordings/analyze", "application/x-npy", b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order'"
                                                      b": False, 'shape': (1000000000000, 6), }" + b" " * 50
                                                      + b"\n"),
    ("/v1/recordings/analyze", "text/csv", bytes(random.Random(0).randbytes(20_000))),
]


async def bad_garbage(url: str, tally: Tally, http: httpx.AsyncClient, i: int) -> None:
    """A careless client's bad requests, 20 a second (a flood at the socket's pace is a rate
    limiter's job, left to the proxy in front of it: docs/api.md, 'Limits and security')."""
    path, ctype, body = GARBAGE[i % len(GARBAGE)]
    r = await http.post(f"{url}{path}", content=body, headers={"Content-Type": ctype})
    tally.see("garbage", str(r.status_code))
    await asyncio.sleep(0.05)


# ------------------------------------------------------------------------------ the phases

BAD_KINDS = ("cut", "stalled", "drop-stream", "unread-stream", "drop-device", "garbage", "half-open")


async def bad_clients(url: str, port: int, seconds: float, kinds: tuple[str, ...], tally: Tally) -> None:
    """The hostile phase's bad clients (run in a process of their own: see :func:`phase`)."""
    end = time.monotonic() + seconds
    counter = iter(range(10**9))
    async with httpx.AsyncClient(timeout=60) as http:
        bad: dict[str, list[Callable[[], Awaitable[None]]]] = {
            "cut": [lambda: bad_cut_upload(port, tally)],
            "stalled": [lambda: bad_stalled_download(port, tally)] * 2,
            "drop-stream": [lambda: bad_stream_drop(url, tally)],
            "unread-stream": [lambda: bad_stream_never_read(url, tally)],
            "drop-device": [lambda: bad_device_drop(url, tally)],
            "garbage": [lambda: bad_garbage(url, tally, http, next(counter))],
            "half-open": [lambda: bad_half_open(port, tally)] * 20,
        }
        await asyncio.gather(*(loop_until(end, fn, tally, kind) for kind in kinds for fn in bad[kind]))


def run_bad_clients(url: str, port: int, seconds: float, kinds: list[str]) -> None:
    """``--bad-clients``: run them and print their tally as one JSON line."""
    tally = Tally()
    asyncio.run(bad_clients(url, port, seconds, tuple(kinds), tally))
    print(json.dumps({"statuses": dict(tally.statuses), "errors": dict(tally.errors)}))


async def phase(srv: Server, seconds: float, hostile: bool, tally: Tally, peak: list[Sample],
                kinds: tuple[str, ...] = BAD_KINDS) -> None:
    """The good clients for ``seconds``; with ``hostile``, the bad ones beside them in a second
    process, so that the good clients' figures measure the server, not this script's event
    loop busy with the bad clients (one process for both measured 4x the lateness)."""
    end = time.monotonic() + seconds
    url = srv.url
    proc = None
    if hostile:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, __file__, "--bad-clients", url, str(srv.port), str(seconds), *kinds,
            stdout=asyncio.subprocess.PIPE)
    async with httpx.AsyncClient(timeout=60) as http:
        tasks = [loop_until(end, lambda: good_rest(url, tally, http), tally, "good rest") for _ in range(2)]
        tasks += [loop_until(end, lambda: good_stream(url, tally), tally, "good stream") for _ in range(4)]
        tasks += [loop_until(end, lambda: good_device(url, tally), tally, "good device")]

        async def watch() -> None:
            while time.monotonic() < end:
                peak.append(srv.sample())
                await asyncio.sleep(0.5)

        await asyncio.gather(watch(), *tasks)
    if proc is not None:
        out, _ = await asyncio.wait_for(proc.communicate(), timeout=120)
        theirs = json.loads(out.decode().strip().splitlines()[-1])
        tally.statuses.update(theirs["statuses"])
        tally.errors.update(theirs["errors"])


def settle(srv: Server, seconds: float) -> Sample:
    """Idle for ``seconds``, then one validate request, then the figures. anyio keeps idle
    worker threads and prunes those idle for 10 s only when the next one is taken, so without
    a request the pool of the busiest moment stays (pooled, not leaked)."""
    time.sleep(seconds)
    httpx.post(f"{srv.url}/v1/scenarios/validate", json=GOOD_BATCH, timeout=30)
    time.sleep(0.5)
    return srv.sample()


def p99(xs: list[float]) -> float:
    return float(np.percentile(xs, 99)) if xs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each phase")
    # anyio's idle worker threads exit after 10 s; the batches' idle memory trim runs at once
    ap.add_argument("--settle", type=float, default=15.0, help="idle time before the end figures")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    ap.add_argument("--bad", nargs="+", choices=BAD_KINDS, default=list(BAD_KINDS),
                    help="which bad clients run in the hostile phase (default: all)")
    ap.add_argument("--bad-clients", nargs="+", metavar="ARG", help=argparse.SUPPRESS)  # URL PORT S KINDS...
    args = ap.parse_args(argv)
    if args.bad_clients:
        url, port, seconds, *kinds = args.bad_clients
        run_bad_clients(url, int(port), float(seconds), kinds)
        return 0
    print("machine floor:", machine_jitter(3.0))
    srv = Server({})
    try:
        start = srv.sample()
        clean, hostile = Tally(), Tally()
        peak: list[Sample] = [start]
        asyncio.run(phase(srv, args.seconds, False, clean, peak))
        before = settle(srv, args.settle)
        asyncio.run(phase(srv, args.seconds, True, hostile, peak, tuple(args.bad)))
        end = settle(srv, args.settle)
        five = srv.five_xx()
    finally:
        exit_s = srv.close()
    top = max(peak, key=lambda s: s.rss_mb)
    print(f"\nserver: start RSS {start.rss_mb:.0f} MB, {start.threads} threads, {start.fds} fds; "
          f"after the clean phase {before.rss_mb:.0f} MB, {before.threads} threads, {before.fds} fds")
    print(f"        peak RSS {top.rss_mb:.0f} MB, threads {max(s.threads for s in peak)}, "
          f"fds {max(s.fds for s in peak)}; end (after {args.settle:g} s idle) {end.rss_mb:.0f} MB, "
          f"{end.threads} threads, {end.fds} fds; SIGTERM exit in {exit_s:.1f} s")
    print(srv.log_summary())
    for name, t in (("clean", clean), ("hostile", hostile)):
        print(f"\n{name} phase: what the clients saw")
        for k, v in sorted(t.statuses.items()):
            print(f"  {k:<32} {v}")
        for k, v in sorted(t.errors.items()):
            print(f"  error {k:<26} {v}")
    rows = [("good REST latency p99", p99(clean.rest_s), p99(hostile.rest_s)),
            ("good stream lateness p99", p99(clean.lateness_s), p99(hostile.lateness_s)),
            ("good device round trip p99", p99(clean.device_s), p99(hostile.device_s))]
    print(f"\n{'figure':<28} {'clean':>10} {'hostile':>10} {'ratio':>7}  (target <= 2x)")
    ok = True
    for name, a, b in rows:
        ratio = b / a if a > 0 else float("nan")
        ok &= bool(ratio <= 2.0)
        print(f"{name:<28} {a * 1e3:8.1f}ms {b * 1e3:8.1f}ms {ratio:7.2f}")
    rss_ok = end.rss_mb <= 1.2 * before.rss_mb
    threads_ok, fds_ok = end.threads <= before.threads, end.fds <= before.fds
    five_total = sum(five.values())
    print(f"\nRSS end / after clean: {end.rss_mb / before.rss_mb:.2f} (target <= 1.20) "
          f"{'met' if rss_ok else 'NOT met'}")
    print(f"threads back: {'met' if threads_ok else 'NOT met'} ({before.threads} -> {end.threads}); "
          f"fds back: {'met' if fds_ok else 'NOT met'} ({before.fds} -> {end.fds})")
    print(f"5xx in /metrics: {five_total:g} {'met' if not five_total else 'NOT met: ' + str(five)}")
    print("machine floor:", machine_jitter(3.0))
    ok &= rss_ok and threads_ok and fds_ok and not five_total
    return 1 if (args.strict and not ok) else 0


if __name__ == "__main__":
    sys.exit(main())
