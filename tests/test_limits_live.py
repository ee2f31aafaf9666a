"""Connection and request limits through a real uvicorn on 127.0.0.1 (issue 9, defects 3-5).

Every server here is started by ``tests.test_ws_streams.live_server``, i.e. with
``service.ws.server.uvicorn_options(settings)``: the same protocol, timeouts and caps
``imutwin serve`` runs (one test runs ``imutwin serve`` itself, for its flags). Clients are
raw sockets, so they can do what httpx will not: stop mid-head, mid-body, or stop reading.

Timing bounds: each test sets its timeout to about a second and allows several seconds
beyond it. The machine is shared (2 cores, other test runs): scheduling delays of a few
hundred ms are common, a few seconds are not; what must fail is "never", which is what
the code did before (connections open for ever, producers parked until GC or 600 s).
"""

from __future__ import annotations

import json
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import anyio
import httpx
import pytest

from service.http_guard import HttpLimits, head_bytes_after, problem_response
from service.limits import BatchGate
from service.problems import ProblemError
from service.settings import Settings
from tests.served import served
from tests.test_ws_streams import LiveServer, live_server

SLACK_S = 4.0  # beyond each configured timeout: scheduling noise on a loaded 2-core machine
BIG_CSV = {"version": 1, "duration_s": 50.0, "seed": 3,  # 400 k rows at 8 kHz, ~50 MB of CSV: far more
           "output": {"fields": ["si", "counts"]}}        # than socket buffers and the prefetch queue hold


def settings(**kw: Any) -> Settings:
    base: dict[str, Any] = {"log_level": "info", "header_timeout_s": 30.0, "body_timeout_s": 30.0,
                            "write_timeout_s": 30.0, "keep_alive_timeout_s": 30.0}
    return Settings(**{**base, **kw})


@pytest.fixture
def srv(request: pytest.FixtureRequest) -> Iterator[LiveServer]:
    """A server with the test's ``@pytest.mark.parametrize('srv', [settings(...)], indirect=True)``."""
    with live_server(request.param) as s:
        yield s


@pytest.fixture
def connect(srv: LiveServer) -> Iterator[Callable[..., socket.socket]]:
    """Opens raw sockets to ``srv``; closes those still open before the server stops (a
    failed test's stalled client must not hold up the next)."""
    opened: list[socket.socket] = []

    def open_(rcvbuf: int | None = None) -> socket.socket:
        opened.append(raw(srv, rcvbuf))
        return opened[-1]

    yield open_
    for s in opened:
        s.close()


def with_settings(**kw: Any) -> pytest.MarkDecorator:
    return pytest.mark.parametrize("srv", [settings(**kw)], indirect=True, ids=[""])


def raw(srv: LiveServer, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket()
    if rcvbuf is not None:  # before connect, so the window is small from the start
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect((srv.host, srv.port))
    return s


def head(path: str, method: str = "GET", extra: str = "", **headers: str) -> bytes:
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1"]
    lines += [f"{k.replace('_', '-')}: {v}" for k, v in headers.items()]
    return ("\r\n".join(lines) + "\r\n" + extra + "\r\n").encode()


def read_until_closed(s: socket.socket, within_s: float) -> tuple[bytes, bool]:
    """Everything the server sends until it closes (True) or ``within_s`` passes (False)."""
    got = b""
    deadline = time.monotonic() + within_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return got, False
        s.settimeout(left)
        try:
            part = s.recv(65536)
        except TimeoutError:
            return got, False
        except ConnectionResetError:
            return got, True
        if not part:
            return got, True
        got += part


def read_response(s: socket.socket, within_s: float = 5.0) -> bytes:
    """One whole response (head and Content-Length body): the server may send the two in
    separate writes, and what follows on a kept-alive connection must not be taken with it."""
    got = b""
    deadline = time.monotonic() + within_s
    while True:
        head_part, sep, body = got.partition(b"\r\n\r\n")
        if sep:
            m = re.search(rb"(?i)content-length: *(\d+)", head_part)
            if m and len(body) >= int(m.group(1)):
                return got
        s.settimeout(max(0.01, deadline - time.monotonic()))
        part = s.recv(65536)
        if not part:
            return got
        got += part


def status_of(response: bytes) -> int:
    m = re.match(rb"HTTP/1\.1 (\d{3}) ", response)
    assert m, response[:200]
    return int(m.group(1))


def problem_of(response: bytes) -> dict[str, Any]:
    head_part, _, body = response.partition(b"\r\n\r\n")
    assert b"content-type: application/problem+json" in head_part.lower(), head_part
    doc: dict[str, Any] = json.loads(body)
    return doc


def metric(srv: LiveServer, series: str) -> float:
    """The value of one exposition line (``name{labels}``), 0 if absent."""
    text = httpx.get(f"{srv.http}/metrics", timeout=5.0).text
    for ln in text.splitlines():
        if ln.startswith(series + " "):
            return float(ln.split()[1])
    return 0.0


def wait_for(pred: Any, within_s: float, step_s: float = 0.05) -> float:
    """Seconds until ``pred()`` held; fails after ``within_s``."""
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > within_s:
            raise AssertionError(f"not within {within_s} s")
        time.sleep(step_s)
    return time.monotonic() - t0


def prefetch_threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name == "imutwin-prefetch" and t.is_alive()}


def no_500s(srv: LiveServer) -> bool:
    text = httpx.get(f"{srv.http}/metrics", timeout=5.0).text
    return not any('status="500"' in ln for ln in text.splitlines())


# ---------------------------------------------------------------- pure helpers (defined in http_guard)

def test_head_bytes_counts_up_to_the_blank_line_and_across_reads():
    assert head_bytes_after(0, b"", b"GET / HTTP/1.1\r\nHost: x\r\n\r\nBODY") == (27, True)
    assert head_bytes_after(0, b"", b"GET / HTTP/1.1\r\n") == (16, False)
    # the terminator split across reads ("\r\n" then "\r\n"), and h11's bare-LF form
    assert head_bytes_after(16, b"\r\n", b"\r\nxyz") == (18, True)
    assert head_bytes_after(5, b"a\n", b"\nrest") == (6, True)


def test_problem_response_is_a_complete_closing_http_response():
    raw_bytes = problem_response(408, "request-timeout", "late", retry_after_s=3)
    assert status_of(raw_bytes) == 408
    doc = problem_of(raw_bytes)
    assert doc["type"] == "urn:imutwin:problem:request-timeout" and doc["detail"] == "late"
    head_part, _, body = raw_bytes.partition(b"\r\n\r\n")
    assert f"content-length: {len(body)}".encode() in head_part
    assert b"connection: close" in head_part and b"retry-after: 3" in head_part


def test_http_limits_come_from_the_settings():
    s = Settings(header_timeout_s=3.0, write_timeout_s=4.0, max_header_bytes=2048, max_connections=7)
    assert HttpLimits.from_settings(s) == HttpLimits(3.0, 4.0, 2048, 7)


def test_every_serve_flag_sets_a_setting():
    from service.cli import _ENV_FLAGS, build_parser

    argv = ["serve", "--header-timeout", "2", "--body-timeout", "3", "--keep-alive-timeout", "4",
            "--write-timeout", "5", "--max-connections", "6", "--max-header-bytes", "7000",
            "--max-concurrent-batches", "8", "--batch-queue", "9"]
    args = vars(build_parser().parse_args(argv))
    given = {dest: args[dest] for dest in _ENV_FLAGS if args[dest] is not None}
    assert len(given) == 8  # every flag above landed on its own dest
    s = Settings(**given)  # each dest is a field, and the values pass its bounds
    assert (s.header_timeout_s, s.max_connections, s.batch_queue_s) == (2.0, 6, 9.0)
    assert all(env == "IMUTWIN_" + dest.upper() for dest, env in _ENV_FLAGS.items())


def test_batch_gate_waits_then_refuses_and_hands_slots_over_in_order():
    async def main() -> None:
        gate = BatchGate(limit=1, wait_s=0.2)
        await gate.acquire()
        with pytest.raises(ProblemError) as exc:  # nobody releases: refused after wait_s
            await gate.acquire()
        assert exc.value.status == 503 and exc.value.kind == "overloaded"
        assert exc.value.headers["Retry-After"] == "1"
        order: list[int] = []

        async def waiter(i: int) -> None:
            gate.wait_s = 5.0
            async with gate.slot():
                order.append(i)
                await anyio.sleep(0.01)

        async with anyio.create_task_group() as tg:
            for i in range(3):
                tg.start_soon(waiter, i)
                await anyio.sleep(0.02)  # queued in this order
            gate.release()  # the first acquire's slot, handed to waiter 0, then on
        assert order == [0, 1, 2] and gate.held == 0

    anyio.run(main)


# ---------------------------------------------------------------- defect 3: disconnects are not 500s

@with_settings()
def test_a_client_gone_mid_upload_is_a_499_not_a_500(srv, connect, caplog):
    caplog.set_level("INFO", logger="imutwin")
    before = metric(srv, 'imutwin_http_requests_total{route="/v1/simulations",method="POST",status="499"}')
    s = connect()
    s.sendall(head("/v1/simulations", "POST", Content_Type="application/json", Content_Length="1000000")
              + b'{"version"')  # 10 bytes of the announced 1,000,000
    s.close()
    series = 'imutwin_http_requests_total{route="/v1/simulations",method="POST",status="499"}'
    wait_for(lambda: metric(srv, series) == before + 1, within_s=SLACK_S)
    assert metric(srv, 'imutwin_http_client_disconnects_total{phase="request"}') >= 1
    assert no_500s(srv)
    errors = [r for r in caplog.records if r.levelno >= 40]
    assert not errors, [r.getMessage() for r in errors]
    gone = [r for r in caplog.records if "went away" in r.getMessage()]
    assert len(gone) == 1 and gone[0].exc_info is None  # one line, no traceback


@with_settings()
def test_a_client_gone_mid_download_is_a_499_and_stops_its_producer_at_once(srv, connect, caplog):
    caplog.set_level("INFO", logger="imutwin")
    before = prefetch_threads()
    s = connect(rcvbuf=4096)
    body = json.dumps(BIG_CSV).encode()
    s.sendall(head("/v1/simulations?format=csv", "POST", Content_Type="application/json",
                   Content_Length=str(len(body))) + body)
    assert s.recv(4096).startswith(b"HTTP/1.1 200")  # a chunked batch: its first bytes are enough
    ours = wait_for_new_threads(before)
    time.sleep(0.5)  # it fills its queue and the socket buffers, then waits on the client
    assert all(t.is_alive() for t in ours), "the batch ended on its own: make it bigger"
    s.close()  # unread data: the kernel resets the connection
    took = wait_for(lambda: not any(t.is_alive() for t in ours), within_s=SLACK_S)
    # One block's work (tens of ms) plus the producer's 0.1 s poll; measured 0.05 s (the first
    # check) on a quiet run; 2 s leaves room for a loaded machine, "never" (GC or 600 s) fails.
    assert took < 2.0, took
    wait_for(lambda: metric(srv, 'imutwin_http_client_disconnects_total{phase="response"}') == 1, SLACK_S)
    assert metric(srv, 'imutwin_http_requests_total{route="/v1/simulations",method="POST",status="499"}') == 1
    assert no_500s(srv)
    assert not [r for r in caplog.records if r.levelno >= 40]


def wait_for_new_threads(before: set[threading.Thread]) -> set[threading.Thread]:
    found: set[threading.Thread] = set()

    def started() -> bool:
        found.update(prefetch_threads() - before)
        return bool(found)

    wait_for(started, within_s=10.0)
    return found


# ---------------------------------------------------------------- defect 4: a stalled reader is dropped

@with_settings(write_timeout_s=1.0)
def test_a_client_that_never_reads_is_dropped_after_the_write_timeout(srv, connect):
    before = prefetch_threads()
    s = connect(rcvbuf=4096)
    body = json.dumps(BIG_CSV).encode()
    s.sendall(head("/v1/simulations?format=csv", "POST", Content_Type="application/json",
                   Content_Length=str(len(body))) + body)
    ours = wait_for_new_threads(before)
    t0 = time.monotonic()
    # connected, reading nothing: the server gives up after ~1 s of a full send buffer
    wait_for(lambda: not any(t.is_alive() for t in ours), within_s=1.0 + SLACK_S)
    waited = time.monotonic() - t0
    assert waited >= 0.5, waited  # not before the timeout could have run (the batch is ~40 MB)
    wait_for(lambda: metric(srv, 'imutwin_http_client_disconnects_total{phase="response"}') == 1, SLACK_S)
    assert no_500s(srv)
    _, closed = read_until_closed(s, within_s=SLACK_S)  # the connection itself is gone
    assert closed
    s.close()
    assert httpx.get(f"{srv.http}/healthz", timeout=5.0).status_code == 200


# ---------------------------------------------------------------- defect 5: timeouts and caps

@with_settings(header_timeout_s=1.0)
def test_half_sent_request_heads_are_all_closed_after_the_header_timeout(srv, connect):
    n = 50
    socks = [connect() for _ in range(n)]
    t0 = time.monotonic()
    for i, s in enumerate(socks):
        if i % 2:
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Half: ")  # half a head
        # the even ones send nothing at all
    replies = []
    for s in socks:
        got, closed = read_until_closed(s, within_s=max(0.1, t0 + 1.0 + SLACK_S - time.monotonic()))
        assert closed, "still open"
        replies.append(got)
        s.close()
    elapsed = time.monotonic() - t0
    assert elapsed < 1.0 + SLACK_S, elapsed
    assert all(status_of(r) == 408 for r in replies if r)
    assert problem_of(replies[1])["type"] == "urn:imutwin:problem:request-timeout"
    assert httpx.get(f"{srv.http}/healthz", timeout=5.0).status_code == 200


@with_settings(header_timeout_s=1.5)
def test_a_head_dribbled_byte_by_byte_is_cut_off_too(srv, connect):
    s = connect()
    t0 = time.monotonic()
    closed = False
    for ch in b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: " + b"a" * 200:
        try:
            s.sendall(bytes([ch]))
        except (BrokenPipeError, ConnectionResetError):
            closed = True
            break
        got, closed = read_until_closed(s, within_s=0.2)  # a byte every 0.2 s resets no idle timer
        if closed:
            break
    assert closed and time.monotonic() - t0 < 1.5 + SLACK_S
    s.close()


@with_settings(header_timeout_s=1.0, keep_alive_timeout_s=1.0)
def test_the_header_timeout_applies_to_each_request_on_a_kept_alive_connection(srv, connect):
    s = connect()
    s.sendall(head("/healthz"))
    s.settimeout(5.0)
    assert read_response(s).startswith(b"HTTP/1.1 200")
    s.sendall(b"GET /healthz HTTP/1.1\r\n")  # the second request stops mid-head
    got, closed = read_until_closed(s, within_s=1.0 + SLACK_S)
    assert closed and status_of(got) == 408
    s.close()
    s = connect()  # and an idle kept-alive connection goes after keep_alive_timeout_s (uvicorn's)
    s.sendall(head("/healthz"))
    got, closed = read_until_closed(s, within_s=1.0 + SLACK_S)
    assert closed and status_of(got) == 200
    s.close()


@with_settings(max_header_bytes=8192)
def test_a_head_over_max_header_bytes_is_a_431(srv, connect):
    # 12 KiB: over the cap but under h11's own 16 KiB default, so only the cap can refuse it
    s = connect()
    s.sendall(head("/healthz", X_Pad="a" * 12 * 1024))
    got, closed = read_until_closed(s, within_s=SLACK_S)
    assert closed and status_of(got) == 431
    assert problem_of(got)["type"] == "urn:imutwin:problem:header-too-large"
    s.close()
    # a 7 KiB head is served
    r = httpx.get(f"{srv.http}/healthz", headers={"X-Pad": "a" * 7 * 1024}, timeout=5.0)
    assert r.status_code == 200


@with_settings()  # the default cap, 16 KiB
def test_a_100_kib_head_is_refused_by_default(srv, connect):
    s = connect()
    got = b""
    try:
        s.sendall(head("/healthz", X_Pad="a" * 100 * 1024))
        got, closed = read_until_closed(s, within_s=SLACK_S)
    except (BrokenPipeError, ConnectionResetError):
        closed = True  # refused while we were still sending
    assert closed and (not got or status_of(got) == 431)
    s.close()


@with_settings(body_timeout_s=1.0)
def test_a_body_that_stops_coming_is_a_408_after_the_body_timeout(srv, connect):
    s = connect()
    t0 = time.monotonic()
    s.sendall(head("/v1/simulations", "POST", Content_Type="application/json", Content_Length="100")
              + b'{"version"')
    got, closed = read_until_closed(s, within_s=1.0 + SLACK_S)
    assert closed and time.monotonic() - t0 >= 0.9  # not before the timeout
    assert status_of(got) == 408
    assert problem_of(got)["type"] == "urn:imutwin:problem:request-timeout"
    s.close()
    series = 'imutwin_http_requests_total{route="/v1/simulations",method="POST",status="408"}'
    assert metric(srv, series) == 1


@with_settings(max_connections=5, header_timeout_s=30.0)
def test_a_request_past_max_connections_is_a_503_with_retry_after(srv, connect):
    idle = [connect() for _ in range(5)]
    time.sleep(0.3)  # the server has accepted them
    s = connect()
    s.sendall(head("/healthz"))
    got, closed = read_until_closed(s, within_s=SLACK_S)
    assert closed and status_of(got) == 503
    assert b"retry-after: 1" in got.lower()
    assert problem_of(got)["type"] == "urn:imutwin:problem:overloaded"
    s.close()
    for c in idle:
        c.close()
    wait_for(lambda: httpx.get(f"{srv.http}/healthz", timeout=5.0).status_code == 200, SLACK_S)


@with_settings(max_concurrent_batches=1, batch_queue_s=0.5)
def test_a_batch_past_max_concurrent_batches_waits_then_is_a_503(srv):
    small = {"version": 1, "duration_s": 1.0, "seed": 1}
    with httpx.Client(timeout=30.0) as client, client.stream(
            "POST", f"{srv.http}/v1/simulations?format=csv", json=BIG_CSV) as held:
        assert held.status_code == 200
        chunks = held.iter_raw()  # kept: a discarded iter_raw() closes the response
        next(chunks)  # streaming: the only slot is taken until this response ends
        t0 = time.monotonic()
        r = httpx.post(f"{srv.http}/v1/simulations?format=csv", json=small, timeout=30.0)
        waited = time.monotonic() - t0
        assert r.status_code == 503 and r.headers["retry-after"] == "1"
        assert r.headers["content-type"] == "application/problem+json"
        assert r.json()["type"] == "urn:imutwin:problem:overloaded"
        assert waited >= 0.45, waited  # it waited batch_queue_s for a slot first
        r = httpx.post(f"{srv.http}/v1/scenarios/validate", json=small, timeout=30.0)
        assert r.status_code == 503  # validate shares the slots
        assert srv.gauge("imutwin_active_batches") == 1
    # the held response ended (client closed): its slot is free again
    wait_for(lambda: srv.gauge("imutwin_active_batches") == 0, SLACK_S)
    r = httpx.post(f"{srv.http}/v1/simulations?format=csv", json=small, timeout=30.0)
    assert r.status_code == 200


# ---------------------------------------------------------------- the flags of `imutwin serve`

def test_serve_flags_reach_the_protocol_and_the_factory(tmp_path):
    flags = ("--header-timeout", "1", "--body-timeout", "1", "--max-header-bytes", "4096")
    with served(tmp_path, args=flags) as sv:
        live = LiveServer("127.0.0.1", sv.port, None, None)  # type: ignore[arg-type]  # a subprocess: no app, no thread
        s = raw(live)  # --header-timeout: the protocol
        s.sendall(b"GET /healthz HTTP/1.1\r\n")
        got, closed = read_until_closed(s, within_s=1.0 + SLACK_S)
        assert closed and status_of(got) == 408
        s.close()
        s = raw(live)  # --max-header-bytes: the protocol
        s.sendall(head("/healthz", X_Pad="a" * 6000))
        got, closed = read_until_closed(s, within_s=SLACK_S)
        assert closed and status_of(got) == 431
        s.close()
        s = raw(live)  # --body-timeout: the app, built by the factory from the environment
        s.sendall(head("/v1/scenarios/validate", "POST", Content_Type="application/json",
                       Content_Length="50") + b"{")
        got, closed = read_until_closed(s, within_s=1.0 + SLACK_S)
        assert closed and status_of(got) == 408
        s.close()
