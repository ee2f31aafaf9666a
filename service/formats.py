"""Output columns and the wire formats of a batch: columnar JSON, CSV, NDJSON and NPY.

Columns come in a fixed order: ``t_s``; the ``si`` group; ``temperature``; ``truth``;
then the int16 ``counts`` group. Every encoder turns one :class:`~sim_core.simulation.SampleBlock`
into bytes with numpy and orjson (no per-sample Python objects), so CSV, NDJSON and NPY
stream in memory bounded by a block. Columnar JSON needs every column whole before the
next one starts: it gathers the batch as compact arrays (8 bytes per float value) and
streams the text column by column. Layouts are documented in docs/api.md.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import orjson
from numpy.typing import NDArray

from sim_core.environment import STANDARD_GRAVITY_M_S2
from sim_core.simulation import SampleBlock, block_column

Format = Literal["json", "csv", "ndjson", "npy"]
FORMATS: tuple[Format, ...] = ("json", "csv", "ndjson", "npy")
MEDIA_TYPES: dict[Format, str] = {
    "json": "application/json",
    "csv": "text/csv",
    "ndjson": "application/x-ndjson",
    "npy": "application/x-npy",
}
EXTENSIONS: dict[str, Format] = {".json": "json", ".csv": "csv", ".ndjson": "ndjson", ".jsonl": "ndjson",
                                 ".npy": "npy"}
_NP = orjson.OPT_SERIALIZE_NUMPY
_RAD_TO_DEG = 180.0 / math.pi
_CHUNK_BYTES = 256 * 1024  # a streamed chunk gathers encoded blocks up to about this size
_JSON_SLICE = 32768  # values per orjson call when a JSON column is encoded


@dataclass(frozen=True)
class Column:
    """One output column: its name (unit in it), unit, dtype and where it is in a block
    (:func:`sim_core.simulation.block_column` ``attr``, ``axis``, ``scale``: plain data, so
    a campaign's Dask tasks can take the same columns without this module)."""

    name: str
    unit: str
    dtype: str  # numpy dtype string, little-endian: '<f8' or '<i2'
    attr: str
    axis: int | None = None
    scale: float = 1.0

    def get(self, block: SampleBlock) -> NDArray[Any]:
        return block_column(block, self.attr, self.axis, self.scale)

    @property
    def is_int(self) -> bool:
        return self.dtype == "<i2"


@dataclass(frozen=True)
class OutputSpec:
    """The columns a scenario asked for (``output.fields`` and ``output.units``)."""

    fields: tuple[str, ...]
    units: str
    columns: tuple[Column, ...]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.columns]

    @property
    def float_columns(self) -> tuple[Column, ...]:
        return tuple(c for c in self.columns if not c.is_int)

    @property
    def int_columns(self) -> tuple[Column, ...]:
        return tuple(c for c in self.columns if c.is_int)

    def numpy_dtype(self) -> np.dtype[Any]:
        """The NPY record: every column as a named field, packed, little-endian."""
        return np.dtype([(c.name, c.dtype) for c in self.columns])


def _col(name: str, unit: str, attr: str, axis: int | None = None, scale: float = 1.0,
         dtype: str = "<f8") -> Column:
    return Column(name=name, unit=unit, dtype=dtype, attr=attr, axis=axis, scale=scale)


def output_spec(output: Any, *, chip: bool) -> OutputSpec:
    """Columns for an ``Output`` document section (``fields``, ``units``)."""
    fields = tuple(output.fields)
    dps_g = output.units == "dps_g"
    g_unit, g_suffix, g_scale = ("deg/s", "dps", _RAD_TO_DEG) if dps_g else ("rad/s", "rad_s", 1.0)
    a_unit, a_suffix, a_scale = ("g", "g", 1.0 / STANDARD_GRAVITY_M_S2) if dps_g else ("m/s^2", "m_s2", 1.0)
    cols: list[Column] = [_col("t_s", "s", "t_s")]
    xyz = "xyz"
    if "si" in fields:
        cols += [_col(f"gyro_{a}_{g_suffix}", g_unit, "gyro_rad_s", i, g_scale)
                 for i, a in enumerate(xyz)]
        cols += [_col(f"accel_{a}_{a_suffix}", a_unit, "accel_m_s2", i, a_scale)
                 for i, a in enumerate(xyz)]
    if "temperature" in fields:
        cols.append(_col("temp_degc", "degC", "temp_degc"))
    if "truth" in fields:
        cols.append(_col("t_true_s", "s", "t_true_s"))
        cols += [_col(f"q_{c}", "1", "q_nb", i) for i, c in enumerate("wxyz")]
        cols += [_col(f"{n}_deg", "deg", "euler_rad", i, _RAD_TO_DEG)
                 for i, n in enumerate(("heading", "pitch", "roll"))]
        cols += [_col(f"gyro_true_{a}_{g_suffix}", g_unit, "omega_true_rad_s", i, g_scale)
                 for i, a in enumerate(xyz)]
        cols += [_col(f"accel_true_{a}_{a_suffix}", a_unit, "f_true_m_s2", i, a_scale)
                 for i, a in enumerate(xyz)]
    if "counts" in fields and chip:
        cols += [_col(f"gyro_{a}_counts", "LSB", "gyro_counts", i, dtype="<i2")
                 for i, a in enumerate(xyz)]
        cols += [_col(f"accel_{a}_counts", "LSB", "accel_counts", i, dtype="<i2")
                 for i, a in enumerate(xyz)]
        cols.append(_col("temp_counts", "LSB", "temp_counts", dtype="<i2"))
    return OutputSpec(fields=fields, units=output.units, columns=tuple(cols))


# ----------------------------------------------------------------------------- encoders

def _close(blocks: Iterable[SampleBlock]) -> None:
    """Stop a block producer early (a client that went away)."""
    close = getattr(blocks, "close", None)
    if callable(close):
        close()


def _matrix(block: SampleBlock, cols: tuple[Column, ...], dtype: str) -> NDArray[Any]:
    """(n, k) C-ordered matrix of the columns for one block."""
    out = np.empty((block.n, len(cols)), dtype=dtype)
    for j, c in enumerate(cols):
        out[:, j] = c.get(block)
    return out


def _rows(matrix: NDArray[Any]) -> list[bytes]:
    """One ``a,b,c`` byte string per row, formatted by orjson (shortest round-trip floats)."""
    text = orjson.dumps(matrix, option=_NP)
    return text[2:-2].split(b"],[")


class Encoder:
    """Bytes for a batch: ``head()``, then ``block(b)`` per block, then ``tail()``."""

    media_type: str = "application/octet-stream"

    def __init__(self, spec: OutputSpec, n_samples: int, meta: dict[str, Any]) -> None:
        self.spec = spec
        self.n_samples = n_samples
        self.meta = meta

    def head(self) -> bytes:
        return b""

    def block(self, b: SampleBlock) -> bytes:  # pragma: no cover - abstract
        raise NotImplementedError

    def tail(self) -> bytes:
        return b""

    def stream(
        self, blocks: Iterable[SampleBlock], on_block: Callable[[int], None] | None = None
    ) -> Iterator[bytes]:
        """Encoded chunks of about 256 KiB (never more than one block past that)."""
        try:
            parts: list[bytes] = [self.head()]
            size = len(parts[0])
            for b in blocks:
                chunk = self.block(b)
                if on_block is not None:
                    on_block(b.n)
                parts.append(chunk)
                size += len(chunk)
                if size >= _CHUNK_BYTES:
                    yield b"".join(parts)
                    parts, size = [], 0
            parts.append(self.tail())
            yield b"".join(parts)
        finally:
            _close(blocks)


class CsvEncoder(Encoder):
    """A header row of column names (units in the names), then one row per sample."""

    media_type = "text/csv; charset=utf-8; header=present"

    def head(self) -> bytes:
        return (",".join(self.spec.names) + "\n").encode()

    def block(self, b: SampleBlock) -> bytes:
        fl, it = self.spec.float_columns, self.spec.int_columns
        rows = _rows(_matrix(b, fl, "<f8"))
        if it:
            irows = _rows(_matrix(b, it, "<i2"))
            rows = [f + b"," + i for f, i in zip(rows, irows, strict=True)]
        return b"\n".join(rows) + b"\n"


class NdjsonEncoder(Encoder):
    """One JSON object per sample and line, keys the column names."""

    media_type = "application/x-ndjson"

    def __init__(self, spec: OutputSpec, n_samples: int, meta: dict[str, Any]) -> None:
        super().__init__(spec, n_samples, meta)
        keys = [orjson.dumps(n) for n in spec.names]
        self._template = b"{" + b",".join(k + b":%b" for k in keys) + b"}"

    def block(self, b: SampleBlock) -> bytes:
        values = [orjson.dumps(np.ascontiguousarray(c.get(b)), option=_NP)[1:-1].split(b",")
                  for c in self.spec.columns]
        t = self._template
        return b"\n".join([t % v for v in zip(*values, strict=True)]) + b"\n"


class NpyEncoder(Encoder):
    """A NumPy ``.npy`` v1.0 file: a 1-D array of packed little-endian records."""

    media_type = "application/x-npy"

    def head(self) -> bytes:
        buf = io.BytesIO()
        header = {"descr": np.lib.format.dtype_to_descr(self.spec.numpy_dtype()), "fortran_order": False,
                  "shape": (self.n_samples,)}
        np.lib.format.write_array_header_1_0(buf, header)
        return buf.getvalue()  # magic, version 1.0, header length, header dict padded to 64

    def block(self, b: SampleBlock) -> bytes:
        rec = np.empty(b.n, dtype=self.spec.numpy_dtype())
        for c in self.spec.columns:
            rec[c.name] = c.get(b)
        return rec.tobytes()


class JsonEncoder(Encoder):
    """Columnar JSON: metadata, ``units`` per column, then ``columns``: one array per column.

    The batch is gathered as arrays (8 bytes per float, 2 per count) and the text streamed
    column by column in slices, so the text itself is never held whole.
    """

    media_type = "application/json"

    def stream(
        self, blocks: Iterable[SampleBlock], on_block: Callable[[int], None] | None = None
    ) -> Iterator[bytes]:
        try:
            yield from self._stream(blocks, on_block)
        finally:
            _close(blocks)

    def _stream(
        self, blocks: Iterable[SampleBlock], on_block: Callable[[int], None] | None
    ) -> Iterator[bytes]:
        fl, it = self.spec.float_columns, self.spec.int_columns
        n = self.n_samples
        fdata = np.empty((len(fl), n), dtype=np.float64)
        idata = np.empty((len(it), n), dtype=np.int16)
        filled = 0
        for b in blocks:
            sl = slice(b.index0, b.index0 + b.n)
            for j, c in enumerate(fl):
                fdata[j, sl] = c.get(b)
            for j, c in enumerate(it):
                idata[j, sl] = c.get(b)
            filled = max(filled, sl.stop)
            if on_block is not None:
                on_block(b.n)
        if filled != n:  # pragma: no cover - Simulation.blocks covers n_samples exactly
            raise RuntimeError(f"the simulation gave {filled} samples, expected {n}")
        head = dict(self.meta)
        head["units"] = {c.name: c.unit for c in self.spec.columns}
        parts = [orjson.dumps(head)[:-1] + b',"columns":{']
        size = len(parts[0])
        arrays = {c.name: fdata[j] for j, c in enumerate(fl)} | {c.name: idata[j] for j, c in enumerate(it)}
        for k, c in enumerate(self.spec.columns):
            parts.append((b"," if k else b"") + orjson.dumps(c.name) + b":[")
            arr = arrays[c.name]
            for s in range(0, n, _JSON_SLICE):
                text = orjson.dumps(arr[s:s + _JSON_SLICE], option=_NP)[1:-1]
                parts.append(b"," + text if s else text)
                size += len(text)
                if size >= _CHUNK_BYTES:
                    yield b"".join(parts)
                    parts, size = [], 0
            parts.append(b"]")
        parts.append(b"}}")
        yield b"".join(parts)


ENCODERS: dict[Format, type[Encoder]] = {"json": JsonEncoder, "csv": CsvEncoder, "ndjson": NdjsonEncoder,
                                         "npy": NpyEncoder}


def encoder_for(fmt: Format, spec: OutputSpec, n_samples: int, meta: dict[str, Any]) -> Encoder:
    return ENCODERS[fmt](spec, n_samples, meta)


def format_from_filename(name: str) -> Format | None:
    for ext, fmt in EXTENSIONS.items():
        if name.lower().endswith(ext):
            return fmt
    return None
