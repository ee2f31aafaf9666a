"""A lean RFC 6455 WebSocket client for the benchmarks: measuring equipment that costs a small
fraction of the server it measures.

The stream bench (bench/bench_streams.py) runs its clients on the same cores as the server,
so what a client spends per frame is taken from the server under test. A general client
(the ``websockets`` package: a frame object, a message assembled and copied, a task woken
per message) costs about twice this one's CPU per frame (the figures: bench/bench_streams.py's
docstring); this one parses frames where they lie:

- ``handshake_request`` / ``check_handshake``: the opening handshake (RFC 6455 section 4: a
  random ``Sec-WebSocket-Key``, the ``101`` and its ``Sec-WebSocket-Accept`` checked; no
  extension asked, so none (no compression) may come back);
- ``client_frame``: a masked client frame (section 5.3: a fresh 4-byte mask per frame);
- ``FrameReader``: server frames parsed from one ``bytearray`` as bytes arrive (section 5.2):
  7-, 16- and 64-bit lengths, fragmented messages reassembled, control frames (which may come
  between fragments) returned at once; of a binary message only its first ``head_bytes``
  bytes are kept (a frame header: the payload is skipped, never copied);
- ``Connection``: one connection over a non-blocking socket for a caller's ``select.epoll``
  loop (no asyncio: its event loop alone cost more per frame than this parsing, figures in
  bench/bench_streams.py's docstring): the connect and handshake, then bytes in, messages out;
  answers pings with a pong of the same payload and a close with a close.

Pure functions, and a reader fed bytes (no I/O, no clock), so they are tested against the
``websockets`` package's own frame serialiser and parser (tests/test_bench_client.py).
"""

from __future__ import annotations

import base64
import errno
import hashlib
import os
import socket
import struct
from typing import Any

OP_CONT, OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA
GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455 section 1.3
MAX_HANDSHAKE_BYTES = 65_536  # a 101 response is a few hundred bytes
MAX_MESSAGE_BYTES = 2**24  # as the bench's former client (websockets max_size)
CLOSE_TIMEOUT_S = 5.0  # after the close frames crossed, the server closes TCP (section 7.1.1)
_U16 = struct.Struct(">H")
_U64 = struct.Struct(">Q")

# A message: (opcode, value): OP_TEXT a str, OP_BINARY the message's first head_bytes bytes,
# OP_PING / OP_PONG / OP_CLOSE the control frame's payload.
Message = tuple[int, Any]


class ProtocolError(ValueError):
    """The server broke RFC 6455 (or sent more than we accept)."""


# ------------------------------------------------------------------------------ handshake

def accept_value(key: str) -> str:
    """The ``Sec-WebSocket-Accept`` a server must answer ``key`` with (section 4.2.2)."""
    return base64.b64encode(hashlib.sha1(key.encode() + GUID).digest()).decode()


def handshake_request(host: str, path: str, key: str) -> bytes:
    """The opening GET (section 4.1); ``key`` is base64 of 16 random bytes."""
    return (f"GET {path} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode()


def check_handshake(head: bytes, key: str) -> None:
    """Raise ``ProtocolError`` unless ``head`` (the response up to its blank line) accepts ``key``."""
    lines = head.decode("latin-1").split("\r\n")
    status = lines[0].split(" ", 2)
    if len(status) < 2 or status[1] != "101":
        raise ProtocolError(f"the server did not switch protocols: {lines[0]!r}")
    headers: dict[str, str] = {}
    for line in lines[1:]:
        if line:
            name, sep, value = line.partition(":")
            if not sep:
                raise ProtocolError(f"bad header line in the 101: {line!r}")
            headers[name.strip().lower()] = value.strip()
    if headers.get("upgrade", "").lower() != "websocket":
        raise ProtocolError(f"Upgrade is {headers.get('upgrade')!r}, not websocket")
    if "upgrade" not in [t.strip().lower() for t in headers.get("connection", "").split(",")]:
        raise ProtocolError(f"Connection is {headers.get('connection')!r}, not Upgrade")
    if headers.get("sec-websocket-accept") != accept_value(key):
        raise ProtocolError(f"Sec-WebSocket-Accept {headers.get('sec-websocket-accept')!r} does not "
                            f"answer the key {key!r}")
    if "sec-websocket-extensions" in headers:  # none asked: a compressed frame would be misread
        raise ProtocolError(f"extensions not asked for: {headers['sec-websocket-extensions']!r}")


# --------------------------------------------------------------------------------- frames

def client_frame(opcode: int, payload: bytes, mask: bytes) -> bytes:
    """One final (FIN) client frame of ``payload``, masked with the 4 bytes ``mask`` (section 5.3)."""
    n = len(payload)
    if n < 126:
        head = bytes((0x80 | opcode, 0x80 | n))
    elif n < 65_536:
        head = bytes((0x80 | opcode, 0x80 | 126)) + _U16.pack(n)
    else:
        head = bytes((0x80 | opcode, 0x80 | 127)) + _U64.pack(n)
    # octet i XOR mask[i % 4], all octets at once as one integer
    keys = (mask * (n // 4 + 1))[:n]
    masked = (int.from_bytes(payload, "little") ^ int.from_bytes(keys, "little")).to_bytes(n, "little")
    return head + mask + masked


def close_payload(code: int, reason: str = "") -> bytes:
    """A close frame's payload: the 2-byte status code and a UTF-8 reason (section 5.5.1)."""
    return _U16.pack(code) + reason.encode()


def parse_close(payload: bytes) -> tuple[int | None, str]:
    """(status code or None when the close had no body, reason) of a close frame's payload."""
    if len(payload) < 2:
        return None, ""
    return _U16.unpack_from(payload)[0], payload[2:].decode(errors="replace")


class FrameReader:
    """Server frames from a byte stream: ``feed`` the bytes as they come, get the messages they
    complete. Server frames are never masked; no extension was negotiated (RSV bits 0).

    A binary message yields only its first ``head_bytes`` bytes (fewer if it is shorter): the
    rest of its payload is skipped where it lies in the buffer, never copied.
    """

    def __init__(self, head_bytes: int = 32, max_message_bytes: int = MAX_MESSAGE_BYTES) -> None:
        self.head_bytes = head_bytes
        self.max_message_bytes = max_message_bytes
        self._buf = bytearray()
        self._op: int | None = None  # opcode of the fragmented message being reassembled
        self._parts: list[bytes] = []  # its text pieces, or its binary head's pieces
        self._kept = 0  # bytes in _parts (binary: at most head_bytes)
        self._size = 0  # payload bytes of the message so far

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        """The messages ``data`` completes, in order; raises ``ProtocolError`` on a bad frame."""
        buf = self._buf
        buf += data
        out: list[Message] = []
        pos, end = 0, len(buf)
        while end - pos >= 2:
            b0, b1 = buf[pos], buf[pos + 1]
            if b1 & 0x80:
                raise ProtocolError("a masked server frame (section 5.1)")
            if b0 & 0x70:
                raise ProtocolError("RSV bits set without an extension (section 5.2)")
            n, start = b1 & 0x7F, pos + 2
            if n == 126:
                if end - pos < 4:
                    break
                n, start = _U16.unpack_from(buf, pos + 2)[0], pos + 4
            elif n == 127:
                if end - pos < 10:
                    break
                n, start = _U64.unpack_from(buf, pos + 2)[0], pos + 10
            if n > self.max_message_bytes:
                raise ProtocolError(f"a {n}-byte frame > {self.max_message_bytes}")
            if end - start < n:
                break
            pos = start + n
            op, fin = b0 & 0x0F, b0 & 0x80
            if op >= OP_CLOSE:
                if not fin or n > 125 or op > OP_PONG:
                    raise ProtocolError(f"bad control frame: opcode {op}, fin {bool(fin)}, {n} bytes")
                out.append((op, bytes(buf[start:pos])))
            elif op == OP_BINARY and fin and self._op is None:  # the common case: one frame
                out.append((OP_BINARY, bytes(buf[start:start + min(n, self.head_bytes)])))
            elif op == OP_TEXT and fin and self._op is None:
                out.append((OP_TEXT, self._text(buf[start:pos])))
            else:
                message = self._fragment(op, fin, buf, start, pos)
                if message is not None:
                    out.append(message)
        if pos:
            del buf[:pos]  # CPython moves the bytearray's start: no copy of what remains
        return out

    def _fragment(self, op: int, fin: int, buf: bytearray, start: int, stop: int) -> Message | None:
        """One frame of a fragmented message (section 5.4); the message once its last frame came."""
        if op in (OP_TEXT, OP_BINARY):
            if self._op is not None:
                raise ProtocolError("a new data frame inside a fragmented message (section 5.4)")
            self._op, self._parts, self._kept, self._size = op, [], 0, 0
        elif op != OP_CONT or self._op is None:
            raise ProtocolError(f"opcode {op} where a message was not being continued")
        self._size += stop - start
        if self._size > self.max_message_bytes:
            raise ProtocolError(f"a message of more than {self.max_message_bytes} bytes")
        keep = stop - start if self._op == OP_TEXT else min(stop - start, self.head_bytes - self._kept)
        if keep > 0:
            self._parts.append(bytes(buf[start:start + keep]))
            self._kept += keep
        if not fin:
            return None
        whole = b"".join(self._parts)
        message = (OP_TEXT, self._text(whole)) if self._op == OP_TEXT else (OP_BINARY, whole)
        self._op, self._parts = None, []
        return message

    @staticmethod
    def _text(raw: bytes | bytearray) -> str:
        try:
            return raw.decode()
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"a text message that is not UTF-8: {exc}") from None


# ----------------------------------------------------------------------------- connection

class Connection:
    """One client WebSocket over a non-blocking socket, driven by the caller's ``select.epoll``
    loop (bench/bench_streams.py ``stream_clients``): no event loop, no callback, no task.

    ``Connection(host, port, path)`` starts the TCP connect; register ``fileno()`` for writing,
    and once it is writable call ``send_handshake()`` (which raises if the connect failed), then
    register it for reading and hand every ``recv`` to ``receive(data)``: it returns the text
    (str) and binary (the first ``head_bytes`` bytes) messages those bytes complete, once the
    handshake's ``101`` has come (``opened``). Pings are answered with a pong of the same payload
    (the service closes a client that does not answer its pings), a server's close with a close
    of the same code (``close_received``, ``close_code``); nothing after a close is read
    (section 5.5.1). ``close(code)`` sends a close; the server then closes TCP (a ``recv`` of 0
    bytes) and the caller closes the socket.

    What the client sends (a handshake, a start document, pongs, a close: a few hundred bytes)
    goes straight to the socket; a send the kernel cannot take whole (the server stopped
    reading a buffer's worth of it) raises ``ConnectionError`` rather than losing a byte.
    """

    def __init__(self, host: str, port: int, path: str, head_bytes: int = 32) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # as asyncio's transports
        self._key = base64.b64encode(os.urandom(16)).decode()
        self._request = handshake_request(f"{host}:{port}", path, self._key)
        self._reader = FrameReader(head_bytes)
        self._head = bytearray()  # the handshake response so far
        self.handshake_sent = self.opened = False
        self.close_sent = self.close_received = False
        self.close_code: int | None = None
        err = self.sock.connect_ex((host, port))
        if err not in (0, errno.EINPROGRESS):
            self.sock.close()
            raise ConnectionError(err, f"connect to {host}:{port}: {os.strerror(err)}")

    def fileno(self) -> int:
        return self.sock.fileno()

    def send_handshake(self) -> None:
        """The socket is writable: the connect is done (or failed: raised); send the opening GET."""
        err = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            raise ConnectionError(err, f"connect: {os.strerror(err)}")
        self.handshake_sent = True
        self._write(self._request)

    def receive(self, data: bytes | bytearray | memoryview) -> list[Message]:
        """The text and binary messages ``data`` (the next bytes from the server) completes."""
        if not self.opened:
            self._head += data
            end = self._head.find(b"\r\n\r\n")
            if end < 0:
                if len(self._head) > MAX_HANDSHAKE_BYTES:
                    raise ProtocolError(f"no end of the handshake response in {len(self._head)} bytes")
                return []
            check_handshake(bytes(self._head[:end]), self._key)
            data, self.opened = bytes(self._head[end + 4:]), True
            self._head = bytearray()
        if self.close_received:
            return []  # nothing follows a close (section 5.5.1)
        out: list[Message] = []
        for op, value in self._reader.feed(data):
            if op == OP_TEXT or op == OP_BINARY:
                out.append((op, value))
            elif op == OP_PING:
                self._send(OP_PONG, value)
            elif op == OP_CLOSE:
                self.close_received = True
                self.close_code = parse_close(value)[0]
                if not self.close_sent:  # echo the code (section 5.5.1); no code: no body
                    self.close_sent = True
                    self._send(OP_CLOSE, value[:2])
                break
        return out

    def send_text(self, text: str) -> None:
        self._send(OP_TEXT, text.encode())

    def close(self, code: int = 1000) -> None:
        """Send a close (unless one was sent); the server answers and closes TCP."""
        if not self.close_sent:
            self.close_sent = True
            self._send(OP_CLOSE, close_payload(code))

    def _send(self, opcode: int, payload: bytes) -> None:
        self._write(client_frame(opcode, payload, os.urandom(4)))

    def _write(self, data: bytes) -> None:
        sent = self.sock.send(data)  # BlockingIOError (an OSError) when the buffer is full
        if sent < len(data):
            raise ConnectionError(f"the socket took {sent} of {len(data)} bytes: the server is not reading")
