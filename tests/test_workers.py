"""``imutwin serve --workers N`` (service/workers.py): the pieces the workers share (slot files,
merged metrics) on their own, then real supervisors on 127.0.0.1 (tests/served.py).

The supervisors get ``TMPDIR`` = the test's folder: a run directory left by a supervisor
the harness had to kill stays there, not in /tmp.

Which worker takes a new connection is the kernel's choice. The live tests make it theirs by
stopping the other worker (SIGSTOP) while they connect: a stopped process cannot accept, so
the connection goes to the one left running; SIGCONT brings the other back. The supervisor
only kills a worker that misses its health check for HEALTHCHECK_S (30 s); no stop here
lasts more than a few seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from service.limits import HOLDER_BASE, SlotLimiter, holder_offset
from service.metrics import Histogram
from service.problems import ProblemError
from tests.served import ROOT, Served, served

RECV_S = 20.0  # generous: a busy 2-core machine stalls a process for seconds at times
RESPAWN_S = 60.0  # a replacement worker imports numpy, scipy and the app: seconds on a busy machine
# 10 minutes at 10 Hz: streams that hold their slot for the whole test and send little, so a
# client that reads nothing does not fill its queue (and its close is not held up behind it)
LONG_10HZ = {"version": 1, "duration_s": 600.0, "seed": 1,
             "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 99}}}
PY = [sys.executable, "-c"]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


# ------------------------------------------------------------------ slot files, one machine

HOLD_SCRIPT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from service.limits import SlotLimiter
    lim = SlotLimiter(int(sys.argv[2]), "streams", per_holder=int(sys.argv[3]), lock_path=Path(sys.argv[1]),
                      first=0)
    for holder in sys.argv[4:]:
        lim.acquire(holder)
    print("held", flush=True)
    time.sleep(120)
""")


@contextmanager
def holder_process(path: Path, limit: int, per_holder: int, *holders: str) -> Iterator[subprocess.Popen[str]]:
    """Another process holding slots of the slot file ``path`` (killed at the end)."""
    with subprocess.Popen([*PY, HOLD_SCRIPT, str(path), str(limit), str(per_holder), *holders],
                          env=_env(), stdout=subprocess.PIPE, text=True) as proc:
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
            yield proc
        finally:
            proc.kill()


def _refusal(lim: SlotLimiter, holder: str) -> str:
    with pytest.raises(ProblemError) as info:
        lim.acquire(holder)
    assert info.value.status == 429 and info.value.kind == "too-many-streams"
    return info.value.detail


def test_slots_of_one_file_count_for_every_process_and_a_dead_ones_come_back(tmp_path):
    path = tmp_path / "streams.slots"
    here = SlotLimiter(3, "streams", per_holder=2, lock_path=path)
    with holder_process(path, 3, 2, "addr:a", "addr:a") as other:
        # the other process holds a's share: a is refused here although this process holds nothing
        assert "this client (addr:a) has 2 streams open" in _refusal(here, "addr:a")
        here.acquire("addr:b")
        assert _refusal(here, "addr:c") == "3 streams are open; this server allows 3 (IMUTWIN_MAX_STREAMS)"
        assert here.held == 1 and here.held_by("addr:b") == 1  # this process's own
        other.kill()
        other.wait(timeout=10)
    # the kernel dropped the dead process's locks: its slots are free again
    here.acquire("addr:a")
    here.acquire("addr:a")
    assert "3 streams are open" in _refusal(here, "addr:c")
    here.release("addr:a")
    here.acquire("addr:c")
    assert here.held == 3


def test_a_run_of_slots_another_process_holds_is_skipped_in_one_step(tmp_path, monkeypatch):
    """Finding the free slot among 1,000 another process holds probes its runs, not its slots
    (the kernel keeps one lock record per run of adjacent bytes of one process)."""
    import fcntl

    path = tmp_path / "streams.slots"
    limit = 1001
    with holder_process(path, limit, limit, *["addr:a"] * (limit - 1)):
        # the other process holds slots 0..999 (its search starts at 0); this one starts at 1, so
        # the free slot (1000) is 999 held slots away
        here = SlotLimiter(limit, "streams", per_holder=limit, lock_path=path, first=1)
        calls = [0]
        lockf, fcntl_ = fcntl.lockf, fcntl.fcntl

        def counted(real: Any) -> Any:
            def call(*a: Any) -> Any:
                calls[0] += 1
                return real(*a)
            return call

        monkeypatch.setattr(fcntl, "lockf", counted(lockf))  # counted, then done for real
        monkeypatch.setattr(fcntl, "fcntl", counted(fcntl_))
        here.acquire("addr:b")  # the one free slot
        # one run: two calls to skip it, the successful lock, the per-client one (~1,000 one by one)
        assert calls[0] <= 6, calls[0]
        assert "1001 streams are open" in _refusal(here, "addr:b")


def test_a_process_never_counts_its_own_slot_twice():
    """POSIX locks belong to the process (locking a byte it holds succeeds again): the
    limiter's own bookkeeping is what stops it here."""
    lim = SlotLimiter(2, "devices", per_holder=2)
    lim.acquire("x")
    lim.acquire("x")
    with pytest.raises(ProblemError) as info:
        lim.acquire("y")
    assert info.value.kind == "too-many-devices"
    lim.release("x")
    lim.acquire("y")
    with pytest.raises(RuntimeError):
        lim.release("z")


def test_each_holder_has_its_own_run_of_bytes_past_the_total():
    runs = sorted((holder_offset(f"addr:10.0.0.{i}", 50), f"addr:10.0.0.{i}") for i in range(200))
    assert runs[0][0] >= HOLDER_BASE  # never inside the total's bytes (limit <= 10,000 < HOLDER_BASE)
    for (a, _), (b, _) in zip(runs, runs[1:], strict=False):
        assert b - a >= 50  # runs of 50 bytes never overlap (a 40-bit hash: a collision here is ~1e-8)
    assert holder_offset("key:ops", 10_000) < 2**63  # within an off_t at the largest per-client share
    assert holder_offset("key:ops", 4) == holder_offset("key:ops", 4)  # the same in every process


# --------------------------------------------------------------- metrics over processes

def test_histogram_add_counts_equals_observing_one_by_one():
    """add_counts writes prometheus_client's per-bucket values directly (service/metrics.py)."""
    xs = [0.0005, 0.003, 0.003, 0.2, 7.0]
    one = Histogram("one_seconds", "doc", (0.001, 0.01, 1.0))
    for x in xs:
        one.observe(x)
    batch = Histogram("one_seconds", "doc", (0.001, 0.01, 1.0))
    counts = [0] * len(batch.buckets)
    for x in xs:
        counts[batch.bucket_index(x)] += 1
    batch.add_counts(counts, sum(xs))
    assert one.render() == batch.render()
    assert 'one_seconds_bucket{le="0.01"} 3' in one.render()
    with pytest.raises(ValueError):
        batch.add_counts([1], 1.0)


WORKER_SCRIPT = textwrap.dedent("""
    import sys
    from service.metrics import Metrics
    m = Metrics()
    for _ in range(int(sys.argv[1])):
        m.requests.inc(1, "/v1/presets", "GET", "200")
        m.worker_requests.add(1)
    m.samples.inc(1000)
    m.active_streams.add(int(sys.argv[2]))
    m.stream_lateness.observe(0.003)
    print("done", flush=True)
    sys.stdin.read()  # alive until the test closes stdin
""")
RENDER_SCRIPT = textwrap.dedent("""
    import sys
    from prometheus_client.multiprocess import mark_process_dead
    from service.metrics import Metrics
    for pid in sys.argv[1:]:
        mark_process_dead(int(pid))
    sys.stdout.write(Metrics().render())
""")


def _lines(text: str) -> set[str]:
    return set(text.splitlines())


ROUTE = 'imutwin_http_requests_total{route="/v1/presets",method="GET",status="200"}'


def render(env: dict[str, str], *dead: int) -> set[str]:
    """/metrics' text as a fresh process renders it (after retiring the ``dead`` pids)."""
    out = subprocess.run([*PY, RENDER_SCRIPT, *map(str, dead)], env=env, capture_output=True, text=True,
                         check=True).stdout
    return _lines(out)


def test_metrics_from_several_processes_merge_into_the_services(tmp_path):
    env = {**_env(), "PROMETHEUS_MULTIPROC_DIR": str(tmp_path)}
    procs = [subprocess.Popen([*PY, WORKER_SCRIPT, str(n), str(streams)], env=env, text=True,
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE)
             for n, streams in ((3, 2), (4, 1))]
    try:
        for p in procs:
            assert p.stdout is not None and p.stdout.readline().strip() == "done"
        lines = render(env)
        assert f"{ROUTE} 7" in lines  # 3 + 4
        assert "imutwin_samples_generated_total 2000" in lines
        assert "imutwin_active_streams 3" in lines  # livesum: 2 + 1
        assert 'imutwin_stream_lateness_seconds_bucket{le="0.005"} 2' in lines
        assert "imutwin_stream_lateness_seconds_count 2" in lines
        assert {f'imutwin_worker_requests{{pid="{p.pid}"}} {n}'
                for p, n in zip(procs, (3, 4), strict=True)} <= lines
        # the first one dies: its gauges go (as the supervisor retires them), its counts stay
        procs[0].kill()
        procs[0].wait(timeout=10)
        lines = render(env, procs[0].pid)
        assert f"{ROUTE} 7" in lines
        assert "imutwin_active_streams 1" in lines
        assert not any(f'pid="{procs[0].pid}"' in ln for ln in lines)
    finally:
        for p in procs:
            p.kill()
            p.wait(timeout=10)
            for f in (p.stdin, p.stdout):
                if f is not None:
                    f.close()


def test_one_process_metrics_need_no_directory():
    env = {k: v for k, v in _env().items() if k != "PROMETHEUS_MULTIPROC_DIR"}
    lines = render(env)
    assert "imutwin_worker_requests 0" in lines  # one process: no pid label
    assert "imutwin_active_streams 0" in lines


# ------------------------------------------------------------------------- live supervisors

def workers_of(s: Served, n: int, within_s: float = RESPAWN_S) -> list[int]:
    """The pids of the supervisor's ``n`` workers once that many run (multiprocessing's
    resource tracker, also its child, is not one)."""
    deadline = time.monotonic() + within_s
    while True:
        pids = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                cmd = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if int(stat[1]) == s.proc.pid and b"spawn_main" in cmd:
                pids.append(int(entry.name))
        if len(pids) == n or time.monotonic() > deadline:
            assert len(pids) == n, f"{len(pids)} workers, not {n}:\n{s.log()[-3000:]}"
            return sorted(pids)
        time.sleep(0.2)


STOP_S = 2.0  # longest a worker stays stopped while another is waited for (far below HEALTHCHECK_S)


def ready_workers(s: Served, n: int) -> list[int]:
    """:func:`workers_of`, once each of them answers (a replacement takes a while to start)."""
    workers = workers_of(s, n)
    for w in workers:
        deadline = time.monotonic() + RESPAWN_S
        while True:
            try:
                with only(w, workers):
                    if httpx.get(f"{s.http}/readyz", timeout=STOP_S).status_code == 200:
                        break
            except httpx.TimeoutException:
                pass
            assert time.monotonic() < deadline, f"worker {w} never served:\n{s.log()[-3000:]}"
            time.sleep(0.5)  # the others run meanwhile
    return workers


@contextmanager
def only(worker: int, workers: list[int]) -> Iterator[None]:
    """New connections go to ``worker``: every other worker is stopped meanwhile."""
    others = [p for p in workers if p != worker]
    for p in others:
        os.kill(p, signal.SIGSTOP)
    try:
        yield
    finally:
        for p in others:
            os.kill(p, signal.SIGCONT)


def metrics_lines(s: Served) -> set[str]:
    return _lines(httpx.get(f"{s.http}/metrics", timeout=RECV_S).text)


def gauge(s: Served, name: str) -> float:
    return float(next(ln for ln in metrics_lines(s) if ln.startswith(name + " ")).split()[1])


@contextmanager
def open_stream(s: Served) -> Iterator[ClientConnection]:
    """A started real-time stream of :data:`LONG_10HZ` (binary frames)."""
    with connect(s.ws("/v1/streams"), open_timeout=RECV_S, compression=None, max_size=2**22) as ws:
        ws.send(json.dumps({"type": "start", "scenario": LONG_10HZ, "options": {"format": "binary"}}))
        msg = json.loads(ws.recv(timeout=RECV_S))
        assert msg["type"] == "start", msg
        yield ws


def refused_stream(s: Served) -> dict[str, Any]:
    with pytest.raises(InvalidStatus) as info, connect(s.ws("/v1/streams"), open_timeout=RECV_S):
        pass
    resp = info.value.response
    assert resp.status_code == 429, resp.status_code
    doc: dict[str, Any] = json.loads(resp.body or b"{}")
    return doc


PRESET_ROUTE = 'imutwin_http_requests_total{route="/v1/presets/{name}",method="GET",status="200"}'


def test_two_workers_both_serve_and_metrics_sum_over_them(tmp_path):
    with served(tmp_path, {"TMPDIR": str(tmp_path)}, args=("--workers", "2")) as s:
        workers = ready_workers(s, 2)
        sent = 0
        for w in workers:  # some requests to each worker for certain: the other one stopped
            with only(w, workers), httpx.Client(timeout=RECV_S) as c:
                for _ in range(5):
                    assert c.get(f"{s.http}/v1/presets/mpu6050").status_code == 200
                    sent += 1

        def one(_: int) -> int:  # then a burst on fresh connections, wherever the kernel puts them
            return httpx.get(f"{s.http}/v1/presets/mpu6050", timeout=RECV_S).status_code

        with ThreadPoolExecutor(8) as pool:
            assert set(pool.map(one, range(40))) == {200}
        sent += 40
        lines = metrics_lines(s)  # whichever worker answers, the same service-wide figures
        assert f"{PRESET_ROUTE} {sent}" in lines
        per_worker = {int(ln.split('"')[1]): float(ln.split()[1]) for ln in lines
                      if ln.startswith("imutwin_worker_requests{")}
        assert set(per_worker) == set(workers)
        assert all(v >= 5 for v in per_worker.values()), per_worker  # each answered its five at least
        # the figures do not depend on who answers the scrape
        for w in workers:
            with only(w, workers):
                assert f"{PRESET_ROUTE} {sent}" in metrics_lines(s)
        s.terminate(within_s=20.0)
        assert "Traceback" not in s.log(), s.log()


def test_the_stream_limit_is_the_services_and_a_killed_workers_slots_come_back(tmp_path):
    env = {"IMUTWIN_MAX_STREAMS": "4", "IMUTWIN_MAX_STREAMS_PER_CLIENT": "4", "TMPDIR": str(tmp_path)}
    with served(tmp_path, env, args=("--workers", "2")) as s, ExitStack() as stack:
        workers = ready_workers(s, 2)
        by_worker: dict[int, list[ClientConnection]] = {w: [] for w in workers}
        for w in workers:  # two streams in each worker
            with only(w, workers):
                for _ in range(2):
                    by_worker[w].append(stack.enter_context(open_stream(s)))
        assert gauge(s, "imutwin_active_streams") == 4
        for w in workers:  # the fifth is refused by either worker, as one process refuses it
            with only(w, workers):
                doc = refused_stream(s)
                assert doc["type"] == "urn:imutwin:problem:too-many-streams"
                assert doc["detail"] == "4 streams are open; this server allows 4 (IMUTWIN_MAX_STREAMS)"
        # a worker dies with its streams: the kernel frees its slots, the supervisor replaces it
        dead, alive = workers
        os.kill(dead, signal.SIGKILL)
        for ws in by_worker[dead]:
            with pytest.raises(ConnectionClosed):
                while True:
                    ws.recv(timeout=RECV_S)
        replaced = ready_workers(s, 2)
        assert dead not in replaced and alive in replaced
        assert gauge(s, "imutwin_active_streams") == 2  # the dead worker's gauge retired
        new = next(p for p in replaced if p != alive)
        with only(new, replaced):
            for _ in range(2):
                stack.enter_context(open_stream(s))
        assert refused_stream(s)["type"] == "urn:imutwin:problem:too-many-streams"
        assert gauge(s, "imutwin_active_streams") == 4
        assert "ended (exit code -9)" in s.log(), s.log()
        s.terminate(within_s=20.0)  # the open streams end at once: nothing waits for the grace period


def test_sigterm_to_the_supervisor_drains_every_worker_and_a_second_one_is_passed_on(tmp_path):
    """Each worker: a running stream (ends with ``end`` reason shutdown, close 1001), a client
    whose stream it cannot send to (keeps that worker draining: the grace period here is 60 s)
    and a kept-alive HTTP connection, on which /readyz turns 503 while the worker drains. A
    new connection is refused. The second SIGTERM reaches the workers: no more waiting."""
    grace_s = 60.0
    with ExitStack() as stack:
        env = {"IMUTWIN_SHUTDOWN_GRACE_S": str(grace_s), "TMPDIR": str(tmp_path)}
        s = stack.enter_context(served(tmp_path, env, args=("--workers", "2")))
        workers = ready_workers(s, 2)
        environ = (Path("/proc") / str(workers[0]) / "environ").read_bytes().split(b"\0")
        var = next(v for v in environ if v.startswith(b"PROMETHEUS_MULTIPROC_DIR="))
        run_dir = Path(var.split(b"=", 1)[1].decode()).parent
        assert run_dir.is_dir() and (run_dir / "streams.slots").exists()
        streams, keepalive = [], []
        for w in workers:
            with only(w, workers):
                streams.append(stack.enter_context(open_stream(s)))
                stack.enter_context(stalled_stream(s))
                c = stack.enter_context(httpx.Client(timeout=RECV_S))
                assert c.get(f"{s.http}/readyz").status_code == 200
                keepalive.append(c)
        time.sleep(STALL_S)
        t0 = time.monotonic()
        s.proc.send_signal(signal.SIGTERM)
        for ws in streams:
            end = None
            with pytest.raises(ConnectionClosed) as info:
                while True:
                    m = ws.recv(timeout=RECV_S)
                    if isinstance(m, str):
                        end = json.loads(m)
            assert info.value.rcvd is not None and info.value.rcvd.code == 1001
            assert end is not None and end["type"] == "end" and end["reason"] == "shutdown", end
        for c in keepalive:  # both workers still draining (their stalled clients): not ready
            r = c.get(f"{s.http}/readyz")
            assert r.status_code == 503 and r.json()["type"] == "urn:imutwin:problem:not-ready"
        with pytest.raises(httpx.ConnectError):  # nobody listens any more (the supervisor neither)
            httpx.get(f"{s.http}/healthz", timeout=RECV_S)
        assert s.proc.poll() is None  # still waiting for the stalled clients
        took = s.terminate(within_s=20.0)  # the second SIGTERM
        assert time.monotonic() - t0 < grace_s / 2, s.log()  # far from the 60 s grace period
        assert took < 15.0
        assert s.proc.returncode == 0
        assert "still running" not in s.log() and "Traceback" not in s.log(), s.log()
        assert not run_dir.exists()  # the supervisor removed its run directory
        assert not [p for p in workers if Path(f"/proc/{p}").exists()]  # and no worker outlived it


STALL_S = 3.0  # the stalled stream's ~4.5 MB/s fill the loopback buffers (a few MB) within this


@contextmanager
def stalled_stream(s: Served) -> Iterator[None]:
    """A stream whose client reads nothing after the handshake (tests/test_ws_server_process.py)."""
    from tests.test_ws_server_process import stalled_stream as stalled

    with stalled(s):
        yield


def test_serve_refuses_a_worker_count_out_of_range(capsys):
    from service.cli import main

    for bad in ("0", "257"):  # at least 1; at most 256 (Settings.workers)
        assert main(["serve", "--workers", bad]) == 2
        assert "IMUTWIN_WORKERS" in capsys.readouterr().err


def test_one_worker_is_one_process_without_a_supervisor(tmp_path):
    with served(tmp_path, {"TMPDIR": str(tmp_path)}) as s:  # IMUTWIN_WORKERS defaults to 1
        assert workers_of(s, 0) == []  # ready and serving, and no worker process under it
        lines = metrics_lines(s)
        assert any(ln.startswith("imutwin_worker_requests ") for ln in lines)  # one series, no pid
        assert not list(tmp_path.glob("imutwin-run-*"))  # no run directory either
        s.terminate(within_s=20.0)


def test_workers_whose_supervisor_is_killed_shut_down_by_themselves(tmp_path):
    """A supervisor killed outright cannot stop its workers: they notice (their parent changes)
    and shut down as on SIGTERM, instead of holding the port for ever."""
    with served(tmp_path, {"TMPDIR": str(tmp_path)}, args=("--workers", "2")) as s:
        workers = ready_workers(s, 2)
        s.proc.kill()
        s.proc.wait(timeout=10)
        deadline = time.monotonic() + RECV_S  # a 0.5 s poll, then the drain of an idle worker
        while any(Path(f"/proc/{p}").exists() for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in workers if Path(f"/proc/{p}").exists()], s.log()
        assert "the supervisor is gone; shutting down" in s.log()
        with pytest.raises(httpx.ConnectError):
            httpx.get(f"{s.http}/healthz", timeout=RECV_S)


def test_sighup_replaces_every_worker_and_the_service_keeps_answering(tmp_path):
    with served(tmp_path, {"TMPDIR": str(tmp_path)}, args=("--workers", "2")) as s:
        old = ready_workers(s, 2)
        s.proc.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 2 * RESPAWN_S
        while True:  # one at a time: each replacement serves before its predecessor is retired
            assert httpx.get(f"{s.http}/readyz", timeout=RECV_S).status_code == 200
            now = workers_of(s, 2)
            if not set(now) & set(old):
                break
            assert time.monotonic() < deadline, s.log()[-3000:]
            time.sleep(0.2)
        new = ready_workers(s, 2)
        per_worker = {int(ln.split('"')[1]) for ln in metrics_lines(s)
                      if ln.startswith("imutwin_worker_requests{")}
        assert per_worker <= set(new) and not per_worker & set(old)  # the retired workers' gauges are gone
        s.terminate(within_s=20.0)
