"""REST throughput of ``imutwin serve --workers 1`` and ``--workers 2``, in one run on this machine.

    .venv/bin/python bench/bench_workers.py [--seconds S] [--rounds R] [--clients C] [--quick]

Prints figures and the ratio (target: 2 workers >= 1.7x one, on 2 cores), never asserts.

Both servers are real ``imutwin serve`` subprocesses on 127.0.0.1, started once and warmed up;
the rounds alternate between them (1, 2, 2, 1, 1, 2, ...) so a change in what else runs on the
machine lands on both. The load comes from separate client processes (stdlib ``http.client``,
one kept-alive connection per client thread), never from this script's own interpreter.

The request (``--mix``, default ``validate``): ``POST /v1/scenarios/validate`` of a 30 s
scenario - parsing, checking and deriving the facts, the Python half every request has,
about 2.6 ms of server CPU for ~0.3 ms of the client's (both measured and printed: the
clients run on the same two cores). It is the share of a request that one process cannot
spread over cores (the GIL). Batches today are different: the 32,768-sample generation block
runs in compiled kernels that release the GIL, so one worker alone already uses ~1.6 cores
on 30 s batches (``--mix npy``, ``--mix json``: ~25 ms of server CPU each), and a second
worker adds little on two cores. Printed next to the figures: the machine's scheduling
floor (a 1 ms sleep's overshoot, bench/bench_streams.py), the load average before and after
(the machine may be shared) and how the requests spread over the workers
(``imutwin_worker_requests`` in /metrics).
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
from bench_service import wait_ready  # one readiness wait for the benches' servers (this folder)
from bench_streams import machine_jitter  # the same floor figure as the other benches (this folder)

ROOT = Path(__file__).resolve().parents[1]
HOST = "127.0.0.1"
BATCH_30S: dict[str, Any] = {
    "version": 1, "duration_s": 30.0, "seed": 1,
    "sensor": {"chip": {"dlpf_cfg": 1, "smplrt_div": 0}},  # 1 kHz
    "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 30.0}},
    "output": {"fields": ["counts"]},
}
# name -> (path, body, what it is)
MIXES: dict[str, tuple[str, dict[str, Any], str]] = {
    "npy": ("/v1/simulations?format=npy", BATCH_30S,
            "POST /v1/simulations, 30 s at 1 kHz as NPY counts (~660 kB)"),
    "json": ("/v1/simulations?format=json", {**BATCH_30S, "duration_s": 5.0, "output": {"fields": ["si"]}},
             "POST /v1/simulations, 5 s at 1 kHz as columnar JSON (~640 kB)"),
    "validate": ("/v1/scenarios/validate", BATCH_30S, "POST /v1/scenarios/validate (~3 kB)"),
}
CLIENT_PROCESSES = 2
WORKER_SERIES = re.compile(r'^imutwin_worker_requests\{pid="(\d+)"\} (\S+)$', re.M)


# ------------------------------------------------------------------------ the load (own process)

def client_main(port: int, threads: int, seconds: float, mix: str) -> None:
    """``threads`` clients, each on one kept-alive connection, posting until ``seconds`` are
    over; prints one JSON line: requests done, errors, latencies (s), this process's CPU (s)."""
    path, doc, _ = MIXES[mix]
    body = json.dumps(doc).encode()
    headers = {"Content-Type": "application/json", "Content-Length": str(len(body))}
    lat: list[list[float]] = [[] for _ in range(threads)]
    errors = [0] * threads
    cpu0 = time.process_time()
    end = time.monotonic() + seconds

    def run(i: int) -> None:
        conn = http.client.HTTPConnection(HOST, port, timeout=60)
        while time.monotonic() < end:
            t = time.perf_counter()
            try:
                conn.request("POST", path, body=body, headers=headers)
                r = conn.getresponse()
                r.read()
                if r.status == 200:
                    lat[i].append(time.perf_counter() - t)
                else:
                    errors[i] += 1
            except (OSError, http.client.HTTPException):
                errors[i] += 1
                conn.close()
                conn = http.client.HTTPConnection(HOST, port, timeout=60)
        conn.close()

    ts = [threading.Thread(target=run, args=(i,)) for i in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    print(json.dumps({"latencies": [x for xs in lat for x in xs], "errors": sum(errors),
                      "cpu_s": time.process_time() - cpu0}))


# ------------------------------------------------------------------------------- the servers

def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def proc_cpu_s(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def tree(pid: int) -> list[int]:
    """``pid`` and its children (the supervisor's workers)."""
    kids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    kids.append(int(entry.name))
            except OSError:
                continue
    return [pid, *kids]


class Server:
    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.port = free_port()
        env = {**os.environ, "PYTHONPATH": str(ROOT), "IMUTWIN_LOG_LEVEL": "warning"}
        self.proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(self.port),
                                      "--workers", str(workers)], cwd=ROOT, env=env,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_ready(self.proc, f"{self.url}/readyz", 120)
        except RuntimeError as exc:
            raise RuntimeError(f"imutwin serve --workers {workers} did not start: {exc}") from None

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}"

    def cpu_s(self) -> float:
        return sum(proc_cpu_s(p) for p in tree(self.proc.pid))

    def spread(self) -> dict[int, float]:
        text = httpx.get(f"{self.url}/metrics", timeout=30).text
        return {int(pid): float(v) for pid, v in WORKER_SERIES.findall(text)}

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)


def load(server: Server, clients: int, seconds: float, mix: str) -> dict[str, Any]:
    """One round: ``clients`` clients over CLIENT_PROCESSES processes for ``seconds``."""
    per = [clients // CLIENT_PROCESSES + (i < clients % CLIENT_PROCESSES) for i in range(CLIENT_PROCESSES)]
    cpu0 = server.cpu_s()
    t0 = time.monotonic()
    cmd = [sys.executable, __file__, "--client", str(server.port)]
    procs = [subprocess.Popen([*cmd, str(n), str(seconds), mix], cwd=ROOT, stdout=subprocess.PIPE, text=True)
             for n in per if n]
    outs = [json.loads(p.communicate(timeout=seconds + 120)[0]) for p in procs]
    wall = time.monotonic() - t0
    lat = sorted(x for o in outs for x in o["latencies"])
    return {"rps": len(lat) / seconds, "n": len(lat), "errors": sum(o["errors"] for o in outs),
            "p50_ms": 1e3 * lat[len(lat) // 2] if lat else float("nan"),
            "p99_ms": 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else float("nan"),
            "server_cpu_s": server.cpu_s() - cpu0, "client_cpu_s": sum(o["cpu_s"] for o in outs),
            "wall_s": wall}


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of one round (default 10)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds per server (default 3)")
    ap.add_argument("--clients", type=int, default=16, help="concurrent clients (default 16)")
    ap.add_argument("--quick", action="store_true", help="2 rounds of 4 s (a smoke run)")
    ap.add_argument("--mix", choices=sorted(MIXES), default="validate", help="the request (default validate)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="the servers (default 1 2)")
    ap.add_argument("--client", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client:
        client_main(int(args.client[0]), int(args.client[1]), float(args.client[2]), args.client[3])
        return 0
    if args.quick:
        args.seconds, args.rounds = 4.0, 2
    ns = list(dict.fromkeys(args.workers))
    print(f"imutwin workers bench: {os.cpu_count()} cores, python {sys.version.split()[0]}; "
          f"{args.clients} clients in {CLIENT_PROCESSES} processes; {MIXES[args.mix][2]}; "
          f"{args.rounds} rounds of {args.seconds:g} s per server")
    print(f"load average before: {loadavg()}")
    print(f"machine floor: {machine_jitter(3.0)}")
    servers = {n: Server(n) for n in ns}
    results: dict[int, list[dict[str, Any]]] = {n: [] for n in ns}
    spread0: dict[int, dict[int, float]] = {}
    spread: dict[int, dict[int, float]] = {}
    try:
        for s in servers.values():  # warm-up: first requests compile and fill caches in every worker
            load(s, args.clients, min(3.0, args.seconds), args.mix)
        spread0 = {n: servers[n].spread() for n in ns}
        for r in range(args.rounds):
            for n in (ns if r % 2 == 0 else ns[::-1]):  # interleaved: 1 2, 2 1, 1 2, ...
                res = load(servers[n], args.clients, args.seconds, args.mix)
                results[n].append(res)
                print(f"  round {r + 1}, --workers {n}: {res['rps']:6.1f} requests/s  "
                      f"p50 {res['p50_ms']:6.0f} ms  p99 {res['p99_ms']:6.0f} ms  errors {res['errors']}  "
                      f"server CPU {res['server_cpu_s'] / args.seconds:.2f} cores, "
                      f"clients' {res['client_cpu_s'] / args.seconds:.2f}", flush=True)
        spread = {n: servers[n].spread() for n in ns}
    finally:
        for s in servers.values():
            s.stop()

    print(f"load average after: {loadavg()}")
    print(f"machine floor: {machine_jitter(3.0)}")
    med = {n: statistics.median(x["rps"] for x in results[n]) for n in ns}
    for n in ns:
        done = sum(x["n"] for x in results[n])
        cpu = sum(x["server_cpu_s"] for x in results[n]) / max(done, 1)
        ccpu = sum(x["client_cpu_s"] for x in results[n]) / max(done, 1)
        per_worker = {pid: v - spread0[n].get(pid, 0.0) for pid, v in spread[n].items()}
        total = sum(per_worker.values()) or 1.0
        shares = ", ".join(f"{100 * v / total:.0f} %" for _, v in sorted(per_worker.items()))
        print(f"--workers {n}: median {med[n]:6.1f} requests/s over {args.rounds} rounds; server CPU "
              f"{1e3 * cpu:.1f} ms per request, clients' {1e3 * ccpu:.2f} ms"
              + (f"; requests per worker: {shares}" if per_worker else ""))
    if 1 in med and 2 in med:
        ratio = med[2] / med[1]
        print(f"ratio --workers 2 / --workers 1: {ratio:.2f}x   target: >= 1.7x "
              + ("met" if ratio >= 1.7 else "MISSED"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
