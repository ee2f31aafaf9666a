"""Real recordings as noise sources: parsing CSV/NPY in raw counts or SI units.

The packaged recording ``mpu6050-rest-100hz`` is a real MPU-6050 lying still (see
``sim_core/data/mpu6050-rest-100hz/README.md`` for its licence and provenance).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from importlib import resources
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sim_core.environment import STANDARD_GRAVITY_M_S2
from sim_core.noise import NoiseRecording

Array = NDArray[np.float64]
DEG = math.pi / 180.0
COLUMNS = ("ax", "ay", "az", "gx", "gy", "gz")
PACKAGED = {"mpu6050-rest-100hz": ("mpu6050-rest-100hz", "rest-449s.csv"),
            "mpu6050-multi-pose-100hz": ("mpu6050-rest-100hz", "multi-pose-102s.csv")}


@dataclass(frozen=True, kw_only=True)
class RawRecording:
    """Six columns of a recording as read (counts or SI), with its rate and header facts."""

    fs_hz: float | None
    data: Array  # (M, 6): ax, ay, az, gx, gy, gz
    header: dict[str, str]


HEADER_SEARCH_LINES = 64  # the column header must be among the first lines (a real file: a few facts)
MAX_HEADER_LINE_CHARS = 4096  # a longer line is not a header (and is not split into cells)


def find_finite_violation(data: Array, columns: tuple[str, ...] = COLUMNS) -> tuple[int, str] | None:
    """``(row, column name)`` of the first NaN or infinite value in ``data`` (M, C), else None."""
    bad = ~np.isfinite(data)
    if not bad.any():
        return None
    row = int(np.flatnonzero(bad.any(axis=1))[0])
    return row, columns[int(np.flatnonzero(bad[row])[0])]


def parse_recording_csv(text: str) -> RawRecording:
    """Parse a CSV of columns ``ax,ay,az,gx,gy,gz`` (any order, other columns ignored).

    Lines before the column header of the form ``key,value`` are header facts;
    ``Fs``/``fs_hz`` gives the rate. The header must be within the first
    ``HEADER_SEARCH_LINES`` lines; the data lines are parsed in one vectorised pass
    (``np.loadtxt``), so a large file without a header is refused after looking at its
    start only. Errors name the line; NaN or infinite values are refused naming the
    data row and column.
    """
    head = text.split("\n", HEADER_SEARCH_LINES)
    header: dict[str, str] = {}
    for i, line in enumerate(head[:HEADER_SEARCH_LINES]):
        if len(line) > MAX_HEADER_LINE_CHARS:
            break
        cells = [c.strip() for c in line.split(",")]
        low = [c.lower() for c in cells]
        if all(c in low for c in COLUMNS):
            cols = [low.index(c) for c in COLUMNS]
            rest = head[i + 1:]
            body = rest[0] if len(rest) == 1 else "\n".join(rest)
            try:
                arr = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=np.float64)
            except ValueError as exc:
                raise ValueError(f"recording: a data line after line {i + 1} is not numeric: {exc}") from None
            if arr.shape[0] < 2:
                raise ValueError("recording: fewer than 2 data lines")
            if arr.shape[1] < len(cells):
                raise ValueError(f"recording: data has {arr.shape[1]} columns, header {len(cells)}")
            data = arr[:, cols]
            bad = find_finite_violation(data)
            if bad is not None:
                raise ValueError(f"recording: data row {bad[0]} (line {i + 2 + bad[0]}), column {bad[1]}: "
                                 "NaN or infinite value")
            fs = None
            for key in ("fs", "fs_hz", "rate_hz"):
                for k, v in header.items():
                    if k.lower() == key:
                        try:
                            fs = float(v)
                        except ValueError:
                            raise ValueError(f"recording: header {k} = {v!r} is not a number") from None
                        if not (math.isfinite(fs) and fs > 0):
                            raise ValueError(f"recording: header {k} = {v!r} is not a positive rate")
            return RawRecording(fs_hz=fs, data=data, header=header)
        if len(cells) >= 2 and cells[0]:
            header[cells[0]] = cells[1]
    raise ValueError(f"recording: no column header with {','.join(COLUMNS)} in the first "
                     f"{HEADER_SEARCH_LINES} lines")


class UnreadableRecording(ValueError):
    """The bytes are not a file of the format at all (bad magic, truncated, a header that
    does not match the data), as opposed to a readable file with the wrong contents."""


NPY_MAGIC = b"\x93NUMPY"
MAX_NPY_HEADER_BYTES = 10_000  # numpy's own default limit for np.load


def _npy_header(body: bytes) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """``(shape, fortran_order, dtype, data offset)`` of an NPY file's header, read without
    touching the data (``numpy.lib.format``); never unpickles."""
    fp = io.BytesIO(body)
    try:
        version = np.lib.format.read_magic(fp)
    except ValueError as exc:
        raise UnreadableRecording(f"not an .npy file: {exc}") from None
    fmt = np.lib.format
    if version not in ((1, 0), (2, 0)):
        raise UnreadableRecording(f"NPY format version {version[0]}.{version[1]} is not read here; "
                                  "save with numpy's default (1.0)")
    read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
    try:
        shape, fortran, dtype = read(fp, max_header_size=MAX_NPY_HEADER_BYTES)
    except (ValueError, SyntaxError, EOFError, TypeError, RecursionError) as exc:
        raise UnreadableRecording(f"the NPY header cannot be read: {exc}") from None
    if any(int(n) < 0 for n in shape):
        raise UnreadableRecording(f"the NPY header declares a negative shape {shape}")
    return tuple(int(n) for n in shape), bool(fortran), np.dtype(dtype), fp.tell()


def _numeric(dtype: np.dtype) -> bool:
    return dtype.kind in "iuf" and dtype.shape == ()


def parse_recording_npy(body: bytes) -> Array:
    """The (M, 6) float64 columns ``ax..gz`` of an NPY file's bytes.

    Accepted: a numeric (integer or float) array of shape (M, 6) in that column order, or a
    1-D structured array with numeric fields named ``ax..gz`` (other fields ignored); either
    byte order, C or Fortran order. The header is checked before anything is allocated: the
    data must be exactly ``prod(shape) * itemsize`` bytes (a header declaring more than the
    body holds is :class:`UnreadableRecording`). Object arrays (pickles) are refused without
    being loaded. NaN or infinite values are refused naming the row and column.
    """
    shape, fortran, dtype, offset = _npy_header(body)
    if dtype.hasobject:
        raise ValueError(f"the NPY array holds Python objects ({dtype}); pickles are not read: send numbers")
    declared = math.prod(shape) * dtype.itemsize
    held = len(body) - offset
    if declared != held:
        raise UnreadableRecording(f"the NPY header declares shape {shape} of {dtype.str} ({declared} bytes "
                                  f"of data) but the body holds {held} bytes after the header")
    if dtype.names is not None:
        if len(shape) != 1:
            raise ValueError(f"a structured recording must be 1-D (one record per sample), got shape {shape}")
        missing = [c for c in COLUMNS if c not in dtype.names]
        if missing:
            raise ValueError(f"the structured array lacks the fields {missing}; it has {list(dtype.names)}")
        bad = [c for c in COLUMNS if not _numeric(dtype.fields[c][0])]  # type: ignore[index]
        if bad:
            raise ValueError(f"the fields {bad} must be integer or float numbers, got "
                             f"{[str(dtype.fields[c][0]) for c in bad]}")  # type: ignore[index]
        rec = np.frombuffer(body, dtype=dtype, count=shape[0], offset=offset)
        data = np.stack([rec[c].astype(np.float64) for c in COLUMNS], axis=1)
    else:
        if len(shape) != 2 or shape[1] != 6 or not _numeric(dtype):
            raise ValueError(f"the array must be numeric (M, 6) [{', '.join(COLUMNS)}], got shape {shape} "
                             f"dtype {dtype}")
        flat = np.frombuffer(body, dtype=dtype, count=math.prod(shape), offset=offset)
        data = flat.reshape(shape, order="F" if fortran else "C").astype(np.float64)
    if data.shape[0] < 2:
        raise ValueError(f"the recording has {data.shape[0]} samples; need at least 2")
    bad_at = find_finite_violation(data)
    if bad_at is not None:
        raise ValueError(f"row {bad_at[0]}, column {bad_at[1]}: NaN or infinite value")
    return data


def to_noise_recording(
    data: Array,
    *,
    fs_hz: float,
    units: Literal["counts", "si"],
    gyro_lsb_per_dps: float = 131.0,
    accel_lsb_per_g: float = 16384.0,
    source: str = "user recording",
) -> NoiseRecording:
    """A (M, 6) array (ax, ay, az, gx, gy, gz) in ``units`` to a noise source in SI.

    ``counts``: raw int16 LSB, converted with the chip's sensitivities (defaults: MPU-6050
    at +/-250 deg/s and +/-2 g); ``si``: m/s^2 and rad/s.
    """
    a = np.asarray(data, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 6:
        raise ValueError(f"recording must have shape (M, 6) [ax, ay, az, gx, gy, gz], got {a.shape}")
    if units == "counts":
        accel = a[:, :3] / accel_lsb_per_g * STANDARD_GRAVITY_M_S2
        gyro = a[:, 3:] / gyro_lsb_per_dps * DEG
    elif units == "si":
        accel, gyro = a[:, :3], a[:, 3:]
    else:
        raise ValueError(f"units must be 'counts' or 'si', got {units!r}")
    return NoiseRecording(fs_hz=fs_hz, accel_m_s2=accel, gyro_rad_s=gyro, source=source)


def packaged_raw(name: str) -> RawRecording:
    """A recording shipped in the package, as read (raw counts)."""
    if name not in PACKAGED:
        raise KeyError(f"unknown recording {name!r}; known: {', '.join(sorted(PACKAGED))}")
    folder, file = PACKAGED[name]
    text = resources.files("sim_core").joinpath("data", folder, file).read_text()
    return parse_recording_csv(text)


def packaged_recording(name: str = "mpu6050-rest-100hz") -> NoiseRecording:
    """The packaged recording as a noise source (MPU-6050 at +/-250 deg/s, +/-2 g)."""
    raw = packaged_raw(name)
    assert raw.fs_hz is not None
    return to_noise_recording(raw.data, fs_hz=raw.fs_hz, units="counts",
                              source=f"packaged:{name}")
