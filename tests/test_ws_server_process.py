"""The WebSocket server as a process (``imutwin serve`` in a subprocess, so the test's client
never shares the server's GIL): it keeps answering however its streams go, goes idle when
they end, and shuts down on SIGTERM within its grace period.
"""

from __future__ import annotations

import json
import socket
import time
from typing import Any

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
