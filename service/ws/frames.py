"""Stream frames on the wire: the columns, the binary layout and the JSON layout.

A stream's columns are the scenario's output columns (``service.formats.output_spec``),
reordered by item size for the binary payload: every ``float64`` column first, then the
``float32`` ones, then the ``int16`` ones (each group in the batch's order). The start
message lists them in that order; JSON frames use the same order and names.

Binary data frame (all little-endian; ``HEADER`` below is the authority)::

    offset size type     field
         0    4 bytes    magic "IMUF"
         4    1 u8       version (1)
         5    1 u8       flags: bit 0 = the last data frame of the stream
         6    2 u16      header_bytes (32): the payload starts here
         8    4 u32      seq: frame number in the stream, 0, 1, 2, ... (a gap skips numbers)
        12    4 u32      n: samples in this frame
        16    8 u64      first_sample: stream index of the frame's first sample
        24    4 u32      field_mask: bit j set = column j of the start message is present
        28    4 u32      payload_bytes: bytes after the header
        32    .          column-major payload: for each present column j in order, n values
                         of its dtype; each column starts at a multiple of its item size

JSON data frame: ``{"type": "data", "seq", "first_sample", "n", "last", "columns": {name:
[n values]}}``; floats are written shortest-round-trip (they parse to the same float64),
counts as integers.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import orjson
from numpy.typing import NDArray

from service.formats import Column, OutputSpec
from sim_core.simulation import SampleBlock

MAGIC = b"IMUF"
FRAME_VERSION = 1
HEADER = struct.Struct("<4sBBHIIQII")
HEADER_BYTES = HEADER.size  # 32
FLAG_LAST = 0x01
# (name, offset, type) of each header field, for the documents and their test
HEADER_FIELDS: tuple[tuple[str, int, str], ...] = (
    ("magic", 0, "bytes[4]"), ("version", 4, "u8"), ("flags", 5, "u8"), ("header_bytes", 6, "u16"),
    ("seq", 8, "u32"), ("n", 12, "u32"), ("first_sample", 16, "u64"), ("field_mask", 24, "u32"),
    ("payload_bytes", 28, "u32"),
)
TIME_COLUMNS = frozenset({"t_s", "t_true_s"})  # always float64: float32 time is too coarse
MAX_COLUMNS = 32  # the field mask has 32 bits
_NP = orjson.OPT_SERIALIZE_NUMPY

FrameFormat = Literal["json", "binary"]
FloatType = Literal["float64", "float32"]
DTYPE_NAMES = {"<f8": "float64", "<f4": "float32", "<i2": "int16"}


@dataclass(frozen=True)
class WireColumn:
    """One column as sent: name (unit in it), unit, little-endian dtype, and its source."""

    name: str
    unit: str
    dtype: str  # '<f8', '<f4' or '<i2'
    source: Column

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "unit": self.unit, "dtype": DTYPE_NAMES[self.dtype]}


def wire_columns(spec: OutputSpec, fmt: FrameFormat, float_type: FloatType) -> tuple[WireColumn, ...]:
    """The stream's columns in payload order: float64, then float32, then int16 columns.

    ``float_type`` applies to binary frames and to every float column but the times.
    """
    def dtype(c: Column) -> str:
        if c.is_int:
            return "<i2"
        if fmt == "binary" and float_type == "float32" and c.name not in TIME_COLUMNS:
            return "<f4"
        return "<f8"

    cols = [WireColumn(name=c.name, unit=c.unit, dtype=dtype(c), source=c) for c in spec.columns]
    order = {"<f8": 0, "<f4": 1, "<i2": 2}
    cols.sort(key=lambda c: order[c.dtype])  # stable: the batch's order within a group
    if len(cols) > MAX_COLUMNS:  # pragma: no cover - the scenario has at most 29 columns
        raise ValueError(f"{len(cols)} columns > {MAX_COLUMNS}")
    return tuple(cols)


def binary_layout(columns: Sequence[WireColumn]) -> dict[str, Any]:
    """The start message's description of a binary data frame."""
    return {
        "byte_order": "little", "magic": MAGIC.decode(), "version": FRAME_VERSION,
        "header_bytes": HEADER_BYTES, "header_format": HEADER.format,
        "header_fields": [{"name": n, "offset": o, "type": t} for n, o, t in HEADER_FIELDS],
        "field_mask": (1 << len(columns)) - 1,
        "payload": "column-major: for each column of `columns` in order, n values of its dtype",
        "item_bytes": {c.name: np.dtype(c.dtype).itemsize for c in columns},
    }


# One encoded data frame: (seq, first_sample, n, payload); payload bytes is a binary message,
# str a text (JSON) one. A plain tuple of atomic values: the garbage collector untracks it, so
# queued frames do not make full collections longer.
Frame = tuple[int, int, int, bytes | str]


class FrameBuffer:
    """A stream's frames encoded ahead, a generation block at a time, and the rows of the frame
    that block left incomplete.

    :meth:`append` encodes every binary frame a block completes at once
    (:func:`encode_binary_frames`; JSON frames, whose text is ~2.5x the rows, are encoded one
    by one as they are taken), so the generation thread's Python per frame is a deque's:
    frames are numbered from 0, frame ``k`` holds samples ``k f .. k f + n - 1``, and the
    stream's last frame (``n_samples`` reached) is made when its rows are in, short or not.
    A binary frame's bytes are its rows' (and a 32-byte header), so the buffer holds the
    unread rows, a frame at a time: each is freed as it is taken. (It replaced a buffer of
    rows in 256-row pieces, framed one frame at a time: 4.0-4.4 against 1.6-1.7 us of CPU a
    frame for the bench's 1 kHz stream, docs/adr/0008, "Revised (2026-12-17, third)".)
    """

    def __init__(self, columns: Sequence[WireColumn], fmt: FrameFormat, samples_per_frame: int,
                 n_samples: int) -> None:
        self.columns = tuple(columns)
        groups: dict[str, list[WireColumn]] = {}
        for c in self.columns:
            groups.setdefault(c.dtype, []).append(c)
        self._groups = list(groups.items())
        self._names = [[c.name for c in cs] for _, cs in self._groups]
        self.fmt, self.f, self.n_samples = fmt, samples_per_frame, n_samples
        self.n_frames = -(-n_samples // samples_per_frame)
        self.mask = (1 << len(self.columns)) - 1
        # (seq, first, n, payload): bytes, or for JSON the frame's rows (one view per group)
        self._frames: deque[tuple[int, int, int, Any]] = deque()
        self._rest: list[NDArray[Any]] | None = None  # per group (c, r < f) rows of the next frame
        self._seq = 0  # the next frame to encode
        self.rows = 0  # rows appended and not yet taken (encoded frames and the rest)

    @property
    def frames(self) -> int:
        return len(self._frames)

    @property
    def nbytes(self) -> int:
        rest = sum(m.nbytes for m in self._rest) if self._rest is not None else 0
        return sum(len(fr[3]) if isinstance(fr[3], bytes) else sum(p.nbytes for p in fr[3])
                   for fr in self._frames) + rest

    def append(self, block: SampleBlock) -> None:
        parts = []
        for g, (dt, cs) in enumerate(self._groups):
            rest = self._rest[g] if self._rest is not None else None
            r = 0 if rest is None else rest.shape[1]
            m = np.empty((len(cs), r + block.n), dtype=dt)
            if rest is not None:
                m[:, :r] = rest
            for j, c in enumerate(cs):
                m[j, r:] = c.source.get(block)
            parts.append(m)
        self.rows += block.n
        total = parts[0].shape[1]
        f, seq = self.f, self._seq
        first = seq * f
        full = total // f  # frames complete in these rows
        k = self.n_frames - seq if first + total >= self.n_samples else full  # at the end, the last too
        full = min(full, k)
        if full:
            self._encode(seq, [m[:, :full * f] for m in parts], f, full, seq + full == self.n_frames)
        if k > full:  # the short last frame
            self._encode(seq + full, [m[:, full * f:] for m in parts], total - full * f, 1, True)
        self._seq = seq + k
        used = k * f
        self._rest = [m[:, used:].copy() for m in parts] if used < total else None

    def _encode(self, seq: int, parts: list[NDArray[Any]], n: int, k: int, last: bool) -> None:
        first = seq * self.f
        if self.fmt == "binary":
            payloads = encode_binary_frames(seq, first, parts, n, k, last, self.mask)
            self._frames.extend((seq + i, first + i * n, n, b) for i, b in enumerate(payloads))
        else:  # JSON text is ~2.5x the rows: encoded when taken, the rows (views) kept till then
            self._frames.extend((seq + i, first + i * n, n, [p[:, i * n:(i + 1) * n] for p in parts])
                                for i in range(k))

    def take(self) -> tuple[int, int, int, bytes | str]:
        """The next frame (there must be one: :attr:`frames`)."""
        seq, first, n, payload = self._frames.popleft()
        self.rows -= n
        if isinstance(payload, list):
            payload = encode_json(seq, first, payload, self._names, n, seq == self.n_frames - 1)
        return seq, first, n, payload


def encode_binary(seq: int, first: int, parts: list[NDArray[Any]], n: int, last: bool, mask: int) -> bytes:
    """One frame: header + column-major payload (``parts``: ``(k, n)`` matrices, C order =
    column-major). The layout's plain statement, for clients and tests; the service encodes a
    block's frames at once (:func:`encode_binary_frames`, tested equal to this)."""
    payload = b"".join(p.tobytes() for p in parts)
    head = HEADER.pack(MAGIC, FRAME_VERSION, FLAG_LAST if last else 0, HEADER_BYTES, seq, n, first,
                       mask, len(payload))
    return head + payload


def encode_binary_frames(seq: int, first: int, parts: list[NDArray[Any]], n: int, k: int, last: bool,
                         mask: int) -> list[bytes]:
    """``k`` consecutive frames of ``n`` samples each - frame ``seq + i`` starts at sample
    ``first + i n`` - from ``parts``, ``(c, k n)`` matrices of their rows (one per dtype group);
    ``last``: the final one is the stream's last.

    The bytes of :func:`encode_binary` frame by frame (tested), written for all ``k`` frames at
    once into one ``(k, frame bytes)`` array: a header template, the frame numbers and first
    samples as two column writes, each group's payload as one strided copy."""
    sizes = [p.shape[0] * n * p.dtype.itemsize for p in parts]
    payload = sum(sizes)
    width = HEADER_BYTES + payload
    out = np.empty((k, width), dtype=np.uint8)
    out[:, :HEADER_BYTES] = np.frombuffer(
        HEADER.pack(MAGIC, FRAME_VERSION, 0, HEADER_BYTES, 0, n, 0, mask, payload), dtype=np.uint8)
    out[:, 8:12].view("<u4")[:, 0] = np.arange(seq, seq + k, dtype=np.uint32)
    out[:, 16:24].view("<u8")[:, 0] = np.arange(k, dtype=np.uint64) * n + first
    if last:
        out[k - 1, 5] = FLAG_LAST
    off = HEADER_BYTES
    for p, size in zip(parts, sizes, strict=True):
        c, item = p.shape[0], p.dtype.itemsize
        dst = np.ndarray((k, c, n), dtype=p.dtype, buffer=out, offset=off, strides=(width, n * item, item))
        dst[...] = p.reshape(c, k, n).transpose(1, 0, 2)
        off += size
    return [row.tobytes() for row in out]


def encode_json(seq: int, first: int, parts: list[NDArray[Any]], names: list[list[str]], n: int,
                last: bool) -> str:
    cols = {name: part[j] for part, group in zip(parts, names, strict=True) for j, name in enumerate(group)}
    return orjson.dumps({"type": "data", "seq": seq, "first_sample": first, "n": n, "last": last,
                         "columns": cols}, option=_NP).decode()


@dataclass(frozen=True)
class DecodedFrame:
    seq: int
    first_sample: int
    n: int
    last: bool
    columns: dict[str, NDArray[Any]]


def decode_binary(data: bytes, columns: Sequence[dict[str, Any]]) -> DecodedFrame:
    """The inverse of :func:`encode_binary`, for clients and tests (``columns``: the start
    message's list)."""
    magic, version, flags, hbytes, seq, n, first, mask, size = HEADER.unpack_from(data, 0)
    if magic != MAGIC or version != FRAME_VERSION:
        raise ValueError(f"not an imutwin frame (magic {magic!r}, version {version})")
    if len(data) != hbytes + size:
        raise ValueError(f"frame has {len(data)} bytes; the header says {hbytes} + {size}")
    out: dict[str, NDArray[Any]] = {}
    off = hbytes
    for j, c in enumerate(columns):
        if not mask >> j & 1:
            continue
        dt = np.dtype({"float64": "<f8", "float32": "<f4", "int16": "<i2"}[c["dtype"]])
        out[c["name"]] = np.frombuffer(data, dtype=dt, count=n, offset=off)
        off += n * dt.itemsize
    return DecodedFrame(seq=seq, first_sample=first, n=n, last=bool(flags & FLAG_LAST), columns=out)
