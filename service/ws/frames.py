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


CHUNK_ROWS = 256  # rows per buffered piece: consumed pieces are freed while the rest waits


class ColumnBuffer:
    """Rows of the wire columns not yet framed: pieces of ``CHUNK_ROWS`` rows, one C-ordered
    ``(k, rows)`` matrix per dtype each.

    Filled a generation block at a time (:meth:`append`), drained a frame at a time
    (:meth:`take`). Holds at most what is not yet framed, rounded up to a piece: a piece is
    freed as soon as its last row is framed, so a stream holds its unread rows, not a whole
    block (docs/adr/0001-blocks-and-randomness.md, "Revised").
    """

    def __init__(self, columns: Sequence[WireColumn]) -> None:
        self.columns = tuple(columns)
        groups: dict[str, list[WireColumn]] = {}
        for c in self.columns:
            groups.setdefault(c.dtype, []).append(c)
        self._groups = list(groups.items())
        self._pieces: deque[list[NDArray[Any]]] = deque()  # each: one (k, r) matrix per group
        self._pos = 0  # rows of the first piece already taken
        self._rows = 0
        self.first_index = 0  # stream index of the first row not yet taken

    @property
    def rows(self) -> int:
        return self._rows

    @property
    def nbytes(self) -> int:
        """Bytes of the pieces held (the unread rows, rounded up to whole pieces)."""
        return sum(m.nbytes for piece in self._pieces for m in piece)

    def append(self, block: SampleBlock) -> None:
        sources = [[c.source.get(block) for c in cs] for _, cs in self._groups]
        for a in range(0, block.n, CHUNK_ROWS):
            b = min(block.n, a + CHUNK_ROWS)
            piece = []
            for (dt, cs), cols in zip(self._groups, sources, strict=True):
                m = np.empty((len(cs), b - a), dtype=dt)
                for j, col in enumerate(cols):
                    m[j] = col[a:b]
                piece.append(m)
            self._pieces.append(piece)
        self._rows += block.n

    def _advance(self, n: int, keep: bool) -> list[list[NDArray[Any]]]:
        """Consume ``n`` rows (at most what is buffered); the views taken if ``keep``."""
        out = []
        while n > 0 and self._pieces:
            head = self._pieces[0]
            width = head[0].shape[1]
            t = min(n, width - self._pos)
            if keep:
                out.append([m[:, self._pos:self._pos + t] for m in head])
            self._pos += t
            self._rows -= t
            self.first_index += t
            n -= t
            if self._pos == width:
                self._pieces.popleft()
                self._pos = 0
        return out

    def take(self, n: int) -> list[NDArray[Any]]:
        """The next ``n`` rows (fewer at the end) as ``(k, n)`` arrays, one per dtype group
        (views of one piece, or a copy joining two)."""
        parts = self._advance(n, keep=True)
        if not parts:
            return [np.empty((len(cs), 0), dtype=dt) for dt, cs in self._groups]
        if len(parts) == 1:
            return parts[0]
        return [np.concatenate([p[g] for p in parts], axis=1) for g in range(len(self._groups))]

    def skip(self, n: int) -> int:
        """Drop the next ``n`` rows (fewer at the end); returns how many went."""
        k = min(n, self._rows)
        self._advance(k, keep=False)
        return k

    def names(self) -> list[list[str]]:
        return [[c.name for c in cs] for _, cs in self._groups]


def encode_binary(seq: int, first: int, parts: list[NDArray[Any]], n: int, last: bool, mask: int) -> bytes:
    """Header + column-major payload (``parts``: ``(k, n)`` matrices, C order = column-major)."""
    payload = b"".join(p.tobytes() for p in parts)
    head = HEADER.pack(MAGIC, FRAME_VERSION, FLAG_LAST if last else 0, HEADER_BYTES, seq, n, first,
                       mask, len(payload))
    return head + payload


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
