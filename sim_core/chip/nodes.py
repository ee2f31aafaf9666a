"""The chip chain's node path: the motion at nodes, the DLPF's exact response between them.

docs/adr/0013-chain-motion-at-nodes.md. For a linear chain (no front-end clip, white noise
drawn at the output samples: ADR 0007) that drops many internal samples, the deterministic
filter input (motion, error model, temperature) is evaluated only at **nodes**, every ``h``
internal samples, and between them it is the centred cubic through nodes ``m - 1 .. m + 2``
for interval ``m`` (internal samples ``m h .. m h + h - 1``, ``u = j / h``):

    x[m h + j] = sum_q l_q(j / h) v[m - 1 + q],   l_q the Lagrange basis on nodes -1, 0, 1, 2

and the slow noise terms, which the simulation already draws every ``d`` internal samples
and interpolates linearly (``prev + (cur - prev) (i mod d + 1) / d``), a line on each slow
interval, go through the filter on their own (it is linear), exactly. The DLPF is LTI on the
internal grid, state space ``(A, B, C, D)`` (:func:`dlpf.state_space`, delays included), so
over one interval, exactly for such inputs,

    deterministic:  s <- A^h s + sum_q v[m - 1 + q] W_q,      W_q = sum_j A^(h-1-j) B l_q(j / h)
    slow terms:     s <- A^d s + prev S_0 + cur S_1,          S_1 = sum_j A^(d-1-j) B (j + 1) / d

(``S_0 = sum_j A^(d-1-j) B - S_1``); an output at ``m h`` (``h`` divides the decimation) is
``C s + D x[m h]`` of the deterministic state plus the slow state advanced into its slow
interval (``A^o``, partial sums). The nodes are a pure function
of time (no state): the cubic's look-ahead nodes are evaluated past the block's end. An
interval whose stencil ``[t_{m-1}, t_{m+2}]`` holds a breakpoint (a profile's segment start,
a temperature table's knee, ...; sim_core/derivative_bounds.py) is computed on the internal
grid instead, sample by sample, so steps in the rate pass the filter exactly as on the
internal path. Elsewhere the error is the cubic's, bounded from the motion
(:func:`error_bound_lsb`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray

from sim_core.chip import chain_kernels, dlpf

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
    """One filter's node-path constants for node spacing ``h`` (samples of the filter's own
    grid): ``a, b, c, dd`` the state space (live states only), ``ah`` ``A^h``, ``wn`` (4, n)
    the node weights ``W_q``, ``ss`` (n,) the settled state per unit of a constant input,
    ``(I - A)^-1 B``."""

    h: int
    a: Array
    b: Array
    c: Array
    dd: float
    ah: Array
    wn: Array
    ss: Array


@dataclass(frozen=True, eq=False)
class SlowTables:
    """One filter's constants for the slow terms' line over slow intervals of ``d`` samples:
    ``ad`` ``A^d``, ``w_prev``, ``w_cur`` (n,) ``S_0``, ``S_1`` of a whole interval, and for a
    read ``o`` samples into one (o = 0 .. d - 1) ``apow`` (d, n, n) ``A^o`` and ``p_prev``,
    ``p_cur`` (d, n) the partial sums."""

    d: int
    ad: Array
    w_prev: Array
    w_cur: Array
    apow: Array
    p_prev: Array
    p_cur: Array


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


def _impulse_to_state(a: Array, b: Array, n: int) -> Array:
    """``g[j] = A^(n-1-j) B`` (n, n_s): how input sample ``j`` of ``n`` reaches the state after them."""
    g = np.empty((n, a.shape[0]))
    ab = b.copy()
    for j in range(n - 1, -1, -1):  # per sample of one interval, once per (filter, n): cached
        g[j] = ab
        ab = a @ ab
    return g


@cache
def node_tables(filt: dlpf.DigitalFilter, h: int) -> NodeTables:
    """:class:`NodeTables` of ``filt`` (a cached design: the cache keys on the object)."""
    if h < 1:
        raise ValueError(f"the node spacing must be >= 1, got {h}")
    a, b, c, dd = _live_states(*dlpf.state_space(filt))
    g = _impulse_to_state(a, b, h)
    ss = np.linalg.solve(np.eye(a.shape[0]) - a, b)
    return NodeTables(h=h, a=a, b=b, c=c, dd=dd, ah=np.linalg.matrix_power(a, h),
                      wn=lagrange(np.arange(h) / h) @ g, ss=np.asarray(ss, dtype=np.float64))


@cache
def slow_tables(filt: dlpf.DigitalFilter, d: int) -> SlowTables:
    """:class:`SlowTables` of ``filt`` for slow intervals of ``d`` samples."""
    t = node_tables(filt, 1)
    a, b = t.a, t.b
    n = a.shape[0]
    frac = (np.arange(d) + 1) / d  # the line's weight on ``cur`` at each sample of the interval
    g = _impulse_to_state(a, b, d)
    w_cur = frac @ g
    apow = np.empty((d, n, n))
    p_prev, p_cur = np.zeros((d, n)), np.zeros((d, n))
    apow[0] = np.eye(n)
    for o in range(1, d):  # the partial sums up to o samples in: P(o) = A P(o - 1) + B x[o - 1]
        apow[o] = a @ apow[o - 1]
        p_cur[o] = a @ p_cur[o - 1] + b * frac[o - 1]
        p_prev[o] = a @ p_prev[o - 1] + b * (1.0 - frac[o - 1])
    return SlowTables(d=d, ad=np.linalg.matrix_power(a, d), w_prev=g.sum(axis=0) - w_cur, w_cur=w_cur,
                      apow=apow, p_prev=p_prev, p_cur=p_cur)


@cache
def impulse_l1(filt: dlpf.DigitalFilter) -> float:
    """``sum |h[n]|`` of the filter's impulse response: the most an input error of 1 can move
    its output. From the state space (``h[0] = D``, ``h[k] = C A^(k-1) B``), 16 384 samples
    (the slowest MPU-6050 pole, radius 0.996, decays to 1e-28) in 128 chunks of 128, numpy
    only: no scipy.signal import on a run's start-up (ADR 0004)."""
    a, b, c, dd = dlpf.state_space(filt)
    chunk = np.empty((a.shape[0], 128))
    ab = b.copy()
    for k in range(128):  # A^k B, k < 128
        chunk[:, k] = ab
        ab = a @ ab
    step = np.linalg.matrix_power(a, 128)
    total = abs(dd)
    for _ in range(128):  # per chunk of 128 samples
        total += float(np.abs(c @ chunk).sum())
        chunk = step @ chunk
    return total


def spacings(decimation: int, accel_ratio: int) -> list[int]:
    """Node spacings (internal gyro samples), largest first, that fit the grids: ``h`` divides
    the decimation (the outputs are nodes) and is a multiple of ``accel_ratio`` (the accel's
    nodes are the same instants, ``h / accel_ratio`` accel samples apart); at least
    :data:`NODE_MIN_SPACING`."""
    r = accel_ratio
    if decimation % r:
        return []
    return [h for h in range(decimation, NODE_MIN_SPACING - 1, -1)
            if decimation % h == 0 and h % r == 0]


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


def node_filter(filt: dlpf.DigitalFilter, sig: NodeSignal, h: int, step: int,
                state: tuple[Array, Array] | None) -> tuple[Array, tuple[Array, Array]]:
    """The filter's output at every ``step``-th sample of the block (``n h / step``, 3), and
    its state after the block: (deterministic part, slow part), (n_s, 3) each, whose sum is
    the filter's state (it is linear). ``h``: the node spacing (samples of the filter's grid);
    ``state`` None: the first block, settled on its first input (as the internal path's
    filter starts). The kernels of sim_core/chip/chain_kernels.py (interpreted in a short
    run, ADR 0004); :func:`node_filter_reference` states a whole run in numpy."""
    t, st = node_tables(filt, h), slow_tables(filt, sig.slow_decimation)
    n_int = sig.exact.shape[0]
    every = step // h
    if state is None:  # settled: the constant first input splits linearly into its two parts
        e0 = int(sig.exact[0])
        x_det = sig.xe[e0 * h] if e0 >= 0 else sig.v[1]
        x_slow = sig.slow_prev + (sig.slow[0] - sig.slow_prev) * (1 / sig.slow_decimation)
        sd, sw = np.outer(t.ss, x_det), np.outer(t.ss, x_slow)
    else:
        sd, sw = np.array(state[0], dtype=np.float64), np.array(state[1], dtype=np.float64)
    out = np.empty((n_int // every, 3))
    chain_kernels.node_filter(sig.v, sig.exact, sig.xe, h, every, t.a, t.b, t.c, t.dd, t.ah, t.wn, sd, out)
    chain_kernels.slow_filter(sig.slow, sig.slow_prev, st.d, step, t.c, t.dd, st.ad, st.w_prev, st.w_cur,
                              st.apow, st.p_prev, st.p_cur, sw, out)
    return out, (sd, sw)


def node_input(sig: NodeSignal, h: int) -> Array:
    """The filter input the node path stands for, written out on the internal grid (n h, 3):
    the cubic through the nodes at every sample (or the exact samples), plus the slow terms'
    interpolation (kernels.errors_and_noise's)."""
    n_int = sig.exact.shape[0]
    basis = lagrange(np.arange(h) / h)  # (4, h)
    stencil = sig.v[np.arange(n_int)[:, None] + np.arange(4)[None, :]]  # (n, 4, 3)
    x = np.einsum("qj,mqa->mja", basis, stencil)  # (n, h, 3)
    ex = sig.exact >= 0
    if np.any(ex):
        x[ex] = sig.xe.reshape(-1, h, 3)[sig.exact[ex]]
    d = sig.slow_decimation
    i = np.arange(n_int * h)
    s_idx = i // d
    cur = sig.slow[s_idx]
    prev = np.where((s_idx == 0)[:, None], sig.slow_prev[None, :], sig.slow[np.maximum(s_idx - 1, 0)])
    frac = ((i - s_idx * d) + 1) / d
    return x.reshape(-1, 3) + (prev + (cur - prev) * frac[:, None])


def node_filter_reference(filt: dlpf.DigitalFilter, sig: NodeSignal, h: int, step: int) -> Array:
    """The numpy statement of a whole run of :func:`node_filter` (one signal covering it): the
    input written out (:func:`node_input`) through the internal path's own filter
    (``dlpf.filter_step``, settled on the first sample), every ``step``-th sample kept."""
    x = node_input(sig, h)
    y, _ = dlpf.filter_step(filt, dlpf.filter_steady_state(filt, x[0]), x)
    return y[::step]
