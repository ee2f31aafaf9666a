"""Scalar profiles built from segments, with analytic first and second derivatives.

One vocabulary serves every channel that changes with time: Euler angles (value in rad,
slope in rad/s), body rates (value in rad/s, slope in rad/s^2) and linear accelerations
(value in m/s^2). A profile starts at ``initial`` and runs its segments one after the other;
each segment starts from the value where the previous one ended, except :class:`Sinusoid`,
which is absolute (``offset + amplitude sin(2 pi f tau + phase)``). After the last segment the
value holds. Before ``t = 0`` the profile is its initial value.

Derivatives are analytic; at a segment boundary the right-hand limit is used (a ramp's
corner is a step in slope, i.e. an impulse in the second derivative, which is not
represented: the second derivative is the piecewise one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def _positive(name: str, value: float) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


@dataclass(frozen=True, kw_only=True)
class Hold:
    """Keep the value for ``duration_s`` (``math.inf`` = forever)."""

    duration_s: float

    def __post_init__(self) -> None:
        _positive_or_inf("duration_s", self.duration_s)


@dataclass(frozen=True, kw_only=True)
class ConstantSlope:
    """Change at a constant ``slope`` (per second) for ``duration_s``.

    For an angle the slope is a constant angular rate; for a body rate it is a constant
    angular acceleration.
    """

    slope: float
    duration_s: float

    def __post_init__(self) -> None:
        _finite("slope", self.slope)
        _positive_or_inf("duration_s", self.duration_s)


@dataclass(frozen=True, kw_only=True)
class RampTo:
    """Move to ``target`` at ``|slope| = slope_limit`` then hold it.

    ``duration_s`` is optional: without it the segment lasts exactly as long as the move;
    with it, the value holds at the target for the rest of the segment (a duration too short
    to reach the target is an error).
    """

    target: float
    slope_limit: float
    duration_s: float | None = None

    def __post_init__(self) -> None:
        _finite("target", self.target)
        _positive("slope_limit", self.slope_limit)
        if self.duration_s is not None:
            _positive_or_inf("duration_s", self.duration_s)


@dataclass(frozen=True, kw_only=True)
class Sinusoid:
    """``offset + amplitude * sin(2 pi frequency_hz * tau + phase_rad)``, tau from segment start."""

    amplitude: float
    frequency_hz: float
    duration_s: float
    phase_rad: float = 0.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude)
        _positive("frequency_hz", self.frequency_hz)
        _positive_or_inf("duration_s", self.duration_s)
        _finite("phase_rad", self.phase_rad)
        _finite("offset", self.offset)


Segment = Hold | ConstantSlope | RampTo | Sinusoid


def _positive_or_inf(name: str, value: float) -> float:
    v = float(value)
    if math.isnan(v) or v <= 0.0:
        raise ValueError(f"{name} must be > 0 (or inf), got {value!r}")
    return v


_HOLD, _SLOPE, _RAMP, _SINE = 0, 1, 2, 3


@dataclass(frozen=True, kw_only=True)
class Profile:
    """A scalar function of time from an initial value and a sequence of segments."""

    initial: float = 0.0
    segments: tuple[Segment, ...] = ()
    _table: dict[str, Array] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _finite("initial", self.initial)
        if not isinstance(self.segments, tuple):
            object.__setattr__(self, "segments", tuple(self.segments))
        object.__setattr__(self, "_table", self._build())

    def _build(self) -> dict[str, Array]:
        n = len(self.segments)
        kind = np.zeros(n, dtype=np.int64)
        start = np.zeros(n)
        v0 = np.zeros(n)
        slope = np.zeros(n)
        move_s = np.zeros(n)  # ramp: time spent moving
        amp = np.zeros(n)
        omega = np.zeros(n)
        phase = np.zeros(n)
        offset = np.zeros(n)
        t = 0.0
        v = self.initial
        for i, seg in enumerate(self.segments):
            if not math.isfinite(t):
                raise ValueError(
                    f"segments[{i}] follows a segment of infinite duration and is never reached"
                )
            start[i], v0[i] = t, v
            if isinstance(seg, Hold):
                kind[i] = _HOLD
                dur = seg.duration_s
            elif isinstance(seg, ConstantSlope):
                kind[i], slope[i] = _SLOPE, seg.slope
                dur = seg.duration_s
                v = v + seg.slope * dur if math.isfinite(dur) else v
            elif isinstance(seg, RampTo):
                kind[i] = _RAMP
                delta = seg.target - v
                need = abs(delta) / seg.slope_limit
                if seg.duration_s is not None and seg.duration_s < need:
                    raise ValueError(
                        f"segments[{i}].duration_s = {seg.duration_s} is too short to reach "
                        f"target {seg.target} from {v} at slope_limit {seg.slope_limit} "
                        f"(needs {need})"
                    )
                slope[i] = math.copysign(seg.slope_limit, delta) if delta != 0 else 0.0
                move_s[i] = need
                dur = need if seg.duration_s is None else seg.duration_s
                v = seg.target
            elif isinstance(seg, Sinusoid):
                kind[i] = _SINE
                amp[i], omega[i] = seg.amplitude, 2.0 * math.pi * seg.frequency_hz
                phase[i], offset[i] = seg.phase_rad, seg.offset
                dur = seg.duration_s
                if math.isfinite(dur):
                    v = seg.offset + seg.amplitude * math.sin(omega[i] * dur + seg.phase_rad)
            else:  # pragma: no cover - guarded by the type
                raise TypeError(f"segments[{i}] is not a segment: {seg!r}")
            t = t + dur
        return {
            "kind": kind, "start": start, "v0": v0, "slope": slope, "move_s": move_s,
            "amp": amp, "omega": omega, "phase": phase, "offset": offset,
            "end_t": np.array([t]), "end_v": np.array([v]),
        }

    def segment_table(self) -> tuple[Array, NDArray[np.int64], tuple[float, float, float]]:
        """The segments as arrays, for a compiled evaluator (sim_core.kernels): rows (8, S)
        start, v0, slope, move_s, amp, omega, phase, offset; the kinds (S,) (0 hold,
        1 slope, 2 ramp, 3 sinusoid); and (initial, end time, end value)."""
        tb = self._table
        names = ("start", "v0", "slope", "move_s", "amp", "omega", "phase", "offset")
        rows = np.array([tb[k] for k in names], dtype=np.float64).reshape(8, len(self.segments))
        kind: NDArray[np.int64] = np.asarray(tb["kind"], dtype=np.int64)
        return rows, kind, (
            self.initial, float(tb["end_t"][0]), float(tb["end_v"][0]))

    @property
    def duration_s(self) -> float:
        """Total duration of the segments (inf if the last one never ends)."""
        return float(self._table["end_t"][0])

    def evaluate(self, t_s: Array, order: Literal[0, 1, 2] = 2) -> tuple[Array, Array, Array]:
        """Value, first and second derivative at times ``t_s`` (N,) -> three (N,) arrays.

        ``order`` limits the work: derivatives above it are returned as zeros.
        """
        t = np.asarray(t_s, dtype=np.float64)
        tb = self._table
        val = np.full(t.shape, self.initial)
        d1 = np.zeros(t.shape)
        d2 = np.zeros(t.shape)
        if not self.segments:
            return val, d1, d2
        single = len(self.segments) == 1 and math.isinf(self.duration_s)
        if single and tb["kind"][0] == _SLOPE and t.size and float(t.min()) >= 0.0:
            # the paper's constant-rate law: one endless slope, no segment lookup
            k = float(tb["slope"][0])
            return self.initial + k * t, np.full(t.shape, k), d2
        if single and tb["kind"][0] == _SINE:
            # the common vibration / oscillation case: no segment lookup
            amp, om = tb["amp"][0], tb["omega"][0]
            if t.size and float(t.min()) >= 0.0:  # the simulation's grid: no masking needed
                ph = om * t + tb["phase"][0]
                val = tb["offset"][0] + amp * np.sin(ph)
                if order >= 1:
                    d1 = (amp * om) * np.cos(ph)
                if order >= 2:
                    d2 = (-amp * om * om) * np.sin(ph)
                return val, d1, d2
            ph = om * np.maximum(t, 0.0) + tb["phase"][0]
            after = t >= 0.0
            val = np.where(after, tb["offset"][0] + amp * np.sin(ph), self.initial)
            if order >= 1:
                d1 = np.where(after, amp * om * np.cos(ph), 0.0)
            if order >= 2:
                d2 = np.where(after, -amp * om * om * np.sin(ph), 0.0)
            return val, d1, d2
        idx = np.searchsorted(tb["start"], t, side="right") - 1
        past_end = t >= tb["end_t"][0]
        active = (idx >= 0) & ~past_end
        i = np.clip(idx, 0, None)
        tau = t - tb["start"][i]
        kind = tb["kind"][i]
        v0 = tb["v0"][i]
        slope = tb["slope"][i]
        # constant slope (also hold: slope 0)
        lin = v0 + slope * tau
        # ramp: move then hold
        moving = tau < tb["move_s"][i]
        ramp = np.where(moving, lin, v0 + slope * tb["move_s"][i])
        has_sine = bool(np.any(tb["kind"] == _SINE))
        if has_sine:
            ph = tb["omega"][i] * tau + tb["phase"][i]
            amp, om = tb["amp"][i], tb["omega"][i]
            sine = tb["offset"][i] + amp * np.sin(ph)
        else:
            sine = lin
        v = np.select([kind == _HOLD, kind == _SLOPE, kind == _RAMP], [v0, lin, ramp], sine)
        val = np.where(active, v, val)
        val = np.where(past_end, tb["end_v"][0], val)
        if order >= 1:
            s1 = np.select(
                [kind == _HOLD, kind == _SLOPE, kind == _RAMP],
                [np.zeros_like(v0), slope, np.where(moving, slope, 0.0)],
                amp * om * np.cos(ph) if has_sine else 0.0,
            )
            d1 = np.where(active, s1, 0.0)
        if order >= 2 and has_sine:
            s2 = np.where(kind == _SINE, -amp * om * om * np.sin(ph), 0.0)
            d2 = np.where(active, s2, 0.0)
        return val, d1, d2


def constant_slope_profile(initial: float, slope: float) -> Profile:
    """``initial + slope * t`` for all t >= 0 (the paper's constant-rate law, one angle)."""
    return Profile(initial=initial, segments=(ConstantSlope(slope=slope, duration_s=math.inf),))


SegmentKind = Literal["hold", "constant_slope", "ramp_to", "sinusoid"]
