"""The WebSocket server as a process (``imutwin serve`` in a subprocess, so the test's client
never shares the server's GIL): it keeps answering however its streams go, goes idle when
they end, and shuts down on SIGTERM within its grace period.
"""

from __future__ import annotations

import json
import signal
import socket
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from tests.served import Served, cpu_seconds, served

RECV_S = 20.0  # generous: a busy 2-core machine stalls a process for seconds at times

# 8 kHz, every column, 4x real time in frames of 32 samples: 1000 frames of ~18 KB a second.
# 8 s of stream time last 2 s of wall time and are ~36 MB of JSON, far more than the socket
# buffers (a few MB), so a client that reads nothing for 3 s leaves the server blocked in a
# send past the stream's end: when it can send again, every remaining frame is overdue.
BEHIND_8K = {"version": 1, "duration_s": 8.0, "seed": 9,
             "output": {"fields": ["si", "counts", "temperature", "truth"]}}
BEHIND_OPTIONS = {"format": "json", "samples_per_frame": 32, "speed": 4.0, "queue_frames": 16,
                  "policy": "skip"}


def slow_client(s: Served) -> ClientConnection:
    """A client that buffers little: a 32 KiB receive buffer and a 1-message queue."""
    sock = socket.create_connection(("127.0.0.1", s.port))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32768)
    return connect(s.ws("/v1/streams"), sock=sock, max_queue=1, compression=None, max_size=2**22,
                   open_timeout=RECV_S, close_timeout=5)


def start(ws: ClientConnection, scenario: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    ws.send(json.dumps({"type": "start", "scenario": scenario, "options": options}))
    msg = json.loads(ws.recv(timeout=RECV_S))
    assert msg["type"] == "start", msg
    return msg


def read_to_end(ws: ClientConnection, within_s: float = RECV_S) -> tuple[int, dict[str, Any]]:
    """(data frames received, the end message)."""
    frames = 0
    deadline = time.monotonic() + within_s
    while True:
        m = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        if isinstance(m, str) and m.startswith('{"type":'):
            doc = json.loads(m)
            if doc["type"] == "end":
                return frames, doc
        else:
            frames += 1


def idle_cpu_fraction(pid: int, window_s: float = 2.0) -> float:
    c0 = cpu_seconds(pid)
    time.sleep(window_s)
    return (cpu_seconds(pid) - c0) / window_s


def test_a_reader_still_behind_at_the_last_frame_does_not_wedge_the_server(tmp_path):
    """The wedge of issue 9: a real-time 'skip' stream that is more than max_lag_s behind when
    its last frame is due. The last frame is never skipped, so the skip target stayed at that
    frame and the sender looped back to it without ever awaiting: the event loop spun at
    100 % CPU, answered neither /healthz nor handshakes, ignored SIGTERM (py-spy: MainThread
    active in Stream.run, service/ws/engine.py). Now the last frame goes out late."""
    with served(tmp_path) as s:
        with slow_client(s) as ws:
            st = start(ws, BEHIND_8K, BEHIND_OPTIONS)
            time.sleep(3.0)  # read nothing until a second after the stream should have ended
            frames, end = read_to_end(ws)
        assert end["reason"] == "complete" and end["gaps"] >= 1, end  # it did fall behind and skip
        assert end["samples_sent"] + end["samples_skipped"] == st["n_samples"] == 64_000
        # the server still answers HTTP and handshakes, and goes idle (the spin was 100 % of a core)
        assert s.healthz_s(timeout_s=RECV_S) < RECV_S
        with connect(s.ws("/v1/streams"), open_timeout=RECV_S, compression=None) as probe:
            probe.close()
        assert idle_cpu_fraction(s.proc.pid) < 0.3  # idle: about 1 %; 0.3 leaves room for a GC or a log line
        s.terminate(within_s=15.0)


# ------------------------------------------------------------------------------- shutdown

LONG_1K = {"version": 1, "duration_s": 600.0, "seed": 1, "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 0}}}


# the stalled stream sends ~4.5 MB/s (250 frames of ~18 KB): after 3 s the kernel's buffers
# (a few MB on loopback) are full and the server's sends wait for a drain that never comes
STALL_S = 3.0


@contextmanager
def stalled_stream(s: Served) -> Iterator[socket.socket]:
    """A stream whose client never reads anything after the handshake (a raw socket with a
    4 KiB receive buffer): the server's sends block once the socket buffers are full."""
    with socket.create_connection(("127.0.0.1", s.port), timeout=RECV_S) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.sendall(f"GET /v1/streams HTTP/1.1\r\nHost: 127.0.0.1:{s.port}\r\nUpgrade: websocket\r\n"
                     "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                     "Sec-WebSocket-Version: 13\r\n\r\n".encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += sock.recv(1)  # byte by byte: nothing past the 101 response is read
        assert head.startswith(b"HTTP/1.1 101"), head
        payload = json.dumps({"type": "start", "scenario": {**BEHIND_8K, "duration_s": 600.0},
                              "options": {**BEHIND_OPTIONS, "speed": 1.0}}).encode()
        assert len(payload) < 65536  # a 16-bit length, a zero masking key (RFC 6455 5.2)
        sock.sendall(bytes([0x81, 0x80 | 126]) + len(payload).to_bytes(2, "big") + b"\0\0\0\0" + payload)
        yield sock


def test_sigterm_ends_streams_and_device_sessions_with_1001_and_exits_within_the_grace(tmp_path):
    grace_s = 5.0
    with ExitStack() as stack:
        s = stack.enter_context(served(tmp_path, {"IMUTWIN_SHUTDOWN_GRACE_S": str(grace_s)}))
        stream = stack.enter_context(connect(s.ws("/v1/streams"), open_timeout=RECV_S, compression=None,
                                             max_size=2**22))
        st = start(stream, LONG_1K, {"format": "binary"})
        device = stack.enter_context(connect(s.ws("/v1/devices/mpu6050"), open_timeout=RECV_S))
        device.send(json.dumps({"type": "open"}))
        assert json.loads(device.recv(timeout=RECV_S))["type"] == "ready"
        for _ in range(3):  # the stream runs
            assert isinstance(stream.recv(timeout=RECV_S), bytes)
        took = s.terminate(within_s=grace_s + 5.0)  # the hard exit is grace + 5 s: this is the graceful path
        end = None
        try:
            while True:
                m = stream.recv(timeout=RECV_S)
                if isinstance(m, str):
                    end = json.loads(m)
        except ConnectionClosed as exc:
            assert exc.rcvd is not None and exc.rcvd.code == 1001, exc
            assert "shutting down" in exc.rcvd.reason
        assert end is not None and end["type"] == "end" and end["reason"] == "shutdown", end
        assert end["stream_id"] == st["stream_id"] and end["frames_sent"] >= 3
        got = []
        try:
            while True:
                got.append(json.loads(device.recv(timeout=RECV_S)))
        except ConnectionClosed as exc:
            assert exc.rcvd is not None and exc.rcvd.code == 1001, exc
        assert got and got[-1]["type"] == "end" and got[-1]["reason"] == "shutdown", got
        assert took < grace_s  # nothing had to wait for the grace period
        assert "Traceback" not in s.log() and "still running" not in s.log(), s.log()


def test_a_stalled_client_delays_shutdown_at_most_the_grace_and_a_second_sigterm_forces_exit(tmp_path):
    """Two servers at once (one start-up's wait): each with a client that reads nothing."""
    grace_s = 3.0
    with ExitStack() as stack:
        short = stack.enter_context(served(tmp_path, {"IMUTWIN_SHUTDOWN_GRACE_S": str(grace_s)}))
        long = stack.enter_context(served(tmp_path, {"IMUTWIN_SHUTDOWN_GRACE_S": "60"}))
        stack.enter_context(stalled_stream(short))
        stack.enter_context(stalled_stream(long))
        time.sleep(STALL_S)
        long.proc.send_signal(signal.SIGTERM)
        took = short.terminate(within_s=grace_s + 5.0)  # the stalled session is cancelled at the grace
        assert took < grace_s + 5.0  # 5 s: the hard exit's margin; it must be the graceful path
        assert "still running" not in short.log(), short.log()
        assert long.proc.poll() is None  # still waiting for its stalled client (up to 60 s)
        took = long.terminate(within_s=10.0)  # the second signal: no more waiting
        assert took < 10.0
        assert "still running" not in long.log(), long.log()  # it exited by itself, not by the hard exit
