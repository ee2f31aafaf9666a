"""Bounds on the time derivatives of the analytic motion's signals, and where they break.

The chip chain's node path (sim_core/chip/nodes.py, docs/adr/0013-chain-motion-at-nodes.md)
evaluates the motion only at nodes and interpolates a cubic between them; the error of a cubic
through 4 equally spaced nodes is bounded by the signal's fourth derivative (Lagrange's
remainder). This module gives that bound for Euler-angle profiles with gravity only (the fused
kinematics of sim_core/kernels.py) and the error model on top, by **derivative-bound
arithmetic**: a smooth function ``u`` is described by a vector ``U`` (ORDER + 1,) with
``|u^(k)(t)| <= U[k]`` for every ``t`` between breakpoints, and

* a sum bounds by the sum, a product by Leibniz: ``(uv)^(k) = sum_i C(k, i) u^(i) v^(k-i)``;
* ``sin(u)`` and ``cos(u)`` by Faa di Bruno with ``|sin^(j)| <= 1``: the complete Bell
  polynomial of ``U[1..k]`` (``B4 = x1^4 + 6 x1^2 x2 + 4 x1 x3 + 3 x2^2 + x4``).

Profile segments: a hold has all derivatives 0, a slope or ramp ``|slope|`` then 0, a
sinusoid ``A omega^k``; a profile's vector is the maximum over its segments (each holds
everywhere between breakpoints). Breakpoints (every segment start, a ramp's end of motion, the
profile's end, a temperature table's times, ...) are where a derivative jumps: no interval
whose stencil contains one is interpolated (the node path computes it on the internal grid).
All vectors are per axis maxima: the bound holds for each axis.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim_core.profiles import Profile
from sim_core.temperature import (
    ConstantTemperature,
    LinearRampTemperature,
    TableTemperature,
    TemperatureProfile,
    WarmupTemperature,
)

Array = NDArray[np.float64]
ORDER = 4  # the cubic's remainder needs the fourth derivative
CUBIC_REMAINDER = (9.0 / 16.0) / 24.0
"""``max |(s + 1) s (s - 1) (s - 2)| / 4!`` over ``s`` in [0, 1]: the centred cubic through
nodes -1, 0, 1, 2 (spacing 1) read between nodes 0 and 1 (the maximum, 9/16, at s = 1/2), so
``|error| <= CUBIC_REMAINDER * max|u''''| * spacing^4``."""


def mul(u: Array, v: Array) -> Array:
    """The bound vector of a product ``u v`` (Leibniz)."""
    return np.array([sum(math.comb(k, i) * u[i] * v[k - i] for i in range(k + 1)) for k in range(ORDER + 1)])


def trig(rates: Array) -> Array:
    """The bound vector of ``sin(a)`` or ``cos(a)``, from ``rates`` (ORDER + 1,): the bounds of
    ``a'``, ``a''``, ... (Faa di Bruno with every derivative of sin bounded by 1)."""
    x1, x2, x3, x4 = rates[0], rates[1], rates[2], rates[3]
    return np.array([1.0, x1, x1 * x1 + x2, x1 ** 3 + 3 * x1 * x2 + x3,
                     x1 ** 4 + 6 * x1 * x1 * x2 + 4 * x1 * x3 + 3 * x2 * x2 + x4])


def profile_rate_bounds(profile: Profile) -> Array:
    """Bounds of the profile's derivatives of orders 1 .. ORDER + 1 (ORDER + 1,): the bound
    vector of its rate (the Euler rate enters the body rate, so it needs one order more)."""
    rows, kind, _ = profile.segment_table()
    out = np.zeros(ORDER + 1)
    for i in range(kind.shape[0]):  # per segment (a few), not per sample
        if kind[i] in (1, 2):  # slope, ramp: constant rate while moving
            out[0] = max(out[0], abs(rows[2, i]))
        elif kind[i] == 3:  # sinusoid: A omega^k
            amp, om = abs(rows[4, i]), abs(rows[5, i])
            out = np.maximum(out, amp * om ** np.arange(1, ORDER + 2))
    return out


def profile_breakpoints(profile: Profile) -> Array:
    """Instants (s) where a derivative of the profile may jump: every segment's start, a
    ramp's end of motion, the end of the last segment (when finite)."""
    rows, kind, (_, end_t, _) = profile.segment_table()
    pts = list(rows[0])
    pts += [rows[0, i] + rows[3, i] for i in range(kind.shape[0]) if kind[i] == 2]
    if math.isfinite(end_t):
        pts.append(end_t)
    return np.array(pts, dtype=np.float64)


def euler_signal_bounds(heading: Profile, pitch: Profile, roll: Profile,
                        g_m_s2: float) -> tuple[Array, Array]:
    """Bound vectors (ORDER + 1,) of the body rate (rad/s) and of the specific force of gravity
    (m/s^2) of an Euler-profile motion, per axis (kernels._rates_and_gravity):

        w = [t' cos p - h' cos t sin p, p' + h' sin t, t' sin p + h' cos t cos p]
        f = g [-cos t sin p, sin t, cos t cos p]
    """
    rh, rt, rp = (profile_rate_bounds(p) for p in (heading, pitch, roll))
    tt, tp = trig(rt), trig(rp)
    w02 = mul(rt, tp) + mul(rh, mul(tt, tp))
    w1 = rp + mul(rh, tt)
    f = g_m_s2 * np.maximum(mul(tt, tp), tt)
    return np.maximum(w02, w1), f


def temperature_bounds(temp: TemperatureProfile, t_max_s: float) -> tuple[Array, Array]:
    """The bound vector (ORDER + 1,) of ``T(t) - T(0)`` for ``|t| <= t_max_s`` and the
    profile's breakpoints (s)."""
    z = np.zeros(ORDER + 1)
    if isinstance(temp, ConstantTemperature):
        return z, np.zeros(0)
    if isinstance(temp, LinearRampTemperature):
        r = abs(temp.rate_degc_s)
        if temp.end_degc is None:
            span, pts = r * t_max_s, np.zeros(0)
        else:
            span = abs(temp.end_degc - temp.start_degc)
            pts = np.array([(temp.end_degc - temp.start_degc) / temp.rate_degc_s]) if r else np.zeros(0)
        z[0], z[1] = span, r
        return z, pts
    if isinstance(temp, WarmupTemperature):  # rise (1 - exp(-t / tau)): |d^k| <= |rise| / tau^k
        rise = abs(temp.rise_degc) / temp.tau_s ** np.arange(ORDER + 1, dtype=np.float64)
        return np.asarray(rise, dtype=np.float64), np.array([0.0])
    if isinstance(temp, TableTemperature):
        t, v = np.asarray(temp.times_s), np.asarray(temp.temps_degc)
        z[0] = float(np.max(np.abs(v - temp.at(np.zeros(1))[0])))
        z[1] = float(np.max(np.abs(np.diff(v) / np.diff(t)))) if t.size > 1 else 0.0
        return z, t.astype(np.float64)
    raise TypeError(f"unknown temperature profile {temp!r}")  # pragma: no cover - the union is closed


def error_model_bound(x: Array, m: Array, c2: Array, k1: Array, k_t: Array, b_t: Array, dtemp: Array,
                      g_sens: Array | None = None, f: Array | None = None) -> Array:
    """The bound vector of one sensor's deterministic output (kernels.errors_and_noise
    without noise) ``(k1 + k_t dT)(v + c2 v^2) + (b1 + b_t dT) (+ G f)``, ``v = M x``, from
    the bound vectors of the true signal ``x``, of ``dT`` and of ``f`` (each (ORDER + 1,))."""
    v = float(np.max(np.abs(m).sum(axis=1))) * x  # |M x|_inf <= |M|_inf |x|_inf
    c = float(np.max(np.abs(c2)))
    if c:
        v = v + c * mul(v, v)
    k = float(np.max(np.abs(k_t))) * dtemp
    k[0] += float(np.max(np.abs(k1)))
    out = mul(k, v) + float(np.max(np.abs(b_t))) * dtemp
    if g_sens is not None and f is not None:
        out = out + float(np.max(np.abs(g_sens).sum(axis=1))) * f
    return out
