"""Error-model fields in the units people read on datasheets, and their conversion to SI.

This table is the one place where an edge unit (deg/s, g, %, deg/sqrt(h) ...) meets the
core's SI fields. Presets are stored in these units, and the service's scenario document
uses the same names, so a preset is exactly a set of sensor overrides.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sim_core.environment import STANDARD_GRAVITY_M_S2 as G0
from sim_core.errors import AccelErrors, GyroErrors
from sim_core.noise import AccelNoise, GyroNoise

DEG = math.pi / 180.0


@dataclass(frozen=True)
class EdgeField:
    """An edge field: its shape, the core object and field it sets, and the factor to SI."""

    shape: tuple[int, ...]  # () scalar, (3,), (6,), (3, 3)
    target: str  # "errors" or "noise"
    core_name: str
    factor: float
    doc: str


GYRO_FIELDS: dict[str, EdgeField] = {
    "bias_dps": EdgeField((3,), "errors", "bias_rad_s", DEG, "bias at power-on temperature"),
    "bias_tempco_dps_per_degc": EdgeField(
        (3,), "errors", "bias_tempco_rad_s_per_degc", DEG, "bias slope with temperature (K_T)"),
    "turn_on_bias_sigma_dps": EdgeField(
        (3,), "errors", "turn_on_bias_sigma_rad_s", DEG, "sigma of the bias drawn per power-on"),
    "scale_error_pct": EdgeField((3,), "errors", "scale_error", 0.01, "scale-factor error (K - 1)"),
    "scale_tempco_pct_per_degc": EdgeField(
        (3,), "errors", "scale_tempco_per_degc", 0.01, "scale-factor slope with temperature"),
    "nonorthogonality_deg": EdgeField(
        (6,), "errors", "nonorthogonality_rad", DEG,
        "Kholopov's angles g_xz, g_xy, g_yz, g_yx, g_zy, g_zx of the matrix N"),
    "g_sensitivity_dps_per_g": EdgeField(
        (3, 3), "errors", "g_sensitivity_rad_s_per_m_s2", DEG / G0,
        "rate error per g of specific force, row = gyro axis, column = force axis"),
    "nonlinearity_per_dps": EdgeField(
        (3,), "errors", "nonlinearity_per_rad_s", 1.0 / DEG,
        "quadratic term c: w += c w^2 (w in deg/s)"),
    "noise_density_dps_rthz": EdgeField(
        (3,), "noise", "density_rad_s_rthz", DEG, "datasheet white-noise density, one-sided"),
    "arw_deg_rth": EdgeField(
        (3,), "noise", "arw_rad_rts", DEG / 60.0,
        "Allan angle random walk (ADEV at 1 s), deg/sqrt(h); = density / sqrt(2)"),
    "bias_instability_deg_h": EdgeField(
        (3,), "noise", "bias_instability_rad_s", DEG / 3600.0, "bias instability B (floor 0.664 B)"),
    "bias_instability_tau_min_s": EdgeField(
        (), "noise", "bias_instability_tau_min_s", 1.0, "start of the flat Allan floor"),
    "bias_instability_tau_max_s": EdgeField(
        (), "noise", "bias_instability_tau_max_s", 1.0, "end of the flat Allan floor"),
    "rrw_deg_h_rth": EdgeField(
        (3,), "noise", "rrw_rad_s_rts", DEG / 3600.0 / 60.0, "rate random walk K, deg/h/sqrt(h)"),
    "gm_sigma_dps": EdgeField((3,), "noise", "gm_sigma_rad_s", DEG, "Gauss-Markov bias sigma"),
    "gm_tau_s": EdgeField((), "noise", "gm_tau_s", 1.0, "Gauss-Markov correlation time"),
}

ACCEL_FIELDS: dict[str, EdgeField] = {
    "bias_mg": EdgeField((3,), "errors", "bias_m_s2", G0 / 1000.0, "bias at power-on temperature"),
    "bias_tempco_mg_per_degc": EdgeField(
        (3,), "errors", "bias_tempco_m_s2_per_degc", G0 / 1000.0, "bias slope (k_T)"),
    "turn_on_bias_sigma_mg": EdgeField(
        (3,), "errors", "turn_on_bias_sigma_m_s2", G0 / 1000.0, "sigma of the per-power-on bias"),
    "scale_error_pct": EdgeField((3,), "errors", "scale_error", 0.01, "scale-factor error (k - 1)"),
    "scale_tempco_pct_per_degc": EdgeField(
        (3,), "errors", "scale_tempco_per_degc", 0.01, "scale-factor slope with temperature"),
    "misalignment_deg": EdgeField(
        (3,), "errors", "misalignment_rad", DEG,
        "Kholopov's angles a_yz, a_zy, a_zx of the upper-triangular matrix T"),
    "nonlinearity_per_g": EdgeField(
        (3,), "errors", "nonlinearity_per_m_s2", 1.0 / G0, "quadratic term c: f += c f^2 (f in g)"),
    "noise_density_ug_rthz": EdgeField(
        (3,), "noise", "density_m_s2_rthz", G0 * 1e-6, "datasheet white-noise density, one-sided"),
    "vrw_m_s_rth": EdgeField(
        (3,), "noise", "vrw_m_s_rts", 1.0 / 60.0,
        "Allan velocity random walk (ADEV at 1 s), m/s/sqrt(h); = density / sqrt(2)"),
    "bias_instability_ug": EdgeField(
        (3,), "noise", "bias_instability_m_s2", G0 * 1e-6, "bias instability B (floor 0.664 B)"),
    "bias_instability_tau_min_s": EdgeField(
        (), "noise", "bias_instability_tau_min_s", 1.0, "start of the flat Allan floor"),
    "bias_instability_tau_max_s": EdgeField(
        (), "noise", "bias_instability_tau_max_s", 1.0, "end of the flat Allan floor"),
    "rrw_ug_rts": EdgeField(
        (3,), "noise", "rrw_m_s2_rts", G0 * 1e-6, "acceleration random walk K, ug/sqrt(s)"),
    "gm_sigma_mg": EdgeField((3,), "noise", "gm_sigma_m_s2", G0 / 1000.0, "Gauss-Markov bias sigma"),
    "gm_tau_s": EdgeField((), "noise", "gm_tau_s", 1.0, "Gauss-Markov correlation time"),
}

SENSOR_FIELDS: dict[str, dict[str, EdgeField]] = {"gyro": GYRO_FIELDS, "accel": ACCEL_FIELDS}


def _scaled(value: Any, f: EdgeField, where: str) -> Any:
    if f.shape == ():
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{where} must be a finite number, got {value!r}")
        return float(value) * f.factor
    rows = f.shape[0]
    if not isinstance(value, list | tuple) or len(value) != rows:
        raise ValueError(f"{where} must be a list of {rows} values, got {value!r}")
    if len(f.shape) == 2:
        sub = EdgeField(f.shape[1:], f.target, f.core_name, f.factor, f.doc)
        return tuple(_scaled(v, sub, f"{where}[{i}]") for i, v in enumerate(value))
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{where}[{i}] must be a finite number, got {v!r}")
        out.append(float(v) * f.factor)
    return tuple(out)


def sensor_from_edge(
    sensor: str, values: Mapping[str, Any], where: str = ""
) -> tuple[AccelErrors | GyroErrors, AccelNoise | GyroNoise]:
    """Core error and noise configs of ``sensor`` ("gyro" or "accel") from edge-unit values.

    Unknown names are an error that names them (nothing a client sent is silently dropped).
    """
    table = SENSOR_FIELDS[sensor]
    errors: dict[str, Any] = {}
    noise: dict[str, Any] = {}
    for name, value in values.items():
        f = table.get(name)
        if f is None:
            raise ValueError(f"{where}{sensor}.{name} is not a {sensor} error term; known: "
                             f"{', '.join(sorted(table))}")
        (errors if f.target == "errors" else noise)[f.core_name] = _scaled(
            value, f, f"{where}{sensor}.{name}")
    if sensor == "gyro":
        return GyroErrors(**errors), GyroNoise(**noise)
    return AccelErrors(**errors), AccelNoise(**noise)


# Two names for one white-noise term: an override of one replaces the other in the base.
EXCLUSIVE: dict[str, tuple[str, str]] = {
    "gyro": ("noise_density_dps_rthz", "arw_deg_rth"),
    "accel": ("noise_density_ug_rthz", "vrw_m_s_rth"),
}


def merge_edge(
    sensor: str, base: Mapping[str, Any], overrides: Mapping[str, Any]
) -> dict[str, Any]:
    """``base`` with the fields of ``overrides`` replaced; setting one of the two white-noise
    names drops the other from ``base``."""
    out = dict(base)
    a, b = EXCLUSIVE[sensor]
    if a in overrides:
        out.pop(b, None)
    if b in overrides:
        out.pop(a, None)
    out.update(overrides)
    return out


def edge_from_core(sensor: str, errors: Any, noise: Any) -> dict[str, Any]:
    """Inverse of :func:`sensor_from_edge` for the non-zero fields (for reports)."""
    out: dict[str, Any] = {}
    for name, f in SENSOR_FIELDS[sensor].items():
        src = errors if f.target == "errors" else noise
        if f.core_name not in {x.name for x in dataclasses.fields(src)}:
            continue
        v = getattr(src, f.core_name)

        def conv(x: Any, factor: float = f.factor) -> Any:
            return [conv(y) for y in x] if isinstance(x, tuple | list) else x / factor

        if f.shape == () or any(_flat(v)):
            out[name] = conv(v)
    return out


def _flat(v: Any) -> list[float]:
    if isinstance(v, tuple | list):
        return [y for x in v for y in _flat(x)]
    return [float(v)]
