"""The deterministic error model of the accelerometer and the gyroscope (docs/conventions.md, "Error model").

Kholopov's equations, per axis, in the sensor frame:

    accelerometer  a = k(T) inv(T_a) f + b(T) (+ nonlinearity) + n_a
    gyroscope      w = B(T) + K(T) N w_0 (+ g-sensitivity G f) (+ nonlinearity) + n_g
    biases         B(T) = B(T0) + K_T (T - T0),    b(T) = b(T0) + k_T (T - T0)

``T0`` is the die temperature at power-on (t = 0). Scale factors are ``1 + error +
tempco (T - T0)``. Every term is a named field with its unit in the name; zero means off.
Noise (``n_a``, ``n_g``) lives in :mod:`sim_core.noise`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
ZERO33: tuple[Vec3, Vec3, Vec3] = (ZERO3, ZERO3, ZERO3)


def check_vec(name: str, value: Any, n: int = 3) -> tuple[float, ...]:
    """Validate ``value`` as ``n`` finite numbers; return it as a tuple of floats."""
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {n} numbers, got {value!r}") from None
    if len(v) != n:
        raise ValueError(f"{name} must have {n} elements, got {len(v)}")
    for i, x in enumerate(v):
        if not math.isfinite(x):
            raise ValueError(f"{name}[{i}] must be finite, got {x!r}")
    return v


def _validate_vectors(
    obj: Any, matrices: tuple[str, ...] = (), sizes: dict[str, int] | None = None
) -> None:
    """Check every tuple field of a config dataclass (3 numbers unless ``sizes`` says)."""
    for f in fields(obj):
        if f.name.startswith("_"):
            continue
        value = getattr(obj, f.name)
        if f.name in matrices:
            rows = tuple(check_vec(f"{f.name}[{i}]", row) for i, row in enumerate(value))
            if len(rows) != 3:
                raise ValueError(f"{f.name} must be a 3x3 matrix, got {len(rows)} rows")
            object.__setattr__(obj, f.name, rows)
        elif isinstance(value, tuple | list):
            n = (sizes or {}).get(f.name, 3)
            object.__setattr__(obj, f.name, check_vec(f.name, value, n))


def _non_negative(obj: Any, name: str) -> None:
    v = getattr(obj, name)
    if any(x < 0 for x in v):
        raise ValueError(f"{name} is a standard deviation and must be >= 0, got {v}")


@dataclass(frozen=True, kw_only=True)
class AccelErrors:
    """Accelerometer error terms (SI). Misalignment angles are Kholopov's ``alpha_yz,
    alpha_zy, alpha_zx`` of the upper-triangular matrix ``T_a``."""

    bias_m_s2: Vec3 = ZERO3
    bias_tempco_m_s2_per_degc: Vec3 = ZERO3
    turn_on_bias_sigma_m_s2: Vec3 = ZERO3
    scale_error: Vec3 = ZERO3
    scale_tempco_per_degc: Vec3 = ZERO3
    misalignment_rad: Vec3 = ZERO3
    nonlinearity_per_m_s2: Vec3 = ZERO3

    def __post_init__(self) -> None:
        _validate_vectors(self)
        _non_negative(self, "turn_on_bias_sigma_m_s2")

    def t_inverse(self) -> Array:
        """``inv(T_a)`` with ``T_a = [[1, -a_yz, a_zy], [0, 1, -a_zx], [0, 0, 1]]``."""
        a_yz, a_zy, a_zx = self.misalignment_rad
        t = np.array([[1.0, -a_yz, a_zy], [0.0, 1.0, -a_zx], [0.0, 0.0, 1.0]])
        return np.linalg.inv(t)


@dataclass(frozen=True, kw_only=True)
class GyroErrors:
    """Gyroscope error terms (SI).

    ``nonorthogonality_rad`` are Kholopov's six angles ``(g_xz, g_xy, g_yz, g_yx, g_zy,
    g_zx)`` of the matrix N. ``g_sensitivity_rad_s_per_m_s2`` is a 3x3 matrix G: rate error
    ``G @ f`` from the specific force.
    """

    bias_rad_s: Vec3 = ZERO3
    bias_tempco_rad_s_per_degc: Vec3 = ZERO3
    turn_on_bias_sigma_rad_s: Vec3 = ZERO3
    scale_error: Vec3 = ZERO3
    scale_tempco_per_degc: Vec3 = ZERO3
    nonorthogonality_rad: tuple[float, float, float, float, float, float] = (0.0,) * 6
    g_sensitivity_rad_s_per_m_s2: tuple[Vec3, Vec3, Vec3] = ZERO33
    nonlinearity_per_rad_s: Vec3 = ZERO3

    def __post_init__(self) -> None:
        _validate_vectors(
            self,
            matrices=("g_sensitivity_rad_s_per_m_s2",),
            sizes={"nonorthogonality_rad": 6},
        )
        _non_negative(self, "turn_on_bias_sigma_rad_s")

    def n_matrix(self) -> Array:
        """Kholopov's non-orthogonality matrix N (rows are unit vectors)."""
        g_xz, g_xy, g_yz, g_yx, g_zy, g_zx = self.nonorthogonality_rad
        c, s = math.cos, math.sin
        return np.array(
            [
                [c(g_xz) * c(g_xy), s(g_xz) * c(g_xy), s(g_xy)],
                [s(g_yz), c(g_yx) * c(g_yz), s(g_yx) * c(g_yz)],
                [s(g_zy) * c(g_zx), s(g_zx), c(g_zy) * c(g_zx)],
            ]
        )


def _vec(v: tuple[float, ...]) -> Array:
    return np.asarray(v, dtype=np.float64)


def apply_accel_errors(
    err: AccelErrors, f_s_m_s2: Array, dtemp_degc: Array, turn_on_bias_m_s2: Array
) -> Array:
    """Measured specific force before noise, (N, 3) m/s^2.

    ``f_s_m_s2`` (N, 3) true specific force in the sensor frame; ``dtemp_degc`` (N,) the
    temperature change since power-on ``T - T0``; ``turn_on_bias_m_s2`` (3,) this power-on's
    draw of the turn-on bias.
    """
    # Kholopov: a = k T^-1 f + b(T)
    x = f_s_m_s2 @ err.t_inverse().T
    c2 = _vec(err.nonlinearity_per_m_s2)
    if np.any(c2):
        x = x + c2 * x * x
    dt = dtemp_degc[:, None]
    k = 1.0 + _vec(err.scale_error) + _vec(err.scale_tempco_per_degc) * dt
    b = _vec(err.bias_m_s2) + turn_on_bias_m_s2 + _vec(err.bias_tempco_m_s2_per_degc) * dt
    return k * x + b


def apply_gyro_errors(
    err: GyroErrors,
    omega_s_rad_s: Array,
    f_s_m_s2: Array,
    dtemp_degc: Array,
    turn_on_bias_rad_s: Array,
) -> Array:
    """Measured angular rate before noise, (N, 3) rad/s (shapes as in the accel case)."""
    # Kholopov: w = B(T) + K N w0
    x = omega_s_rad_s @ err.n_matrix().T
    c2 = _vec(err.nonlinearity_per_rad_s)
    if np.any(c2):
        x = x + c2 * x * x
    dt = dtemp_degc[:, None]
    k = 1.0 + _vec(err.scale_error) + _vec(err.scale_tempco_per_degc) * dt
    b = _vec(err.bias_rad_s) + turn_on_bias_rad_s + _vec(err.bias_tempco_rad_s_per_degc) * dt
    w = k * x + b
    g = np.asarray(err.g_sensitivity_rad_s_per_m_s2, dtype=np.float64)
    if np.any(g):
        w = w + f_s_m_s2 @ g.T
    return w
