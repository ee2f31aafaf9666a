"""The chip chain's node path: the motion at nodes, the DLPF's exact response between them.

docs/adr/0013-chain-motion-at-nodes.md. For a linear chain (no front-end clip, white noise
drawn at the output samples: ADR 0007) that drops many internal samples, the deterministic
filter input (motion, error model, temperature) is evaluated only at **nodes**, every ``h``
internal samples, and between them it is the centred cubic through nodes ``m - 1 .. m + 2``
for interval ``m`` (internal samples ``m h .. m h + h - 1``, ``u = j / h``):

    x[m h + j] = sum_q l_q(j / h) v[m - 1 + q],   l_q the Lagrange basis on nodes -1, 0, 1, 2

plus the slow noise terms, which the simulation already draws every ``d`` internal samples
and interpolates linearly (``prev + (cur - prev) (i mod d + 1) / d``): with ``h`` dividing
``d`` that is a line in ``j`` on each interval, taken exactly. The DLPF is LTI on the
internal grid, state space ``(A, B, C, D)`` (:func:`dlpf.state_space`, delays included), so
over one interval, exactly for such an input,

    s <- A^h s + sum_q v[m - 1 + q] W_q + prev S_0(m) + cur S_1(m),
    W_q = sum_j A^(h-1-j) B l_q(j / h),   S_1 = sum_j A^(h-1-j) B (q h + j + 1) / d,   S_0 = G - S_1

(``G = sum_j A^(h-1-j) B``, ``q`` the interval's place in its slow sample), and an output at
``m h`` (``h`` divides the decimation) is ``C s + D x[m h]``. The nodes are a pure function
of time (no state): the cubic's look-ahead nodes are evaluated past the block's end. An
interval whose stencil ``[t_{m-1}, t_{m+2}]`` holds a breakpoint (a profile's segment start,
a temperature table's knee, ...; sim_core/derivative_bounds.py) is computed on the internal
grid instead, sample by sample, so steps in the rate pass the filter exactly as on the
internal path. Elsewhere the error is the cubic's, bounded from the motion
(:func:`error_bound_lsb`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from sim_core.chip import dlpf

Array = NDArray[np.float64]
NODE_MAX_ERROR_LSB = 0.01
"""``motion_sampling="auto"`` takes the node path only with a spacing whose error bound (the
cubic's remainder through the filter, :func:`error_bound_lsb`) is at most this many LSB of the
output register on every axis of both sensors: 1 LSB is 1.33e-4 rad/s at FS_SEL 0, so 0.01 LSB
is 1/100 of the rounding step the chip itself adds (uniform, 0.29 LSB RMS)."""
NODE_MIN_SPACING = 4
"""The least spacing (internal gyro samples per node) worth the node path."""


def lagrange(u: Array) -> Array:
    """The centred cubic's Lagrange basis (4, N) on nodes -1, 0, 1, 2 at ``u`` (N,)."""
    return np.stack([-u * (u - 1) * (u - 2) / 6, (u + 1) * (u - 1) * (u - 2) / 2,
                     -(u + 1) * u * (u - 2) / 2, (u + 1) * u * (u - 1) / 6])


@dataclass(frozen=True, eq=False)
class NodeTables:
    """One filter's node-path constants for spacing ``h`` (samples of the filter's own grid)
    and slow decimation ``d`` (module docstring): ``a, b, c, dd`` the state space, ``ah``
    ``A^h``, ``g`` (h, n) ``A^(h-1-j) B``, ``wn`` (4, n) the node weights, ``ws`` (d / h, 2, n)
    the slow weights (prev, cur) per place in the slow sample, ``ss`` (n,) the settled state
    per unit of a constant input, ``(I - A)^-1 B``."""

    h: int
    d: int
    a: Array
    b: Array
    c: Array
    dd: float
    ah: Array
    g: Array
    wn: Array
    ws: Array
    ss: Array


def _live_states(a: Array, b: Array, c: Array, dd: float) -> tuple[Array, Array, Array, float]:
    """The state space without the states that stay 0 (a zero row of ``A`` and of ``B``: the
    second state of a one-sample delay section or of a first-order one), which starts at 0 and
    never moves: the same filter with fewer products per interval (gyro DLPF_CFG 0: 3 of 4)."""
    live = np.ones(a.shape[0], dtype=bool)
    changed = True
    while changed:  # per state (<= 8), not per sample
        changed = False
        for i in np.flatnonzero(live):
            if b[i] == 0.0 and not np.any(a[i, live]):
                live[i] = False
                changed = True
    return a[np.ix_(live, live)].copy(), b[live].copy(), c[live].copy(), dd


@cache
def node_tables(filt: dlpf.DigitalFilter, h: int, d: int) -> NodeTables:
    """:class:`NodeTables` of ``filt`` (a cached design: the cache keys on the object)."""
    if h < 1 or d % h:
        raise ValueError(f"the node spacing must divide the slow decimation, got h={h}, d={d}")
    a, b, c, dd = _live_states(*dlpf.state_space(filt))
    n = a.shape[0]
    g = np.empty((h, n))
    ab = b.copy()
    for j in range(h - 1, -1, -1):  # per sample of one interval, once per (filter, h): cached
        g[j] = ab
        ab = a @ ab
    wn = lagrange(np.arange(h) / h) @ g
    ws = np.empty((d // h, 2, n))
    total = g.sum(axis=0)
    for q in range(d // h):
        w1 = ((q * h + np.arange(h) + 1) / d) @ g
        ws[q, 0], ws[q, 1] = total - w1, w1
    ss = np.linalg.solve(np.eye(n) - a, b)
    return NodeTables(h=h, d=d, a=a, b=b, c=c, dd=dd, ah=np.linalg.matrix_power(a, h), g=g, wn=wn,
                      ws=ws, ss=ss)


@cache
def impulse_l1(filt: dlpf.DigitalFilter) -> float:
    """``sum |h[n]|`` of the filter's impulse response: the most an input error of 1 can move
    its output (16 384 samples: the slowest MPU-6050 pole, radius 0.996, decays to 1e-28)."""
    x = np.zeros((16384, 3))
    x[0] = 1.0
    y, _ = dlpf.filter_step(filt, np.zeros(filt.state_shape), x)
    return float(np.abs(y[:, 0]).sum())


def spacings(decimation: int, accel_ratio: int, slow_gyro: int, slow_accel: int) -> list[int]:
    """Node spacings (internal gyro samples), largest first, that fit the grids: ``h`` divides
    the decimation and the gyro's slow decimation, and ``h / accel_ratio`` (the accel's
    spacing, the same instants) is whole and divides the accel's; at least
    :data:`NODE_MIN_SPACING`."""
    r = accel_ratio
    if decimation % r:
        return []
    return [h for h in range(decimation, NODE_MIN_SPACING - 1, -1)
            if decimation % h == 0 and h % r == 0 and slow_gyro % h == 0 and slow_accel % (h // r) == 0]


def error_bound_lsb(fourth_derivative: float, spacing_s: float, filt: dlpf.DigitalFilter,
                    lsb_per_unit: float) -> float:
    """The most the node path's output can differ from the internal path's, in LSB, for a
    signal whose fourth derivative is at most ``fourth_derivative`` (unit/s^4) between
    breakpoints: the cubic's remainder (derivative_bounds.CUBIC_REMAINDER) at node spacing
    ``spacing_s`` (s), through the filter (``sum |h|``), in LSB (``lsb_per_unit``)."""
    from sim_core.derivative_bounds import CUBIC_REMAINDER

    return CUBIC_REMAINDER * fourth_derivative * spacing_s ** 4 * impulse_l1(filt) * lsb_per_unit


@dataclass(frozen=True, kw_only=True)
class NodeSignal:
    """One sensor's deterministic filter input over one block of ``n`` intervals, and its slow
    noise: ``v`` (n + 3, 3) the values at nodes -1 .. n + 1 (node ``m`` at ``v[m + 1]``);
    ``exact`` (n,) -1 for an interpolated interval, else the row ``e`` of ``xe``
    (E h, 3) whose samples ``e h .. e h + h - 1`` are the interval's, on the internal grid;
    ``slow`` (n h / d, 3) the slow terms' sums at the slow samples and ``slow_prev`` (3,)
    their sum before the block (kernels.slow_sums), every ``slow_decimation`` samples."""

    v: Array
    exact: NDArray[np.int64]
    xe: Array
    slow: Array
    slow_prev: Array
    slow_decimation: int


def node_filter(tables: NodeTables, sig: NodeSignal, every: int, state: Array | None, *,
                compiled: bool) -> tuple[Array, Array]:
    """The filter's output at every ``every``-th interval start (n / every, 3) and its state
    (n, 3) after the block; ``state`` None: settled on the block's first input (as the
    internal path's filter starts). ``compiled``: the kernel (sim_core/chip/chain_kernels.py),
    else :func:`node_filter_reference`."""
    n_int = sig.exact.shape[0]
    if compiled:
        from sim_core.chip import chain_kernels

        t = tables
        s = np.zeros((t.a.shape[0], 3)) if state is None else np.array(state, dtype=np.float64)
        out = np.empty((n_int // every, 3))
        chain_kernels.node_filter(sig.v, sig.exact, sig.xe, sig.slow, sig.slow_prev, t.h, t.d, every,
                                  t.a, t.b, t.ah, t.wn, t.ws, t.c, t.dd, t.ss, state is None, s, out)
        return out, s
    return node_filter_reference(tables, sig, every, state)


def node_filter_reference(tables: NodeTables, sig: NodeSignal, every: int,
                          state: Array | None) -> tuple[Array, Array]:
    """The numpy statement of the kernel: the input written out on the internal grid (the
    cubic at every sample, or the exact samples, plus the slow terms' interpolation), then
    each interval's state increment ``sum_j A^(h-1-j) B x[m h + j]`` sample by sample
    (``tables.g``), so it checks the kernel's precomputed weights."""
    t = tables
    h, d = t.h, t.d
    n_int = sig.exact.shape[0]
    j = np.arange(h)
    basis = lagrange(j / h)  # (4, h)
    stencil = sig.v[np.arange(n_int)[:, None] + np.arange(4)[None, :]]  # (n, 4, 3)
    x = np.einsum("qj,mqa->mja", basis, stencil)  # (n, h, 3)
    ex = sig.exact >= 0
    if np.any(ex):
        x[ex] = sig.xe.reshape(-1, h, 3)[sig.exact[ex]]
    i = np.arange(n_int * h)
    s_idx = i // d
    cur = sig.slow[s_idx]
    prev = np.where((s_idx == 0)[:, None], sig.slow_prev[None, :], sig.slow[np.maximum(s_idx - 1, 0)])
    frac = ((i - s_idx * d) + 1) / d
    x = x.reshape(-1, 3) + (prev + (cur - prev) * frac[:, None])
    xi = x.reshape(n_int, h, 3)
    inc = np.einsum("jr,mja->mra", t.g, xi)  # (n, n_state, 3)
    s = np.outer(t.ss, x[0]) if state is None else np.array(state, dtype=np.float64)
    out = np.empty((n_int // every, 3))
    for m in range(n_int):  # per interval (h samples each), the recursion's order
        if m % every == 0:
            out[m // every] = t.c @ s + t.dd * xi[m, 0]
        s = t.ah @ s + inc[m]
    return out, s
