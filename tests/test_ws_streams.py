"""``/v1/streams`` through a real uvicorn on 127.0.0.1 (a free port, a background thread,
``create_app(Settings(...))``), with the ``websockets`` client.

Timing assertions carry wide margins: this machine runs other work, and the client runs in
the server's process (one GIL). What they must catch is a systematic error - frames early,
or a schedule that drifts - not a scheduling hiccup.
"""

from __future__ import annotations

import json
import socket
import struct
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np
import pytest
import uvicorn
from fastapi import FastAPI
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from service.app import create_app
from service.convert import parse_scenario, scenario_to_config
from service.settings import Settings
from service.ws.frames import HEADER_BYTES, MAGIC, decode_binary, wire_columns
from service.ws.server import server_class, uvicorn_options
from sim_core.simulation import FIELDS, run

STARTUP_S = 15.0
RECV_S = 10.0
HEALTH_S = 5.0  # an answering server replies in milliseconds; 5 s absorbs a busy machine's stalls


@dataclass
class LiveServer:
    host: str
    port: int
    app: FastAPI
    thread: threading.Thread
    server: Any = None  # the uvicorn server (ImutwinServer)
    loop: Any = None  # its event loop

    def healthy(self) -> bool:
        """The server thread runs and answers /healthz within HEALTH_S."""
        if not self.thread.is_alive():
            return False
        try:
            return httpx.get(f"{self.http}/healthz", timeout=HEALTH_S).status_code == 200
        except httpx.TransportError:
            return False

    def ws(self, path: str) -> str:
        return f"ws://{self.host}:{self.port}{path}"

    @property
    def http(self) -> str:
        return f"http://{self.host}:{self.port}"

    def gauge(self, name: str) -> float:
        text = httpx.get(f"{self.http}/metrics", timeout=5.0).text
        line = next(ln for ln in text.splitlines() if ln.startswith(name + " "))
        return float(line.split()[1])

    def wait_gauge(self, name: str, value: float, within_s: float = 3.0) -> float:
        deadline = time.monotonic() + within_s
        while True:
            v = self.gauge(name)
            if v == value or time.monotonic() > deadline:
                return v
            time.sleep(0.02)


def scheduling_noise_s(n: int = 100) -> float:
    """This machine's scheduling noise now: the 90th percentile of how late a 1 ms sleep
    wakes in this thread (0.1 ms on a quiet machine, tens of ms on a loaded one), over
    ``n`` sleeps (about 0.15 s). Timing bounds add a multiple of it, so they stay tight on a
    quiet machine and do not fail on a busy one for a hiccup rather than a defect."""
    late = []
    for _ in range(n):
        t = time.perf_counter()
        time.sleep(0.001)
        late.append(time.perf_counter() - t - 0.001)
    return float(np.quantile(late, 0.9))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def live_server(settings: Settings, stop_s: float = 15.0, app: Any = None) -> Iterator[LiveServer]:
    """uvicorn serving create_app(settings) (or ``app``) in a daemon thread, as ``imutwin
    serve`` runs it (the service's uvicorn options and server class: WebSocket sessions end
    with 1001 when it stops)."""
    app = create_app(settings) if app is None else app
    port = _free_port()
    config = uvicorn.Config(app, host="127.0.0.1", port=port, lifespan="on",
                            **uvicorn_options(settings))
    server = server_class()(config)
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    deadline = time.monotonic() + STARTUP_S
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            pytest.fail("uvicorn did not start")
        time.sleep(0.02)
    live = LiveServer("127.0.0.1", port, app, thread, server, server_loop(server))
    try:
        yield live
    finally:
        server.should_exit = True
        thread.join(timeout=stop_s)
        assert not thread.is_alive(), "uvicorn did not stop"


def server_loop(server: Any) -> Any:
    """The event loop a started uvicorn server runs on (from its listening sockets)."""
    return server.servers[0].get_loop()


class SharedServer:
    """One live server for a module's tests, checked after each test: a test that leaves it
    not answering fails in its own teardown, and the next test gets a new server (a wedged
    shared server once failed 16 tests after the one that wedged it)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._stack: ExitStack | None = None
        self._live: LiveServer | None = None

    def _get(self) -> LiveServer:
        if self._live is None:
            self._stack = ExitStack()
            self._live = self._stack.enter_context(live_server(self.settings))
        return self._live

    def _discard(self) -> None:
        stack, self._stack, self._live = self._stack, None, None
        if stack is not None:
            try:
                stack.close()
            except AssertionError:  # a wedged server's thread (daemon) is left behind
                pass

    def per_test(self) -> Iterator[LiveServer]:
        live = self._get()
        yield live
        if not live.healthy():
            self._discard()
            pytest.fail(f"the live server stopped answering during this test (/healthz in {HEALTH_S} s); "
                        "the next test gets a new one")

    def close(self) -> None:
        self._discard()


SETTINGS = Settings(max_streams=3, max_streams_per_client=3, max_message_bytes=64 * 1024,
                    max_stream_duration_s=600.0, log_level="warning")


@pytest.fixture(scope="module")
def shared() -> Iterator[SharedServer]:
    sh = SharedServer(SETTINGS)
    yield sh
    sh.close()


@pytest.fixture
def srv(shared: SharedServer) -> Iterator[LiveServer]:
    yield from shared.per_test()


@pytest.fixture(params=["loop", "thread"])
def pump_on(request: pytest.FixtureRequest, srv: LiveServer,
            monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The test runs twice: with the pump's rounds where cheap blocks put them, on the event
    loop, and with every round in the generation thread (engine.INLINE_BLOCK_MAX_S below any
    block); the server's engine counts where its rounds ran."""
    from service.ws import engine as eng

    if request.param == "thread":
        monkeypatch.setattr(eng, "INLINE_BLOCK_MAX_S", -1.0)
    e = srv.app.state.stream_engine
    loop0, thread0 = e.rounds_on_loop, e.rounds_in_thread
    yield request.param
    if request.param == "thread":
        assert e.rounds_in_thread > thread0 and e.rounds_on_loop == loop0
    else:
        assert e.rounds_on_loop > loop0


def open_ws(srv: LiveServer, path: str = "/v1/streams", **kw: Any) -> ClientConnection:
    kw.setdefault("compression", None)
    kw.setdefault("max_size", 2**22)
    return connect(srv.ws(path), open_timeout=10, close_timeout=5, **kw)


def start(ws: ClientConnection, scenario: dict[str, Any], **options: Any) -> dict[str, Any]:
    ws.send(json.dumps({"type": "start", "scenario": scenario, "options": options}))
    msg = json.loads(ws.recv(timeout=RECV_S))
    assert msg["type"] == "start", msg
    return msg


def closed(ws: ClientConnection, within_s: float = RECV_S) -> tuple[list[Any], int, str]:
    """Read until the server closes: (messages before the close, code, reason)."""
    got: list[Any] = []
    deadline = time.monotonic() + within_s
    try:
        while time.monotonic() < deadline:
            m = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            got.append(m if isinstance(m, bytes) else json.loads(m))
    except ConnectionClosed as exc:
        assert exc.rcvd is not None
        return got, exc.rcvd.code, exc.rcvd.reason
    raise AssertionError(f"not closed within {within_s} s")


@dataclass
class Received:
    start: dict[str, Any]
    frames: list[dict[str, Any]]  # seq, first_sample, n, last, columns, t (arrival, monotonic)
    others: list[dict[str, Any]]
    end: dict[str, Any] | None
    t_start: float


def read_stream(ws: ClientConnection, start_msg: dict[str, Any], until: str = "end") -> Received:
    t0 = time.monotonic()
    frames, others = [], []
    end = None
    while True:
        m = ws.recv(timeout=RECV_S)
        now = time.monotonic()
        if isinstance(m, bytes):
            f = decode_binary(m, start_msg["columns"])
            frames.append({"seq": f.seq, "first_sample": f.first_sample, "n": f.n, "last": f.last,
                           "columns": f.columns, "t": now})
            continue
        d = json.loads(m)
        if d["type"] == "data":
            d["columns"] = {k: np.asarray(v) for k, v in d["columns"].items()}
            d["t"] = now
            frames.append(d)
        elif d["type"] == "end":
            end = d
            break
        else:
            others.append(d)
            if d["type"] == until:
                break
    return Received(start_msg, frames, others, end, t0)


def concat(frames: list[dict[str, Any]], name: str) -> np.ndarray:
    return np.concatenate([f["columns"][name] for f in frames])


# ---------------------------------------------------------------------- stream = batch

BATCH_SCENARIO: dict[str, Any] = {
    "version": 1, "duration_s": 10.0, "seed": 1234,
    # DLPF_CFG 0, SMPLRT_DIV 7: 1 kHz out of 8 kHz, generation blocks of 512 samples, so
    # 10 s crosses 19 block boundaries, most of them inside frames of 777 samples
    "sensor": {"preset": "mpu6050", "chip": {"dlpf_cfg": 0, "smplrt_div": 7, "fs_sel": 1}},
    "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 30.0, "pitch_rate_dps": -12.0,
                            "roll_rate_dps": 7.0}},
    "temperature": {"type": "warmup", "ambient_degc": 20.0, "rise_degc": 8.0, "tau_s": 30.0},
    "output": {"fields": ["si", "counts", "temperature", "truth"]},
}


@pytest.fixture(scope="module")
def batch_expected() -> dict[str, np.ndarray]:
    """What the batch holds: sim_core.simulation.run of the converted config, through the
    service's own columns (the same transform the REST batch applies)."""
    conv = scenario_to_config(parse_scenario(json.dumps(BATCH_SCENARIO)))
    block = run(conv.config, seed=conv.seed, fields=FIELDS)
    cols = {c.name: np.asarray(c.get(block)) for c in conv.output.columns}
    # and the SI columns are the core's fields themselves
    for i, a in enumerate("xyz"):
        assert np.array_equal(cols[f"gyro_{a}_rad_s"], block.gyro_rad_s[:, i])
        assert np.array_equal(cols[f"accel_{a}_counts"], block.accel_counts[:, i])  # type: ignore[index]
    return cols


def _same_bits(got: np.ndarray, want: np.ndarray) -> bool:
    if got.dtype.kind == "f":
        want = want.astype(got.dtype)  # float32 frames: the batch's float64 rounded once
        return got.shape == want.shape and np.array_equal(got.view(np.uint8), want.view(np.uint8))
    return bool(np.array_equal(got, want))


@pytest.mark.parametrize("fmt", ["json", "binary"])
def test_stream_equals_batch_bit_for_bit(srv, batch_expected, fmt, pump_on):
    with open_ws(srv) as ws:
        st = start(ws, BATCH_SCENARIO, format=fmt, samples_per_frame=777, pace="max")
        r = read_stream(ws, st)
        _, code, reason = closed(ws)
    n = 10_000
    assert st["n_samples"] == n and st["seed"] == 1234 and st["output_rate_hz"] == 1000.0
    assert st["n_frames"] == 13 and st["policy"] == "backpressure" and st["pace"] == "max"
    assert [f["seq"] for f in r.frames] == list(range(13))
    assert [f["first_sample"] for f in r.frames] == [777 * k for k in range(13)]
    assert [f["last"] for f in r.frames] == [False] * 12 + [True]
    names = [c["name"] for c in st["columns"]]
    assert sorted(names) == sorted(batch_expected)
    for name in names:
        got = concat(r.frames, name)
        assert len(got) == n, name
        assert _same_bits(got, batch_expected[name]), name
    assert r.end is not None and r.end["reason"] == "complete"
    assert r.end["samples_sent"] == n and r.end["samples_skipped"] == 0 and r.end["gaps"] == 0
    assert (code, reason) == (1000, "complete")


def test_binary_float32_frames(srv, batch_expected):
    doc = {**BATCH_SCENARIO, "duration_s": 2.0}
    with open_ws(srv) as ws:
        st = start(ws, doc, format="binary", binary_float="float32", samples_per_frame=333, pace="max")
        r = read_stream(ws, st)
    dtypes = {c["name"]: c["dtype"] for c in st["columns"]}
    assert dtypes["t_s"] == dtypes["t_true_s"] == "float64"  # times stay float64
    assert dtypes["gyro_x_rad_s"] == "float32" and dtypes["gyro_x_counts"] == "int16"
    # payload order: every float64 column, then float32, then int16, so each is aligned
    order = [dtypes[c["name"]] for c in st["columns"]]
    assert order == sorted(order, key=["float64", "float32", "int16"].index)
    layout = st["binary"]
    assert layout["header_bytes"] == HEADER_BYTES == 32 and layout["magic"] == MAGIC.decode()
    for name, dt in dtypes.items():
        got = concat(r.frames, name)
        want = batch_expected[name][:2000]
        assert got.dtype == np.dtype({"float64": "<f8", "float32": "<f4", "int16": "<i2"}[dt])
        assert _same_bits(got, want), name  # float32: the batch's float64 rounded once


def test_binary_header_layout_by_hand(srv):
    """Decode one frame with struct alone, as a C or JS client would from the document."""
    doc = {"version": 1, "duration_s": 0.2, "seed": 5, "sensor": {"chip": {"dlpf_cfg": 3}},
           "output": {"fields": ["si", "counts"]}}
    with open_ws(srv) as ws:
        st = start(ws, doc, format="binary", samples_per_frame=64, pace="max")
        frame = ws.recv(timeout=RECV_S)
    assert isinstance(frame, bytes)
    magic, version, flags, hbytes, seq, n, first, mask, size = struct.unpack_from("<4sBBHIIQII", frame)
    assert (magic, version, flags, hbytes, seq, n, first) == (b"IMUF", 1, 0, 32, 0, 64, 0)
    k = len(st["columns"])
    assert mask == (1 << k) - 1 and size == len(frame) - 32 == 64 * (7 * 8 + 7 * 2)
    t = np.frombuffer(frame, "<f8", 64, 32)
    assert np.array_equal(t, np.arange(64) / 1000.0)
    az = st["columns"].index(next(c for c in st["columns"] if c["name"] == "accel_z_counts"))
    off = 32 + 7 * 64 * 8 + (az - 7) * 64 * 2
    counts = np.frombuffer(frame, "<i2", 64, off)
    assert abs(float(np.mean(counts)) - 16384) < 200  # level at rest, +/-2 g: +1 g on Z


# ----------------------------------------------------------------------------- pacing

def test_realtime_pacing_follows_the_stream_clock(srv):
    """1 kHz, frames of 20 samples at 2x: a frame every 10 ms for 1.5 s. Deadlines come
    from the start (t0 + (first + n) / (rate * speed)), so lateness does not grow along the
    stream; with sleeps that accumulated it would grow by the per-sleep overshoot each frame."""
    doc = {"version": 1, "duration_s": 3.0, "seed": 2, "sensor": {"chip": {"dlpf_cfg": 3}}}
    with open_ws(srv) as ws:
        st = start(ws, doc, format="binary", samples_per_frame=20, speed=2.0)
        r = read_stream(ws, st)
    noise = scheduling_noise_s()  # measured now: the bounds below widen with it on a busy machine
    assert st["frame_interval_s"] == pytest.approx(0.01) and st["pace"] == "realtime"
    assert len(r.frames) == 150
    lateness = np.array([f["t"] - r.t_start - (f["first_sample"] + f["n"]) / 2000.0 for f in r.frames])
    # never early (the client's t0 is the start message's arrival, after the server's t0)
    assert lateness.min() > -0.005 - noise, (lateness.min(), noise)
    assert np.median(lateness) < 0.02 + 2 * noise, (np.median(lateness), noise)
    # no drift: the second half is not later than the first, beyond noise (sleeps that
    # accumulated would add their overshoot, 0.1-1 ms, per frame: 8-75 ms over 75 frames)
    first, second = np.median(lateness[:75]), np.median(lateness[75:])
    assert second - first < 0.01 + 2 * noise, (first, second, noise)
    total = r.frames[-1]["t"] - r.t_start
    assert 1.5 <= total + 0.005 + noise and total < 1.5 + 0.25 + 4 * noise, (total, noise)
    assert r.end is not None and r.end["lateness_s"]["p50"] < 0.02 + 2 * noise, (r.end, noise)
    assert not [o for o in r.others if o["type"] == "gap"]


def test_pause_resume_stop_and_heartbeats(srv):
    doc = {"version": 1, "duration_s": 30.0, "seed": 3, "sensor": {"chip": {"dlpf_cfg": 3}}}
    with open_ws(srv) as ws:
        st = start(ws, doc, format="json", samples_per_frame=10, heartbeat_s=0.1)
        seen = []
        while len(seen) < 5:
            m = json.loads(ws.recv(timeout=RECV_S))
            if m["type"] == "data":
                seen.append(m)
        ws.send(json.dumps({"type": "pause"}))
        before_ack = []
        while True:
            m = json.loads(ws.recv(timeout=RECV_S))
            if m["type"] == "paused":
                break
            before_ack.append(m)
        paused_at = time.monotonic()
        during = []
        while time.monotonic() - paused_at < 0.6:
            during.append(json.loads(ws.recv(timeout=RECV_S)))
        assert during and all(m["type"] == "heartbeat" and m["paused"] for m in during), during
        assert len(during) >= 3  # every 0.1 s without other messages
        ws.send(json.dumps({"type": "ping", "id": 7}))
        ws.send(json.dumps({"type": "resume"}))
        after = []
        while len([m for m in after if m["type"] == "data"]) < 5:
            after.append(json.loads(ws.recv(timeout=RECV_S)))
        kinds = [m["type"] for m in after]
        assert kinds.index("pong") < kinds.index("resumed") < kinds.index("data")
        pong = next(m for m in after if m["type"] == "pong")
        assert pong["id"] == 7
        resumed = next(m for m in after if m["type"] == "resumed")
        assert resumed["paused_total_s"] >= 0.55
        ws.send(json.dumps({"type": "stop"}))
        rest, code, reason = closed(ws)
    data = seen + [m for m in before_ack + after + rest if isinstance(m, dict) and m["type"] == "data"]
    seqs = [m["seq"] for m in data]
    assert seqs == list(range(len(seqs)))  # nothing lost or repeated across pause and resume
    end = rest[-1]
    assert end["type"] == "end" and end["reason"] == "stopped" and (code, reason) == (1000, "stopped")
    assert end["samples_sent"] == 10 * len(seqs) and end["paused_total_s"] >= 0.55
    assert st["n_samples"] == 30_000 > end["samples_sent"]


def test_a_stream_paused_too_long_is_closed(srv, monkeypatch):
    from service.ws import engine

    monkeypatch.setattr(engine, "MAX_PAUSE_S", 0.3)  # the server runs in this process
    with open_ws(srv) as ws:
        start(ws, {**SMALL_REALTIME, "duration_s": 30.0}, samples_per_frame=100, heartbeat_s=0.1)
        ws.send(json.dumps({"type": "pause"}))
        got, code, reason = closed(ws)
    assert code == 1008 and reason == "paused for more than 0.3 s"
    assert got[-1]["type"] == "error" and got[-1]["problem"]["type"].endswith(":paused-too-long")
    assert srv.wait_gauge("imutwin_active_streams", 0) == 0


SMALL_REALTIME = {"version": 1, "duration_s": 1.0, "sensor": {"chip": {"dlpf_cfg": 3}}}


# ------------------------------------------------------------------------- slow readers

def _slow_client(srv: LiveServer) -> ClientConnection:
    """A client that buffers little: a 32 KiB receive buffer and a 1-message queue."""
    sock = socket.create_connection(("127.0.0.1", srv.port))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32768)
    return open_ws(srv, sock=sock, max_queue=1)


# 8 kHz, every column, 4x real time in frames of 32 samples: 1000 frames of ~18 KB a second,
# so a client that stops reading for a second fills the kernel's socket buffers (a few MB)
# and the server's sends block
FAST_8K = {"version": 1, "duration_s": 12.0, "seed": 9,
           "output": {"fields": ["si", "counts", "temperature", "truth"]}}
FAST_OPTIONS = {"format": "json", "samples_per_frame": 32, "speed": 4.0, "queue_frames": 16}


def test_slow_reader_with_policy_close_is_closed_with_a_reason(srv):
    with _slow_client(srv) as ws:
        st = start(ws, FAST_8K, **FAST_OPTIONS, policy="close")
        assert st["queue_frames"] == 16 and st["max_lag_s"] == pytest.approx(0.1)
        time.sleep(1.0)  # read nothing: the server's sends block, the stream falls behind
        got, code, reason = closed(ws)
    assert code == 1008 and "behind" in reason and "policy 'close'" in reason
    err = got[-1]
    assert err["type"] == "error" and err["problem"]["type"].endswith(":client-too-slow")
    assert srv.wait_gauge("imutwin_active_streams", 0) == 0


def test_slow_reader_with_policy_skip_gets_gaps_and_every_sample_accounted(srv, pump_on):
    with _slow_client(srv) as ws:
        st = start(ws, FAST_8K, **FAST_OPTIONS, policy="skip")
        time.sleep(1.5)
        r = read_stream(ws, st)
    gaps = [o for o in r.others if o["type"] == "gap"]
    assert gaps, "a client 1 s behind a 0.1 s queue must skip"
    spans = sorted([(f["first_sample"], f["n"]) for f in r.frames]
                   + [(g["first_sample"], g["n_samples"]) for g in gaps])
    pos = 0
    for first, n in spans:  # frames and gaps tile the stream: no overlap, no hole
        assert first == pos, (first, pos)
        pos += n
    assert pos == st["n_samples"] == 96_000
    assert r.end is not None
    assert r.end["samples_skipped"] == sum(g["n_samples"] for g in gaps) > 0
    assert r.end["samples_sent"] + r.end["samples_skipped"] == 96_000 and r.end["gaps"] == len(gaps)
    # what was sent is still the batch's samples, at the right indices
    t = concat(r.frames, "t_s")
    idx = np.concatenate([np.arange(f["first_sample"], f["first_sample"] + f["n"]) for f in r.frames])
    assert np.array_equal(t, idx / 8000.0)
    assert srv.gauge("imutwin_stream_samples_skipped_total") >= r.end["samples_skipped"]


def test_a_vanishing_client_frees_its_stream_at_once(srv):
    assert srv.wait_gauge("imutwin_active_streams", 0) == 0
    with _slow_client(srv) as ws:
        start(ws, {**FAST_8K, "duration_s": 600.0}, **FAST_OPTIONS)
        assert srv.gauge("imutwin_active_streams") == 1
        time.sleep(0.5)  # the server is blocked sending to a client that does not read
        sock = ws.socket
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # RST, no FIN
        sock.close()
        t = time.monotonic()
        within_s = 2.0 + 20 * scheduling_noise_s()  # "at once": well under the 15 s stall timeout
        assert srv.wait_gauge("imutwin_active_streams", 0, within_s=within_s) == 0
        assert time.monotonic() - t < within_s
    deadline = time.monotonic() + 2.0
    while srv.app.state.stream_engine.active and time.monotonic() < deadline:
        time.sleep(0.02)
    assert srv.app.state.stream_engine.active == 0


@pytest.mark.parametrize(("seq", "elapsed_s", "expected"), [
    (10, 1.0, 19),  # 1 s at 1000 samples/s in frames of 50: frame 19 ends at 1.0 s, the one due now
    (10, 0.1, 11),  # the frame due now is behind seq: still skip past seq itself
    (10, 100.0, 99),  # past the stream's end: the last frame (99 of 100), never beyond
    (99, 100.0, 99),  # at the last frame: nothing to skip (the wedge looped here for ever)
])
def test_skip_target(seq, elapsed_s, expected):
    from service.ws.engine import skip_target

    assert skip_target(seq, elapsed_s, 1000.0, 50, 100) == expected


def _source(duration_s: float, **scenario: Any) -> Any:
    from service.batch import convert
    from service.convert import start_simulation
    from service.ws.engine import FrameSource
    from service.ws.frames import wire_columns

    doc = {"version": 1, "duration_s": duration_s, "seed": 3, **scenario}
    conv = convert(parse_scenario(json.dumps(doc)))
    return FrameSource(start_simulation(conv), wire_columns(conv.output, "binary", "float64"), "binary", 50,
                       lambda n: None)


def test_produce_stops_at_its_deadline_and_resumes_where_it_stopped():
    """A long skip (a stream far behind) is done a block at a time past the deadline, over
    several calls, and ends in the same frames as one call without a deadline."""
    whole = _source(12.0).produce(5, skip_until=1900)  # 96 000 samples at 8 kHz: 1920 frames, 47 blocks
    src = _source(12.0)
    calls, got = 0, []
    while len(got) < 5:
        got += src.produce(5 - len(got), skip_until=1900, deadline=0.0)  # always past its deadline
        calls += 1
    assert calls > 2  # several blocks to generate: one per call past the deadline
    assert [f[0] for f in got] == [f[0] for f in whole] == [1900, 1901, 1902, 1903, 1904]
    assert [f[3] for f in got] == [f[3] for f in whole]  # the same bytes


def test_a_one_second_stream_computes_about_one_second():
    # DLPF_CFG 3: 1 kHz, 2 048-sample blocks; the run's only block is computed to 1 024
    # samples (16 granules of 64), not a whole block (model 0.1.0: 32 768, 32 s of samples)
    src = _source(1.0, sensor={"chip": {"dlpf_cfg": 3}})
    frames = src.prime(4)
    while not src.exhausted:
        frames += src.produce(4, 0)
    assert sum(f[2] for f in frames) == 1000 and src.sim.samples_computed == 1024


def test_a_stream_holds_its_unread_rows_not_whole_blocks():
    # after the first block (2 048 rows) and a first queue of 20 frames (1 000 rows), 1 048
    # rows wait: 20 encoded frames of 50 rows of 7 float64 columns (a 32-byte header each)
    # and the 48 rows of the next frame; each frame is freed as it is queued
    src = _source(60.0, sensor={"chip": {"dlpf_cfg": 3}})
    src.prime(20)
    b = src.buffer
    assert b.rows == 1048 and b.frames == 20
    assert b.nbytes == 1048 * 7 * 8 + 20 * 32
    src.produce(20, 0)  # 1 000 more rows queued: their frames are freed
    assert b.rows == 48 and b.frames == 0 and b.nbytes == 48 * 7 * 8


def test_a_frame_buffer_encodes_the_frames_one_by_one_would_whatever_the_blocks():
    """FrameBuffer.append encodes every frame a block completes at once: the same frames as
    encode_binary / encode_json one frame at a time, for blocks that do not fall on frame
    boundaries, three dtype groups (8-, 4- and 2-byte items, offsets inside a frame that are
    not multiples of the larger items) and a short last frame."""
    from service.ws.frames import FrameBuffer, encode_binary, encode_json

    conv = scenario_to_config(parse_scenario(json.dumps({"version": 1, "duration_s": 0.1, "seed": 2,
                                                         "output": {"fields": ["si", "counts"]}})))
    whole = run(conv.config, seed=conv.seed, fields=FIELDS)  # 800 samples at 8 kHz
    for fmt, ftype in (("binary", "float32"), ("json", "float64")):
        cols = wire_columns(conv.output, fmt, ftype)
        assert len({c.dtype for c in cols}) == (3 if fmt == "binary" else 2)
        buf = FrameBuffer(cols, fmt, 33, 800)  # 24 frames of 33 and a last one of 8
        for a, b in ((0, 100), (100, 101), (101, 450), (450, 800)):
            buf.append(whole.slice(a, b))
        got = [buf.take() for _ in range(buf.frames)]
        assert [g[0] for g in got] == list(range(25)) and got[-1][2] == 8 and buf.rows == 0
        groups: dict[str, list[Any]] = {}
        for c in cols:
            groups.setdefault(c.dtype, []).append(c)
        for seq, first, n, payload in got:
            parts = [np.stack([c.source.get(whole)[first:first + n].astype(dt) for c in cs])
                     for dt, cs in groups.items()]
            last = seq == 24
            if fmt == "binary":
                assert payload == encode_binary(seq, first, parts, n, last, (1 << len(cols)) - 1)
            else:
                names = [[c.name for c in cs] for cs in groups.values()]
                assert payload == encode_json(seq, first, parts, names, n, last)


def test_a_running_stream_holds_its_queue_not_the_frames_it_sent(srv):
    # what a stream holds in frames is its bounded queue and the frames encoded ahead in its
    # buffer (plus one being sent): the session kept its first queue's 20 frames alive, sent,
    # to its end (~57 kB a 1 kHz stream). Counted with tracemalloc in this process (the live
    # server's thread): every binary frame of 50 samples of the 7 SI columns is one bytes
    # object of 33 + 32 + 50 * 7 * 8 bytes.
    import tracemalloc

    from service.ws import frames

    frame_size = sys.getsizeof(bytes(HEADER_BYTES + 50 * 7 * 8))
    doc = {**SMALL_REALTIME, "duration_s": 4.0}
    tracemalloc.start()
    try:
        with ExitStack() as stack:
            socks = [stack.enter_context(open_ws(srv)) for _ in range(3)]
            starts = [start(ws, {**doc, "seed": i}, format="binary", samples_per_frame=50)
                      for i, ws in enumerate(socks)]
            for ws in socks:  # past the first queue: 30 of the 80 frames (1.5 s)
                for _ in range(30):
                    assert isinstance(ws.recv(timeout=RECV_S), bytes)
            engine = srv.app.state.stream_engine

            def unsent() -> int:  # queued or encoded ahead, now (the server's thread goes on)
                return sum(len(st.queue) + st.source.buffer.frames for st in list(engine._streams))

            before = unsent()
            snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(True, frames.__file__)])
            after = unsent()
    finally:
        tracemalloc.stop()
    held = sum(1 for t in snap.traces if t.size == frame_size)
    queue = starts[0]["queue_frames"]
    assert queue == 20  # 1 s of 50 ms frames (the default queue span)
    # frames are only made a block at a time and only freed once sent, so what is held is at
    # most the larger of the two counts, plus one a stream in flight
    assert 0 < held <= max(before, after) + len(socks), (held, before, after)  # the leak: +30 a stream


def test_a_crowd_with_its_own_seeds_shares_one_conversion():
    from service.ws.engine import ScenarioCache

    cache = ScenarioCache(size=2)
    base = {"version": 1, "duration_s": 2.0, "sensor": {"chip": {"dlpf_cfg": 3}}}
    a = cache.convert(parse_scenario(json.dumps({**base, "seed": 1})))
    b = cache.convert(parse_scenario(json.dumps({**base, "seed": 2})))
    assert cache.hits == 1 and (a.seed, b.seed) == (1, 2) and a.config is b.config
    # the unit drawn from the preset's spread is part of the scenario: another conversion
    unit = {**base, "seed": 2, "sensor": {"chip": {"dlpf_cfg": 3}, "unit_seed": 5}}
    c = cache.convert(parse_scenario(json.dumps(unit)))
    assert cache.hits == 1 and c.config is not a.config
    # and a stream of a shared conversion is the batch of its own scenario, bit for bit
    want = run(scenario_to_config(parse_scenario(json.dumps({**base, "seed": 2}))).config,
               seed=2, fields=FIELDS)
    got = run(b.config, seed=b.seed, fields=FIELDS)
    assert np.array_equal(got.gyro_rad_s, want.gyro_rad_s)
    assert np.array_equal(got.accel_counts, want.accel_counts)


def test_the_switch_interval_is_short_only_while_streams_run(srv):
    # the generation thread and the event loop share the GIL (engine.SWITCH_INTERVAL_S); a
    # process without streams (batches, tests, an app embedded elsewhere) keeps its own
    import sys

    from service.ws.engine import SWITCH_INTERVAL_S

    def settled() -> float:  # the pump of an earlier test's stream notices it has none left
        deadline = time.monotonic() + 5.0  # (within a scan, 0.5 s)
        while sys.getswitchinterval() == SWITCH_INTERVAL_S and time.monotonic() < deadline:
            time.sleep(0.05)
        return sys.getswitchinterval()

    before = settled()
    assert before != SWITCH_INTERVAL_S
    with open_ws(srv) as ws:
        st = start(ws, SMALL_REALTIME, format="binary", samples_per_frame=100)
        during = sys.getswitchinterval()
        read_stream(ws, st)
    assert during == SWITCH_INTERVAL_S and settled() == before


def test_the_pump_returns_free_pages_after_admissions(srv):
    # TRIM_AFTER_ADMISSIONS_S (3 s) after the last admission, while a stream runs, the pump
    # hands the admission threads' freed pages back once (service.memory.release_free_pages)
    from service.ws.engine import TRIM_AFTER_ADMISSIONS_S

    engine = srv.app.state.stream_engine
    before = engine.trims
    with open_ws(srv) as ws:
        st = start(ws, {**SMALL_REALTIME, "duration_s": TRIM_AFTER_ADMISSIONS_S + 1.5}, format="binary",
                    samples_per_frame=100)
        r = read_stream(ws, st)
    assert r.end is not None and r.end["reason"] == "complete"
    assert engine.trims == before + 1


def test_the_pump_returns_free_pages_every_interval_while_streams_run(srv, monkeypatch):
    # rounds on the event loop fragment the main heap (engine.TRIM_INTERVAL_S): while a stream
    # runs the pump hands free pages back every interval, admissions or not
    from service.ws import engine as eng

    monkeypatch.setattr(eng, "TRIM_INTERVAL_S", 0.5)
    monkeypatch.setattr(eng, "TRIM_AFTER_ADMISSIONS_S", 1e9)  # only the interval trims here
    engine = srv.app.state.stream_engine
    before = engine.trims
    with open_ws(srv) as ws:
        st = start(ws, {**SMALL_REALTIME, "duration_s": 3.0}, format="binary", samples_per_frame=100)
        r = read_stream(ws, st)
    assert r.end is not None and r.end["reason"] == "complete"
    # 3 s at one every 0.5 s (the pump looks at least every SCAN_INTERVAL_S, 0.5 s)
    assert 3 <= engine.trims - before <= 8


# ------------------------------------------------------------------ refusals and limits

SMALL = {"version": 1, "duration_s": 1.0, "sensor": {"chip": {"dlpf_cfg": 3}}}


def _error_close(ws: ClientConnection) -> tuple[dict[str, Any], int, str]:
    got, code, reason = closed(ws)
    assert got and got[-1]["type"] == "error", got
    return got[-1]["problem"], code, reason


@pytest.mark.parametrize(("message", "pointer", "status"), [
    ("not json", None, 400),
    (json.dumps([1, 2]), None, 400),
    (json.dumps({"type": "go", "scenario": SMALL}), "/type", 422),
    (json.dumps({"type": "start", "scenario": {**SMALL, "duration_s": -1}}), "/scenario/duration_s", 422),
    (json.dumps({"type": "start", "scenario": {**SMALL, "duration_s": 10_000}}), "/scenario/duration_s", 422),
    (json.dumps({"type": "start", "scenario": SMALL, "options": {"samples_per_frame": 0}}),
     "/options/samples_per_frame", 422),
    (json.dumps({"type": "start", "scenario": SMALL, "options": {"pace": "max", "policy": "skip"}}),
     "/options", 422),
    # 8 kHz in frames of 1 sample: 8000 frames per second in real time is refused
    (json.dumps({"type": "start", "scenario": {"version": 1, "duration_s": 1},
                 "options": {"samples_per_frame": 1}}), "/options/samples_per_frame", 422),
    (json.dumps({"type": "start", "scenario": SMALL, "extra": 1}), "/extra", 422),
])
def test_bad_start_messages_close_1008_with_the_problem(srv, message, pointer, status):
    with open_ws(srv) as ws:
        ws.send(message)
        problem, code, reason = _error_close(ws)
    assert code == 1008 and reason and len(reason.encode()) <= 123
    assert problem["status"] == status and problem["type"].startswith("urn:imutwin:problem:")
    if pointer is not None:
        assert problem["pointer"].startswith(pointer), problem
    assert srv.wait_gauge("imutwin_active_streams", 0) == 0


def test_binary_start_message_is_refused(srv):
    with open_ws(srv) as ws:
        ws.send(b"\x00\x01")
        problem, code, _ = _error_close(ws)
    assert code == 1008 and "JSON text message" in problem["detail"]


def test_oversized_messages_close_1009(srv):
    with open_ws(srv) as ws:  # the first message: over max_message_bytes (64 KiB here)
        ws.send(json.dumps({"type": "start", "scenario": {**SMALL, "description": "x" * 70_000}}))
        _, code, reason = closed(ws)
    assert code == 1009 and reason
    with open_ws(srv) as ws:  # a control message over 4 KiB
        start(ws, {**SMALL, "duration_s": 30.0}, samples_per_frame=100)
        ws.send(json.dumps({"type": "ping", "id": "y" * 5000}))
        got, code, reason = closed(ws)
    assert code == 1009 and "4096" in reason
    assert got[-1]["type"] == "error" and got[-1]["problem"]["status"] == 413


def test_unknown_control_message_closes_1008(srv):
    with open_ws(srv) as ws:
        start(ws, {**SMALL, "duration_s": 30.0}, samples_per_frame=100)
        ws.send(json.dumps({"type": "rewind"}))
        problem, code, reason = _error_close(ws)
    assert code == 1008 and "rewind" in reason and problem["status"] == 422


def test_drain_ends_open_streams_with_1001_and_refuses_new_ones_with_503():
    """The app's drain() (what ImutwinServer calls on SIGTERM, before uvicorn's own
    shutdown), called here on the server's loop: a running stream gets ``end`` (reason
    shutdown) and close 1001, a handshake after it a 503 problem."""
    import asyncio

    with live_server(SETTINGS) as s, open_ws(s) as ws:
        start(ws, {**SMALL, "duration_s": 60.0}, samples_per_frame=100)
        drain = s.server.lifespan.state["imutwin.drain"]
        done = asyncio.run_coroutine_threadsafe(drain(5.0), s.loop)
        got, code, reason = closed(ws)
        done.result(timeout=RECV_S)
        assert code == 1001 and reason == "the server is shutting down"
        end = [m for m in got if isinstance(m, dict) and m.get("type") == "end"]
        assert end and end[-1]["reason"] == "shutdown", got[-3:]
        with pytest.raises(InvalidStatus) as info, open_ws(s):
            pass
        assert info.value.response.status_code == 503
        assert json.loads(info.value.response.body)["type"].endswith(":not-ready")


def test_the_stream_limit_refuses_with_a_reason(srv):
    assert srv.wait_gauge("imutwin_active_streams", 0) == 0
    doc = {**SMALL, "duration_s": 60.0}
    with ExitStack() as stack:
        for _ in range(3):
            start(stack.enter_context(open_ws(srv)), doc, samples_per_frame=100)
        assert srv.gauge("imutwin_active_streams") == 3
        with pytest.raises(InvalidStatus) as info, open_ws(srv):
            pass
        resp = info.value.response
        assert resp.status_code == 429 and resp.headers["Retry-After"] == "1"
        body = json.loads(resp.body)
        assert body["type"] == "urn:imutwin:problem:too-many-streams"
        assert "3 streams are open; this server allows 3" in body["detail"]
    assert srv.wait_gauge("imutwin_active_streams", 0) == 0
    with open_ws(srv) as ws:  # free again
        assert read_stream(ws, start(ws, SMALL, pace="max")).end is not None


def test_origin_must_be_allowed(srv):
    with pytest.raises(InvalidStatus) as info, open_ws(srv, origin="http://elsewhere.example"):
        pass
    assert info.value.response.status_code == 403
    assert "elsewhere.example" in json.loads(info.value.response.body)["detail"]
    with open_ws(srv, origin=f"http://127.0.0.1:{srv.port}") as ws:
        assert read_stream(ws, start(ws, SMALL, pace="max")).end is not None


def test_permessage_deflate_only_when_asked(srv):
    with open_ws(srv, compression="deflate") as ws:  # offered, as browsers do: not taken
        assert "Sec-WebSocket-Extensions" not in ws.response.headers
        assert read_stream(ws, start(ws, SMALL, pace="max")).end is not None
    with open_ws(srv, "/v1/streams?deflate=1", compression="deflate") as ws:
        assert "permessage-deflate" in ws.response.headers["Sec-WebSocket-Extensions"]
        st = start(ws, SMALL, pace="max", samples_per_frame=500)
        r = read_stream(ws, st)
    assert sum(f["n"] for f in r.frames) == 1000


@pytest.mark.parametrize("length", [0, 1, 125, 126, 2832, 65535, 65536, 70000])
@pytest.mark.parametrize("text", [False, True])
def test_the_protocols_frame_head_is_the_frame_websockets_writes(length, text):
    from websockets.frames import Frame, Opcode

    from service.ws.protocol import OP_BINARY, OP_TEXT, frame_head

    payload = bytes(i % 97 + 32 for i in range(length))  # ASCII: valid UTF-8 text too
    ours = frame_head(OP_TEXT if text else OP_BINARY, length) + payload
    assert ours == Frame(Opcode.TEXT if text else Opcode.BINARY, payload).serialize(mask=False)


def test_the_servers_send_nowait_writes_at_once_and_refuses_a_full_socket():
    """service/ws/server.py's protocol offers the ``imutwin.send_nowait`` scope extension (the
    stream dispatcher's write): a message goes out at once, in order with the ASGI sends, and
    a socket whose client does not read is refused (False) instead of waited for; the ASGI
    send then waits for room, and nothing is lost."""
    from service.ws.common import SEND_NOWAIT

    accepted: list[int] = []

    async def app(scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "lifespan":
            while (m := await receive())["type"] != "lifespan.shutdown":
                await send({"type": m["type"] + ".complete"})
            await send({"type": "lifespan.shutdown.complete"})
            return
        await receive()
        await send({"type": "websocket.accept"})
        nowait = scope["extensions"][SEND_NOWAIT]["send"]
        assert nowait("hello")  # text
        k = 0
        while k < 4000 and nowait(k.to_bytes(4, "little") + bytes(65532)):  # 64 KiB each
            k += 1
        accepted.append(k)
        await send({"type": "websocket.send", "bytes": k.to_bytes(4, "little")})  # waits for room
        await send({"type": "websocket.send", "text": json.dumps({"accepted": k})})
        await send({"type": "websocket.close", "code": 1000})

    with live_server(Settings(), app=app) as srv:
        sock = socket.create_connection((srv.host, srv.port))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32768)
        with connect(srv.ws("/"), sock=sock, open_timeout=10, max_queue=1, max_size=2**20) as ws:
            deadline = time.monotonic() + RECV_S
            while not accepted and time.monotonic() < deadline:  # read nothing until refused
                time.sleep(0.02)
            assert ws.recv(timeout=RECV_S) == "hello"
            got = []
            while isinstance(m := ws.recv(timeout=RECV_S), bytes):
                got.append(int.from_bytes(m[:4], "little"))
            k = accepted[0]
    # a 32 KiB receive buffer and the server's socket buffers hold far less than 4000 x 64 KiB
    assert 0 < k < 4000
    assert got == list(range(k + 1)) and json.loads(m) == {"accepted": k}


# ----------------------------------------------------------------------- the documents

def test_asyncapi_and_docs_describe_what_the_code_sends():
    """openapi/asyncapi.yaml and docs/websocket.md are hand-written: every header field,
    message type, option and device opcode the code has must be in them, as the code has it."""
    import pathlib
    import re

    from service.ws import devices as dev
    from service.ws.frames import HEADER, HEADER_FIELDS
    from service.ws.messages import STREAM_CLIENT_MESSAGES, STREAM_SERVER_MESSAGES, StreamOptions

    root = pathlib.Path(__file__).resolve().parents[1]
    api = (root / "openapi" / "asyncapi.yaml").read_text()
    md = (root / "docs" / "websocket.md").read_text()
    assert api.startswith("asyncapi: 3.0.0")
    sizes = {"bytes[4]": 4, "u8": 1, "u16": 2, "u32": 4, "u64": 8}
    for name, offset, typ in HEADER_FIELDS:
        row = rf"\|\s*{offset}\s*\|\s*{sizes[typ]}\s*\|\s*{re.escape(typ)}\s*\|\s*{name}\b"
        assert re.search(row, api), (name, "asyncapi.yaml")
        assert re.search(row, md), (name, "websocket.md")
    assert sum(sizes[t] for _, _, t in HEADER_FIELDS) == HEADER.size == 32
    assert HEADER.format in api and HEADER.format in md
    for kind in set(STREAM_SERVER_MESSAGES) | set(STREAM_CLIENT_MESSAGES):
        assert re.search(rf"(const: {kind}\b|enum: \[[^\]]*\b{kind}\b)", api), kind
    options = api[api.index("    StreamOptions:\n"):api.index("    Control:\n")]
    for name in StreamOptions.model_fields:
        assert f"        {name}:\n" in options, name
        assert f"`{name}`" in md, name
    for op, name in ((dev.OP_READ, "READ"), (dev.OP_WRITE, "WRITE"), (dev.OP_ADVANCE, "ADVANCE"),
                     (dev.OP_TICKS, "TICKS"), (dev.OP_STATUS, "STATUS"), (dev.OP_FIFO, "FIFO")):
        assert f"| 0x{op:02x} | {name} |" in api, name
        assert f"`0x{op:02x}` {name}" in md, name
    for op in ("read", "write", "fifo", "transfer", "advance", "status"):
        assert f"op: {{const: {op}}}" in api, op


def test_an_mpu9250_stream_carries_the_magnetometer_as_the_batch_does(srv):
    # the magnetometer's columns (docs/chip.md, "MPU-9250") stream like every other column
    doc = {"version": 1, "duration_s": 2.0, "seed": 9,
           "sensor": {"preset": "mpu9250", "chip": {"dlpf_cfg": 3, "smplrt_div": 9}},
           "motion": {"attitude": {"type": "constant_rates", "heading_rate_dps": 45.0}},
           "environment": {"magnetic_field": {"type": "constant", "field_n_ut": [1.0, 20.0, -45.0]}},
           "output": {"fields": ["si", "magnetometer", "counts"]}}
    conv = scenario_to_config(parse_scenario(json.dumps(doc)))
    block = run(conv.config, seed=conv.seed, fields=conv.output.block_fields)
    want = {c.name: np.asarray(c.get(block)) for c in conv.output.columns}
    with open_ws(srv) as ws:
        st = start(ws, doc, format="binary", samples_per_frame=64, pace="max")
        r = read_stream(ws, st)
        closed(ws)
    for name in ("mag_x_ut", "mag_z_ut", "mag_hx_counts"):
        assert _same_bits(concat(r.frames, name), want[name]), name
