"""The MPU-6050 DLPF designs (sim_core/chip/dlpf.py) against the datasheet table.

Measurements here use scipy's own routines (sosfreqz on a dense grid, group_delay per
section) rather than the module's internal helpers, so the design and the check are
independent.
"""

from __future__ import annotations

import math
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from scipy import signal

from sim_core.chip import dlpf
from sim_core.chip.dlpf import (
    DigitalFilter,
    Sensor,
    accel_internal_rate_hz,
    dlpf_datasheet,
    dlpf_design,
    dlpf_prototype,
    filter_steady_state,
    filter_step,
    gyro_internal_rate_hz,
    noise_bandwidth_hz,
)

SENSORS: tuple[Sensor, ...] = ("gyro", "accel")
CASES: list[tuple[int, Sensor]] = [(cfg, s) for s in SENSORS for cfg in range(8)]
DISTINCT: list[tuple[int, Sensor]] = [(cfg, s) for s in SENSORS for cfg in range(7)]  # 7 is 0
# The one entry no causal, non-peaking filter meets (0 ms delay); see docs/dlpf.md.
EXCEPTIONS = {(0, "accel"), (7, "accel")}
PEAKING_CFGS = (5, 6)  # the table's delays at 5 and 10 Hz force a resonant design

# The acceptance band of the brief: bandwidth and delay within 10 % of the datasheet.
TABLE_TOL = 0.10
# The solve itself hits the table to ~1e-12; measured through a 2^16-point grid with
# linear interpolation the -3 dB point is good to ~1e-5. Asserting 1e-4 catches a drifting
# solve long before it leaves the 10 % band.
SOLVE_TOL = 1e-4


def _measured_bandwidth_hz(filt: DigitalFilter) -> float:
    """Highest frequency where |H| crosses 1/sqrt(2), from sosfreqz on a uniform grid."""
    f = np.linspace(0.0, filt.fs_hz / 2, 2**16 + 1)
    _, h = signal.sosfreqz(filt.sos, worN=f, fs=filt.fs_hz)
    m2 = np.abs(h) ** 2 - 0.5
    i = int(np.nonzero(m2 >= 0.0)[0][-1])  # last point at or above -3 dB
    return float(f[i] + (f[i + 1] - f[i]) * m2[i] / (m2[i] - m2[i + 1]))


def _measured_delay_s(filt: DigitalFilter, f_hz: float) -> float:
    """Group delay at ``f_hz``, s: sum of scipy's per-section group delays.

    Per section, because scipy.signal.sos2tf drops a delay section's leading zero.
    """
    total = 0.0
    for row in filt.sos:
        _, gd = signal.group_delay((row[:3], row[3:]), w=[f_hz], fs=filt.fs_hz)
        total += float(gd[0])
    return total / filt.fs_hz


def _max_gain(filt: DigitalFilter) -> float:
    _, h = signal.sosfreqz(filt.sos, worN=2**15, fs=filt.fs_hz)
    return float(np.max(np.abs(h)))


# --------------------------------------------------------------------------- rates, table


def test_internal_rates() -> None:
    for cfg in range(8):
        assert gyro_internal_rate_hz(cfg) == (8000.0 if cfg in (0, 7) else 1000.0)
        assert accel_internal_rate_hz(cfg) == 1000.0
        assert dlpf_design(cfg, "gyro").fs_hz == gyro_internal_rate_hz(cfg)
        assert dlpf_design(cfg, "accel").fs_hz == 1000.0


def test_cfg7_is_cfg0() -> None:
    for s in SENSORS:
        assert dlpf_design(7, s) is dlpf_design(0, s)
        assert dlpf_datasheet(7, s) == dlpf_datasheet(0, s)


# --------------------------------------------------------------------------- the table


@pytest.mark.parametrize(("cfg", "sensor"), CASES)
def test_bandwidth_matches_datasheet(cfg: int, sensor: Sensor) -> None:
    filt = dlpf_design(cfg, sensor)
    spec = dlpf_datasheet(cfg, sensor)
    bw = _measured_bandwidth_hz(filt)
    assert abs(bw / spec.bandwidth_hz - 1.0) <= TABLE_TOL
    assert abs(bw / spec.bandwidth_hz - 1.0) <= SOLVE_TOL
    assert abs(filt.bandwidth_hz / bw - 1.0) <= SOLVE_TOL  # the field is what it claims


@pytest.mark.parametrize(("cfg", "sensor"), CASES)
def test_group_delay_matches_datasheet(cfg: int, sensor: Sensor) -> None:
    filt = dlpf_design(cfg, sensor)
    spec = dlpf_datasheet(cfg, sensor)
    # "Low-frequency" = a thousandth of the bandwidth: the delay there differs from its DC
    # limit by ~(f/f0)^2 ~ 1e-6 relative.
    gd = _measured_delay_s(filt, spec.bandwidth_hz / 1000.0)
    assert abs(filt.group_delay_s / gd - 1.0) <= 1e-5  # the field is what it claims
    if (cfg, sensor) in EXCEPTIONS:
        # Documented exception: the datasheet's 0 ms is unreachable; the design is the
        # first-order bilinear low-pass at 260 Hz, delay 1 / (2 fs tan(pi B / fs)).
        expected = 1.0 / (2.0 * filt.fs_hz * math.tan(math.pi * spec.bandwidth_hz / filt.fs_hz))
        assert spec.delay_s == 0.0
        assert gd == pytest.approx(expected, rel=1e-5)
        assert gd == pytest.approx(0.4695e-3, abs=0.0001e-3)
        assert _max_gain(filt) <= 1.0 + 1e-12
    else:
        assert abs(gd / spec.delay_s - 1.0) <= TABLE_TOL
        assert abs(gd / spec.delay_s - 1.0) <= SOLVE_TOL


@pytest.mark.parametrize(("cfg", "sensor"), DISTINCT)
def test_peaking_only_where_the_table_forces_it(cfg: int, sensor: Sensor) -> None:
    filt = dlpf_design(cfg, sensor)
    proto = dlpf_prototype(cfg, sensor)
    peak_db = 20.0 * math.log10(_max_gain(filt))
    if cfg in PEAKING_CFGS:
        assert proto.peaking
        # docs/dlpf.md quotes 4.9-5.2 dB (CFG 5) and 8.2-8.4 dB (CFG 6).
        assert (4.8 <= peak_db <= 5.3) if cfg == 5 else (8.1 <= peak_db <= 8.5)
    else:
        assert not proto.peaking
        assert peak_db <= 1e-9


def test_delay_product_family() -> None:
    # P(zeta) = 2 zeta r(zeta): max sqrt(2) at Butterworth, 1 in the first-order limit.
    assert dlpf._delay_product(1.0 / math.sqrt(2.0)) == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert dlpf._delay_product(1e6) == pytest.approx(1.0, abs=1e-9)
    zs = np.linspace(0.05, 0.7, 50)
    assert np.all(np.diff([dlpf._delay_product(z) for z in zs]) > 0)
    zs = np.linspace(0.71, 50.0, 50)
    assert np.all(np.diff([dlpf._delay_product(z) for z in zs]) < 0)


# --------------------------------------------------------------------------- DC and steps


@pytest.mark.parametrize(("cfg", "sensor"), DISTINCT)
def test_unity_dc_gain(cfg: int, sensor: Sensor) -> None:
    filt = dlpf_design(cfg, sensor)
    _, h = signal.sosfreqz(filt.sos, worN=[0.0], fs=filt.fs_hz)
    assert abs(h[0] - 1.0) <= 1e-12
    # A filter that has seen x0 forever keeps returning x0 exactly (bit for bit).
    x0 = np.array([9.80665, -1.234e-3, 3.0e4])
    zi = filter_steady_state(filt, x0)
    y, zf = filter_step(filt, zi, np.tile(x0, (2000, 1)))
    assert np.array_equal(y, np.tile(x0, (2000, 1)))
    assert np.array_equal(zf, zi)


@pytest.mark.parametrize(("cfg", "sensor"), DISTINCT)
def test_step_response_settles_to_input(cfg: int, sensor: Sensor) -> None:
    filt = dlpf_design(cfg, sensor)
    # Long enough for the slowest pole to decay by 1e-13.
    r = max(float(np.max(np.abs(np.roots(row[3:])))) if row[4:].any() else 0.0
            for row in filt.sos)
    n = int(math.ceil(math.log(1e-13) / math.log(r))) + 10
    x0 = np.array([1.0, -2.0, 9.80665])
    y, _ = filter_step(filt, np.zeros(filt.state_shape), np.tile(x0, (n, 1)))
    assert np.all(y[: dlpf_prototype(cfg, sensor).delay_samples] == 0.0)
    np.testing.assert_allclose(y[-1], x0, rtol=1e-11, atol=0.0)


# --------------------------------------------------------------------------- streaming


@pytest.mark.parametrize(("cfg", "sensor"), DISTINCT)
def test_blocks_equal_one_call(cfg: int, sensor: Sensor) -> None:
    filt = dlpf_design(cfg, sensor)
    rng = np.random.default_rng([cfg, len(sensor), 2024])
    x = rng.standard_normal((1400, 3)) + np.array([0.0, 1.0, 9.8])
    zi0 = filter_steady_state(filt, np.array([0.1, 1.0, 9.8]))
    y_ref, z_ref = filter_step(filt, zi0, x)
    for block in (1, 7, 1000):
        zi = zi0
        parts = []
        for start in range(0, len(x), block):
            y, zi = filter_step(filt, zi, x[start:start + block])
            parts.append(y)
        assert np.array_equal(np.concatenate(parts), y_ref)
        assert np.array_equal(zi, z_ref)


def test_filter_step_matches_the_transfer_function() -> None:
    # The complementary realisation is H itself: agree with sosfilt(sos) to rounding.
    rng = np.random.default_rng(7)
    x = rng.standard_normal((3000, 3))
    for cfg, sensor in DISTINCT:
        filt = dlpf_design(cfg, sensor)
        y, _ = filter_step(filt, np.zeros(filt.state_shape), x)
        y_ref = signal.sosfilt(np.array(filt.sos), x, axis=0)
        np.testing.assert_allclose(y, y_ref, rtol=0.0, atol=1e-11)


def test_empty_block_and_no_mutation() -> None:
    filt = dlpf_design(3, "gyro")
    zi = filter_steady_state(filt, np.array([1.0, 2.0, 3.0]))
    zi_copy = zi.copy()
    x = np.ones((5, 3))
    x_copy = x.copy()
    y, zf = filter_step(filt, zi, np.empty((0, 3)))
    assert y.shape == (0, 3) and np.array_equal(zf, zi) and zf is not zi
    filter_step(filt, zi, x)
    assert np.array_equal(zi, zi_copy) and np.array_equal(x, x_copy)


# --------------------------------------------------------------------------- noise


@pytest.mark.parametrize(("cfg", "sensor"), DISTINCT)
def test_enbw_equals_frequency_integral(cfg: int, sensor: Sensor) -> None:
    # Parseval: ENBW = integral over [0, fs/2] of |H|^2; midpoint rule on 2^18 points is
    # exact to ~1e-9 for these smooth responses.
    filt = dlpf_design(cfg, sensor)
    n = 2**18
    f = (np.arange(n) + 0.5) * (filt.fs_hz / 2) / n
    _, h = signal.sosfreqz(filt.sos, worN=f, fs=filt.fs_hz)
    integral = float(np.sum(np.abs(h) ** 2)) * (filt.fs_hz / 2) / n
    assert noise_bandwidth_hz(filt) == pytest.approx(integral, rel=1e-6)


@pytest.mark.parametrize(("cfg", "sensor"), DISTINCT)
def test_white_noise_rms(cfg: int, sensor: Sensor) -> None:
    """Output RMS of white noise of density d is d sqrt(ENBW).

    Tolerance: the RMS estimate from N samples on 3 independent axes of a Gaussian process
    with normalised autocorrelation rho has relative standard error
    ``sqrt(sum_k rho[k]^2 / (2 * 3 N))``. N is chosen so that this is at most 0.5 % for
    every design (the resonant CFG 6 needs ~0.9 M samples); the 3 % bound is then 6 sigma
    (a false alarm about once in 1e9 runs), while the classic factor-of-sqrt(2) bugs (density
    vs Allan coefficient, one- vs two-sided density) are 41 % off.
    """
    filt = dlpf_design(cfg, sensor)
    fs = filt.fs_hz
    enbw = noise_bandwidth_hz(filt)
    # Autocorrelation of the output from the impulse response (zero-padded FFT).
    imp = np.zeros((2**14 if fs < 2000 else 2**12, 3))
    imp[0] = 1.0
    h, _ = filter_step(filt, np.zeros(filt.state_shape), imp)
    hh = np.fft.rfft(h[:, 0], 2 * len(h))
    ac = np.fft.irfft(np.abs(hh) ** 2)[: len(h)]
    rho2 = 1.0 + 2.0 * float(np.sum((ac[1:] / ac[0]) ** 2))
    n = max(100_000, int(math.ceil(rho2 / (2 * 3 * 0.005**2))))
    rel_se = math.sqrt(rho2 / (2 * 3 * n))
    assert rel_se <= 0.005

    density = 0.05  # unit/sqrt(Hz), one-sided
    settle = len(h)  # discard the start-up transient (impulse response has died out)
    rng = np.random.default_rng([cfg, len(sensor), 7])
    x = rng.standard_normal((n + settle, 3)) * (density * math.sqrt(fs / 2))
    y, _ = filter_step(filt, np.zeros(filt.state_shape), x)
    rms = float(np.sqrt(np.mean(y[settle:] ** 2)))
    assert rms / (density * math.sqrt(enbw)) == pytest.approx(1.0, abs=0.03)


# --------------------------------------------------------------------------- arguments


@pytest.mark.parametrize("bad", [-1, 8, 2.0, True, "3", None])
def test_bad_cfg_raises(bad: object) -> None:
    for fn in (gyro_internal_rate_hz, accel_internal_rate_hz):
        with pytest.raises(ValueError, match="dlpf_cfg"):
            fn(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dlpf_cfg"):
        dlpf_design(bad, "gyro")  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", ["mag", "Gyro", "", None, 0])
def test_bad_sensor_raises(bad: object) -> None:
    with pytest.raises(ValueError, match="sensor"):
        dlpf_design(3, bad)  # type: ignore[arg-type]


def test_numpy_integer_cfg_accepted() -> None:
    assert dlpf_design(np.int64(3), "gyro") is dlpf_design(3, "gyro")  # type: ignore[arg-type]


def test_bad_filter_arguments_raise() -> None:
    filt = dlpf_design(2, "accel")
    zi = np.zeros(filt.state_shape)
    with pytest.raises(ValueError, match="x must"):
        filter_step(filt, zi, np.zeros((10, 2)))
    with pytest.raises(ValueError, match="x must"):
        filter_step(filt, zi, np.zeros(10))
    with pytest.raises(ValueError, match="x must be finite"):
        filter_step(filt, zi, np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="zi must"):
        filter_step(filt, np.zeros((1, 2, 3)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="x0 must"):
        filter_steady_state(filt, np.zeros(2))
    with pytest.raises(ValueError, match="x0 must be finite"):
        filter_steady_state(filt, np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match="filt must"):
        noise_bandwidth_hz("not a filter")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="filt must"):
        filter_step(None, zi, np.zeros((1, 3)))  # type: ignore[arg-type]


def test_digital_filter_validates() -> None:
    good: dict[str, Any] = dict(sos=np.array([[0.25, 0.5, 0.25, 1.0, 0.0, 0.0]]), fs_hz=1000.0,
                bandwidth_hz=250.0, group_delay_s=1e-3)
    DigitalFilter(**good)
    bad_cases: list[tuple[dict[str, Any], str]] = [
        (dict(sos=np.zeros((1, 5))), "sos"),
        (dict(sos=np.array([[1.0, 0.0, 0.0, 2.0, 0.0, 0.0]])), "sos"),
        (dict(sos=np.array([[2.0, 0.0, 0.0, 1.0, 0.0, 0.0]])), "sos section 0"),
        (dict(sos=np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 1.5]])), "sos must be stable"),
        (dict(fs_hz=-1.0), "fs_hz"),
        (dict(bandwidth_hz=600.0), "bandwidth_hz"),
        (dict(group_delay_s=math.nan), "group_delay_s"),
    ]
    for change, name in bad_cases:
        with pytest.raises(ValueError, match=name):
            DigitalFilter(**{**good, **change})


def test_design_is_cached_and_read_only() -> None:
    filt = dlpf_design(4, "gyro")
    assert dlpf_design(4, "gyro") is filt
    with pytest.raises(ValueError):
        filt.sos[0, 0] = 0.0


def test_nothing_computed_at_import_and_no_web_imports() -> None:
    code = (
        "import sys, sim_core.chip.dlpf as d\n"
        "assert d._design_cached.cache_info().currsize == 0\n"
        "assert d._prototype_cached.cache_info().currsize == 0\n"
        "bad = {'fastapi', 'pydantic', 'starlette', 'service'} & set(sys.modules)\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
