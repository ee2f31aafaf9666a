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


def parse_recording_csv(text: str) -> RawRecording:
    """Parse a CSV of columns ``ax,ay,az,gx,gy,gz`` (any order, other columns ignored).

    Lines before the column header of the form ``key,value`` are header facts;
    ``Fs``/``fs_hz`` gives the rate. Errors name the line.
    """
    lines = text.splitlines()
    header: dict[str, str] = {}
    for i, line in enumerate(lines):
        cells = [c.strip() for c in line.split(",")]
        low = [c.lower() for c in cells]
        if all(c in low for c in COLUMNS):
            cols = [low.index(c) for c in COLUMNS]
            body = "\n".join(lines[i + 1:])
            try:
                arr = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=np.float64)
            except ValueError as exc:
                raise ValueError(f"recording: a data line after line {i + 1} is not numeric: {exc}") from None
            if arr.shape[0] < 2:
                raise ValueError("recording: fewer than 2 data lines")
            if arr.shape[1] < len(cells):
                raise ValueError(f"recording: data has {arr.shape[1]} columns, header {len(cells)}")
            fs = None
            for key in ("fs", "fs_hz", "rate_hz"):
                for k, v in header.items():
                    if k.lower() == key:
                        try:
                            fs = float(v)
                        except ValueError:
                            raise ValueError(f"recording: header {k} = {v!r} is not a number") from None
            return RawRecording(fs_hz=fs, data=arr[:, cols], header=header)
        if len(cells) >= 2 and cells[0]:
            header[cells[0]] = cells[1]
    raise ValueError(f"recording: no column header with {','.join(COLUMNS)} found")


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
