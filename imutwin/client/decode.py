"""Wire formats to numpy structured arrays: the batch formats (NPY, CSV, columnar JSON) and
the stream's data frames (binary and JSON). Pure functions of bytes.

Every result is a 1-D structured array, one record per sample, fields named as the service
names its columns (``t_s``, ``gyro_x_rad_s``, ``accel_z_counts`` ...; the unit is in the
name, docs/api.md). Floats are float64 (float32 in binary frames asked for with
``binary_float: float32``; times always float64), the ``*_counts`` columns int16: the NPY
batch's own record, so CSV and JSON decode to an array equal to the NPY one (both write
shortest round-trip floats, which parse back to the same float64).
"""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

# The binary data frame header (docs/websocket.md "Binary data frame"): magic, version,
# flags, header_bytes, seq, n, first_sample, field_mask, payload_bytes; little-endian.
FRAME_HEADER = struct.Struct("<4sBBHIIQII")
FRAME_MAGIC = b"IMUF"
FRAME_VERSION = 1
FLAG_LAST = 0x01
WIRE_DTYPES = {"float64": "<f8", "float32": "<f4", "int16": "<i2"}
COUNTS_SUFFIX = "_counts"  # the raw int16 columns; every other column is float64


def column_dtype(name: str) -> str:
    """The NPY dtype of a batch column, by its name (CSV and JSON carry no dtypes)."""
    return "<i2" if name.endswith(COUNTS_SUFFIX) else "<f8"


def batch_dtype(names: Sequence[str]) -> np.dtype[Any]:
    return np.dtype([(n, column_dtype(n)) for n in names])


def decode_npy(body: bytes) -> NDArray[Any]:
    """A ``.npy`` file (pickles refused)."""
    return np.load(io.BytesIO(body), allow_pickle=False)


def decode_csv(body: bytes) -> NDArray[Any]:
    """The batch CSV: a header row of column names, then one row per sample."""
    text = body.decode("utf-8")
    head, _, rest = text.partition("\n")
    names = [n.strip() for n in head.strip().split(",")]
    dt = batch_dtype(names)
    if not rest.strip():
        return np.empty(0, dtype=dt)
    values = np.loadtxt(io.StringIO(rest), delimiter=",", dtype=np.float64, ndmin=2)
    if values.shape[1] != len(names):
        raise ValueError(f"CSV rows have {values.shape[1]} values; the header names {len(names)} columns")
    out = np.empty(values.shape[0], dtype=dt)
    for j, n in enumerate(names):
        out[n] = values[:, j]  # counts: integers below 2**15, exact in float64
    return out


def decode_json(body: bytes) -> NDArray[Any]:
    """The columnar JSON batch: ``columns_order`` and ``columns`` (name -> values)."""
    doc = json.loads(body)
    return columns_to_records(doc["columns_order"], doc["columns"], batch_dtype(doc["columns_order"]))


def columns_to_records(names: Sequence[str], columns: dict[str, Any], dtype: np.dtype[Any]) -> NDArray[Any]:
    """Records of ``dtype`` from ``columns`` (name -> sequence of values, all one length)."""
    n = len(columns[names[0]]) if names else 0
    out = np.empty(n, dtype=dtype)
    for name in names:
        out[name] = np.asarray(columns[name], dtype=dtype[name])
    return out


BATCH_DECODERS = {"npy": decode_npy, "csv": decode_csv, "json": decode_json}


@dataclass(frozen=True)
class Frame:
    """One data frame of a stream: its number, the stream index of its first sample,
    whether it is the last one, and its samples."""

    seq: int
    first_sample: int
    last: bool
    data: NDArray[Any]

    @property
    def n(self) -> int:
        return int(self.data.shape[0])


def frame_dtype(columns: Sequence[dict[str, Any]]) -> np.dtype[Any]:
    """The record of a stream's frames, from the ``start`` message's ``columns``
    (``{"name", "unit", "dtype"}``, dtype float64, float32 or int16)."""
    return np.dtype([(c["name"], WIRE_DTYPES[c["dtype"]]) for c in columns])


def decode_binary_frame(data: bytes, dtype: np.dtype[Any]) -> Frame:
    """A binary data frame: the 32-byte header, then per column (bit j of field_mask set: the
    j-th column of ``start.columns``) n values, column after column."""
    magic, version, flags, hbytes, seq, n, first, mask, size = FRAME_HEADER.unpack_from(data, 0)
    if magic != FRAME_MAGIC or version != FRAME_VERSION:
        raise ValueError(f"not an imutwin frame (magic {magic!r}, version {version})")
    if len(data) != hbytes + size:
        raise ValueError(f"frame has {len(data)} bytes; the header says {hbytes} + {size}")
    names = [name for j, name in enumerate(dtype.names or ()) if mask >> j & 1]
    out = np.empty(n, dtype=np.dtype([(name, dtype[name]) for name in names]))
    off = hbytes
    for name in names:
        dt = dtype[name]
        out[name] = np.frombuffer(data, dtype=dt, count=n, offset=off)
        off += n * dt.itemsize
    return Frame(seq=seq, first_sample=first, last=bool(flags & FLAG_LAST), data=out)


def decode_json_frame(doc: dict[str, Any], dtype: np.dtype[Any]) -> Frame:
    """A JSON data frame: ``{"type": "data", "seq", "first_sample", "n", "last", "columns"}``."""
    names = [n for n in (dtype.names or ()) if n in doc["columns"]]
    data = columns_to_records(names, doc["columns"], np.dtype([(n, dtype[n]) for n in names]))
    return Frame(seq=int(doc["seq"]), first_sample=int(doc["first_sample"]), last=bool(doc["last"]),
                 data=data)


def to_frame(records: NDArray[Any], as_: str) -> Any:
    """``records`` as ``as_``: "numpy" (itself), "pandas" or "polars" (imported here, when
    asked for: neither is a dependency)."""
    if as_ == "numpy":
        return records
    if as_ == "pandas":
        import pandas as pd

        return pd.DataFrame(records)
    if as_ == "polars":
        import polars as pl

        return pl.DataFrame({n: records[n] for n in records.dtype.names or ()})
    raise ValueError(f"as_ must be 'numpy', 'pandas' or 'polars', got {as_!r}")
