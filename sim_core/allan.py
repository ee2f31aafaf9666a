"""Overlapping Allan deviation of rate-type signals and IEEE Std 952 noise-term fits.

Two pure functions:

- :func:`overlapping_adev` turns a rate record (gyro rad/s or accelerometer m/s^2),
  time-major ``(N,)`` or ``(N, k)``, into an :class:`AllanResult`: the overlapping Allan
  deviation at log-spaced (or given) averaging times with a chi-square confidence interval.
- :func:`fit_noise_terms` reads the classic noise coefficients off one column of that
  result with the IEEE Std 952 slope method: quantisation ``Q`` (slope -1), white noise
  ``N`` (slope -1/2, the Allan ARW/VRW), bias instability ``B`` (the floor) and rate
  random walk ``K`` (slope +1/2).

Units follow the input. Write ``[u]`` for the unit of ``rate`` (rad/s or m/s^2): the Allan
deviation is in ``[u]``; ``N`` in ``[u]*s^0.5`` (= ``[u]/sqrt(Hz)``, e.g. rad/sqrt(s));
``B`` in ``[u]``; ``K`` in ``[u]/s^0.5``; ``Q`` in ``[u]*s`` (an angle or a velocity).
Conversions for gyros: rad/sqrt(s) * (180/pi) * 60 = deg/sqrt(h).

``N`` here is the *Allan* coefficient (the ADEV at tau = 1 s of the -1/2 line). White noise
of one-sided datasheet density ``N_d`` has ``N = N_d / sqrt(2)``, and white noise drawn at
``fs_hz`` with standard deviation ``sigma`` has ``N = sigma / sqrt(fs_hz)``; see docs/conventions.md, "Noise".

Quantisation caveat: rounding the *rate* samples to an LSB is white rate noise (slope -1/2;
it adds ``LSB^2 / (12 fs_hz)`` to ``N^2``). The slope -1 "quantisation noise" ``Q`` of
IEEE Std 952 is rounding of the *integrated angle* (or velocity), as in sensors that
output angle increments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.special import gammaincinv

__all__ = [
    "AllanResult",
    "NoiseTerm",
    "NoiseTerms",
    "fit_noise_terms",
    "overlapping_adev",
]

#: Shortest record accepted, in samples (two averaging factors with the default grid).
MIN_SAMPLES = 16

#: The default tau grid stops at ``m = N // DEFAULT_MIN_CLUSTERS``: at least this many
#: non-overlapping clusters remain at the longest default tau (edf >= ~5 for any noise).
DEFAULT_MIN_CLUSTERS = 8

#: Probability content of +-1 sigma of a normal distribution, erf(1/sqrt(2)).
ONE_SIGMA_CONFIDENCE = 0.6826894921370859

# IEEE Std 952-1997 Annex C: the Allan deviation of flicker rate noise levels off at
# sqrt(2 ln 2 / pi) * B = 0.6643 * B.
_BIAS_FLOOR_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

# Samples per block in the sum of squared second differences. 2**16 float64 values
# (512 kB) keep the temporaries in cache; whole-array expressions are ~2x slower.
_BLOCK = 1 << 16

# Slope-method constants (see fit_noise_terms).
_SLOPE_HALF_WINDOW_DECADES = 0.25
_SLOPE_TOLERANCE = 0.1
_MIN_REGION_POINTS = 3
_MIN_REGION_EDF = 10.0


@dataclass(frozen=True, kw_only=True)
class AllanResult:
    """Overlapping Allan deviation of an ``(N,)`` or ``(N, k)`` rate record.

    Attributes:
        tau_s: ``(M,)`` averaging times in s, strictly increasing, ``n_clusters / fs_hz``.
        adev: ``(M,)`` for a 1-D record or ``(M, k)`` for a 2-D one: the overlapping Allan
            deviation, in the unit of the rate.
        adev_lo: lower edge of the confidence interval, same shape and unit as ``adev``.
        adev_hi: upper edge of the confidence interval, same shape and unit as ``adev``.
        n_clusters: ``(M,)`` int64, the averaging factor ``m`` of each tau: the number of
            samples per cluster (not the number of clusters, which is about ``N / m``).
        edf: ``(M,)`` equivalent chi-square degrees of freedom used for the interval.
        confidence: probability content of ``[adev_lo, adev_hi]`` (two-sided).
        n_samples: record length ``N``.
        fs_hz: sample rate in Hz.

    Arrays are stored as read-only copies.
    """

    tau_s: np.ndarray
    adev: np.ndarray
    adev_lo: np.ndarray
    adev_hi: np.ndarray
    n_clusters: np.ndarray
    edf: np.ndarray
    confidence: float
    n_samples: int
    fs_hz: float

    def __post_init__(self) -> None:
        for name in ("tau_s", "adev", "adev_lo", "adev_hi", "edf"):
            _freeze(self, name, np.array(getattr(self, name), dtype=np.float64))
        _freeze(self, "n_clusters", np.array(self.n_clusters, dtype=np.int64))
        if self.tau_s.ndim != 1 or self.tau_s.size == 0:
            raise ValueError(f"tau_s must be a non-empty 1-D array, got shape {self.tau_s.shape}")
        n_taus = self.tau_s.shape[0]
        if self.adev.ndim not in (1, 2) or self.adev.shape[0] != n_taus:
            raise ValueError(f"adev must have shape ({n_taus},) or ({n_taus}, k), got {self.adev.shape}")
        for name in ("adev_lo", "adev_hi"):
            if getattr(self, name).shape != self.adev.shape:
                raise ValueError(
                    f"{name} must have the shape of adev {self.adev.shape}, got {getattr(self, name).shape}"
                )
        for name in ("n_clusters", "edf"):
            if getattr(self, name).shape != (n_taus,):
                raise ValueError(f"{name} must have shape ({n_taus},), got {getattr(self, name).shape}")
        if not np.all(np.diff(self.tau_s) > 0):
            raise ValueError("tau_s must be strictly increasing")
        if not (math.isfinite(self.fs_hz) and self.fs_hz > 0):
            raise ValueError(f"fs_hz must be a finite positive number, got {self.fs_hz!r}")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence!r}")


@dataclass(frozen=True, kw_only=True)
class NoiseTerm:
    """One noise coefficient read off an Allan deviation curve.

    Attributes:
        value: the coefficient (unit in :class:`NoiseTerms`); NaN when not ``resolved``.
        upper_bound: the largest value of the term whose line stays under the upper
            confidence edge ``adev_hi`` at every tau (independent noises add Allan
            variance, so no term lies above the total). Meant for unresolved terms: it
            says how small the term must be. A 1-sigma-style bound, not a guarantee;
            for a resolved term it can come out marginally below ``value``.
        tau_lo_s: shortest tau in s of the region the value came from; NaN if unresolved.
        tau_hi_s: longest tau in s of that region; NaN if unresolved.
        resolved: True when the curve shows the term's region (see :func:`fit_noise_terms`).
    """

    value: float
    upper_bound: float
    tau_lo_s: float
    tau_hi_s: float
    resolved: bool


@dataclass(frozen=True, kw_only=True)
class NoiseTerms:
    """IEEE Std 952 noise coefficients of one Allan deviation curve (``[u]`` = rate unit).

    Attributes:
        quantisation: ``Q`` in ``[u]*s``; ADEV = ``sqrt(3) * Q / tau`` (slope -1).
        white: ``N`` in ``[u]*s^0.5``; ADEV = ``N / sqrt(tau)`` (slope -1/2). For a gyro
            this is the Allan angle random walk, for an accelerometer the velocity random
            walk. ``N`` equals the ADEV at tau = 1 s of the -1/2 line.
        bias_instability: ``B`` in ``[u]``; the Allan floor is ``0.664 * B``.
        random_walk: ``K`` in ``[u]/s^0.5``; ADEV = ``K * sqrt(tau / 3)`` (slope +1/2).
        tau_floor_s: tau in s of the smallest Allan deviation (where ``B`` was read).
        local_slope: ``(M,)`` local log-log slope of the curve at each tau of the result.
    """

    quantisation: NoiseTerm
    white: NoiseTerm
    bias_instability: NoiseTerm
    random_walk: NoiseTerm
    tau_floor_s: float
    local_slope: np.ndarray

    def __post_init__(self) -> None:
        _freeze(self, "local_slope", np.array(self.local_slope, dtype=np.float64))


def overlapping_adev(
    rate: npt.ArrayLike,
    fs_hz: float,
    *,
    taus_s: npt.ArrayLike | None = None,
    taus_per_decade: int = 10,
    confidence: float = ONE_SIGMA_CONFIDENCE,
) -> AllanResult:
    """Overlapping Allan deviation of a rate record, with a chi-square confidence interval.

    With ``theta = cumsum(rate) / fs_hz`` (angle or velocity, ``N + 1`` points starting at
    0) and ``tau = m / fs_hz``, IEEE Std 952-1997 Annex C (also NIST SP 1065, overlapping
    ADEV from phase data) gives::

        AVAR(tau) = sum_k (theta[k+2m] - 2 theta[k+m] + theta[k])^2 / (2 tau^2 (N + 1 - 2m))

    summed over all ``N + 1 - 2m`` overlapping positions ``k``. The column mean is removed
    first (AVAR is blind to a constant, and it keeps the cumulative sum small).

    Confidence interval: ``adev * sqrt(edf / chi2.ppf(1 - p, edf))`` to
    ``adev * sqrt(edf / chi2.ppf(p, edf))`` with ``p = (1 - confidence) / 2`` (NIST SP 1065
    eq. 45). The edf is the smallest of the simple approximations of NIST SP 1065 Table 5
    (Howe, Allan & Barnes 1981) for white, flicker and random-walk rate noise at this
    ``(N, m)``. The noise type is not identified, so the interval is the widest of the
    three: it holds whichever of them dominates at a tau (and angle quantisation, with
    more edf still), and is about 1.2x wider than needed where white noise dominates.

    Args:
        rate: ``(N,)`` or ``(N, k)`` rate samples, time-major, finite, ``N >= 16``; rad/s,
            m/s^2 or any unit ``[u]``. Each column is analysed independently.
        fs_hz: sample rate in Hz, finite and > 0.
        taus_s: optional ``(M,)`` averaging times in s. Each is rounded to the nearest
            ``m / fs_hz`` with integer ``1 <= m <= (N - 1) // 2``; the result holds the
            sorted unique taus actually used. Default: about ``taus_per_decade`` log-spaced
            taus per decade from ``1 / fs_hz`` to ``(N // 8) / fs_hz`` (so at least 8
            non-overlapping clusters remain), with duplicate integer ``m`` dropped.
        taus_per_decade: density of the default tau grid, >= 1. Ignored with ``taus_s``.
        confidence: two-sided probability content of the interval, in (0, 1); the default
            is the +-1 sigma content 0.6827.

    Returns:
        :class:`AllanResult`; ``adev`` is ``(M,)`` for 1-D ``rate`` and ``(M, k)`` for 2-D.

    Raises:
        ValueError: naming ``rate`` (not 1-D/2-D, not real, NaN/inf, shorter than 16
            samples), ``fs_hz``, ``taus_s``, ``taus_per_decade`` or ``confidence``.

    Cost: ``O(N k M)``. Loops run over columns, taus and 65536-sample blocks, each step a
    vectorised pass; no per-sample Python. Measured on this project's 2-core dev box
    (numpy 2.4, otherwise idle): a 10-hour 100 Hz record (3.6e6 x 3 samples, M = 55
    default taus) takes 0.8-1.0 s, 1.0-1.6 s on a first call in a fresh process; extra
    memory is one ``(k, N + 1)`` float64 array, 87 MB. The fit takes ~1 ms.
    """
    x, one_d = _validate_rate(rate)
    fs = _validate_fs(fs_hz)
    if isinstance(confidence, bool) or not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must be a number in (0, 1), got {confidence!r}")
    n, k = x.shape[0], x.shape[1]
    if taus_s is None:
        m = _default_m(n, taus_per_decade)
    else:
        m = _m_from_taus(taus_s, n, fs)

    # theta in samples x [u]: S[j] = sum(rate[:j] - mean); theta = S / fs. Working with S
    # keeps fs out of the variance: AVAR = sum(d2 S)^2 / (2 m^2 (N + 1 - 2m)).
    s = np.zeros((k, n + 1), dtype=np.float64)
    np.subtract(x.T, x.mean(axis=0)[:, None], out=s[:, 1:])
    np.cumsum(s[:, 1:], axis=1, out=s[:, 1:])

    sum_sq = _sum_sq_second_difference(s, m)  # (M, k)
    n_terms = (n + 1 - 2 * m).astype(np.float64)
    avar = sum_sq / (2.0 * (m.astype(np.float64) ** 2 * n_terms))[:, None]
    adev = np.sqrt(avar)

    edf = _edf_conservative(n + 1, m)
    p_lo = 0.5 * (1.0 - confidence)
    # NIST SP 1065 eq. (45): edf * s^2 / chi2 brackets the true variance. The chi-square
    # quantile is chi2.ppf(p, edf) = 2 * gammaincinv(edf / 2, p).
    scale_lo = np.sqrt(edf / (2.0 * gammaincinv(0.5 * edf, 1.0 - p_lo)))
    scale_hi = np.sqrt(edf / (2.0 * gammaincinv(0.5 * edf, p_lo)))
    adev_lo = adev * scale_lo[:, None]
    adev_hi = adev * scale_hi[:, None]

    if one_d:
        adev, adev_lo, adev_hi = adev[:, 0], adev_lo[:, 0], adev_hi[:, 0]
    return AllanResult(
        tau_s=m / fs,
        adev=adev,
        adev_lo=adev_lo,
        adev_hi=adev_hi,
        n_clusters=m,
        edf=edf,
        confidence=float(confidence),
        n_samples=n,
        fs_hz=fs,
    )


def fit_noise_terms(result: AllanResult, *, column: int = 0) -> NoiseTerms:
    """Read Q, N, B and K off one column of an Allan deviation with the slope method.

    IEEE Std 952-1997 Annex C identifies each noise by the slope of its Allan deviation
    in log-log axes: -1 quantisation, -1/2 white, 0 bias instability, +1/2 rate random
    walk. What this function does, exactly:

    1. Local slope. At each tau, a least-squares line through ``log adev`` vs
       ``log tau`` over the taus within +-0.25 decade (always including the two
       neighbours), weighted by ``edf`` (``var(ln adev) ~ 1 / (2 edf)``).
    2. Regions. A tau belongs to the region of slope ``mu`` when its local slope is within
       0.1 of ``mu`` and its ``edf >= 10`` (below that the slope is noise). The region is
       the longest contiguous run of such taus (ties: the run with more total edf); the
       term is *resolved* when that run has at least 3 taus (about 0.2 decade on the
       default grid). The terms must appear in tau order: when the white region exists,
       the Q region is sought only at shorter taus and the K region only at longer ones
       (this rejects chance -1 slopes in the noisy long-tau tail). So ``K`` is
       unresolved when no +1/2 slope shows before the longest reliable tau, ``Q`` when
       the shortest taus do not fall as 1/tau.
    3. Fixed-slope lines. Over its region, each term's line ``adev = C * tau^mu`` gets
       ``log C = weighted mean of (log adev - mu log tau)``, weights ``edf``. Then
       ``Q = C / sqrt(3)``, ``N = C`` (the line at tau = 1 s), ``K = sqrt(3) C`` (so
       ``adev = K sqrt(tau / 3)``, the line's value at tau = 3 s is ``K``).
    4. Overlap correction (one pass). Each line is refitted to the Allan *variance* minus
       the variances of the other resolved lines, over the same region, skipping taus
       where the others explain more than 3/4 of the variance. This removes the few-%
       bias a region's edge picks up from the neighbouring noise term.
    5. Bias instability. ``B = min(adev) / 0.664`` at ``tau_floor_s`` (IEEE 952:
       floor = sqrt(2 ln2 / pi) B). Resolved when the minimum is followed, at longer tau,
       by a point whose lower confidence edge lies above the minimum's upper edge (the
       curve visibly turns up), or when a run of at least 3 taus of slope 0 +- 0.1
       contains the minimum; its tau range is that run, or the minimum's tau alone.
       Where white noise and rate random walk cross without a genuine flat, this floor
       is an upper bound on ``B`` rather than a flicker measurement.

    Unresolved terms get ``value = NaN``; every term carries an ``upper_bound`` from the
    upper confidence edge of the whole curve. Short-tau correlation (e.g. a DLPF) bends
    the curve away from these slopes; read such a curve with care.

    Args:
        result: output of :func:`overlapping_adev`.
        column: column of a 2-D ``result.adev`` to fit, ``0 <= column < k``; must be 0 for
            a 1-D result.

    Returns:
        :class:`NoiseTerms` for that column (units in its docstring).

    Raises:
        ValueError: naming ``column`` when it is out of range.
    """
    a, a_hi = _column(result, column)
    tau = result.tau_s
    edf = result.edf
    n_taus = tau.shape[0]

    usable = np.isfinite(a) & (a > 0)
    x = np.log10(tau)
    y = np.where(usable, np.log10(np.where(usable, a, 1.0)), np.nan)
    slope = _local_slope(x, y, np.where(usable, edf, 0.0))

    bounds = _upper_bounds(tau, np.where(usable, a_hi, np.inf))
    reliable = usable & (edf >= _MIN_REGION_EDF) & np.isfinite(slope)

    # Steps 2-3: regions and fixed-slope lines for the power-law terms.
    mus = {"quantisation": -1.0, "white": -0.5, "random_walk": 0.5}
    factors = {"quantisation": 1.0 / math.sqrt(3.0), "white": 1.0, "random_walk": math.sqrt(3.0)}
    regions: dict[str, np.ndarray] = {}  # resolved terms only
    idx = np.arange(n_taus)
    white_run = _longest_run(reliable & (np.abs(slope + 0.5) <= _SLOPE_TOLERANCE), edf)
    allowed = {"quantisation": reliable.copy(), "white": reliable, "random_walk": reliable.copy()}
    if white_run is not None:
        # Terms show in tau order: Q below the white region, K above it.
        allowed["quantisation"] &= idx < white_run[0]
        allowed["random_walk"] &= idx > white_run[-1]
    log_c: dict[str, float] = {}
    for name, mu in mus.items():
        found = _longest_run(allowed[name] & (np.abs(slope - mu) <= _SLOPE_TOLERANCE), edf)
        if found is not None:
            regions[name] = found
            log_c[name] = _fixed_slope_intercept(x[found], y[found], edf[found], mu)

    # Step 4: refit each line to the variance left after the other lines.
    avar = np.where(usable, a, 0.0) ** 2
    refined: dict[str, float] = {}
    for name, log_c_name in log_c.items():
        region = regions[name]
        others = np.zeros(n_taus)
        for other, log_c_other in log_c.items():
            if other != name:
                others += 10.0 ** (2.0 * (log_c_other + mus[other] * x))
        rest = avar - others
        keep = region[rest[region] > 0.25 * avar[region]]
        if keep.size:
            y_rest = 0.5 * np.log10(rest[keep])
            refined[name] = _fixed_slope_intercept(x[keep], y_rest, edf[keep], mus[name])
        else:
            refined[name] = log_c_name

    terms: dict[str, NoiseTerm] = {}
    for name in mus:
        fitted = regions.get(name)
        if fitted is None:
            terms[name] = NoiseTerm(
                value=math.nan,
                upper_bound=bounds[name],
                tau_lo_s=math.nan,
                tau_hi_s=math.nan,
                resolved=False,
            )
        else:
            terms[name] = NoiseTerm(
                value=float(factors[name] * 10.0 ** refined[name]),
                upper_bound=bounds[name],
                tau_lo_s=float(tau[fitted[0]]),
                tau_hi_s=float(tau[fitted[-1]]),
                resolved=True,
            )

    # Step 5: the floor.
    if not np.any(usable):
        i_min = 0
        floor_terms = NoiseTerm(
            value=math.nan,
            upper_bound=math.nan,
            tau_lo_s=math.nan,
            tau_hi_s=math.nan,
            resolved=False,
        )
    else:
        i_min = int(np.argmin(np.where(usable, a, np.inf)))
        a_lo = _column_lo(result, column)
        later = np.arange(n_taus) > i_min
        turns_up = bool(np.any(later & usable & (a_lo > a_hi[i_min])))
        flat = _longest_run_containing(reliable & (np.abs(slope) <= _SLOPE_TOLERANCE), i_min)
        resolved_b = turns_up or flat is not None
        lo, hi = (flat[0], flat[-1]) if flat is not None else (i_min, i_min)
        floor_terms = NoiseTerm(
            value=float(a[i_min] / _BIAS_FLOOR_FACTOR) if resolved_b else math.nan,
            upper_bound=bounds["bias_instability"],
            tau_lo_s=float(tau[lo]) if resolved_b else math.nan,
            tau_hi_s=float(tau[hi]) if resolved_b else math.nan,
            resolved=resolved_b,
        )

    return NoiseTerms(
        quantisation=terms["quantisation"],
        white=terms["white"],
        bias_instability=floor_terms,
        random_walk=terms["random_walk"],
        tau_floor_s=float(tau[i_min]),
        local_slope=slope,
    )


# ---------------------------------------------------------------------------------------
# helpers


def _freeze(obj: object, name: str, value: np.ndarray) -> None:
    value.setflags(write=False)
    object.__setattr__(obj, name, value)


def _validate_rate(rate: npt.ArrayLike) -> tuple[np.ndarray, bool]:
    """``rate`` as a float64 ``(N, k)`` array (a view or a copy, never mutated), and 1-D?"""
    arr = np.asarray(rate)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"rate must be a real numeric array, got dtype {arr.dtype}")
    if arr.ndim not in (1, 2):
        raise ValueError(f"rate must have shape (N,) or (N, k), got {arr.shape}")
    x = arr.astype(np.float64, copy=False).reshape(arr.shape[0], -1)
    if x.shape[1] == 0:
        raise ValueError(f"rate must have at least one column, got shape {arr.shape}")
    if x.shape[0] < MIN_SAMPLES:
        raise ValueError(
            f"rate is too short: need at least {MIN_SAMPLES} samples along axis 0, got {x.shape[0]}"
        )
    if not np.all(np.isfinite(x)):
        bad = int(np.count_nonzero(~np.isfinite(x)))
        raise ValueError(f"rate must be finite, got {bad} NaN or inf value(s)")
    return x, arr.ndim == 1


def _validate_fs(fs_hz: float) -> float:
    if isinstance(fs_hz, bool) or not isinstance(fs_hz, (int, float, np.integer, np.floating)):
        raise ValueError(f"fs_hz must be a finite positive number, got {fs_hz!r}")
    fs = float(fs_hz)
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"fs_hz must be a finite positive number, got {fs_hz!r}")
    return fs


def _default_m(n: int, taus_per_decade: int) -> np.ndarray:
    if isinstance(taus_per_decade, bool) or not isinstance(taus_per_decade, (int, np.integer)):
        raise ValueError(f"taus_per_decade must be an integer >= 1, got {taus_per_decade!r}")
    if taus_per_decade < 1:
        raise ValueError(f"taus_per_decade must be an integer >= 1, got {taus_per_decade}")
    m_max = n // DEFAULT_MIN_CLUSTERS
    decades = math.log10(m_max)
    n_points = max(2, int(math.ceil(decades * taus_per_decade)) + 1)
    m = np.unique(np.round(np.logspace(0.0, decades, n_points)).astype(np.int64))
    return m


def _m_from_taus(taus_s: npt.ArrayLike, n: int, fs: float) -> np.ndarray:
    taus = np.asarray(taus_s)
    if taus.dtype.kind not in "iuf" or taus.ndim != 1 or taus.size == 0:
        raise ValueError(
            f"taus_s must be a non-empty 1-D array of numbers, got shape {taus.shape} dtype {taus.dtype}"
        )
    taus = taus.astype(np.float64)
    if not np.all(np.isfinite(taus) & (taus > 0)):
        raise ValueError("taus_s must be finite and > 0")
    m = np.round(taus * fs).astype(np.int64)
    m_max = (n - 1) // 2
    if np.any((m < 1) | (m > m_max)):
        raise ValueError(
            f"taus_s must lie in [{1 / fs:g}, {m_max / fs:g}] s for {n} samples at "
            f"{fs:g} Hz (1 to {m_max} samples per cluster), got "
            f"[{taus.min():g}, {taus.max():g}] s"
        )
    return np.unique(m)


def _sum_sq_second_difference(s: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``(M, k)`` sums over k of ``(s[k+2m] - 2 s[k+m] + s[k])^2`` for each row of ``s``.

    ``s`` is ``(k, N + 1)`` C-contiguous. Blocked so the temporary stays in cache; the
    inner product is BLAS ``ddot``.
    """
    k, n1 = s.shape
    out = np.zeros((m.shape[0], k), dtype=np.float64)
    buf = np.empty(_BLOCK, dtype=np.float64)
    for c in range(k):
        row = s[c]
        for i, mi in enumerate(m.tolist()):
            n_terms = n1 - 2 * mi
            acc = 0.0
            for start in range(0, n_terms, _BLOCK):
                stop = min(start + _BLOCK, n_terms)
                d = buf[: stop - start]
                np.subtract(row[start + 2 * mi : stop + 2 * mi], row[start + mi : stop + mi], out=d)
                d -= row[start + mi : stop + mi]
                d += row[start:stop]
                acc += float(np.dot(d, d))
            out[i, c] = acc
    return out


def _edf_conservative(n_phase: int, m: np.ndarray) -> np.ndarray:
    """Smallest of the NIST SP 1065 Table 5 simple edf approximations for overlapping ADEV.

    ``n_phase`` is the number of phase (theta) points, ``N + 1``. Formulas from Howe,
    Allan & Barnes (1981), as tabulated in NIST SP 1065 (Riley 2008) Table 5:

    - white FM (white rate):        ``[3(n-1)/(2m) - 2(n-2)/n] * 4m^2 / (4m^2 + 5)``
    - flicker FM (bias instability): ``2(n-2)^2 / (2.3n - 4.9)`` for m = 1,
      ``5 n^2 / (4m(n + 3m))`` for m >= 2
    - random-walk FM (rate RW):     ``(n-2)/m * ((n-1)^2 - 3m(n-1) + 4m^2) / (n-3)^2``
    """
    n = float(n_phase)
    mf = m.astype(np.float64)
    white = (3.0 * (n - 1.0) / (2.0 * mf) - 2.0 * (n - 2.0) / n) * (4.0 * mf**2 / (4.0 * mf**2 + 5.0))
    flicker = np.where(
        m == 1,
        2.0 * (n - 2.0) ** 2 / (2.3 * n - 4.9),
        5.0 * n**2 / (4.0 * mf * (n + 3.0 * mf)),
    )
    walk = (n - 2.0) / mf * ((n - 1.0) ** 2 - 3.0 * mf * (n - 1.0) + 4.0 * mf**2) / (n - 3.0) ** 2
    # The approximations are not meant for m close to n/2; keep at least one degree.
    return np.maximum(np.minimum(np.minimum(white, flicker), walk), 1.0)


def _column(result: AllanResult, column: int) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(column, bool) or not isinstance(column, (int, np.integer)):
        raise ValueError(f"column must be an integer, got {column!r}")
    if result.adev.ndim == 1:
        if column != 0:
            raise ValueError(f"column must be 0 for a 1-D result, got {column}")
        return result.adev, result.adev_hi
    k = result.adev.shape[1]
    if not 0 <= column < k:
        raise ValueError(f"column must be in [0, {k - 1}] for this result, got {column}")
    return result.adev[:, column], result.adev_hi[:, column]


def _column_lo(result: AllanResult, column: int) -> np.ndarray:
    return result.adev_lo if result.adev_lo.ndim == 1 else result.adev_lo[:, column]


def _local_slope(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``(M,)`` weighted least-squares slope dy/dx in a +-0.25 decade window at each x.

    ``y`` may hold NaN where ``w`` is 0. Vectorised over an ``(M, M)`` window matrix.
    """
    idx = np.arange(x.shape[0])
    window = (np.abs(x[None, :] - x[:, None]) <= _SLOPE_HALF_WINDOW_DECADES) | (
        np.abs(idx[None, :] - idx[:, None]) <= 1
    )
    ww = window * w[None, :]
    y0 = np.where(w > 0, y, 0.0)
    sw = ww.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = (ww @ x) / sw
        my = (ww @ y0) / sw
        dx = x[None, :] - mx[:, None]
        dy = y0[None, :] - my[:, None]
        sxx = (ww * dx * dx).sum(axis=1)
        sxy = (ww * dx * dy).sum(axis=1)
        slope = sxy / sxx
    n_used = (ww > 0).sum(axis=1)
    return np.where((n_used >= 2) & (sxx > 0), slope, np.nan)


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the maximal runs of True in a 1-D boolean mask."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [np.arange(lo, hi) for lo, hi in zip(edges[::2], edges[1::2], strict=True)]


def _longest_run(mask: np.ndarray, edf: np.ndarray) -> np.ndarray | None:
    runs = [r for r in _runs(mask) if r.size >= _MIN_REGION_POINTS]
    if not runs:
        return None
    return max(runs, key=lambda r: (r.size, float(edf[r].sum())))


def _longest_run_containing(mask: np.ndarray, i: int) -> np.ndarray | None:
    for r in _runs(mask):
        if r.size >= _MIN_REGION_POINTS and r[0] <= i <= r[-1]:
            return r
    return None


def _fixed_slope_intercept(x: np.ndarray, y: np.ndarray, w: np.ndarray, mu: float) -> float:
    """Weighted least-squares ``log10 C`` of the line ``y = log10 C + mu x``."""
    return float(np.sum(w * (y - mu * x)) / np.sum(w))


def _upper_bounds(tau: np.ndarray, a_hi: np.ndarray) -> dict[str, float]:
    """Largest value of each term compatible with ``a_hi`` (inf where not usable)."""

    def lowest(v: np.ndarray) -> float:
        out = float(np.min(v))
        return out if math.isfinite(out) else math.nan

    return {
        "quantisation": lowest(a_hi * tau / math.sqrt(3.0)),
        "white": lowest(a_hi * np.sqrt(tau)),
        "bias_instability": lowest(a_hi) / _BIAS_FLOOR_FACTOR,
        "random_walk": lowest(a_hi * np.sqrt(3.0 / tau)),
    }
