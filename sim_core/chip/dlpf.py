"""The MPU-6050 digital low-pass filter (DLPF_CFG, CONFIG register 0x1A bits 2:0).

docs/chip.md, "The chain": noise and signal enter at the sensor's *internal* rate, pass this filter,
and only then are decimated. The datasheet (register map RM-MPU-6000A-00 rev 4.2, register
26) gives per DLPF_CFG a -3 dB bandwidth and a delay for each sensor; this module designs a
filter per (sensor, DLPF_CFG) whose -3 dB bandwidth and low-frequency (DC) group delay both
reproduce that table. ``docs/dlpf.md`` has the derivation, the table and the plot.

Filter family: one second-order section, the bilinear transform (no pre-warping of the
section itself) of the analog prototype

    H(s) = 1 / ((s / w0)^2 + 2 zeta s / w0 + 1),

followed by an integer delay of ``D`` samples. Two facts make the parameter solve small:

* the bilinear transform maps the analog magnitude exactly, with frequency warped as
  ``W = 2 fs tan(pi f / fs)``, so the digital -3 dB point is ``B`` iff the analog one is
  ``W_c = 2 fs tan(pi B / fs)``; the analog -3 dB point is ``w0 r(zeta)`` with
  ``r(zeta)^2 = 1 - 2 zeta^2 + sqrt((1 - 2 zeta^2)^2 + 1)``;
* the bilinear transform preserves the group delay at DC (``dW/dw = fs`` at ``f = 0``), and
  the prototype's DC group delay is ``2 zeta / w0``.

So the DC delay times ``W_c`` is ``P(zeta) = 2 zeta r(zeta)``, whatever ``w0``. ``P`` rises
from 0 to its maximum sqrt(2) at zeta = 1/sqrt(2) (Butterworth) and falls back to 1 as
zeta -> infinity (the second pole leaves, a first-order filter remains). For a datasheet pair
(B, tau): take the smallest ``D >= 0`` with ``(tau - D / fs) W_c <= sqrt(2)``, then solve
``P(zeta) = (tau - D / fs) W_c`` for zeta by bracketing (bisection, sim_core.numerics):

* target >= 1: the branch zeta >= 1/sqrt(2), gain never above 1 (no peaking);
* target < 1: only the branch zeta < 1/sqrt(2) reaches it, with a resonant peak. This is
  the case for DLPF_CFG 5 and 6, and it is forced by the table, not by the family: for a
  causal filter whose gain never exceeds 1 and falls at least 20 dB/decade above B, Bode's
  gain-phase relation bounds the DC delay below by about ``0.857 / (2 pi B)``, and the
  datasheet asks for 0.58-0.87 of ``1 / (2 pi B)``.

Exception: accel DLPF_CFG 0 asks for 260 Hz with 0 ms delay. A causal filter whose gain
never exceeds 1 has a strictly positive DC group delay (same relation), so no such filter
exists. We match the bandwidth and take the smallest delay of the family without peaking:
the zeta -> infinity limit, a first-order bilinear low-pass (0.47 ms at 1 kHz).

DLPF_CFG 7 is "reserved" in the datasheet; it is treated as DLPF_CFG 0 for both sensors
(gyro at 8 kHz, the rate the datasheet gives for 0 and 7).

Coefficients are second-order sections in scipy's ``sos`` layout, ``(n_sections, 6)`` rows
``[b0, b1, b2, 1, a1, a2]``: the designed section first, then ``D`` delay samples as
sections ``[0, 0, 1, 1, 0, 0]`` (two samples) or ``[0, 1, 0, 1, 0, 0]`` (one).
:func:`filter_step` runs the designed section in complementary form, ``y = x - G x`` with
``G = 1 - H = (1 - z^-1) Q(z) / A(z)`` (same transfer function), so that a constant input
passes bit for bit; its state ``zi`` has shape ``filt.state_shape``, ``(k, 2, 3)`` for
time-major ``(N, 3)`` input, and belongs to :func:`filter_step` alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim_core.numerics import bisect_root, discrete_lyapunov

Array = NDArray[np.float64]
Sensor = Literal["gyro", "accel"]

_SQRT2 = math.sqrt(2.0)
_ZETA_BUTTERWORTH = 1.0 / _SQRT2
MIN_RESONANT_PRODUCT = 0.5
"""The least delay product ``P(zeta)`` solved on the resonant branch (zeta ~ 0.17, a peak near
10 dB): just below the MPU-6050 table's least (0.584 at DLPF_CFG 6, 8.4 dB). A row asking for
less takes the near-Nyquist rule of :func:`solve_prototype` instead of a sharper resonance."""

# RM-MPU-6000A-00 rev 4.2, register 26 (CONFIG): DLPF_CFG -> (bandwidth Hz, delay ms).
# DLPF_CFG 7 is reserved; it maps to 0 (see _effective_cfg).
_ACCEL_TABLE: dict[int, tuple[float, float]] = {
    0: (260.0, 0.0),
    1: (184.0, 2.0),
    2: (94.0, 3.0),
    3: (44.0, 4.9),
    4: (21.0, 8.5),
    5: (10.0, 13.8),
    6: (5.0, 19.0),
}
_GYRO_TABLE: dict[int, tuple[float, float]] = {
    0: (256.0, 0.98),
    1: (188.0, 1.9),
    2: (98.0, 2.8),
    3: (42.0, 4.8),
    4: (20.0, 8.3),
    5: (10.0, 13.4),
    6: (5.0, 18.6),
}


# --------------------------------------------------------------------------- validation


def _check_cfg(dlpf_cfg: object) -> int:
    """``dlpf_cfg`` as an int in 0..7, or ValueError naming it."""
    if isinstance(dlpf_cfg, bool) or not isinstance(dlpf_cfg, int | np.integer):
        raise ValueError(f"dlpf_cfg must be an integer 0..7, got {dlpf_cfg!r}")
    cfg = int(dlpf_cfg)
    if not 0 <= cfg <= 7:
        raise ValueError(f"dlpf_cfg must be an integer 0..7 (CONFIG bits 2:0), got {cfg}")
    return cfg


def _check_sensor(sensor: object) -> Sensor:
    """``sensor`` as 'gyro' or 'accel', or ValueError naming it."""
    if isinstance(sensor, str) and sensor == "gyro":
        return "gyro"
    if isinstance(sensor, str) and sensor == "accel":
        return "accel"
    raise ValueError(f"sensor must be 'gyro' or 'accel', got {sensor!r}")


def _effective_cfg(cfg: int) -> int:
    """DLPF_CFG 7 (reserved) behaves as 0: same 8 kHz gyro rate, same filter."""
    return 0 if cfg == 7 else cfg


# --------------------------------------------------------------------------- rates, table


def gyro_internal_rate_hz(dlpf_cfg: int) -> float:
    """Gyro internal sample rate, Hz: 8000.0 for DLPF_CFG 0 or 7, else 1000.0 (datasheet)."""
    cfg = _check_cfg(dlpf_cfg)
    return 8000.0 if cfg in (0, 7) else 1000.0


def accel_internal_rate_hz(dlpf_cfg: int) -> float:
    """Accelerometer internal sample rate, Hz: 1000.0 for every DLPF_CFG (datasheet)."""
    _check_cfg(dlpf_cfg)
    return 1000.0


def internal_rate_hz(dlpf_cfg: int, sensor: Sensor) -> float:
    """Internal sample rate, Hz, of ``sensor`` ('gyro' or 'accel') at ``dlpf_cfg``."""
    s = _check_sensor(sensor)
    return gyro_internal_rate_hz(dlpf_cfg) if s == "gyro" else accel_internal_rate_hz(dlpf_cfg)


@dataclass(frozen=True, kw_only=True)
class DlpfSpec:
    """One datasheet row: -3 dB bandwidth (Hz) and delay (s) of a sensor at a DLPF_CFG."""

    bandwidth_hz: float
    delay_s: float


def dlpf_datasheet(dlpf_cfg: int, sensor: Sensor) -> DlpfSpec:
    """The datasheet bandwidth and delay for ``sensor`` at ``dlpf_cfg`` (7 reads as 0)."""
    cfg = _effective_cfg(_check_cfg(dlpf_cfg))
    s = _check_sensor(sensor)
    bw_hz, delay_ms = (_GYRO_TABLE if s == "gyro" else _ACCEL_TABLE)[cfg]
    return DlpfSpec(bandwidth_hz=bw_hz, delay_s=delay_ms * 1e-3)


# --------------------------------------------------------------------------- the solve


def _r_of_zeta(zeta: float) -> float:
    """Analog -3 dB frequency over w0 of ``1/((s/w0)^2 + 2 zeta s/w0 + 1)``.

    ``r^2 = u + sqrt(u^2 + 1)``, ``u = 1 - 2 zeta^2``; for u < 0 written as
    ``1 / (sqrt(u^2 + 1) - u)`` to avoid cancellation at large zeta.
    """
    u = 1.0 - 2.0 * zeta * zeta
    s = math.hypot(u, 1.0)
    r2 = u + s if u >= 0.0 else 1.0 / (s - u)
    return math.sqrt(r2)


def _delay_product(zeta: float) -> float:
    """``P(zeta)`` = DC group delay times the analog -3 dB angular frequency: ``2 zeta r``."""
    return 2.0 * zeta * _r_of_zeta(zeta)


@dataclass(frozen=True, kw_only=True)
class DlpfPrototype:
    """The solved parameters of one design.

    ``fs_hz``: rate the filter runs at. ``prewarped_bandwidth_hz``: analog -3 dB frequency
    ``W_c / (2 pi)``, Hz. ``zeta``: damping (``math.inf`` = first-order section).
    ``natural_hz``: ``w0 / (2 pi)`` of the prototype, Hz (``prewarped_bandwidth_hz`` when
    first-order). ``delay_samples``: integer delay ``D`` after the section.
    """

    fs_hz: float
    prewarped_bandwidth_hz: float
    zeta: float
    natural_hz: float
    delay_samples: int

    @property
    def peaking(self) -> bool:
        """True when the gain rises above 1 (zeta < 1/sqrt(2))."""
        return self.zeta < _ZETA_BUTTERWORTH


def dlpf_prototype(dlpf_cfg: int, sensor: Sensor) -> DlpfPrototype:
    """Solve the design parameters for ``sensor`` ('gyro' or 'accel') at ``dlpf_cfg`` 0..7.

    See the module docstring for the family and the solve. Raises ValueError naming
    ``dlpf_cfg`` or ``sensor``.
    """
    cfg = _effective_cfg(_check_cfg(dlpf_cfg))
    return _prototype_cached(cfg, _check_sensor(sensor))


@cache
def _prototype_cached(cfg: int, sensor: Sensor) -> DlpfPrototype:
    spec = dlpf_datasheet(cfg, sensor)
    return solve_prototype(spec.bandwidth_hz, spec.delay_s, internal_rate_hz(cfg, sensor))


def _check_row(bandwidth_hz: object, delay_s: object, fs_hz: object) -> tuple[float, float, float]:
    """A datasheet row as floats, or ValueError naming the argument."""
    vals = []
    for name, v in (("bandwidth_hz", bandwidth_hz), ("delay_s", delay_s), ("fs_hz", fs_hz)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
        vals.append(float(v))
    bw, delay, fs = vals
    if not fs > 0.0:
        raise ValueError(f"fs_hz must be > 0, got {fs!r}")
    if not 0.0 < bw < fs / 2.0:
        raise ValueError(f"bandwidth_hz must be in (0, fs_hz / 2 = {fs / 2.0:g}), got {bw!r}")
    if delay < 0.0:
        raise ValueError(f"delay_s must be >= 0, got {delay!r}")
    return bw, delay, fs


def solve_prototype(bandwidth_hz: float, delay_s: float, fs_hz: float) -> DlpfPrototype:
    """Solve the design parameters for one datasheet row: -3 dB ``bandwidth_hz`` (Hz) and
    ``delay_s`` (s) of a filter running at ``fs_hz`` (Hz).

    The module docstring's family and solve, for any chip's table (the MPU-6050's rows go
    through it too). ``delay_s`` 0 takes the least-delay non-peaking member (first order).
    Raises ValueError naming the argument.
    """
    bw_hz, delay, fs_hz = _check_row(bandwidth_hz, delay_s, fs_hz)
    # Bilinear frequency warping: digital B <-> analog W_c (module docstring).
    w_c = 2.0 * fs_hz * math.tan(math.pi * bw_hz / fs_hz)
    prewarped_hz = w_c / (2.0 * math.pi)
    if delay <= 0.0:
        # The accel CFG 0 exception: no causal, non-peaking filter has zero delay; take the
        # least-delay non-peaking member, zeta -> infinity (first order, delay 1 / W_c).
        return DlpfPrototype(fs_hz=fs_hz, prewarped_bandwidth_hz=prewarped_hz,
                             zeta=math.inf, natural_hz=prewarped_hz, delay_samples=0)
    # Smallest integer delay that leaves the section a reachable product (<= sqrt(2)).
    delay_samples = max(0, math.ceil(fs_hz * (delay - _SQRT2 / w_c) - 1e-9))
    target = (delay - delay_samples / fs_hz) * w_c
    if target < MIN_RESONANT_PRODUCT:
        # The near-Nyquist exception (MPU-6500 rows such as 3600 Hz at 8 kHz, 1046 Hz at
        # 4 kHz): one sample (1 / fs) is longer than the section's reach (sqrt(2) / W_c), and
        # the delay left after D samples is either negative or would need a resonance beyond
        # the MPU-6050's own (a product below MIN_RESONANT_PRODUCT). Take the nearer of the two
        # non-peaking ends around the delay: D - 1 samples and a Butterworth section, or D
        # and a first-order one. Never reached by the MPU-6050's table (its least product
        # is 0.584, gyro DLPF_CFG 6), so its designs are unchanged.
        low = (delay_samples - 1) / fs_hz + _SQRT2 / w_c
        high = delay_samples / fs_hz + 1.0 / w_c
        if delay_samples >= 1 and delay - low <= high - delay:
            return DlpfPrototype(fs_hz=fs_hz, prewarped_bandwidth_hz=prewarped_hz,
                                 zeta=_ZETA_BUTTERWORTH,
                                 natural_hz=prewarped_hz / _r_of_zeta(_ZETA_BUTTERWORTH),
                                 delay_samples=delay_samples - 1)
        return DlpfPrototype(fs_hz=fs_hz, prewarped_bandwidth_hz=prewarped_hz,
                             zeta=math.inf, natural_hz=prewarped_hz, delay_samples=delay_samples)
    if target >= _SQRT2 * (1.0 - 1e-12):
        zeta = _ZETA_BUTTERWORTH
    elif target > 1.0:
        # Non-peaking branch, P falls from sqrt(2) to 1 on [1/sqrt(2), inf).
        zeta = bisect_root(lambda z: _delay_product(z) - target, _ZETA_BUTTERWORTH, 1e6,
                      xtol=1e-14, rtol=1e-15)
    else:
        # Only the resonant branch reaches a product below 1 (P rises from 0 to sqrt(2)).
        zeta = bisect_root(lambda z: _delay_product(z) - target, 1e-9, _ZETA_BUTTERWORTH,
                      xtol=1e-14, rtol=1e-15)
    zeta = float(zeta)
    return DlpfPrototype(fs_hz=fs_hz, prewarped_bandwidth_hz=prewarped_hz, zeta=zeta,
                         natural_hz=prewarped_hz / _r_of_zeta(zeta),
                         delay_samples=delay_samples)


def _section_sos(proto: DlpfPrototype) -> Array:
    """The bilinear-transformed section of ``proto`` as one sos row (6,), unity DC gain.

    Bilinear transform ``s = 2 fs (1 - z^-1) / (1 + z^-1)``, ``c = 2 fs / w0``:
    second order ``a = [c^2 + 2 zeta c + 1, 2 (1 - c^2), c^2 - 2 zeta c + 1]``,
    ``b ~ [1, 2, 1]``; first order ``a = [1 + c, 1 - c]``, ``b ~ [1, 1]``. ``b`` is scaled to
    the *stored* ``sum(a)`` so that a constant passes through with unit gain to rounding.
    """
    c = 2.0 * proto.fs_hz / (2.0 * math.pi * proto.natural_hz)
    if math.isinf(proto.zeta):
        a1 = (1.0 - c) / (1.0 + c)
        g = (1.0 + a1) / 2.0
        return np.array([g, g, 0.0, 1.0, a1, 0.0])
    a0 = c * c + 2.0 * proto.zeta * c + 1.0
    a1 = 2.0 * (1.0 - c * c) / a0
    a2 = (c * c - 2.0 * proto.zeta * c + 1.0) / a0
    g = (1.0 + a1 + a2) / 4.0
    return np.array([g, 2.0 * g, g, 1.0, a1, a2])


def _delay_sos(delay_samples: int) -> Array:
    """``delay_samples`` pure delays as sos rows (k, 6): z^-2 sections, one z^-1 if odd."""
    rows = [[0.0, 0.0, 1.0, 1.0, 0.0, 0.0]] * (delay_samples // 2)
    if delay_samples % 2:
        rows.append([0.0, 1.0, 0.0, 1.0, 0.0, 0.0])
    return np.array(rows, dtype=np.float64).reshape(-1, 6)


# --------------------------------------------------------------------------- the filter


def _dc_gain(sos: Array) -> float:
    return float(np.prod(sos[:, 0:3].sum(axis=1) / sos[:, 3:6].sum(axis=1)))


def _dc_group_delay_s(sos: Array, fs_hz: float) -> float:
    """Group delay at f = 0, s: per section ``sum(n b_n)/sum(b_n) - sum(n a_n)/sum(a_n)``."""
    n = np.array([0.0, 1.0, 2.0])
    b, a = sos[:, 0:3], sos[:, 3:6]
    samples = (b @ n) / b.sum(axis=1) - (a @ n) / a.sum(axis=1)
    return float(samples.sum() / fs_hz)


def _magnitude_sq(sos: Array, fs_hz: float, f_hz: float) -> float:
    z1 = np.exp(-2j * math.pi * f_hz / fs_hz)
    powers = np.array([1.0, z1, z1 * z1])
    h = np.prod((sos[:, 0:3] @ powers) / (sos[:, 3:6] @ powers))
    return float(abs(h) ** 2)


def _measured_bandwidth_hz(sos: Array, fs_hz: float) -> float:
    """-3 dB frequency, Hz: the root of ``|H|^2 = |H(0)|^2 / 2`` on (0, fs/2).

    For this family it is unique: the gain starts at 1, may rise to one peak, then falls
    monotonically to 0 at fs/2 (the bilinear zeros sit at z = -1).
    """
    half = 0.5 * _dc_gain(sos) ** 2
    return float(bisect_root(lambda f: _magnitude_sq(sos, fs_hz, f) - half,
                        1e-9 * fs_hz, 0.5 * fs_hz, xtol=1e-12, rtol=1e-15))


_DIFFERENCE_ROW = (1.0, -1.0, 0.0, 1.0, 0.0, 0.0)  # 1 - z^-1, exact in floating point


def _is_delay_row(row: Array) -> bool:
    """A pure delay section: ``b`` one of [1,0,0], [0,1,0], [0,0,1] and ``a = [1, 0, 0]``."""
    b = row[0:3]
    return bool(row[4] == 0.0 and row[5] == 0.0 and np.sort(b).tolist() == [0.0, 0.0, 1.0])


def _complement_sos(row: Array) -> Array:
    """Sections (2, 6) of ``G = 1 - H`` for a unity-DC section ``H = B / A``.

    ``A - B = (1 - z^-1)(q0 + q1 z^-1) + r`` by synthetic division, ``q0 = c0``,
    ``q1 = c0 + c1`` with ``c = a - b``; the remainder ``r = A(1) - B(1)`` (zero up to
    rounding) is dropped, so the realised ``1 - G`` has unity DC gain by construction.
    """
    c = row[3:6] - row[0:3]
    q0, q1 = c[0], c[0] + c[1]
    return np.array([_DIFFERENCE_ROW, [q0, q1, 0.0, 1.0, row[4], row[5]]])


@dataclass(frozen=True, kw_only=True)
class _Stage:
    """One realisation stage: ``y = u - sosfilt(sos, u)`` if ``complement`` else
    ``y = sosfilt(sos, u)``."""

    sos: Array
    complement: bool


@dataclass(frozen=True, kw_only=True, eq=False)
class DigitalFilter:
    """A designed DLPF: coefficients and the figures measured from them.

    ``sos``: (n_sections, 6) float64, the transfer function as scipy second-order-section
    rows ``[b0, b1, b2, 1, a1, a2]``, read-only; every section is either a pure delay or has
    unity DC gain. Use it for analysis (``scipy.signal.sosfreqz``, ``sosfilt`` on a writable
    copy); avoid ``scipy.signal.sos2tf``, which drops the leading zero of a delay section.
    ``fs_hz``: the rate it runs at, Hz. ``bandwidth_hz``: -3 dB frequency of this design, Hz
    (measured from its response). ``group_delay_s``: its group delay at f -> 0, s.

    :func:`filter_step` does not run ``sos`` as it stands: each non-delay section ``H`` runs
    as ``y = u - G u`` with ``G = (1 - z^-1) Q / A``, the same transfer function, in which a
    constant input is differenced to exactly 0, so constants pass bit for bit (plain direct
    form leaves up to ~1e-12 relative error at 5 Hz / 1 kHz, where ``1 + a1 + a2 ~ 1e-3``).
    Its state ``zi`` has shape :attr:`state_shape`.

    ``eq=False``: instances compare by identity (an array field has no single truth value).
    """

    sos: Array
    fs_hz: float
    bandwidth_hz: float
    group_delay_s: float
    _stages: tuple[_Stage, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        sos = np.array(self.sos, dtype=np.float64)  # a private copy
        if sos.ndim != 2 or sos.shape[0] < 1 or sos.shape[1] != 6:
            raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}")
        if not np.all(np.isfinite(sos)):
            raise ValueError("sos must be finite")
        if not np.all(sos[:, 3] == 1.0):
            raise ValueError(f"sos must have a0 == 1 in every section, got {sos[:, 3]}")
        # Stable: both roots of 1 + a1 z^-1 + a2 z^-2 inside the unit circle (Jury).
        a1, a2 = sos[:, 4], sos[:, 5]
        if not np.all((np.abs(a2) < 1.0) & (np.abs(a1) < 1.0 + a2)):
            raise ValueError("sos must be stable (every pole inside the unit circle)")
        stages = []
        for k, row in enumerate(sos):
            if _is_delay_row(row):
                stages.append(_Stage(sos=_readonly(row[None, :]), complement=False))
                continue
            gain = row[0:3].sum() / row[3:6].sum()
            if not abs(gain - 1.0) <= 1e-9:
                raise ValueError(
                    f"sos section {k} must be a pure delay or have unity DC gain, got {gain!r}"
                )
            stages.append(_Stage(sos=_readonly(_complement_sos(row)), complement=True))
        object.__setattr__(self, "sos", _readonly(sos))
        object.__setattr__(self, "_stages", tuple(stages))
        for name in ("fs_hz", "bandwidth_hz"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.bandwidth_hz > self.fs_hz / 2:
            raise ValueError(
                f"bandwidth_hz must not exceed fs_hz / 2 = {self.fs_hz / 2}, "
                f"got {self.bandwidth_hz}"
            )
        if not (isinstance(self.group_delay_s, int | float) and math.isfinite(self.group_delay_s)):
            raise ValueError(f"group_delay_s must be a finite number, got {self.group_delay_s!r}")

    @property
    def n_sections(self) -> int:
        """Rows of ``sos``."""
        return int(self.sos.shape[0])

    @property
    def state_shape(self) -> tuple[int, int, int]:
        """Shape of the :func:`filter_step` state ``zi``: (realisation sections, 2, 3)."""
        return (sum(st.sos.shape[0] for st in self._stages), 2, 3)


def _readonly(a: Array) -> Array:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def dlpf_design(dlpf_cfg: int, sensor: Sensor) -> DigitalFilter:
    """The DLPF of ``sensor`` ('gyro' or 'accel') at ``dlpf_cfg`` (0..7), at its internal rate.

    Matches the datasheet -3 dB bandwidth and delay (see the module docstring; accel CFG 0
    is the documented exception with 0.47 ms instead of 0 ms). Cached: the same object comes
    back for the same arguments, with a read-only ``sos``. Raises ValueError naming
    ``dlpf_cfg`` or ``sensor``.
    """
    cfg = _effective_cfg(_check_cfg(dlpf_cfg))
    return _design_cached(cfg, _check_sensor(sensor))


@cache
def _design_cached(cfg: int, sensor: Sensor) -> DigitalFilter:
    return _filter_of(_prototype_cached(cfg, sensor))


def row_design(bandwidth_hz: float, delay_s: float, fs_hz: float) -> DigitalFilter:
    """The filter of one datasheet row (any chip's table): -3 dB ``bandwidth_hz`` (Hz) and
    ``delay_s`` (s) at ``fs_hz`` (Hz), designed as :func:`dlpf_design` designs the
    MPU-6050's (:func:`solve_prototype`). Cached: the same object for the same row."""
    return _row_design_cached(*_check_row(bandwidth_hz, delay_s, fs_hz))


@cache
def _row_design_cached(bandwidth_hz: float, delay_s: float, fs_hz: float) -> DigitalFilter:
    return _filter_of(solve_prototype(bandwidth_hz, delay_s, fs_hz))


def _filter_of(proto: DlpfPrototype) -> DigitalFilter:
    sos = np.vstack([_section_sos(proto)[None, :], _delay_sos(proto.delay_samples)])
    return DigitalFilter(
        sos=sos,
        fs_hz=proto.fs_hz,
        bandwidth_hz=_measured_bandwidth_hz(sos, proto.fs_hz),
        group_delay_s=_dc_group_delay_s(sos, proto.fs_hz),
    )


def _check_filter(filt: object) -> DigitalFilter:
    if not isinstance(filt, DigitalFilter):
        raise ValueError(f"filt must be a DigitalFilter, got {type(filt).__name__}")
    return filt


def _sos_steady_state(sos: Array, u0: Array) -> tuple[Array, Array]:
    """sosfilt state (k, 2, 3) of ``sos`` after the constant (3,) input ``u0``, and its output.

    Transposed direct form II, per section with input ``u`` and output ``y = g u``
    (``g`` its DC gain): ``z1 = b2 u - a2 y``, ``z0 = b1 u - a1 y + z1``.
    """
    zi = np.empty((sos.shape[0], 2, 3))
    u = u0
    for k, (b0, b1, b2, _a0, a1, a2) in enumerate(sos):  # per section, not per sample
        y = (b0 + b1 + b2) / (1.0 + a1 + a2) * u
        zi[k, 1] = b2 * u - a2 * y
        zi[k, 0] = b1 * u - a1 * y + zi[k, 1]
        u = y
    return zi, u


def filter_steady_state(filt: DigitalFilter, x0: ArrayLike) -> Array:
    """State ``zi`` (``filt.state_shape``) of ``filt`` after the constant input ``x0`` forever.

    ``x0``: (3,) finite, any unit. Filtering the same constant from this state returns it
    exactly (every stage has unity DC gain by construction).
    """
    f = _check_filter(filt)
    x = np.asarray(x0)
    if x.shape != (3,) or x.dtype.kind not in "fiu":
        raise ValueError(f"x0 must be a real array of shape (3,), got shape {x.shape}")
    x = x.astype(np.float64)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be finite, got {x}")
    parts = []
    for st in f._stages:  # per stage, not per sample
        zi, _ = _sos_steady_state(st.sos, x)
        parts.append(zi)  # a complement stage outputs x - 0 = x; a delay stage x
    return np.concatenate(parts, axis=0)


def filter_step(filt: DigitalFilter, zi: ArrayLike, x: ArrayLike) -> tuple[Array, Array]:
    """Filter one block: ``x`` (N, 3) at ``filt.fs_hz`` -> ``(y (N, 3), new zi)``.

    ``zi``: state of shape ``filt.state_shape``, from :func:`filter_steady_state`, zeros
    (a filter at rest), or the previous call; it is this function's own layout, not
    ``sosfilt(filt.sos)``'s. Units pass through. Running a stream block by block gives the
    same samples, bit for bit, as one call on the concatenation (scipy ``sosfilt`` with
    carried state). Neither argument is modified.
    """
    f = _check_filter(filt)
    xa = np.asarray(x)
    if xa.ndim != 2 or xa.shape[1] != 3 or xa.dtype.kind not in "fiu":
        raise ValueError(f"x must be a real array of shape (N, 3), got shape {xa.shape}")
    xa = xa.astype(np.float64, copy=False)
    if not np.all(np.isfinite(xa)):
        raise ValueError("x must be finite (a NaN or inf would poison the filter state)")
    za = np.asarray(zi)
    if za.shape != f.state_shape or za.dtype.kind not in "fiu":
        raise ValueError(
            f"zi must be a real array of shape {f.state_shape}, got shape {za.shape}"
        )
    za = za.astype(np.float64)  # a copy: the caller's state is never touched
    if not np.all(np.isfinite(za)):
        raise ValueError("zi must be finite")
    if xa.shape[0] == 0:
        return np.empty((0, 3)), za
    from scipy.signal import sosfilt  # lazily: importing scipy.signal costs ~1 s of start-up

    u = xa
    new_states = []
    i = 0
    for st in f._stages:  # one vectorised sosfilt per stage (1-2 stages)
        k = st.sos.shape[0]
        # sosfilt's Cython core needs a writable sos; ours are read-only (cached).
        out, zf = sosfilt(np.array(st.sos), u, axis=0, zi=za[i:i + k])
        u = u - out if st.complement else out
        new_states.append(zf)
        i += k
    return np.asarray(u, dtype=np.float64), np.concatenate(new_states, axis=0)


def realisation(filt: DigitalFilter) -> tuple[Array, NDArray[np.int64], NDArray[np.bool_]]:
    """The sections :func:`filter_step` runs, for a compiled kernel: ``sos`` (S, 6) of all
    stages, the end row of each stage, and whether each stage is a complement ``u - G u``."""
    f = _check_filter(filt)
    sos = np.concatenate([st.sos for st in f._stages], axis=0)
    ends = np.cumsum([st.sos.shape[0] for st in f._stages]).astype(np.int64)
    return sos, ends, np.array([st.complement for st in f._stages], dtype=np.bool_)


def _state_space(sos: Array) -> tuple[Array, Array, Array, float]:
    """State-space ``(A, B, C, D)`` of the cascade, transposed direct form II per section.

    Section ``[b0, b1, b2, 1, a1, a2]``: ``A = [[-a1, 1], [-a2, 0]]``,
    ``B = [b1 - a1 b0, b2 - a2 b0]``, ``C = [1, 0]``, ``D = b0``; sections chain as
    ``u_k+1 = y_k``. Built here because ``scipy.signal.sos2tf`` drops a leading zero of the
    product numerator, which loses a pure delay section.
    """
    n = 2 * sos.shape[0]
    a_ss = np.zeros((n, n))
    b_ss = np.zeros(n)
    c_ss = np.zeros(n)  # output row of the cascade so far
    d_ss = 1.0
    for k, (b0, b1, b2, _a0, a1, a2) in enumerate(sos):  # per section, not per sample
        i = 2 * k
        a_ss[i:i + 2, i:i + 2] = [[-a1, 1.0], [-a2, 0.0]]
        bk = np.array([b1 - a1 * b0, b2 - a2 * b0])
        # This section's input is the previous output c_ss x + d_ss u.
        a_ss[i:i + 2, :i] += np.outer(bk, c_ss[:i])
        b_ss[i:i + 2] = bk * d_ss
        c_ss = b0 * c_ss
        c_ss[i] += 1.0
        d_ss = b0 * d_ss
    return a_ss, b_ss, c_ss, float(d_ss)


def state_space(filt: DigitalFilter) -> tuple[Array, Array, Array, float]:
    """State-space ``(A (n, n), B (n,), C (n,), D)`` of the whole filter, pure delays included
    (2 states per section): ``s[i+1] = A s[i] + B x[i]``, ``y[i] = C s[i] + D x[i]``, the
    transfer function of ``filt.sos`` (the chain's node path, sim_core/chip/nodes.py)."""
    return _state_space(_check_filter(filt).sos)


def noise_bandwidth_hz(filt: DigitalFilter) -> float:
    """Equivalent noise bandwidth (one-sided), Hz, normalised to the DC gain.

    White input of one-sided density ``d`` (unit/sqrt(Hz)), i.e. samples of sigma
    ``d sqrt(fs / 2)``, leaves with RMS ``d sqrt(ENBW)``. ``ENBW = fs/2 sum(h[n]^2) / H(0)^2``;
    ``sum(h^2) = D^2 + C P C^T`` from the state-space form, ``P = A P A^T + B B^T``
    (discrete Lyapunov equation), so no impulse response is truncated.
    """
    f = _check_filter(filt)
    a_ss, b_ss, c_ss, d_ss = _state_space(f.sos)
    p = discrete_lyapunov(a_ss, np.outer(b_ss, b_ss))
    energy = d_ss * d_ss + float(c_ss @ p @ c_ss)
    return 0.5 * f.fs_hz * energy / _dc_gain(f.sos) ** 2


def noise_state_space(filt: DigitalFilter) -> tuple[Array, Array, Array, float]:
    """Minimal state-space ``(A (n, n), B (n,), C (n,), D)`` of ``filt`` without its pure
    delays, for noise that enters the filter (docs/adr/0007-output-rate-chain-noise.md).

    A pure delay shifts a stationary process in time and leaves its distribution unchanged,
    so filtered white noise (independent of everything else in the chain) needs only the
    designed sections: ``n`` is 2 per second-order section, 1 for a first-order one (accel
    DLPF_CFG 0), whose unused state would make the innovation covariance singular.
    """
    f = _check_filter(filt)
    rows = np.array([r for r in f.sos if not _is_delay_row(r)])
    a_ss, b_ss, c_ss, d_ss = _state_space(rows)
    if rows.shape[0] == 1 and rows[0, 2] == 0.0 and rows[0, 5] == 0.0:  # first order
        return a_ss[:1, :1].copy(), b_ss[:1].copy(), c_ss[:1].copy(), d_ss
    return a_ss, b_ss, c_ss, d_ss
