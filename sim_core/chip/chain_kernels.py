"""Compiled kernel of the chip chain's output-rate white noise (docs/adr/0007-output-rate-chain-noise.md).

:func:`decimated_white` runs the recursion of :func:`sim_core.chip.chain.decimated_white_reference`
(the numpy statement of the model, which tests/test_chain_noise.py checks it against) in one
pass: per distinct kept internal sample ``m`` of a block, with ``e = sigma * R[kind[m]] z[m]``,

    y[m] = C s + e[0],    s <- Phi[kind[m]] s + e[1:]

``nogil=True`` and ``cache=True`` as the core's kernels, and like them plain Python until a
run long enough compiles them (``sim_core.kernels.kernel``; ADR 0004, "Short runs").
"""

from __future__ import annotations

import numpy as np

from sim_core.kernels import compile_all, kernel


@kernel
def decimated_white(z: np.ndarray, kind: np.ndarray, phi: np.ndarray, root: np.ndarray, c: np.ndarray,
                    sigma: np.ndarray, state: np.ndarray, y: np.ndarray) -> None:
    """Filtered white noise at the kept samples of one block, into ``y`` (E, 3).

    ``z`` (E, n + 1, 3) standard normals; ``kind`` (E,) the gap class of each event (its
    distance to the next kept sample or the block end); ``phi`` (G, n, n) ``A^gap``;
    ``root`` (G, n + 1, n + 1) lower-triangular square roots of the unit-sigma innovation
    covariance (output first, then the state increment); ``c`` (n,) the output row;
    ``sigma`` (3,) the internal-rate white sigma per axis; ``state`` (n, 3), updated in place.
    """
    n_ev = z.shape[0]
    n = c.shape[0]
    e = np.empty(n + 1)
    s_new = np.empty(n)
    for j in range(3):
        sg = sigma[j]
        for m in range(n_ev):
            g = kind[m]
            for r in range(n + 1):
                acc = 0.0
                for q in range(r + 1):
                    acc += root[g, r, q] * z[m, q, j]
                e[r] = acc * sg
            out = e[0]
            for r in range(n):
                out += c[r] * state[r, j]
            y[m, j] = out
            for r in range(n):
                acc = e[r + 1]
                for q in range(n):
                    acc += phi[g, r, q] * state[q, j]
                s_new[r] = acc
            for r in range(n):
                state[r, j] = s_new[r]


@kernel
def node_filter(v: np.ndarray, exact: np.ndarray, xe: np.ndarray, h: int, every: int, a: np.ndarray,
                b: np.ndarray, c: np.ndarray, dd: float, ah: np.ndarray, wn: np.ndarray, state: np.ndarray,
                out: np.ndarray) -> None:
    """The deterministic part of the chain's node path through one filter for one block
    (sim_core/chip/nodes.py): per interval ``m`` of ``h`` samples either
    ``s <- A^h s + sum_q v[m + q] W_q`` (the cubic through nodes m - 1 .. m + 2, exactly), or,
    where ``exact[m] >= 0``, the interval's samples ``xe[exact[m] h:][:h]`` one by one
    (``s <- A s + B x``); at every ``every``-th interval start ``out = C s + D x``.

    ``v`` (n + 3, 3) node values (node m at v[m + 1]); ``wn`` (4, n_s) the node weights;
    ``state`` (n_s, 3) updated in place.
    """
    n_int = exact.shape[0]
    n = c.shape[0]
    s_new = np.empty((n, 3))
    for m in range(n_int):
        keep = m % every == 0
        e = exact[m]
        if e < 0:
            if keep:
                for j in range(3):
                    y = dd * v[m + 1, j]
                    for r in range(n):
                        y += c[r] * state[r, j]
                    out[m // every, j] = y
            for r in range(n):
                w0, w1, w2, w3 = wn[0, r], wn[1, r], wn[2, r], wn[3, r]
                for j in range(3):
                    acc = w0 * v[m, j] + w1 * v[m + 1, j] + w2 * v[m + 2, j] + w3 * v[m + 3, j]
                    for q in range(n):
                        acc += ah[r, q] * state[q, j]
                    s_new[r, j] = acc
            for r in range(n):
                for j in range(3):
                    state[r, j] = s_new[r, j]
            continue
        for jj in range(h):
            for j in range(3):
                x = xe[e * h + jj, j]
                if jj == 0 and keep:
                    y = dd * x
                    for r in range(n):
                        y += c[r] * state[r, j]
                    out[m // every, j] = y
                for r in range(n):
                    acc = b[r] * x
                    for q in range(n):
                        acc += a[r, q] * state[q, j]
                    s_new[r, j] = acc
                for r in range(n):
                    state[r, j] = s_new[r, j]


@kernel
def _slow_interval(slow: np.ndarray, slow_prev: np.ndarray, si: int, ad: np.ndarray, w_prev: np.ndarray,
                   w_cur: np.ndarray, state: np.ndarray, s_new: np.ndarray) -> None:
    """The state (n, 3) over slow interval ``si`` (its line from slow sample ``si - 1``, or
    ``slow_prev``, to ``si``): ``s <- A^d s + prev S_0 + cur S_1``, in place (``s_new`` scratch)."""
    n = state.shape[0]
    for j in range(3):
        pv = slow_prev[j] if si == 0 else slow[si - 1, j]
        cu = slow[si, j]
        for r in range(n):
            acc = w_prev[r] * pv + w_cur[r] * cu
            for q in range(n):
                acc += ad[r, q] * state[q, j]
            s_new[r, j] = acc
        for r in range(n):
            state[r, j] = s_new[r, j]


@kernel
def slow_filter(slow: np.ndarray, slow_prev: np.ndarray, d: int, step: int, c: np.ndarray, dd: float,
                ad: np.ndarray, w_prev: np.ndarray, w_cur: np.ndarray, apow: np.ndarray, p_prev: np.ndarray,
                p_cur: np.ndarray, state: np.ndarray, out: np.ndarray) -> None:
    """The slow noise terms of the chain's node path through one filter, added into ``out``
    (B, 3): their linear interpolation between slow samples (``prev + (cur - prev)
    (i mod d + 1) / d``, as kernels.errors_and_noise) is a line on each slow interval of ``d``
    samples, so ``s <- A^d s + prev S_0 + cur S_1`` exactly; an output at sample ``k step``,
    ``o`` samples into its slow interval, is ``C (A^o s + prev P_0[o] + cur P_1[o]) + D x``.

    ``slow`` (ms, 3), ``slow_prev`` (3,): the slow sums (kernels.slow_sums); ``apow`` (d, n, n)
    ``A^o``, ``p_prev``, ``p_cur`` (d, n); ``state`` (n, 3) updated in place.
    """
    n = c.shape[0]
    ms = slow.shape[0]
    s_new = np.empty((n, 3))
    done = 0  # slow intervals the state has passed
    for k in range(out.shape[0]):
        i = k * step
        si = i // d
        while done < si:
            _slow_interval(slow, slow_prev, done, ad, w_prev, w_cur, state, s_new)
            done += 1
        o = i - si * d
        fr = (o + 1) / d
        for j in range(3):
            pv = slow_prev[j] if si == 0 else slow[si - 1, j]
            cu = slow[si, j]
            y = dd * (pv + (cu - pv) * fr)
            for r in range(n):
                acc = p_prev[o, r] * pv + p_cur[o, r] * cu
                for q in range(n):
                    acc += apow[o, r, q] * state[q, j]
                y += c[r] * acc
            out[k, j] += y
    for si in range(done, ms):
        _slow_interval(slow, slow_prev, si, ad, w_prev, w_cur, state, s_new)


@kernel
def adc_counts(g: np.ndarray, a: np.ndarray, lsb_g: float, lsb_a: float, lo: float, hi: float,
               g_lsb: np.ndarray, a_lsb: np.ndarray, gc: np.ndarray, ac: np.ndarray, g_si: np.ndarray,
               a_si: np.ndarray) -> None:
    """sim_core.chip.chain.adc for 1-LSB output steps, both sensors (B, 3) in one pass: the
    value in LSB (``x lsb``), rounded half to even and saturated at ``lo .. hi`` (int16), then
    decoded (``counts / lsb``): the numpy path's operations, in its order."""
    for i in range(g.shape[0]):
        for j in range(3):
            x = g[i, j] * lsb_g
            g_lsb[i, j] = x
            c = min(max(np.rint(x), lo), hi)
            gc[i, j] = np.int16(c)
            g_si[i, j] = np.int16(c) / lsb_g
            x = a[i, j] * lsb_a
            a_lsb[i, j] = x
            c = min(max(np.rint(x), lo), hi)
            ac[i, j] = np.int16(c)
            a_si[i, j] = np.int16(c) / lsb_a


def warm() -> None:
    """Compile (or load from the cache) the kernel on tiny inputs."""
    compile_all()
    decimated_white(np.zeros((2, 3, 3)), np.zeros(2, dtype=np.int64), np.zeros((1, 2, 2)),
                    np.zeros((1, 3, 3)), np.zeros(2), np.ones(3), np.zeros((2, 3)), np.zeros((2, 3)))
    z2, z22 = np.zeros(2), np.zeros((2, 2))
    node_filter(np.zeros((5, 3)), np.array([-1, 0], dtype=np.int64), np.zeros((2, 3)), 2, 1, z22, z2, z2,
                0.0, z22, np.zeros((4, 2)), np.zeros((2, 3)), np.zeros((2, 3)))
    slow_filter(np.zeros((2, 3)), np.zeros(3), 2, 1, z2, 0.0, z22, z2, z2, np.zeros((2, 2, 2)), z22, z22,
                np.zeros((2, 3)), np.zeros((4, 3)))
    z3, c3 = np.zeros((2, 3)), np.zeros((2, 3), dtype=np.int16)
    adc_counts(z3, z3, 1.0, 1.0, -32768.0, 32767.0, z3.copy(), z3.copy(), c3, c3.copy(), z3.copy(), z3.copy())
