"""Recording upload -> characterisation report, independent of HTTP (the route and the CLI).

A recording is CSV (columns ``ax, ay, az, gx, gy, gz`` in any order, optional ``key,value``
header lines such as ``Fs,100``; the format of the packaged MPU-6050 recordings) or NPY (a
numeric ``(N, 6)`` array in that column order, or a structured array with those fields). The
analysis itself is :func:`sim_core.characterise.analyze_recording`; this module only parses,
validates the parameters and names what is wrong.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from service.problems import FieldError, ProblemError
from sim_core.characterise import analyze_recording
from sim_core.chip.chain import Mpu6050Settings
from sim_core.recordings import COLUMNS, packaged_raw, parse_recording_csv

Units = Literal["counts", "si"]
Kind = Literal["auto", "rest", "multi_pose"]


@dataclass(frozen=True, kw_only=True)
class AnalyzeParams:
    """How to read a recording: its rate (else from the CSV header), units and chip settings.

    ``dlpf_cfg`` and ``smplrt_div`` come together: given, the report's scenario section holds
    the pre-filter noise for the chip chain at those settings (and ``fs_sel``/``afs_sel``
    scale raw counts); not given, it holds Allan coefficients for ideal sampling.
    """

    fs_hz: float | None = None
    units: Units = "counts"
    fs_sel: int | None = None
    afs_sel: int | None = None
    dlpf_cfg: int | None = None
    smplrt_div: int | None = None
    kind: Kind = "auto"
    source: str = "upload"

    def chip(self) -> Mpu6050Settings | None:
        given = {n: getattr(self, n) for n in ("fs_sel", "afs_sel", "dlpf_cfg", "smplrt_div")
                 if getattr(self, n) is not None}
        if not given:
            return None
        if self.dlpf_cfg is None or self.smplrt_div is None:
            missing = [n for n in ("dlpf_cfg", "smplrt_div") if getattr(self, n) is None]
            raise ProblemError(422, "invalid-parameter",
                               f"{missing[0]}: chip settings need dlpf_cfg and smplrt_div together "
                               "(the rate and filter the recording was made with)",
                               [FieldError(detail="required with the other chip settings",
                                           parameter=n, code="missing") for n in missing])
        try:
            return Mpu6050Settings(fs_sel=self.fs_sel or 0, afs_sel=self.afs_sel or 0,
                                   dlpf_cfg=self.dlpf_cfg, smplrt_div=self.smplrt_div)
        except ValueError as exc:
            name = str(exc).split(" ", 1)[0]
            raise ProblemError(422, "invalid-parameter", str(exc),
                               [FieldError(detail=str(exc), parameter=name, code="value_error")]) from None


def _bad_recording(detail: str) -> ProblemError:
    return ProblemError(422, "invalid-recording", detail,
                        [FieldError(detail=detail, pointer="", code="invalid_recording")])


def parse_upload(body: bytes, content_type: str) -> tuple[np.ndarray, float | None]:
    """The (N, 6) columns and the rate a CSV header states (NPY: none)."""
    if not body:
        raise ProblemError(400, "malformed-recording", "the request body is empty: send the recording")
    kind = content_type.split(";")[0].strip().lower()
    if kind in ("application/x-npy", "application/octet-stream") or body[:6] == b"\x93NUMPY":
        try:
            arr = np.load(io.BytesIO(body), allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise ProblemError(400, "malformed-recording", f"not a readable .npy file: {exc}") from None
        if arr.dtype.names is not None:
            missing = [c for c in COLUMNS if c not in arr.dtype.names]
            if missing:
                raise _bad_recording(f"the structured array lacks the fields {missing}; "
                                     f"it has {list(arr.dtype.names)}")
            arr = np.stack([arr[c] for c in COLUMNS], axis=1)
        if arr.ndim != 2 or arr.shape[1] != 6 or arr.dtype.kind not in "biuf":
            raise _bad_recording(f"the array must be numeric (N, 6) [{', '.join(COLUMNS)}], got shape "
                                 f"{arr.shape} dtype {arr.dtype}")
        return arr.astype(np.float64), None
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemError(400, "malformed-recording", f"the CSV is not UTF-8: {exc.reason}") from None
    try:
        raw = parse_recording_csv(text)
    except ValueError as exc:
        raise _bad_recording(str(exc)) from None
    return raw.data, raw.fs_hz


def analyze(data: np.ndarray, header_fs_hz: float | None, params: AnalyzeParams) -> dict[str, Any]:
    """The characterisation report of ``data`` read with ``params``."""
    fs = params.fs_hz if params.fs_hz is not None else header_fs_hz
    if fs is None:
        raise ProblemError(422, "invalid-parameter",
                           "fs_hz: the recording's sample rate is needed (no Fs line in its header)",
                           [FieldError(detail="required: the recording states no rate", parameter="fs_hz",
                                       code="missing")])
    chip = params.chip()
    try:
        return analyze_recording(data, fs_hz=fs, units=params.units, chip=chip, kind=params.kind,
                                 source=params.source)
    except ValueError as exc:
        msg = str(exc)
        name = msg.split(" ", 1)[0]
        where = {"fs_hz": "fs_hz", "chip": "smplrt_div", "units": "units", "kind": "kind"}.get(name)
        if where is not None:
            raise ProblemError(422, "invalid-parameter", f"{where}: {msg}",
                               [FieldError(detail=msg, parameter=where, code="value_error")]) from None
        raise _bad_recording(msg) from None


def analyze_body(body: bytes, content_type: str, params: AnalyzeParams) -> dict[str, Any]:
    data, fs = parse_upload(body, content_type)
    return analyze(data, fs, params)


def load_recording_file(path: str) -> tuple[np.ndarray, float | None, str]:
    """A recording from a file (``.csv``/``.npy``) or ``packaged:NAME``; (data, rate, source)."""
    if path.startswith("packaged:"):
        name = path.split(":", 1)[1]
        try:
            raw = packaged_raw(name)
        except KeyError as exc:
            raise ProblemError(422, "invalid-recording", str(exc.args[0])) from None
        return raw.data, raw.fs_hz, path
    with open(path, "rb") as f:
        body = f.read()
    ctype = "application/x-npy" if path.lower().endswith(".npy") else "text/csv"
    data, fs = parse_upload(body, ctype)
    return data, fs, path
