"""Die-temperature profiles T(t) in degC (docs/conventions.md, "Temperature").

Each profile is a frozen config with ``temp_degc(t_s) -> (N,)``. The power-on temperature
``T0 = temp_degc(0)`` is the reference of the bias and scale-factor temperature terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

_T_MIN_DEGC, _T_MAX_DEGC = -60.0, 150.0  # beyond any MEMS part's rating


def _check_temp(name: str, v: float) -> None:
    if not (math.isfinite(v) and _T_MIN_DEGC <= v <= _T_MAX_DEGC):
        raise ValueError(f"{name} must be a temperature in [{_T_MIN_DEGC}, {_T_MAX_DEGC}] degC, got {v!r}")


@dataclass(frozen=True, kw_only=True)
class ConstantTemperature:
    temp_degc: float = 25.0

    def __post_init__(self) -> None:
        _check_temp("temp_degc", self.temp_degc)

    def at(self, t_s: Array) -> Array:
        return np.full(np.shape(t_s), self.temp_degc)


@dataclass(frozen=True, kw_only=True)
class LinearRampTemperature:
    """``start_degc + rate_degc_s * t``, clamped at ``end_degc`` when given."""

    start_degc: float
    rate_degc_s: float
    end_degc: float | None = None

    def __post_init__(self) -> None:
        _check_temp("start_degc", self.start_degc)
        if not math.isfinite(self.rate_degc_s):
            raise ValueError(f"rate_degc_s must be finite, got {self.rate_degc_s!r}")
        if self.end_degc is not None:
            _check_temp("end_degc", self.end_degc)

    def at(self, t_s: Array) -> Array:
        t = np.asarray(t_s, dtype=np.float64)
        temp = self.start_degc + self.rate_degc_s * t
        if self.end_degc is not None:
            lo, hi = sorted((self.start_degc, self.end_degc))
            temp = np.clip(temp, lo, hi)
        return temp


@dataclass(frozen=True, kw_only=True)
class WarmupTemperature:
    """Exponential warm-up ``ambient_degc + rise_degc * (1 - exp(-t / tau_s))``."""

    ambient_degc: float
    rise_degc: float
    tau_s: float

    def __post_init__(self) -> None:
        _check_temp("ambient_degc", self.ambient_degc)
        _check_temp("ambient_degc + rise_degc", self.ambient_degc + self.rise_degc)
        if not (math.isfinite(self.tau_s) and self.tau_s > 0):
            raise ValueError(f"tau_s must be > 0, got {self.tau_s!r}")

    def at(self, t_s: Array) -> Array:
        t = np.maximum(np.asarray(t_s, dtype=np.float64), 0.0)
        # t / tau_s capped at 1000 (a tiny tau_s would overflow it): expm1(-x) is exactly -1.0
        # from x ~ 37 on, so the same bits as the uncapped ratio, without np.errstate's ~10 us
        # per call (a block of the chain's node path calls this once)
        x = np.minimum(t, 1000.0 * self.tau_s) / self.tau_s
        return self.ambient_degc + self.rise_degc * -np.expm1(-x)


@dataclass(frozen=True, kw_only=True)
class TableTemperature:
    """Piecewise-linear through ``(times_s[i], temps_degc[i])``; holds the end values."""

    times_s: tuple[float, ...]
    temps_degc: tuple[float, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=np.float64)
        v = np.asarray(self.temps_degc, dtype=np.float64)
        if t.ndim != 1 or t.size < 1 or v.shape != t.shape:
            raise ValueError(
                f"times_s and temps_degc must be 1-D of the same length >= 1, got {t.shape} and {v.shape}"
            )
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("times_s must be finite and strictly increasing")
        for i, x in enumerate(v):
            _check_temp(f"temps_degc[{i}]", float(x))

    def at(self, t_s: Array) -> Array:
        return np.interp(np.asarray(t_s, dtype=np.float64), self.times_s, self.temps_degc)


TemperatureProfile = ConstantTemperature | LinearRampTemperature | WarmupTemperature | TableTemperature
