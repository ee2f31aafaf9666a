"""Compiled kernels of the simulation's fast path (numba; docs/adr/0004-compiled-kernels.md).

Each kernel is one pass over a block, in the order and with the arithmetic of the numpy
reference it stands for, so the two agree to rounding (tests/test_kernels.py: 1e-12
relative in float64):

* :func:`euler_kinematics`: ``rotation.euler_to_quat`` (only when the attitude is wanted),
  ``motion.euler_rates_to_body_rates`` and the gravity-only branch of ``ideal.ideal_signals``
  (row 2 of ``r_nb`` times g, from the pitch and roll); :func:`euler_profile_kinematics`
  evaluates the profiles first (:func:`_profile_series`: a sinusoid's phase rotated from
  sample to sample, one sincos per 16 samples; a hold, slope or ramp a segment's run of
  samples at a time), and an angle held from one sample to the next reuses its cos/sin
  (:func:`_trig_of`; same input, same bits);
* :func:`slow_sums`: the slow terms' recursion of ``noise.NoiseGenerator.block`` (part of
  :func:`errors_and_noise`, and on its own for the chip chain's node path, ADR 0013);
* :func:`errors_and_noise`: ``errors.apply_gyro_errors`` / ``apply_accel_errors`` plus
  ``noise.NoiseGenerator.block`` (white scaling, the slow AR(1) / random-walk terms and their
  linear interpolation) on normals drawn by numpy with the same keys, so the random streams
  are those of the reference;
* :func:`quat_to_euler`: ``rotation.quat_to_euler``;
* :func:`sos_filter_keep`: ``chip.dlpf.filter_step`` (scipy ``sosfilt``'s transposed direct
  form II, per stage, complement stages as ``u - G u``), writing only the samples it is
  asked to keep (the decimated ones); the three axes interleaved, each with its own
  operations.

Every kernel is ``nogil=True`` (generation threads run beside the event loop and each other)
and ``cache=True``: compiled once per machine into numba's cache (``__pycache__`` beside this
file, or ``NUMBA_CACHE_DIR``, or the user cache when the package is read-only).

**Two ways to run the same code** (ADR 0004, "Short runs"): importing this module does not
import numba; each kernel (registered by :func:`kernel`, here and in other kernel modules
such as sim_core/chip/chain_kernels.py) is a plain Python function until :func:`compile_all`
(called by :func:`for_samples` for a run long enough, and by :func:`warm`) imports numba and
replaces every kernel name in its module by its compiled dispatcher. The interpreter and the machine
code perform the same IEEE operations in the same order and call the same libm, so they give
the same bits (tests/test_kernels.py checks it); a short run interpreted skips numba's
~0.5 s of import and first dispatch at the cost of ~10-40 us per sample.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

F = TypeVar("F", bound=Callable[..., Any])
# every kernel as written (the interpreter runs these), by module and name
_PLAIN: dict[tuple[str, str], Callable[..., Any]] = {}
_lock = threading.Lock()
_compiled = False

INTERPRET_MAX_SAMPLES = 4096
"""A run of at most this many internal (gyro-rate) samples in a process that has not compiled
the kernels yet runs them interpreted: ~40 us per sample measured for the whole chain, so
<= ~0.15 s, against numba's ~0.5 s of import and first dispatch (ADR 0004, "Short runs")."""


def kernel(fn: F) -> F:
    """Register ``fn`` (a module-level function of any kernel module, e.g.
    sim_core/chip/chain_kernels.py) as a kernel: plain Python until :func:`compile_all`, or
    compiled at once when that already ran (a kernel module imported later)."""
    _PLAIN[(fn.__module__, fn.__name__)] = fn
    if _compiled:
        from numba import njit

        return njit(nogil=True, cache=True)(fn)  # type: ignore[return-value]
    return fn



def compile_all() -> None:
    """Import numba and rebind every registered kernel, in its module, to
    ``njit(nogil=True, cache=True)`` of its code (all names at once, before any compiles, so a
    kernel calling another calls the compiled one). Machine code is compiled or loaded from
    the cache at each first call."""
    global _compiled
    with _lock:
        if _compiled:
            return
        from numba import njit

        for (module, name), fn in _PLAIN.items():
            sys.modules[module].__dict__[name] = njit(nogil=True, cache=True)(fn)
        _compiled = True


def is_compiled() -> bool:
    """Whether :func:`compile_all` has run in this process."""
    return _compiled


def for_samples(n_internal: int) -> None:
    """Choose how a run of ``n_internal`` internal samples executes the kernels: compiled,
    unless it is short (<= :data:`INTERPRET_MAX_SAMPLES`) and nothing compiled them yet."""
    if not _compiled and n_internal > INTERPRET_MAX_SAMPLES:
        compile_all()


TRIG_CACHE = 15
"""Length of the angle cache of :func:`_trig_of` a kinematics kernel keeps: (angle, cos, sin)
for pitch, roll and the three half angles of the attitude."""


@kernel
def _trig_of(a: float, c: np.ndarray, k: int) -> None:
    """``c[k:k + 3]`` = (a, cos a, sin a), computed only when ``c[k]`` is not ``a`` already:
    an angle held from one sample to the next (a hold segment, a level turntable's pitch and
    roll) costs no libm call. The same input gives the same bits, so the result does not
    depend on the cache; signed zeros are told apart (sin(-0.0) is -0.0) and a NaN is never
    cached. ``c`` starts as NaN."""
    if c[k] == a and math.copysign(1.0, c[k]) == math.copysign(1.0, a):
        return
    c[k] = a
    c[k + 1] = math.cos(a)
    c[k + 2] = math.sin(a)


@kernel
def _quat_of_euler(fh: float, ft: float, fp: float, q: np.ndarray, i: int, c: np.ndarray) -> None:
    """``q[i]`` = rotation.euler_to_quat of (heading, pitch, roll): qz(phi) qx(theta) qy(psi);
    ``c`` the :func:`_trig_of` cache (TRIG_CACHE,)."""
    _trig_of(0.5 * fh, c, 6)
    _trig_of(0.5 * ft, c, 9)
    _trig_of(0.5 * fp, c, 12)
    cz, sz = c[7], c[8]
    cx, sx = c[10], c[11]
    cy, sy = c[13], c[14]
    czcx, szsx, czsx, szcx = cz * cx, sz * sx, cz * sx, sz * cx
    q[i, 0] = czcx * cy - szsx * sy
    q[i, 1] = czsx * cy - szcx * sy
    q[i, 2] = czcx * sy + szsx * cy
    q[i, 3] = szcx * cy + czsx * sy


@kernel
def _rates_and_gravity(ft: float, fp: float, dh: float, dt: float, dp: float, g: float, w: np.ndarray,
                       f_b: np.ndarray, i: int, c: np.ndarray) -> None:
    """``w[i]``: motion.euler_rates_to_body_rates (Kholopov's kinematic equations) of pitch
    ``ft``, roll ``fp`` and the rates ``dh, dt, dp``; ``f_b[i]``: the specific force of gravity
    alone, ``g`` times row 2 of ``r_nb`` ([-cos(theta) sin(psi), sin(theta), cos(theta) cos(psi)],
    rotation.euler_to_matrix). Heading does not enter either: the attitude is optional.
    ``c`` the :func:`_trig_of` cache (TRIG_CACHE,)."""
    _trig_of(ft, c, 0)
    _trig_of(fp, c, 3)
    ct, st = c[1], c[2]
    cp, sp = c[4], c[5]
    w[i, 0] = dt * cp - dh * ct * sp
    w[i, 1] = dp + dh * st
    w[i, 2] = dt * sp + dh * ct * cp
    f_b[i, 0] = -ct * sp * g
    f_b[i, 1] = st * g
    f_b[i, 2] = ct * cp * g


@kernel
def euler_kinematics(e: np.ndarray, d1: np.ndarray, g: float, q: np.ndarray, w: np.ndarray,
                     f_b: np.ndarray) -> None:
    """Euler angles ``e`` and rates ``d1`` (N, 3) -> ``q_nb`` (N, 4; or (0, 4): not wanted),
    ``omega_b`` (N, 3) and the specific force of gravity alone ``f_b`` (N, 3) (``g``: its
    magnitude, m/s^2)."""
    want_q = q.shape[0] > 0
    c = np.full(TRIG_CACHE, np.nan)
    for i in range(e.shape[0]):
        _rates_and_gravity(e[i, 1], e[i, 2], d1[i, 0], d1[i, 1], d1[i, 2], g, w, f_b, i, c)
        if want_q:
            _quat_of_euler(e[i, 0], e[i, 1], e[i, 2], q, i, c)


@kernel
def _segment_index(tb: np.ndarray, nseg: int, t: float) -> int:
    """The segment of a profile table ``tb`` (8, S; row 0 the starts) holding ``t``:
    ``searchsorted(start, t, side="right") - 1``, -1 before the first."""
    lo, hi = 0, nseg
    while lo < hi:
        mid = (lo + hi) // 2
        if tb[0, mid] <= t:
            lo = mid + 1
        else:
            hi = mid
    return lo - 1


@kernel
def _linear_at(k: int, v0: float, slope: float, move: float, tau: float) -> tuple[float, float]:
    """Value and first derivative ``tau`` after the start of a hold (``k`` 0), constant-slope
    (1) or ramp (2: ``move`` s at ``slope``, then hold) segment starting at ``v0``."""
    if k == 0:
        return v0, 0.0
    if k == 1:
        return v0 + slope * tau, slope
    if tau < move:
        return v0 + slope * tau, slope
    return v0 + slope * move, 0.0


@kernel
def _profile_at(tb: np.ndarray, kind: np.ndarray, nseg: int, initial: float, end_t: float, end_v: float,
                t: float) -> tuple[float, float]:
    """One profile's value and first derivative at ``t`` (profiles.Profile.evaluate, order 1).

    ``tb`` (8, S): rows start, v0, slope, move_s, amp, omega, phase, offset; ``kind`` (S,).
    """
    if nseg == 0:
        return initial, 0.0
    if t >= end_t:
        return end_v, 0.0
    i = _segment_index(tb, nseg, t)
    if i < 0:
        return initial, 0.0
    tau = t - tb[0, i]
    k = kind[i]
    if k < 3:
        return _linear_at(k, tb[1, i], tb[2, i], tb[3, i], tau)
    amp, om = tb[4, i], tb[5, i]
    ph = om * tau + tb[6, i]
    return tb[7, i] + amp * math.sin(ph), amp * om * math.cos(ph)


SINE_RESYNC = 16
"""A sinusoid segment is evaluated exactly (one sincos) at one sample in this many and
advanced between them by a rotation of the phase step (4 products, 2 sums): each step adds
~1 ulp of the amplitude, so <= ~16 ulp (~4e-15 relative) before the next exact sample."""


@kernel
def _profile_series(tb: np.ndarray, kind: np.ndarray, nseg: int, initial: float, end_t: float,
                    end_v: float, t: np.ndarray, h: float, val: np.ndarray, der: np.ndarray) -> None:
    """:func:`_profile_at` at every ``t`` (N,) into ``val`` and ``der`` (N,); ``t`` is a grid of
    step ``h`` (the simulation's internal grid). Inside a sinusoid segment the phase
    ``omega tau + phase`` is rotated by ``omega h`` from one sample to the next (angle
    addition: sin(a + d) = sin a cos d + cos a sin d), and computed exactly again every
    :data:`SINE_RESYNC` samples and at each segment start, so the trigonometry costs one
    sincos per 16 samples instead of one per sample."""
    n = t.shape[0]
    i = 0
    while i < n:
        ti = t[i]
        seg = -1
        if nseg > 0 and ti < end_t:
            seg = _segment_index(tb, nseg, ti)
        if seg < 0:
            val[i], der[i] = _profile_at(tb, kind, nseg, initial, end_t, end_v, ti)
            i += 1
            continue
        seg_end = min(tb[0, seg + 1], end_t) if seg + 1 < nseg else end_t
        k = kind[seg]
        if k != 3:  # the run of samples in this segment, with _profile_at's arithmetic
            i = _linear_run(tb, seg, k, t, i, seg_end, val, der)
            continue
        j = i + 1
        stop = min(i + SINE_RESYNC, n)
        while j < stop and t[j] < seg_end:
            j += 1
        amp, om, off = tb[4, seg], tb[5, seg], tb[7, seg]
        ph = om * (ti - tb[0, seg]) + tb[6, seg]
        sn, cs = math.sin(ph), math.cos(ph)
        aom = amp * om
        val[i] = off + amp * sn
        der[i] = aom * cs
        if j > i + 1:
            sd, cd = math.sin(om * h), math.cos(om * h)
            for k in range(i + 1, j):
                sn, cs = sn * cd + cs * sd, cs * cd - sn * sd
                val[k] = off + amp * sn
                der[k] = aom * cs
        i = j


@kernel
def _linear_run(tb: np.ndarray, seg: int, k: int, t: np.ndarray, i: int, seg_end: float, val: np.ndarray,
                der: np.ndarray) -> int:
    """:func:`_profile_at` (its :func:`_linear_at`) of a hold, constant-slope or ramp segment
    ``seg`` (kind ``k``) at ``t[i]`` and the samples after it before ``seg_end`` (the next
    segment's start or the profile's end), without a segment search per sample; the index
    after the run."""
    n = t.shape[0]
    start, v0, slope, move = tb[0, seg], tb[1, seg], tb[2, seg], tb[3, seg]
    j = i + 1
    while j < n and t[j] < seg_end:
        j += 1
    for m in range(i, j):
        val[m], der[m] = _linear_at(k, v0, slope, move, t[m] - start)
    return j


@kernel
def euler_profile_kinematics(t: np.ndarray, tb: np.ndarray, kind: np.ndarray, nseg: np.ndarray,
                             scal: np.ndarray, g: float, q: np.ndarray, w: np.ndarray,
                             f_b: np.ndarray) -> None:
    """:func:`euler_kinematics` of the three Euler-angle profiles evaluated at ``t`` (N,), a
    uniform grid (the simulation's internal samples; :func:`_profile_series`).

    ``tb`` (3, 8, S), ``kind`` (3, S), ``nseg`` (3,), ``scal`` (3, 3): per angle the segment
    table of :func:`_profile_at` and (initial, end_t, end_v). ``q`` (N, 4), or (0, 4) when the
    attitude is not wanted (the rate and the force are the same either way).
    """
    n = t.shape[0]
    want_q = q.shape[0] > 0
    h = (t[n - 1] - t[0]) / (n - 1) if n > 1 else 0.0
    e = np.empty((3, n))
    d = np.empty((3, n))
    for a in range(3):
        _profile_series(tb[a], kind[a], nseg[a], scal[a, 0], scal[a, 1], scal[a, 2], t, h, e[a], d[a])
    c = np.full(TRIG_CACHE, np.nan)
    for i in range(n):
        _rates_and_gravity(e[1, i], e[2, i], d[0, i], d[1, i], d[2, i], g, w, f_b, i, c)
        if want_q:
            _quat_of_euler(e[0, i], e[1, i], e[2, i], q, i, c)


@kernel
def quat_to_euler(q: np.ndarray, out: np.ndarray) -> None:
    """Euler angles [heading, pitch, roll] (N, 3) of unit quaternions (N, 4) into ``out``."""
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        r21 = 2 * (y * z + w * x)
        r20 = 2 * (x * z - w * y)
        r22 = 1 - 2 * (x * x + y * y)
        r01 = 2 * (x * y - w * z)
        r11 = 1 - 2 * (x * x + z * z)
        out[i, 0] = math.atan2(-r01, r11)
        out[i, 1] = math.asin(min(max(r21, -1.0), 1.0))
        out[i, 2] = math.atan2(-r20, r22)


@kernel
def slow_sums(e_slow: np.ndarray, c_slow: np.ndarray, phi: np.ndarray, walk: np.ndarray, state: np.ndarray,
              slow: np.ndarray, last_sum: np.ndarray) -> None:
    """The K slow terms (noise.py) summed at the slow samples: ``slow`` (ms, 3) and the sum of
    their last values before the block ``last_sum`` (3,), both zeroed by the caller; ``state``
    (K, 3) updated in place. From the normals ``e_slow`` (ms, K, 3): ``x = phi x + c e``
    (Gauss-Markov) or ``x = x + c e`` (walk). :func:`errors_and_noise` interpolates them
    linearly between slow samples; the chain's node path (sim_core/chip/nodes.py) filters
    that interpolation exactly."""
    ms = slow.shape[0]
    for k in range(e_slow.shape[1]):
        for j in range(3):
            last = state[k, j]
            last_sum[j] += last
            c = c_slow[k, j]
            if walk[k]:
                s = 0.0
                for i in range(ms):
                    s += e_slow[i, k, j] * c
                    slow[i, j] += s + last
                state[k, j] = s + last
            else:
                p = phi[k]
                y = last
                for i in range(ms):
                    y = e_slow[i, k, j] * c + p * y
                    slow[i, j] += y
                state[k, j] = y


@kernel
def errors_and_noise(out: np.ndarray, x_true: np.ndarray, f_true: np.ndarray, stride: int,
                     m: np.ndarray, c2: np.ndarray, k1: np.ndarray, k_t: np.ndarray, b1: np.ndarray,
                     b_t: np.ndarray, g_sens: np.ndarray, dtemp: np.ndarray,
                     white: np.ndarray, ws: np.ndarray, e_slow: np.ndarray, c_slow: np.ndarray,
                     phi: np.ndarray, walk: np.ndarray, state: np.ndarray, d: int) -> None:
    """One sensor's measured signal (n, 3) into ``out``; ``state`` (K, 3) is updated in place.

    Error model (errors.py, Kholopov): ``k (M x + c2 x^2) + b (+ G f)`` with
    ``k = k1 + k_t dT``, ``b = b1 + b_t dT``, on the true signal ``x_true[i * stride]``
    (``f_true`` the true specific force for the g-sensitivity ``g_sens``, skipped when all zero;
    ``c2`` all zero skips the nonlinearity). Noise (noise.py): ``white * ws`` plus the K slow
    terms from their normals ``e_slow`` (n / d, K, 3): ``x = phi x + c e`` (GM) or
    ``x = x + c e`` (walk), summed and interpolated linearly over ``d`` samples from the last
    values ``state``. ``white`` may have no rows (no white noise).
    """
    n = out.shape[0]
    n_terms = e_slow.shape[1]
    ms = n // d
    use_c2 = c2[0] != 0.0 or c2[1] != 0.0 or c2[2] != 0.0
    use_g = False
    for a in range(3):
        for b in range(3):
            if g_sens[a, b] != 0.0:
                use_g = True
    slow = np.zeros((ms, 3))
    last_sum = np.zeros(3)
    slow_sums(e_slow, c_slow, phi, walk, state, slow, last_sum)
    has_white = white.shape[0] > 0
    for i in range(n):
        src = i * stride
        dt = dtemp[src]
        x0, x1, x2 = x_true[src, 0], x_true[src, 1], x_true[src, 2]
        s = i // d
        frac = ((i - s * d) + 1) / d
        for j in range(3):
            v = m[j, 0] * x0 + m[j, 1] * x1 + m[j, 2] * x2
            if use_c2:
                v = v + c2[j] * v * v
            v = (k1[j] + k_t[j] * dt) * v + (b1[j] + b_t[j] * dt)
            if use_g:
                v = v + (f_true[src, 0] * g_sens[j, 0] + f_true[src, 1] * g_sens[j, 1]
                         + f_true[src, 2] * g_sens[j, 2])
            nz = white[i, j] * ws[j] if has_white else 0.0
            if n_terms:
                if d == 1:
                    nz += slow[s, j]
                else:
                    prev = last_sum[j] if s == 0 else slow[s - 1, j]
                    nz = (nz + prev) + (slow[s, j] - prev) * frac
            out[i, j] = v + nz


@kernel
def sos_filter_keep(x: np.ndarray, zi: np.ndarray, sos: np.ndarray, stage_end: np.ndarray,
                    complement: np.ndarray, keep: np.ndarray, out: np.ndarray) -> None:
    """Filter (N, 3) ``x`` through the stages of a DLPF; ``out[k] = y[keep[k]]``.

    ``sos`` (S, 6) the realisation sections of all stages, stage ``s`` owning rows
    ``stage_end[s - 1]:stage_end[s]``; a ``complement`` stage outputs ``u - sosfilt(u)``.
    ``zi`` (S, 2, 3) is the state, updated in place; ``keep`` is non-decreasing.
    """
    n = x.shape[0]
    n_stages = stage_end.shape[0]
    nk = keep.shape[0]
    k = 0
    # the three axes side by side, in locals: each is its own chain of dependent
    # multiply-adds, so interleaved they overlap in the pipeline (the same operations per
    # axis as one axis at a time: the same bits)
    for i in range(n):
        u0, u1, u2 = x[i, 0], x[i, 1], x[i, 2]
        r0 = 0
        for st in range(n_stages):
            r1 = stage_end[st]
            c0, c1, c2 = u0, u1, u2
            for r in range(r0, r1):  # scipy sosfilt, transposed direct form II
                b0, b1, b2, a1, a2 = sos[r, 0], sos[r, 1], sos[r, 2], sos[r, 4], sos[r, 5]
                z = zi[r]
                n0 = b0 * c0 + z[0, 0]
                n1 = b0 * c1 + z[0, 1]
                n2 = b0 * c2 + z[0, 2]
                z[0, 0] = b1 * c0 - a1 * n0 + z[1, 0]
                z[0, 1] = b1 * c1 - a1 * n1 + z[1, 1]
                z[0, 2] = b1 * c2 - a1 * n2 + z[1, 2]
                z[1, 0] = b2 * c0 - a2 * n0
                z[1, 1] = b2 * c1 - a2 * n1
                z[1, 2] = b2 * c2 - a2 * n2
                c0, c1, c2 = n0, n1, n2
            if complement[st]:
                u0, u1, u2 = u0 - c0, u1 - c1, u2 - c2
            else:
                u0, u1, u2 = c0, c1, c2
            r0 = r1
        while k < nk and keep[k] == i:
            out[k, 0], out[k, 1], out[k, 2] = u0, u1, u2
            k += 1


def warm() -> None:
    """Compile (or load from the cache) every kernel on tiny inputs."""
    compile_all()
    from sim_core import normals  # a kernel module of its own (it imports this one)

    normals.fill(normals.block_key(0, 0, 0), 0, np.empty(4), *normals.tables())
    z3 = np.zeros((4, 3))
    euler_profile_kinematics(np.zeros(4), np.zeros((3, 8, 1)), np.zeros((3, 1), dtype=np.int64),
                             np.zeros(3, dtype=np.int64), np.zeros((3, 3)), 9.8, np.zeros((4, 4)),
                             np.zeros((4, 3)), np.zeros((4, 3)))
    euler_kinematics(z3, z3, 9.8, np.zeros((4, 4)), np.zeros((4, 3)), np.zeros((4, 3)))
    quat_to_euler(np.ones((4, 4)) * 0.5, np.zeros((4, 3)))
    eye = np.eye(3)
    v3 = np.zeros(3)
    errors_and_noise(np.zeros((4, 3)), z3, z3, 1, eye, v3, v3 + 1, v3, v3, v3, np.zeros((3, 3)),
                     np.zeros(4), z3, v3, np.zeros((2, 1, 3)), np.zeros((1, 3)), np.zeros(1),
                     np.zeros(1, dtype=np.bool_), np.zeros((1, 3)), 2)
    # called directly by the chain's node path too
    slow_sums(np.zeros((2, 1, 3)), np.zeros((1, 3)), np.zeros(1), np.zeros(1, dtype=np.bool_),
              np.zeros((1, 3)), np.zeros((2, 3)), np.zeros(3))
    sos = np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    sos_filter_keep(z3, np.zeros((1, 2, 3)), sos, np.array([1], dtype=np.int64),
                    np.zeros(1, dtype=np.bool_), np.arange(4, dtype=np.int64), np.zeros((4, 3)))
