"""Tests of sim_core.allan: overlapping Allan deviation and the IEEE Std 952 slope fits.

Statistical tolerances come from the estimator's own statistics: an Allan variance with
``edf`` equivalent degrees of freedom has relative standard deviation ``sqrt(2 / edf)``,
so the Allan deviation has about ``1 / sqrt(2 edf)``. ``result.edf`` is the smallest of the
NIST SP 1065 approximations, so it never understates that spread. Noise is generated here
with numpy directly (sim_core.noise is somebody else's module).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim_core.allan import (
    MIN_SAMPLES,
    AllanResult,
    fit_noise_terms,
    overlapping_adev,
)

FS_HZ = 100.0
BIAS_FLOOR_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)  # IEEE 952: floor = 0.664 B


def _reference_adev(rate: np.ndarray, m: int) -> float:
    """Overlapping ADEV straight from its definition with cluster means (IEEE 952 C.1).

    sigma^2(tau) = < (ybar_{k+m} - ybar_k)^2 > / 2 over all overlapping cluster pairs,
    ybar_k the mean of rate[k : k+m]. Independent of the cumulative-sum formulation.
    """
    ybar = np.convolve(rate, np.ones(m) / m, mode="valid")
    d = ybar[m:] - ybar[:-m]
    return float(np.sqrt(np.mean(d**2) / 2.0))


# ---------------------------------------------------------------------------------------
# overlapping_adev: exact values


def test_matches_definition_at_every_m() -> None:
    rng = np.random.default_rng(20240601)
    rate = rng.standard_normal(200)
    m_all = np.arange(1, 100)  # every m up to (N - 1) // 2
    result = overlapping_adev(rate, 10.0, taus_s=m_all / 10.0)
    reference = np.array([_reference_adev(rate, int(m)) for m in m_all])
    np.testing.assert_array_equal(result.n_clusters, m_all)
    np.testing.assert_allclose(result.tau_s, m_all / 10.0, rtol=1e-15)
    # Only rounding differs between the two formulations (200 samples, O(1) values).
    np.testing.assert_allclose(result.adev, reference, rtol=1e-10)


def test_columns_are_independent_and_match_1d() -> None:
    rng = np.random.default_rng(1)
    rate = rng.standard_normal((500, 3)) * np.array([1.0, 10.0, 0.1])
    both = overlapping_adev(rate, FS_HZ)
    assert both.adev.shape == (both.tau_s.size, 3)
    for c in range(3):
        single = overlapping_adev(rate[:, c], FS_HZ)
        assert single.adev.shape == (single.tau_s.size,)
        np.testing.assert_allclose(both.adev[:, c], single.adev, rtol=1e-12)
        np.testing.assert_allclose(both.adev_hi[:, c], single.adev_hi, rtol=1e-12)


def test_rate_ramp_gives_exact_drift_line() -> None:
    # A rate ramp R*t has cluster means that differ by exactly R*tau, so the ADEV is
    # R*tau/sqrt(2) with no statistics at all (IEEE 952 rate-ramp term). A missing or
    # extra sqrt(2), or tau mislabelled by a wrong use of fs_hz, fails by >= 41 %.
    ramp_rad_s2 = 3e-4
    for fs_hz in (50.0, 400.0):
        t_s = np.arange(4000) / fs_hz
        result = overlapping_adev(5.0 + ramp_rad_s2 * t_s, fs_hz)
        np.testing.assert_allclose(result.tau_s, result.n_clusters / fs_hz, rtol=1e-15)
        # rtol: the ramp is cumulatively summed over 4000 samples; rounding only.
        np.testing.assert_allclose(result.adev, ramp_rad_s2 * result.tau_s / math.sqrt(2.0), rtol=1e-8)


def test_constant_offset_does_not_change_adev() -> None:
    rng = np.random.default_rng(2)
    rate = 1e-3 * rng.standard_normal(10_000)
    plain = overlapping_adev(rate, FS_HZ)
    offset = overlapping_adev(rate + 0.7, FS_HZ)  # a bias 700x the noise
    # The mean is removed before the cumulative sum; 1e-9 leaves room for rounding of
    # the offset data (0.7 carries ~1e-16 * 0.7 / 1e-3 relative error per sample).
    np.testing.assert_allclose(offset.adev, plain.adev, rtol=1e-9)


def test_fs_only_relabels_tau() -> None:
    rng = np.random.default_rng(3)
    rate = rng.standard_normal(8192)
    slow = overlapping_adev(rate, 100.0)
    fast = overlapping_adev(rate, 400.0)
    np.testing.assert_array_equal(slow.n_clusters, fast.n_clusters)
    np.testing.assert_allclose(fast.tau_s * 4.0, slow.tau_s, rtol=1e-15)
    np.testing.assert_array_equal(fast.adev, slow.adev)


# ---------------------------------------------------------------------------------------
# overlapping_adev: statistics


def test_white_noise_follows_sigma_over_sqrt_fs_tau() -> None:
    sigma_rad_s = 0.02
    n = 1 << 18
    rng = np.random.default_rng(4)
    rate = sigma_rad_s * rng.standard_normal(n)
    result = overlapping_adev(rate, FS_HZ)
    theory = sigma_rad_s / np.sqrt(FS_HZ * result.tau_s)
    many = result.edf >= 5000  # taus up to ~0.5 s here: thousands of clusters
    assert np.count_nonzero(many) >= 10
    # 4 standard deviations of the estimate at each tau; at edf >= 5000 that is <= 4 %,
    # far below the 41 % of a sqrt(2) error.
    tolerance = 4.0 / np.sqrt(2.0 * result.edf[many])
    assert np.all(tolerance <= 0.04)
    ratio = result.adev[many] / theory[many]
    assert np.all(np.abs(ratio - 1.0) <= tolerance), ratio


@pytest.mark.parametrize("fs_hz", [100.0, 1000.0])
def test_white_noise_value_at_one_second(fs_hz: float) -> None:
    # The absolute level, not only the slope: ADEV(1 s) = sigma / sqrt(fs). A wrong
    # sample-rate scaling is off by a factor fs or sqrt(fs) (10x-1000x), a wrong sqrt(2)
    # by 41 %; the tolerance is 4 standard deviations of this one estimate (<= 7 %).
    sigma = 0.05
    n = 1 << 21
    rng = np.random.default_rng(5)
    result = overlapping_adev(sigma * rng.standard_normal(n), fs_hz, taus_s=[1.0])
    assert result.tau_s.tolist() == [1.0]
    tolerance = 4.0 / math.sqrt(2.0 * result.edf[0])
    assert tolerance < 0.07
    assert result.adev[0] == pytest.approx(sigma / math.sqrt(fs_hz), rel=tolerance)


def test_random_walk_follows_k_sqrt_tau_over_3() -> None:
    k_rad_s_rts = 1e-3  # rate random walk K, (rad/s)/sqrt(s)
    n = 1 << 18
    rng = np.random.default_rng(6)
    steps = k_rad_s_rts * math.sqrt(1.0 / FS_HZ) * rng.standard_normal((n, 4))
    result = overlapping_adev(np.cumsum(steps, axis=0), FS_HZ)
    theory = k_rad_s_rts * np.sqrt(result.tau_s / 3.0)
    # Mid taus: m >= 10, where the discrete-time correction sqrt(1 + 1/(2 m^2)) is
    # <= 0.25 %, and at least 1000 clusters, where edf >= ~1000 and the relative
    # standard deviation is <= 2.2 %: 10 % is more than 4 of them.
    mid = (result.n_clusters >= 10) & (result.n_clusters <= n // 1000)
    assert np.count_nonzero(mid) >= 10
    ratio = result.adev[mid] / theory[mid, None]
    assert np.all(np.abs(ratio - 1.0) <= 0.10), ratio


def test_confidence_interval_brackets_theory_at_most_taus() -> None:
    sigma = 1.0
    rng = np.random.default_rng(7)
    result = overlapping_adev(sigma * rng.standard_normal((1 << 16, 16)), FS_HZ)
    theory = sigma / np.sqrt(FS_HZ * result.tau_s)[:, None]
    inside = (result.adev_lo <= theory) & (theory <= result.adev_hi)
    # Each interval holds the truth with probability >= 68 % (about 78 % for white
    # noise, the edf being conservative). Neighbouring taus share data, so one record
    # can sit outside over a whole stretch of taus (down to ~30 % inside in 10 seeds
    # tried); pooled over 16 records the fraction was 0.72-0.81, so ask for 65 %.
    assert np.mean(inside) >= 0.65
    assert np.all(result.adev_lo < result.adev) and np.all(result.adev < result.adev_hi)


@pytest.mark.parametrize("kind", ["white", "random_walk"])
def test_confidence_interval_coverage_over_realisations(kind: str) -> None:
    # 1000 independent records as 1000 columns. The random walk's edf is the one used,
    # so its coverage should be the nominal 68 % (measured 0.65-0.68 over 2000 trials:
    # the SP 1065 approximation is slightly optimistic at mid m); white noise has 1.5x
    # more edf than used and gives ~78 %. The binomial standard error with 1000 trials
    # is <= 1.5 %, so [0.58, 0.90] leaves > 4 of them on either side.
    n, trials = 4096, 1000
    rng = np.random.default_rng(8)
    x = rng.standard_normal((n, trials))
    if kind == "white":
        rate, theory_fn = x, lambda r: 1.0 / np.sqrt(FS_HZ * r.tau_s)
    else:
        rate = np.cumsum(x, axis=0) / math.sqrt(FS_HZ)  # K = 1
        theory_fn = lambda r: np.sqrt(r.tau_s / 3.0 * (1.0 + 0.5 / r.n_clusters**2))  # noqa: E731
    result = overlapping_adev(rate, FS_HZ)
    theory = theory_fn(result)[:, None]
    coverage = np.mean((result.adev_lo <= theory) & (theory <= result.adev_hi), axis=1)
    assert np.all((coverage >= 0.58) & (coverage <= 0.90)), coverage


# ---------------------------------------------------------------------------------------
# fit_noise_terms


def test_fit_recovers_white_coefficient_in_datasheet_convention() -> None:
    # docs/conventions.md, "Noise": datasheet density N_d (one-sided) gives RMS N_d*sqrt(fs/2) at fs and
    # an Allan coefficient N = N_d / sqrt(2) -- the sqrt(2) users trip over.
    density_rad_s_rthz = math.radians(0.005)  # MPU-6050 gyro, 0.005 deg/s/sqrt(Hz)
    sigma_rad_s = density_rad_s_rthz * math.sqrt(FS_HZ / 2.0)
    rng = np.random.default_rng(9)
    rate = sigma_rad_s * rng.standard_normal((1 << 18, 3))
    result = overlapping_adev(rate, FS_HZ)
    for c in range(3):
        terms = fit_noise_terms(result, column=c)
        # The fit is dominated by the shortest taus (edf ~ 1e5): its scatter is < 1 %,
        # so 5 % is generous; the datasheet figure itself would be off by 41 %.
        assert terms.white.resolved
        assert terms.white.value == pytest.approx(density_rad_s_rthz / math.sqrt(2.0), rel=0.05)
        assert terms.white.tau_lo_s == pytest.approx(1.0 / FS_HZ)
        # 45 minutes of pure white noise shows no other term.
        assert not terms.random_walk.resolved and math.isnan(terms.random_walk.value)
        assert not terms.quantisation.resolved
        assert not terms.bias_instability.resolved
        # ... but bounds them: K cannot exceed the curve at the longest tau.
        k_bound = result.adev_hi[-1, c] * math.sqrt(3.0 / result.tau_s[-1])
        assert 0.0 < terms.random_walk.upper_bound <= k_bound
        assert terms.local_slope.shape == result.tau_s.shape


def test_fit_recovers_random_walk_next_to_white_noise() -> None:
    n_rad_rts = 1e-3  # white, rad/sqrt(s)
    k_rad_s_rts = math.sqrt(3.0) * n_rad_rts  # lines cross at tau = sqrt(3) N / K = 1 s
    n = 1 << 20  # 2.9 h at 100 Hz
    rng = np.random.default_rng(10)
    white = n_rad_rts * math.sqrt(FS_HZ) * rng.standard_normal(n)
    walk = np.cumsum(k_rad_s_rts * math.sqrt(1.0 / FS_HZ) * rng.standard_normal(n))
    result = overlapping_adev(white + walk, FS_HZ)
    terms = fit_noise_terms(result)
    # K comes from taus ~3 s .. ~1000 s; the ~3000 independent 3-s clusters give it a
    # scatter of ~2 % (16 seeds tried while writing: max error 3.3 %), so 10 % holds.
    assert terms.random_walk.resolved
    assert terms.random_walk.value == pytest.approx(k_rad_s_rts, rel=0.10)
    assert terms.random_walk.tau_lo_s > 1.0  # above the crossing
    assert terms.white.value == pytest.approx(n_rad_rts, rel=0.05)
    assert terms.white.tau_hi_s < 1.0
    # The bathtub bottom: by definition B = min(adev) / 0.664, read at the minimum,
    # which lies near the crossing (theory: 1 s).
    assert terms.bias_instability.resolved
    i_min = int(np.argmin(result.adev))
    assert terms.tau_floor_s == result.tau_s[i_min]
    assert 0.5 <= terms.tau_floor_s <= 2.0
    assert terms.bias_instability.value == pytest.approx(result.adev[i_min] / BIAS_FLOOR_FACTOR, rel=1e-12)


def test_fit_recovers_angle_quantisation() -> None:
    # IEEE 952 quantisation noise: the integrated angle is rounded to q. Rounding a
    # quantity whose spread is >> q leaves an error uniform on [-q/2, q/2] and white
    # (Widrow), so the rate carries diff(e) * fs with Q = q / sqrt(12).
    q_rad = 1e-3
    n = 1 << 18
    rng = np.random.default_rng(11)
    angle = rng.normal(0.0, 100.0 * q_rad, n + 1)
    e_rad = q_rad * np.round(angle / q_rad) - angle
    n_rad_rts = 2e-4  # white below it; the lines cross at 3 Q^2 / N^2 = 6 s
    rate = n_rad_rts * math.sqrt(FS_HZ) * rng.standard_normal(n) + np.diff(e_rad) * FS_HZ
    terms = fit_noise_terms(overlapping_adev(rate, FS_HZ))
    # Fitted over 0.01 .. ~1 s where the white-phase edf is ~1e5: scatter < 1 %;
    # 5 % also covers e being only approximately uniform.
    assert terms.quantisation.resolved
    assert terms.quantisation.value == pytest.approx(q_rad / math.sqrt(12.0), rel=0.05)
    assert terms.quantisation.tau_lo_s == pytest.approx(1.0 / FS_HZ)
    assert terms.quantisation.tau_hi_s < 6.0


def test_rounding_the_rate_adds_white_noise_not_quantisation() -> None:
    # An output register rounds the *rate* to an LSB: the error (uniform, white by
    # Widrow when sigma >~ LSB/2) adds LSB^2 / 12 to the per-sample variance, so
    # N^2 = (sigma^2 + LSB^2 / 12) / fs, and there is no slope -1 region.
    lsb_rad_s = 1e-3
    sigma_rad_s = 0.5 * lsb_rad_s  # rounding adds 33 % variance, 15 % to N
    rng = np.random.default_rng(16)
    rate = lsb_rad_s * np.round(sigma_rad_s * rng.standard_normal(1 << 18) / lsb_rad_s)
    terms = fit_noise_terms(overlapping_adev(rate, FS_HZ))
    expected = math.sqrt((sigma_rad_s**2 + lsb_rad_s**2 / 12.0) / FS_HZ)
    # Fit scatter < 1 % (edf ~ 1e5 at the shortest taus); 3 % is far from the 15 %
    # that ignoring the rounding would give.
    assert terms.white.value == pytest.approx(expected, rel=0.03)
    assert not terms.quantisation.resolved


def _model_result(*, q: float = 0.0, n: float = 0.0, b: float = 0.0, k: float = 0.0) -> AllanResult:
    """A noise-free AllanResult of the IEEE 952 model, 10 taus per decade, 0.01-1e4 s."""
    m = np.unique(np.round(np.logspace(0.0, 6.0, 61)).astype(np.int64))
    tau = m / FS_HZ
    adev = np.sqrt(3 * q**2 / tau**2 + n**2 / tau + (BIAS_FLOOR_FACTOR * b) ** 2 + k**2 * tau / 3)
    return AllanResult(
        tau_s=tau,
        adev=adev,
        adev_lo=0.99 * adev,
        adev_hi=1.01 * adev,
        n_clusters=m,
        edf=np.maximum(1e7 / m, 1.0),
        confidence=0.68,
        n_samples=10**7,
        fs_hz=FS_HZ,
    )


def test_fit_of_noise_free_model_curve() -> None:
    q, n, k = 1e-3, 1e-3, 3e-6  # Q/N cross at 3 s, N/K at 577 s
    terms = fit_noise_terms(_model_result(q=q, n=n, k=k))
    # No noise: what is left is the method's own bias. The overlap correction brings it
    # from ~5 % (neighbouring term inside a region's edge) to < 1 %.
    assert terms.quantisation.value == pytest.approx(q, rel=0.01)
    assert terms.white.value == pytest.approx(n, rel=0.01)
    assert terms.random_walk.value == pytest.approx(k, rel=0.01)
    assert terms.quantisation.tau_hi_s < 3.0 < terms.white.tau_lo_s
    assert terms.white.tau_hi_s < 577.0 < terms.random_walk.tau_lo_s


def test_fit_reads_the_floor_of_a_flat_region() -> None:
    b = 1e-5  # floor 6.6e-6; white meets it at 23 s, rate random walk at 2.4e4 s
    terms = fit_noise_terms(_model_result(n=1e-3 * 0.032, b=b, k=1e-8))
    floor = terms.bias_instability
    assert floor.resolved
    assert floor.tau_lo_s <= terms.tau_floor_s <= floor.tau_hi_s
    assert floor.tau_hi_s / floor.tau_lo_s > 10.0  # a decade or more of flat
    # min(adev) includes the white and walk variances at the minimum: a few % high.
    assert floor.value == pytest.approx(b, rel=0.05)
    assert floor.value >= b


def test_fit_with_a_short_record_leaves_walk_unresolved() -> None:
    # The same white + walk as above, but 40 s long: the +1/2 slope (above ~3 s) has
    # too few clusters to be seen, so K must be flagged, not invented.
    n_rad_rts = 1e-3
    k_rad_s_rts = math.sqrt(3.0) * n_rad_rts / 30.0  # crossing at 30 s
    rng = np.random.default_rng(12)
    n = 4000
    rate = n_rad_rts * math.sqrt(FS_HZ) * rng.standard_normal(n) + np.cumsum(
        k_rad_s_rts * math.sqrt(1.0 / FS_HZ) * rng.standard_normal(n)
    )
    terms = fit_noise_terms(overlapping_adev(rate, FS_HZ))
    assert terms.white.resolved
    assert not terms.random_walk.resolved
    assert math.isnan(terms.random_walk.tau_lo_s)


# ---------------------------------------------------------------------------------------
# validation and data-class behaviour


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rate_is_rejected(bad: float) -> None:
    rate = np.zeros((100, 3))
    rate[37, 1] = bad
    with pytest.raises(ValueError, match="rate must be finite"):
        overlapping_adev(rate, FS_HZ)


def test_short_rate_is_rejected() -> None:
    with pytest.raises(ValueError, match="rate is too short"):
        overlapping_adev(np.zeros(MIN_SAMPLES - 1), FS_HZ)
    overlapping_adev(np.arange(MIN_SAMPLES, dtype=float), FS_HZ)  # the limit itself is fine


@pytest.mark.parametrize("rate", [np.zeros((20, 2, 2)), np.zeros((20, 0)), np.zeros(20) + 1j])
def test_malformed_rate_is_rejected(rate: np.ndarray) -> None:
    with pytest.raises(ValueError, match="rate must"):
        overlapping_adev(rate, FS_HZ)


@pytest.mark.parametrize("fs_hz", [0.0, -100.0, math.nan, math.inf, True, "100"])
def test_bad_fs_is_rejected(fs_hz: object) -> None:
    with pytest.raises(ValueError, match="fs_hz"):
        overlapping_adev(np.zeros(100), fs_hz)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"taus_s": [0.001]}, "taus_s"),  # below 1 / fs
        ({"taus_s": [0.6]}, "taus_s"),  # above (N - 1) // 2 samples
        ({"taus_s": [-1.0]}, "taus_s"),
        ({"taus_s": []}, "taus_s"),
        ({"taus_per_decade": 0}, "taus_per_decade"),
        ({"confidence": 1.0}, "confidence"),
    ],
)
def test_bad_keywords_are_rejected(kwargs: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        overlapping_adev(np.zeros(100), FS_HZ, **kwargs)  # type: ignore[arg-type]


def test_taus_are_rounded_to_whole_samples() -> None:
    result = overlapping_adev(np.arange(1000.0), FS_HZ, taus_s=[1.0, 0.1, 0.1004])
    np.testing.assert_array_equal(result.n_clusters, [10, 100])
    np.testing.assert_allclose(result.tau_s, [0.1, 1.0])


def test_bad_column_is_rejected() -> None:
    rng = np.random.default_rng(13)
    two_d = overlapping_adev(rng.standard_normal((200, 2)), FS_HZ)
    with pytest.raises(ValueError, match="column"):
        fit_noise_terms(two_d, column=2)
    one_d = overlapping_adev(rng.standard_normal(200), FS_HZ)
    with pytest.raises(ValueError, match="column"):
        fit_noise_terms(one_d, column=1)


def test_results_are_frozen_and_inputs_untouched() -> None:
    rng = np.random.default_rng(14)
    rate = rng.standard_normal((300, 2))
    before = rate.copy()
    result = overlapping_adev(rate, FS_HZ)
    np.testing.assert_array_equal(rate, before)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.fs_hz = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        result.adev[0, 0] = 0.0
    terms = fit_noise_terms(result, column=1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        terms.white.value = 0.0  # type: ignore[misc]


def test_default_grid_keeps_enough_clusters() -> None:
    n = 100_000
    result = overlapping_adev(np.random.default_rng(15).standard_normal(n), FS_HZ)
    assert result.n_clusters[0] == 1
    assert result.n_clusters[-1] == n // 8
    assert np.all(np.diff(result.n_clusters) > 0)
    # ~10 per decade (fewer in the first decade, where integer m collide).
    decades = math.log10(n // 8)
    assert 8 * decades <= result.tau_s.size <= 10 * decades + 1
