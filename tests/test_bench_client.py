"""The stream bench's lean WebSocket client (bench/ws_client.py, used by bench/bench_streams.py).

Its frames are checked against a reference implementation, the ``websockets`` package's
sans-I/O layer: server frames serialised by ``websockets.frames.Frame.serialize`` are parsed
by our ``FrameReader``; our client frames are parsed back by ``Frame.parse``; our handshake
request is answered by ``websockets.server.ServerProtocol``. Then the whole client, through
``stream_clients`` (its ``select.epoll`` loop) and ``run_clients`` as the bench runs it:
against a ``websockets`` server on 127.0.0.1 that pings, fragments, closes, refuses and drops
TCP, against a port nobody listens on, against raw sockets that never answer the handshake
or never close TCP after the close frames, against ``imutwin serve`` and against the bench's floor
app (each in a process of its own, bounded: two 1 s streams).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import math
import multiprocessing
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.asyncio.server import ServerConnection, serve
from websockets.frames import Close, Frame, Opcode
from websockets.http11 import Request
from websockets.server import ServerProtocol
from websockets.streams import StreamReader

from tests.served import Served, served

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT / "bench") not in sys.path:  # the bench's modules import each other by name, as its
    sys.path.insert(0, str(ROOT / "bench"))  # script does; its spawned client processes inherit this
import bench_streams  # noqa: E402
import ws_client  # noqa: E402
from ws_client import OP_BINARY, OP_CLOSE, OP_PING, OP_TEXT, FrameReader, ProtocolError  # noqa: E402

from service.ws.frames import HEADER, MAGIC  # noqa: E402

WAIT_S = 30.0  # any one wait below: far beyond a stall of this shared machine


def server_frame(opcode: Opcode, data: bytes, fin: bool = True) -> bytes:
    return Frame(opcode, data, fin=fin).serialize(mask=False)


def imuf(k: int, n: int = 50, body_bytes: int = 50 * 7 * 8) -> bytes:
    """A binary data frame as the service sends it (service/ws/frames.py HEADER), payload zeros."""
    return HEADER.pack(MAGIC, 1, 0, 32, k, n, k * n, 127, body_bytes) + bytes(body_bytes)


# ------------------------------------------------------------------------------ handshake

def test_accept_value_is_the_rfcs_example() -> None:
    # RFC 6455 section 1.3: the key "dGhlIHNhbXBsZSBub25jZQ==" is answered with this accept
    assert ws_client.accept_value("dGhlIHNhbXBsZSBub25jZQ==") == "s3pPLMBiTxaQ9kYGzzhZRbK+xOo="


def test_the_handshake_is_accepted_by_websockets_and_its_answer_checked() -> None:
    key = "x3JJHMbDL1EzLkh9GBhXDw=="
    server = ServerProtocol()
    server.receive_data(ws_client.handshake_request("127.0.0.1:8000", "/v1/streams", key))
    [request] = server.events_received()
    assert isinstance(request, Request)  # websockets parsed our GET as an opening handshake
    assert request.path == "/v1/streams" and "Sec-WebSocket-Extensions" not in request.headers
    response = server.accept(request)
    server.send_response(response)
    raw = server.data_to_send()[0]
    head = raw[:raw.index(b"\r\n\r\n")]
    ws_client.check_handshake(head, key)  # websockets' answer passes
    with pytest.raises(ProtocolError, match="does not answer"):
        ws_client.check_handshake(head, "AQIDBAUGBwgJCgsMDQ4PEA==")  # another key
    with pytest.raises(ProtocolError, match="extensions"):
        ws_client.check_handshake(head + b"\r\nSec-WebSocket-Extensions: permessage-deflate", key)
    with pytest.raises(ProtocolError, match="did not switch"):
        ws_client.check_handshake(b"HTTP/1.1 403 Forbidden\r\nContent-Length: 0", key)


# ---------------------------------------------------------------------------- server frames

@pytest.mark.parametrize("size", [0, 125, 126, 65_535, 65_536, 70_000])  # 7-, 16-, 64-bit lengths
def test_binary_and_text_frames_of_every_length_encoding(size: int) -> None:
    payload = bytes(range(256)) * (size // 256) + bytes(range(size % 256))
    text = ("é" * size)[: size // 2]  # 2 bytes each in UTF-8
    wire = server_frame(Opcode.BINARY, payload) + server_frame(Opcode.TEXT, text.encode())
    assert FrameReader(head_bytes=32).feed(wire) == [(OP_BINARY, payload[:32]), (OP_TEXT, text)]


def test_a_message_fed_one_byte_at_a_time() -> None:
    wire = (server_frame(Opcode.TEXT, b'{"type": "start"}') + server_frame(Opcode.BINARY, imuf(7))
            + server_frame(Opcode.PING, b"beat") + server_frame(Opcode.BINARY, imuf(8, body_bytes=70_000)))
    whole = FrameReader().feed(wire)
    reader = FrameReader()
    bytewise = [m for i in range(len(wire)) for m in reader.feed(wire[i:i + 1])]
    assert bytewise == whole == [(OP_TEXT, '{"type": "start"}'), (OP_BINARY, imuf(7)[:32]),
                                 (OP_PING, b"beat"), (OP_BINARY, imuf(8, body_bytes=70_000)[:32])]
    assert reader.feed(b"") == []


def test_fragmented_messages_are_reassembled_around_control_frames() -> None:
    text = b'{"type": "gap", "first_sample": 100, "n": 50}'
    frame = imuf(3)
    wire = (server_frame(Opcode.TEXT, text[:5], fin=False) + server_frame(Opcode.PING, b"p1")
            + server_frame(Opcode.CONT, text[5:20], fin=False) + server_frame(Opcode.CONT, text[20:])
            # a binary message whose 32-byte header itself is split: 10 + 10 + 12, then payload
            + server_frame(Opcode.BINARY, frame[:10], fin=False)
            + server_frame(Opcode.CONT, frame[10:20], fin=False)
            + server_frame(Opcode.CONT, frame[20:1000], fin=False) + server_frame(Opcode.PING, b"p2")
            + server_frame(Opcode.CONT, frame[1000:]))
    assert FrameReader().feed(wire) == [(OP_PING, b"p1"), (OP_TEXT, text.decode()), (OP_PING, b"p2"),
                                        (OP_BINARY, frame[:32])]


def test_close_frames_carry_their_code() -> None:
    [(op, payload)] = FrameReader().feed(server_frame(Opcode.CLOSE, Close(1001, "going away").serialize()))
    assert op == OP_CLOSE and ws_client.parse_close(payload) == (1001, "going away")
    assert ws_client.parse_close(b"") == (None, "")


@pytest.mark.parametrize(("wire", "match"), [
    (bytes((0x81, 0x82)) + b"\x11\x22\x33\x44" + bytes((ord("h") ^ 0x11, ord("i") ^ 0x22)), "masked"),
    (bytes((0xC1, 2)) + b"hi", "RSV"),  # RSV1 (compression) never negotiated
    (server_frame(Opcode.TEXT, b"a", fin=False) + server_frame(Opcode.TEXT, b"b"), "inside a fragmented"),
    (server_frame(Opcode.CONT, b"a"), "not being continued"),
    (server_frame(Opcode.TEXT, b"\xff\xfe"), "not UTF-8"),
    (bytes((0x89, 126)) + (200).to_bytes(2, "big") + bytes(200), "control frame"),  # a 200-byte ping
])
def test_a_bad_frame_is_a_protocol_error(wire: bytes, match: str) -> None:
    # (the masked frame is written out: websockets' serialize(mask=True) draws a random mask,
    # and parameters must be the same in every pytest-xdist worker)
    with pytest.raises(ProtocolError, match=match):
        FrameReader().feed(wire)


# ---------------------------------------------------------------------------- client frames

@pytest.mark.parametrize("size", [0, 5, 125, 126, 65_535, 65_536])
def test_client_frames_parse_back_in_websockets(size: int) -> None:
    payload = bytes((7 * i + 3) % 256 for i in range(size))
    wire = ws_client.client_frame(OP_TEXT if size % 2 else OP_BINARY, payload, b"\x00\x9f\xff\x31")
    reader = StreamReader()
    reader.feed_data(wire)
    reader.feed_eof()
    parser = Frame.parse(reader.read_exact, mask=True)  # the server side's parse: a mask required
    with pytest.raises(StopIteration) as done:
        next(parser)
    frame = done.value.value
    assert frame.fin and frame.data == payload
    assert frame.opcode == (Opcode.TEXT if size % 2 else Opcode.BINARY)
    assert wire[-size:] != payload or size == 0  # masked on the wire


# ----------------------------------------------------------------------------- end to end

def _check_streams(results: list[bench_streams.ClientResult], frame_samples: int) -> None:
    for r in results:
        assert r.error is None, r.error
        assert r.expected > 0 and r.received == r.expected and r.gaps == 0
        assert len(r.arrivals) == r.expected // frame_samples == len(r.lateness)  # one per data frame
        assert np.all(np.isfinite(r.lateness)) and np.all(np.diff(r.arrivals) >= 0)
        assert r.t_sent <= r.t_start <= r.arrivals[0] and r.arrivals[-1] <= r.t_end


def _drive(url: str, docs: list[dict[str, Any]]) -> list[bench_streams.ClientResult]:
    """``stream_clients`` (the bench's client loop) in a thread, the go time through a pipe as
    ``run_clients`` sends it; returns its results."""
    ours, theirs = multiprocessing.Pipe()
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        future = pool.submit(bench_streams.stream_clients, url, docs, theirs, WAIT_S)
        assert ours.poll(WAIT_S) and ours.recv() == "connected"
        ours.send(time.monotonic())
        return future.result(timeout=2 * WAIT_S)


def _run_against(handler: Any, **serve_options: Any) -> bench_streams.ClientResult:
    """The bench's client loop against a ``websockets`` server on 127.0.0.1 running ``handler``."""
    async def run() -> bench_streams.ClientResult:
        async with serve(handler, "127.0.0.1", 0, compression=None, **serve_options) as server:
            port = server.sockets[0].getsockname()[1]
            [res] = await asyncio.to_thread(_drive, f"ws://127.0.0.1:{port}/v1/streams", [{"type": "start"}])
            return res

    return asyncio.run(run())


def test_the_client_answers_pings_reassembles_and_closes_against_websockets() -> None:
    seen: dict[str, Any] = {}

    async def handler(ws: ServerConnection) -> None:  # a tiny stream service over websockets
        doc = json.loads(await ws.recv())
        seen["doc"] = doc
        await ws.send(json.dumps({"type": "start", "output_rate_hz": 1000.0, "n_samples": 150}))
        await ws.send(imuf(0))
        pong = await ws.ping(b"are you there")  # the service closes a client that does not answer
        await asyncio.wait_for(pong, WAIT_S)
        seen["pong"] = True
        await ws.send([imuf(1)[:20], imuf(1)[20:]])  # one message in two fragments
        await ws.send(['{"type": "gap", ', '"first_sample": 100, "n": 0}'])
        await ws.send(imuf(2))
        await ws.send('{"type": "end", "reason": "complete"}')
        await ws.wait_closed()
        seen["close"] = ws.close_code

    res = _run_against(handler)
    assert res.error is None and seen == {"doc": {"type": "start"}, "pong": True, "close": 1000}
    assert res.expected == 150 and res.received == 150 and res.gaps == 1 and len(res.arrivals) == 3


def test_a_stream_closed_before_its_end_is_an_error_and_the_close_is_answered() -> None:
    seen: dict[str, Any] = {}

    async def handler(ws: ServerConnection) -> None:
        await ws.recv()
        await ws.send(json.dumps({"type": "start", "output_rate_hz": 1000.0, "n_samples": 100}))
        await ws.send(imuf(0))
        await ws.close(1011, "internal error")  # returns once the client's close came back
        rcvd = ws.protocol.close_rcvd  # the close frame the client sent back
        seen["answered"] = rcvd is not None and rcvd.code == 1011

    res = _run_against(handler)
    assert seen == {"answered": True}
    assert res.error is not None and "1011" in res.error and res.received == 50, res.error


def test_a_refused_handshake_is_an_error_not_a_hang() -> None:
    async def handler(ws: ServerConnection) -> None:  # pragma: no cover - never reached
        raise AssertionError("the handshake was refused")

    res = _run_against(handler, process_request=lambda conn, request: conn.respond(429, "too many streams\n"))
    assert res.error is not None and "429" in res.error and math.isnan(res.t_start), res.error


def test_an_eof_before_the_end_is_an_error_naming_it() -> None:
    async def handler(ws: ServerConnection) -> None:
        await ws.recv()
        await ws.send(json.dumps({"type": "start", "output_rate_hz": 1000.0, "n_samples": 100}))
        await ws.send(imuf(0))
        await asyncio.sleep(0.2)  # the frames leave before TCP goes
        ws.transport.close()  # TCP closed with no close frame

    res = _run_against(handler)
    assert res.error is not None and "before the end" in res.error, res.error
    assert res.received == 50 and len(res.arrivals) == 1 and res.t_end >= res.arrivals[0]


def test_a_refused_connect_is_that_streams_error_and_the_others_run() -> None:
    with socket.socket() as s:  # a port nobody listens on (bound, never listening)
        s.bind(("127.0.0.1", 0))
        dead = s.getsockname()[1]

        async def handler(ws: ServerConnection) -> None:
            await ws.recv()
            await ws.send(json.dumps({"type": "start", "output_rate_hz": 1000.0, "n_samples": 50}))
            await ws.send(imuf(0))
            await ws.send('{"type": "end", "reason": "complete"}')
            await ws.wait_closed()

        async def run() -> list[bench_streams.ClientResult]:
            async with serve(handler, "127.0.0.1", 0, compression=None) as server:
                port = server.sockets[0].getsockname()[1]
                ok = await asyncio.to_thread(_drive, f"ws://127.0.0.1:{port}/v1/streams", [{"type": "start"}])
            bad = await asyncio.to_thread(_drive, f"ws://127.0.0.1:{dead}/v1/streams", [{"type": "start"}])
            return ok + bad

        ok, bad = asyncio.run(run())
    assert ok.error is None and ok.received == 50
    assert bad.error is not None and "refused" in bad.error.lower() and math.isnan(bad.t_start), bad.error


def _raw_server(serve_one: Any) -> tuple[socket.socket, threading.Thread]:
    """A listening socket on 127.0.0.1 whose one accepted connection ``serve_one(sock)`` handles
    in a thread (a server that breaks the protocol in ways ``websockets`` will not)."""
    listener = socket.create_server(("127.0.0.1", 0))

    def run() -> None:
        sock, _ = listener.accept()
        with sock:
            serve_one(sock)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return listener, thread


def test_a_handshake_never_answered_times_out_as_that_streams_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_streams, "OPEN_TIMEOUT_S", 0.5)  # the bench's 60 s, shortened
    held = threading.Event()

    def silent(sock: socket.socket) -> None:  # reads the GET, never answers
        sock.recv(4096)
        held.wait(WAIT_S)

    listener, thread = _raw_server(silent)
    with listener:
        t = time.monotonic()
        [res] = _drive(f"ws://127.0.0.1:{listener.getsockname()[1]}/v1/streams", [{"type": "start"}])
        held.set()
        thread.join(WAIT_S)
    assert res.error is not None and "handshake" in res.error and math.isnan(res.t_sent), res.error
    assert res.t_end - t >= 0.5  # it waited its OPEN_TIMEOUT_S


def test_a_server_that_never_closes_tcp_after_the_end_is_left_after_the_close_timeout(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_streams, "CLOSE_TIMEOUT_S", 0.5)  # ws_client's 5 s, shortened
    got: dict[str, bytes] = {}
    held = threading.Event()

    def stubborn(sock: socket.socket) -> None:  # a correct stream, then no TCP close
        head = b""
        while b"\r\n\r\n" not in head:
            head += sock.recv(4096)
        key = next(line.split(b":", 1)[1].strip() for line in head.split(b"\r\n")
                   if line.lower().startswith(b"sec-websocket-key:"))
        sock.sendall(b"HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                     b"Sec-WebSocket-Accept: " + ws_client.accept_value(key.decode()).encode() + b"\r\n\r\n")
        got["start"] = sock.recv(4096)
        start = b'{"type": "start", "output_rate_hz": 1000.0, "n_samples": 50}'
        sock.sendall(server_frame(Opcode.TEXT, start) + server_frame(Opcode.BINARY, imuf(0))
                     + server_frame(Opcode.TEXT, b'{"type": "end"}'))
        got["close"] = sock.recv(4096)
        held.wait(WAIT_S)

    listener, thread = _raw_server(stubborn)
    with listener:
        [res] = _drive(f"ws://127.0.0.1:{listener.getsockname()[1]}/v1/streams", [{"type": "start"}])
        held.set()
        thread.join(WAIT_S)
    assert res.error is None and res.received == res.expected == 50, res.error
    # it waited CLOSE_TIMEOUT_S for the TCP close, then left: not the run's timeout (WAIT_S)
    assert 0.5 <= res.t_end - res.arrivals[-1] < WAIT_S / 2
    reader = StreamReader()
    reader.feed_data(got["close"])
    parser = Frame.parse(reader.read_exact, mask=True)
    with pytest.raises(StopIteration) as done:
        next(parser)
    assert done.value.value.opcode == Opcode.CLOSE and Close.parse(done.value.value.data).code == 1000


def test_the_recorder_reads_start_frames_gaps_and_end() -> None:
    res = bench_streams.ClientResult()
    rec = bench_streams.Recorder(res)
    rec.message(OP_TEXT, json.dumps({"type": "start", "output_rate_hz": 1000.0, "n_samples": 100}), 10.0)
    rec.message(OP_BINARY, imuf(0)[:32], 10.06)  # samples 0-49 due at 10.05 s: 10 ms late
    rec.message(OP_TEXT, '{"type": "gap", "first_sample": 50, "n": 50}', 10.07)
    rec.message(OP_TEXT, '{"type": "end"}', 10.1)
    rec.finish(10.2)
    assert rec.ended
    assert (res.t_start, res.expected, res.received, res.gaps, res.t_end) == (10.0, 100, 50, 1, 10.2)
    assert res.arrivals.tolist() == [10.06] and res.lateness[0] == pytest.approx(0.01, abs=1e-6)
    with pytest.raises(RuntimeError, match="no start"):
        bench_streams.Recorder(bench_streams.ClientResult()).message(OP_TEXT, '{"type": "end"}', 0.0)


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    with served(tmp_path_factory.mktemp("bench-client")) as s:
        yield s


def test_the_bench_client_receives_every_sample_from_the_service(service: Served) -> None:
    docs = [bench_streams._doc(i, 1.0) for i in range(2)]  # two 1 s streams at 1 kHz
    results = bench_streams.run_clients(service.ws("/v1/streams"), docs, 1, WAIT_S)
    _check_streams(results, bench_streams.FRAME_SAMPLES)
    assert [r.expected for r in results] == [1000, 1000]  # 1 s at the scenario's 1 kHz


def test_the_bench_client_receives_every_frame_from_the_floor() -> None:
    srv = bench_streams.Server("floor", 1, 10)
    try:
        docs = [bench_streams._doc(i, 1.0) for i in range(2)]
        results = bench_streams.run_clients(f"ws://127.0.0.1:{srv.port}/v1/streams", docs, 1, WAIT_S)
    finally:
        srv.close()
    _check_streams(results, bench_streams.FRAME_SAMPLES)
    assert not math.isnan(results[0].t_start)
