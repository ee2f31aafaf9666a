"""The chip's output chain as a :class:`~sim_core.simulation.Sampler` (docs/chip.md, "The chain").

    analog signal + noise at the internal rate -> DLPF -> SMPLRT_DIV decimation ->
    (+ recorded noise at the output rate) -> ADC: range, LSB sensitivity, rounding,
    int16 saturation -> counts, and physical units decoded from the counts

MPU-6050 rates: gyro internal 8 kHz with DLPF_CFG 0/7, 1 kHz otherwise; accel 1 kHz; the
output rate is ``gyro_rate / (1 + SMPLRT_DIV)``; above 1 kHz the accel samples repeat (the
output takes the latest accel sample at or before each output instant). The MPU-9250's die
(an MPU-6500) runs the same chain with :class:`Mpu6500Settings`: its own DLPF table, gyro at
1 / 8 / 32 kHz, accel at 1 / 4 kHz (the chain asks its settings for filters and rates). Other chips use
their output data rate with ideal sampling (their filters are not emulated), and their own
ranges and sensitivities.

The chip's own clock may run fast or slow (``clock_error_ppm``): the world is sampled at
the true instants ``n / (fs (1 + e))`` while the samples keep their nominal index.

White noise (``white_noise="output"``; the default ``"auto"`` takes it where the chip keeps
at most one internal sample in :data:`OUTPUT_DRAW_MIN_DECIMATION`) does not enter at the
internal rate: the DLPF is linear and the noise is added after the error model, so the
filtered, decimated white noise is a Gaussian process of its own, drawn exactly (in
distribution, aliasing included) at the kept samples from the filter's state-space form
(:func:`decimated_white_reference`; docs/adr/0007-output-rate-chain-noise.md). The motion, the
error model and the slow noise terms still pass the real filter at the internal rate.
``white_noise="internal"`` is the previous path (white drawn at the internal rate and
filtered with the rest), kept as the readable reference the output-rate path is tested against
and, under ``"auto"``, the one taken where few internal samples are dropped: there the
output-rate draw's per-sample recursion costs more than the vectorised filter (measured, one
process, 30 s runs: 141 against 81 ms at decimation 1, 67 against 59 at 8, 9 against 9 at 10,
49 against 54 at 80).

The motion (``motion_sampling="auto"``, the default): where the chain is linear, a node spacing
fits its decimation and the motion is analytic, the simulation evaluates the deterministic input
only at nodes (the white noise then at the outputs, at any decimation) and the chain filters the
cubic between them exactly (:meth:`Mpu6050Chain.digitise_nodes`,
sim_core/chip/nodes.py, docs/adr/0013-chain-motion-at-nodes.md); ``"internal"`` keeps every
internal sample (the reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache, cached_property, lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from sim_core.chip import chain_kernels, dlpf, mpu6500_dlpf, nodes
from sim_core.chip.nodes import NodeSignal
from sim_core.chip.spec import MPU6050, ChipSpec
from sim_core.normals import KeyedStream
from sim_core.numerics import discrete_lyapunov
from sim_core.simulation import DigitalOut, DirectSampling, SamplerWhite, add_output_noise

Array = NDArray[np.float64]
DEG = math.pi / 180.0
G0 = 9.80665  # the chip's "g" for LSB/g: standard gravity
MAX_CLOCK_ERROR_PPM = 50_000.0  # +/-5 %; the datasheet's +/-1 % fits well inside
WhiteNoise = Literal["auto", "output", "internal"]
MotionSampling = Literal["auto", "nodes", "internal"]
"""Where the chain's deterministic input (motion, error model, temperature) is evaluated:
``nodes`` every few internal samples with the DLPF's exact response to the cubic between them
(sim_core/chip/nodes.py, ADR 0013), ``internal`` at every internal sample (the reference),
``auto`` (the default) the node path where the simulation finds it within its error bound."""
OUTPUT_DRAW_MIN_DECIMATION = 16
"""``white_noise="auto"`` draws the white noise at the output samples (ADR 0007) when the chain
keeps one internal sample in at least this many (e.g. DLPF_CFG 0 at 100 Hz: 80), else at the
internal rate: alone, the output-rate draw measured 0.59x the internal one at decimation 1,
0.86 at 8, 0.96 at 10, 0.98-1.00 from 16 to 80 (bench/bench_chain_paths.py, ADR 0007 "Revised
(2026-12-17, second)"). Where the motion is taken at nodes (ADR 0013), the simulation draws it
at the outputs whatever the decimation: the two together measured 1.5x at 8 and 10."""
"""Where the chain's white noise is drawn: ``output`` at the kept samples, exact in
distribution (the default); ``internal``: at the internal rate, then filtered (the reference)."""


@dataclass(frozen=True, kw_only=True)
class Mpu6050Settings:
    """The register fields that shape the output: FS_SEL, AFS_SEL, DLPF_CFG, SMPLRT_DIV."""

    fs_sel: int = 0
    afs_sel: int = 0
    dlpf_cfg: int = 0
    smplrt_div: int = 0

    def __post_init__(self) -> None:
        for name, hi in (("fs_sel", 3), ("afs_sel", 3), ("dlpf_cfg", 7), ("smplrt_div", 255)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
                raise ValueError(f"{name} must be an integer in 0..{hi}, got {v!r}")

    @property
    def gyro_rate_hz(self) -> float:
        """The chain's internal rate, Hz: the gyro's (8 kHz at DLPF_CFG 0/7, else 1 kHz)."""
        return dlpf.gyro_internal_rate_hz(self.dlpf_cfg)

    @property
    def accel_rate_hz(self) -> float:
        """The accel's internal rate, Hz (1 kHz)."""
        return dlpf.accel_internal_rate_hz(self.dlpf_cfg)

    @property
    def decimation(self) -> int:
        """Internal gyro samples per output sample: 1 + SMPLRT_DIV."""
        return 1 + self.smplrt_div

    @property
    def output_rate_hz(self) -> float:
        """Sample rate = gyro output rate / (1 + SMPLRT_DIV)."""
        return self.gyro_rate_hz / (1 + self.smplrt_div)

    @property
    def gyro_filter(self) -> dlpf.DigitalFilter:
        return dlpf.dlpf_design(self.dlpf_cfg, "gyro")

    @property
    def accel_filter(self) -> dlpf.DigitalFilter:
        return dlpf.dlpf_design(self.dlpf_cfg, "accel")

    @property
    def gyro_datasheet(self) -> dlpf.DlpfSpec:
        """The datasheet row the gyro filter is designed from."""
        return dlpf.dlpf_datasheet(self.dlpf_cfg, "gyro")

    @property
    def accel_datasheet(self) -> dlpf.DlpfSpec:
        return dlpf.dlpf_datasheet(self.dlpf_cfg, "accel")


@dataclass(frozen=True, kw_only=True)
class Mpu6500Settings(Mpu6050Settings):
    """The MPU-6500 (MPU-9250) die's output fields: the MPU-6050's plus GYRO_CONFIG.FCHOICE_B
    (bits 1:0), ACCEL_CONFIG2.A_DLPF_CFG (bits 2:0) and ACCEL_FCHOICE_B (bit 3), with the
    MPU-6500's own DLPF table (:mod:`sim_core.chip.mpu6500_dlpf`).

    Rates: the gyro at 1, 8 or 32 kHz, the accel at 1 or 4 kHz; SMPLRT_DIV divides only with
    FCHOICE_B 0 and 0 < DLPF_CFG < 7, else the output runs at the gyro's internal rate. The
    chain keeps one internal rate with the accel at a whole fraction of it; where the accel
    (4 kHz) is faster than the gyro (1 kHz), the chain runs at 4 kHz and the gyro's row is
    designed at 4 kHz (the same -3 dB bandwidth and delay; only the gyro's aliasing of what
    lies above 500 Hz is not that of a 1 kHz filter), decimated by 4 (1 + SMPLRT_DIV).
    """

    fchoice_b: int = 0
    a_dlpf_cfg: int = 0
    accel_fchoice_b: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, hi in (("fchoice_b", 3), ("a_dlpf_cfg", 7), ("accel_fchoice_b", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
                raise ValueError(f"{name} must be an integer in 0..{hi}, got {v!r}")

    @property
    def _gyro_row(self) -> mpu6500_dlpf.Mpu6500Row:
        return mpu6500_dlpf.gyro_row(self.dlpf_cfg, self.fchoice_b)

    @property
    def _accel_row(self) -> mpu6500_dlpf.Mpu6500Row:
        return mpu6500_dlpf.accel_row(self.a_dlpf_cfg, self.accel_fchoice_b)

    @property
    def gyro_rate_hz(self) -> float:
        """The chain's internal rate, Hz: the gyro's, or the accel's where that is faster."""
        return max(self._gyro_row.fs_hz, self._accel_row.fs_hz)

    @property
    def accel_rate_hz(self) -> float:
        return self._accel_row.fs_hz

    @property
    def decimation(self) -> int:
        per_gyro = int(round(self.gyro_rate_hz / self._gyro_row.fs_hz))
        if mpu6500_dlpf.divider_applies(self.dlpf_cfg, self.fchoice_b):
            return per_gyro * (1 + self.smplrt_div)
        return per_gyro

    @property
    def output_rate_hz(self) -> float:
        """The gyro's internal rate / (1 + SMPLRT_DIV) where the divider applies, else the
        gyro's internal rate."""
        return self.gyro_rate_hz / self.decimation

    @property
    def gyro_filter(self) -> dlpf.DigitalFilter:
        row = self._gyro_row
        return dlpf.row_design(row.bandwidth_hz, row.delay_s, self.gyro_rate_hz)

    @property
    def accel_filter(self) -> dlpf.DigitalFilter:
        return mpu6500_dlpf.design(self._accel_row)

    @property
    def gyro_datasheet(self) -> dlpf.DlpfSpec:
        return dlpf.DlpfSpec(bandwidth_hz=self._gyro_row.bandwidth_hz, delay_s=self._gyro_row.delay_s)

    @property
    def accel_datasheet(self) -> dlpf.DlpfSpec:
        return dlpf.DlpfSpec(bandwidth_hz=self._accel_row.bandwidth_hz, delay_s=self._accel_row.delay_s)


def output_limits(step_lsb: int) -> tuple[int, int]:
    """The most negative and most positive register values that are multiples of ``step_lsb``."""
    return -(32768 // step_lsb) * step_lsb, (32767 // step_lsb) * step_lsb


def quantise(x_lsb: Array, step_lsb: int = 1) -> NDArray[np.int16]:
    """Output register: round to the nearest multiple of ``step_lsb`` counts (ties to even)
    and saturate at the int16 limits (the multiples of the step nearest -32768 and 32767).

    Rounding, not truncation: the shipped recording cannot tell them apart (they differ by a
    constant offset, which a measured bias absorbs), and rounding keeps the mean of the
    counts equal to the mean of the signal, so a bias measured from counts is reproduced
    (docs/chip.md, "Output step"). The error is uniform, of variance ``step_lsb^2 / 12``.
    """
    lo, hi = output_limits(step_lsb)
    y = np.rint(x_lsb) if step_lsb == 1 else np.rint(x_lsb / step_lsb) * step_lsb
    # np.clip's bits by two ufuncs in place (np.clip's Python layer was ~5 us per call, 3 per block)
    np.minimum(np.maximum(y, lo, out=y), hi, out=y)
    return y.astype(np.int16)


SaturationMode = Literal["output", "front_end"]
MAX_FRONT_END_LIMIT_FS = 16.0  # the front end's limit as a multiple of the full-scale range


@dataclass(frozen=True, kw_only=True)
class Saturation:
    """Where the chain clips a signal beyond full scale (docs/chip.md, "Saturation").

    ``"output"``: only the output register saturates (int16, after the DLPF): the MPU-6050 as
    measured. ``"front_end"``: the analog signal (with its noise) is also clipped before the
    DLPF at ``front_end_limit_fs`` times the full-scale range, so the filter's ringing
    starts from the clipped level; the register still saturates at int16.
    """

    mode: SaturationMode = "output"
    front_end_limit_fs: float = 1.0

    def __post_init__(self) -> None:
        if self.mode not in ("output", "front_end"):
            raise ValueError(f"saturation mode must be 'output' or 'front_end', got {self.mode!r}")
        lim = self.front_end_limit_fs
        if isinstance(lim, bool) or not (isinstance(lim, int | float) and math.isfinite(lim)
                                         and 0.0 < lim <= MAX_FRONT_END_LIMIT_FS):
            raise ValueError(f"front_end_limit_fs must be in (0, {MAX_FRONT_END_LIMIT_FS:g}], got {lim!r}")


def front_end_clip(
    saturation: Saturation, gyro_rad_s: Array, accel_m_s2: Array, gyro_fs_rad_s: float,
    accel_fs_m_s2: float,
) -> tuple[Array, Array]:
    """The analog front end: ``(N, 3)`` signals clipped at ``front_end_limit_fs`` times the
    full-scale ranges (rad/s, m/s^2) in mode ``"front_end"``, unchanged in mode ``"output"``."""
    if saturation.mode == "output":
        return gyro_rad_s, accel_m_s2
    k = saturation.front_end_limit_fs
    return (np.clip(gyro_rad_s, -k * gyro_fs_rad_s, k * gyro_fs_rad_s),
            np.clip(accel_m_s2, -k * accel_fs_m_s2, k * accel_fs_m_s2))


def filter_then_keep(
    filters: tuple[dlpf.DigitalFilter | None, dlpf.DigitalFilter | None], state: Any,
    gyro: Array, accel: Array, decimation: int,
) -> tuple[Array, Array, tuple[Array | None, Array | None]]:
    """A chain with one filter per sensor at a common internal rate (the ICM-42688-P's and the
    table chains): each sensor through its filter (``None``: none; a filter starts settled on
    its first input sample when ``state`` has none for it), then every ``decimation``-th
    sample kept. Returns (gyro, accel) at the output rate and the filters' new state."""
    outs: list[Array] = []
    new_state: list[Array | None] = []
    for i, (filt, x) in enumerate(zip(filters, (gyro, accel), strict=True)):
        if filt is None:
            outs.append(x)
            new_state.append(None)
            continue
        zi = dlpf.filter_steady_state(filt, x[0]) if state is None or state[i] is None else state[i]
        y, z = dlpf.filter_step(filt, zi, x)
        outs.append(y)
        new_state.append(z)
    k = np.arange(gyro.shape[0] // decimation) * decimation
    return outs[0][k], outs[1][k], (new_state[0], new_state[1])


@lru_cache(maxsize=32)
def kept_samples(n_gyro: int, decimation: int,
                 accel_ratio: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The internal gyro and accel samples a block of ``n_gyro`` gyro samples keeps: every
    ``decimation``-th gyro sample and the accel sample at that instant (``Mpu6050Chain.decimate``).
    Shared by every block of that length: only read (writable, the type the kernels compiled for)."""
    k = np.arange(n_gyro // decimation, dtype=np.int64) * decimation
    return k, k // accel_ratio


def adc(
    spec: ChipSpec,
    gyro_rad_s: Array,
    accel_m_s2: Array,
    gyro_add_rad_s: Array | None,
    accel_add_m_s2: Array | None,
    temp_degc: Array,
    gyro_lsb_per_rad_s: float,
    accel_lsb_per_m_s2: float,
    *,
    compiled: bool = False,
) -> DigitalOut:
    """Output-rate signals (plus any recorded noise) to counts, and back to SI from the counts.
    ``compiled`` (and 1-LSB output steps): both sensors in one pass of
    ``chain_kernels.adc_counts``, the same arithmetic (the node path, ADR 0013)."""
    g, a = add_output_noise(gyro_rad_s, accel_m_s2, gyro_add_rad_s, accel_add_m_s2)
    if compiled and spec.gyro_output_step_lsb == 1 and spec.accel_output_step_lsb == 1 and g.shape == a.shape:
        lo, hi = output_limits(1)
        g_lsb, a_lsb = np.empty_like(g), np.empty_like(a)
        gc, ac = np.empty(g.shape, dtype=np.int16), np.empty(a.shape, dtype=np.int16)
        g_si, a_si = np.empty_like(g), np.empty_like(a)
        chain_kernels.adc_counts(g, a, gyro_lsb_per_rad_s, accel_lsb_per_m_s2, float(lo), float(hi),
                                 g_lsb, a_lsb, gc, ac, g_si, a_si)
        tc = quantise(spec.temp_counts(temp_degc))
        return DigitalOut(gyro_rad_s=g_si, accel_m_s2=a_si, gyro_counts=gc, accel_counts=ac, temp_counts=tc,
                          gyro_pre_adc_lsb=g_lsb, accel_pre_adc_lsb=a_lsb)
    g_lsb, a_lsb = g * gyro_lsb_per_rad_s, a * accel_lsb_per_m_s2
    gc, ac = quantise(g_lsb, spec.gyro_output_step_lsb), quantise(a_lsb, spec.accel_output_step_lsb)
    tc = quantise(spec.temp_counts(temp_degc))
    return DigitalOut(gyro_rad_s=gc / gyro_lsb_per_rad_s, accel_m_s2=ac / accel_lsb_per_m_s2,
                      gyro_counts=gc, accel_counts=ac, temp_counts=tc,
                      gyro_pre_adc_lsb=g_lsb, accel_pre_adc_lsb=a_lsb)


@dataclass(frozen=True, kw_only=True)
class Mpu6050Chain:
    """The MPU-6050 digital chain for fixed settings, as a sampler of the simulation."""

    settings: Mpu6050Settings = field(default_factory=Mpu6050Settings)
    clock_error_ppm: float = 0.0
    spec: ChipSpec = MPU6050
    white_noise: WhiteNoise = "auto"
    saturation: Saturation = field(default_factory=Saturation)
    motion_sampling: MotionSampling = "auto"

    def __post_init__(self) -> None:
        e = self.clock_error_ppm
        if not (math.isfinite(e) and abs(e) <= MAX_CLOCK_ERROR_PPM):
            raise ValueError(f"clock_error_ppm must be within +/-{MAX_CLOCK_ERROR_PPM:g}, got {e!r}")
        if self.white_noise not in ("auto", "output", "internal"):
            raise ValueError(f"white_noise must be 'auto', 'output' or 'internal', got {self.white_noise!r}")
        if self.motion_sampling not in ("auto", "nodes", "internal"):
            raise ValueError(
                f"motion_sampling must be 'auto', 'nodes' or 'internal', got {self.motion_sampling!r}")

    @property
    def white_noise_in_sampler(self) -> bool:
        """True: the simulation adds no white noise at the internal rate; :meth:`digitise`
        draws it, filtered and decimated, from the generators it is given. Never with a
        front-end clip: clipping signal plus noise before the DLPF is not linear, so the noise
        must be there, at the internal rate, to be clipped with it (ADR 0007's draw needs a
        linear path). ``"auto"``: where the chain keeps one internal sample in at least
        :data:`OUTPUT_DRAW_MIN_DECIMATION` (and, decided by the simulation, wherever the motion
        is taken at nodes: :attr:`output_white_allowed`, ADR 0013)."""
        if self.saturation.mode != "output" or self.white_noise == "internal":
            return False
        return self.white_noise == "output" or self.decimation >= OUTPUT_DRAW_MIN_DECIMATION

    @property
    def output_white_allowed(self) -> bool:
        """Whether the white noise may be drawn at the output samples (the chain is linear:
        no front-end clip, and ``white_noise`` is not "internal"): the node path's condition
        (ADR 0013), which then draws it there at any decimation."""
        return self.saturation.mode == "output" and self.white_noise != "internal"

    @property
    def gyro_rate_hz(self) -> float:
        return self.settings.gyro_rate_hz

    @cached_property  # per block on the node path: the settings' lookups cost ~us each
    def accel_ratio(self) -> int:
        return int(round(self.settings.gyro_rate_hz / self.settings.accel_rate_hz))

    @property
    def decimation(self) -> int:
        return self.settings.decimation

    @property
    def clock_scale(self) -> float:
        return 1.0 + self.clock_error_ppm * 1e-6

    @property
    def white_bandwidths_hz(self) -> tuple[float | None, float | None]:
        return (None, None)

    @cached_property
    def gyro_filter(self) -> dlpf.DigitalFilter:
        return self.settings.gyro_filter

    @cached_property
    def accel_filter(self) -> dlpf.DigitalFilter:
        return self.settings.accel_filter

    @cached_property
    def gyro_lsb_per_rad_s(self) -> float:
        return self.spec.gyro_lsb(self.settings.fs_sel) / DEG

    @cached_property
    def accel_lsb_per_m_s2(self) -> float:
        return self.spec.accel_lsb(self.settings.afs_sel) / G0

    def front_end(self, gyro_rad_s: Array, accel_m_s2: Array) -> tuple[Array, Array]:
        """:func:`front_end_clip` at this chip's full-scale ranges (FS_SEL, AFS_SEL)."""
        return front_end_clip(self.saturation, gyro_rad_s, accel_m_s2,
                              self.spec.gyro_ranges_dps[self.settings.fs_sel] * DEG,
                              self.spec.accel_ranges_g[self.settings.afs_sel] * G0)

    def initial_state(self) -> None:
        """Filters start settled on the first input sample (set on the first block)."""
        return None

    def filter_blocks(
        self, state: Any, gyro_rad_s: Array, accel_m_s2: Array
    ) -> tuple[Array, Array, Any]:
        """DLPF both sensors at their internal rates; returns (gyro, accel, state)."""
        gf, af = self.gyro_filter, self.accel_filter
        if state is None:
            state = (dlpf.filter_steady_state(gf, gyro_rad_s[0]),
                     dlpf.filter_steady_state(af, accel_m_s2[0]))
        g, gz = dlpf.filter_step(gf, state[0], gyro_rad_s)
        a, az = dlpf.filter_step(af, state[1], accel_m_s2)
        return g, a, (gz, az)

    def filter_decimate_compiled(
        self, state: Any, gyro_rad_s: Array, accel_m_s2: Array
    ) -> tuple[Array, Array, Any]:
        """:meth:`filter_blocks` then :meth:`decimate` in one compiled pass per sensor
        (sim_core.kernels.sos_filter_keep): only the output samples are written."""
        from sim_core import kernels

        if state is None:
            state = (dlpf.filter_steady_state(self.gyro_filter, gyro_rad_s[0]),
                     dlpf.filter_steady_state(self.accel_filter, accel_m_s2[0]))
        k_gyro, k_accel = kept_samples(gyro_rad_s.shape[0], self.decimation, self.accel_ratio)
        outs, new_state = [], []
        for (sos, stage_end, complement), zi, x, keep in zip(
                self._realisations, state, (gyro_rad_s, accel_m_s2), (k_gyro, k_accel), strict=True):
            z = np.array(zi, dtype=np.float64)  # a copy: the kernel updates it in place
            y = np.empty((keep.shape[0], 3))
            kernels.sos_filter_keep(np.ascontiguousarray(x), z, sos, stage_end, complement, keep, y)
            outs.append(y)
            new_state.append(z)
        return outs[0], outs[1], (new_state[0], new_state[1])

    @cached_property
    def _realisations(self) -> tuple[tuple[Array, NDArray[np.int64], NDArray[np.bool_]], ...]:
        """(gyro, accel) :func:`dlpf.realisation`: the same every block."""
        return dlpf.realisation(self.gyro_filter), dlpf.realisation(self.accel_filter)

    def decimate(self, gyro: Array, accel: Array) -> tuple[Array, Array]:
        """Output samples: every D-th gyro sample and the latest accel sample at that instant."""
        d, r = self.decimation, self.accel_ratio
        n_out = gyro.shape[0] // d
        k = np.arange(n_out) * d
        return gyro[k], accel[k // r]

    def output_white(
        self, state: Any, white: SamplerWhite, n_gyro: int, *, compiled: bool
    ) -> tuple[Array | None, Array | None, Any]:
        """The filtered white noise at the output samples of a block of ``n_gyro`` internal
        gyro samples: (gyro (B, 3) or None, accel (B, 3) or None, state).

        ``state``: the two filters' noise states ((n, 3) each), None on the first block
        (then drawn stationary from the block's own generators, before the block's draws).
        """
        plans = self._white_plans.get(n_gyro)
        if plans is None:  # once per block length (a run has one or two): the kept samples' events
            d, r = self.decimation, self.accel_ratio
            k = np.arange(n_gyro // d, dtype=np.int64) * d
            plans = (_white_plan(self.gyro_filter, k.tobytes(), n_gyro),
                     _white_plan(self.accel_filter, (k // r).tobytes(), n_gyro // r))
            self._white_plans[n_gyro] = plans
        outs: list[Array | None] = []
        new_state: list[Array | None] = []
        for i, (filt, rng, sigma) in enumerate(((self.gyro_filter, white.gyro_rng, white.gyro_sigma),
                                                (self.accel_filter, white.accel_rng, white.accel_sigma))):
            if not sigma.any():
                outs.append(None)
                new_state.append(None)
                continue
            s = None if state is None else state[i]
            y, s = _decimated_white_planned(filt, plans[i], sigma, s, rng, compiled=compiled)
            outs.append(y)
            new_state.append(s)
        return outs[0], outs[1], (new_state[0], new_state[1])

    @cached_property
    def _white_plans(self) -> dict[int, tuple[Any, Any]]:
        """:meth:`output_white`'s event plans by block length (internal gyro samples)."""
        return {}

    def digitise(
        self,
        state: Any,
        gyro_rad_s: Array,
        accel_m_s2: Array,
        gyro_add_rad_s: Array | None,
        accel_add_m_s2: Array | None,
        temp_degc: Array,
        *,
        compiled: bool = False,
        white: SamplerWhite | None = None,
    ) -> tuple[DigitalOut, Any]:
        """State: ``(gyro filter, accel filter)``, plus ``(gyro, accel)`` noise states when
        the white noise is drawn here (``white`` given)."""
        filt_state = None if state is None else state[:2]
        gyro_rad_s, accel_m_s2 = self.front_end(gyro_rad_s, accel_m_s2)
        if compiled:
            g, a, filt_state = self.filter_decimate_compiled(filt_state, gyro_rad_s, accel_m_s2)
        else:
            g, a, filt_state = self.filter_blocks(filt_state, gyro_rad_s, accel_m_s2)
            g, a = self.decimate(g, a)
        g, a, new_state = self._add_white(state, filt_state, g, a, white, gyro_rad_s.shape[0], compiled)
        return adc(self.spec, g, a, gyro_add_rad_s, accel_add_m_s2, temp_degc,
                   self.gyro_lsb_per_rad_s, self.accel_lsb_per_m_s2, compiled=compiled), new_state

    def _add_white(self, state: Any, filt_state: Any, g: Array, a: Array, white: SamplerWhite | None,
                   n_gyro: int, compiled: bool) -> tuple[Array, Array, Any]:
        """The output-rate white noise added to the filtered outputs ``g``, ``a`` of a block of
        ``n_gyro`` internal gyro samples when it is drawn here (``white`` given), and the
        block's new state: the filters' (``filt_state``), then the noise states (``state[2:]``,
        none on the first block)."""
        if white is None:
            return g, a, filt_state
        noise_state = None if state is None or len(state) < 4 else state[2:]
        gn, an, noise_state = self.output_white(noise_state, white, n_gyro, compiled=compiled)
        return (g if gn is None else g + gn), (a if an is None else a + an), (*filt_state, *noise_state)

    def digitise_nodes(
        self, state: Any, gyro: NodeSignal, accel: NodeSignal, spacing: int, gyro_add_rad_s: Array | None,
        accel_add_m_s2: Array | None, temp_degc: Array, *, white: SamplerWhite | None, compiled: bool,
    ) -> tuple[DigitalOut, Any]:
        """:meth:`digitise` for the node path (sim_core/chip/nodes.py, ADR 0013): each sensor's
        node signal through its filter's exact interval response, ``spacing`` internal gyro
        samples per node (``spacing / accel_ratio`` accel samples), then the output-rate white
        noise and the ADC as :meth:`digitise`. State: the two filters' state-space states
        (:func:`nodes.node_filter`'s pairs), then the noise states."""
        d, r = self.decimation, self.accel_ratio
        filt_state = None if state is None else state[:2]
        outs: list[Array] = []
        new_state: list[Any] = []
        for i, (filt, sig, k) in enumerate(((self.gyro_filter, gyro, 1), (self.accel_filter, accel, r))):
            prior = None if filt_state is None else filt_state[i]
            y, s = nodes.node_filter(filt, sig, spacing // k, d // k, prior)
            outs.append(y)
            new_state.append(s)
        g, a, out_state = self._add_white(state, tuple(new_state), outs[0], outs[1], white,
                                          gyro.exact.shape[0] * spacing, compiled)
        return adc(self.spec, g, a, gyro_add_rad_s, accel_add_m_s2, temp_degc,
                   self.gyro_lsb_per_rad_s, self.accel_lsb_per_m_s2, compiled=compiled), out_state


FAST_PATH_MAX_CORRELATION = 0.05


def decimated_noise_correlation(settings: Mpu6050Settings) -> tuple[float, float]:
    """Correlation coefficient of successive *output* samples of filtered white noise.

    (gyro, accel): ``sum h[n] h[n + D] / sum h[n]^2`` for each sensor's DLPF impulse response
    at its internal rate and its decimation to the output rate (accel: the output period in
    accel samples; 0 when accel samples repeat, which the fast path does not model).
    """
    out = []
    for filt in (settings.gyro_filter, settings.accel_filter):
        lag = filt.fs_hz / settings.output_rate_hz
        if lag < 1.0 - 1e-9:
            out.append(1.0)  # accel faster than its internal rate: held samples
            continue
        n = 8192
        impulse = np.zeros((n, 3))
        impulse[0] = 1.0
        h, _ = dlpf.filter_step(filt, np.zeros(filt.state_shape), impulse)
        h = h[:, 0]
        k = int(round(lag))
        out.append(float(np.dot(h[:-k], h[k:]) / np.dot(h, h)))
    return out[0], out[1]


@dataclass(frozen=True, kw_only=True)
class Mpu6050FastChain(DirectSampling):
    """The statistically equivalent fast path of :class:`Mpu6050Chain`.

    White noise is drawn directly at the output rate with the RMS it has after the DLPF,
    ``N_d sqrt(ENBW)`` (aliasing of the whole filtered band included), instead of at the
    internal rate and then filtered and decimated. That is the same Gaussian process when
    successive output samples of filtered noise are uncorrelated, which is checked: the
    correlation at the decimation lag must be below ``FAST_PATH_MAX_CORRELATION`` (e.g.
    DLPF_CFG 0 at 100 Hz: gyro 8 kHz / 80, accel 1 kHz / 10). The motion is sampled at the
    output instants without the DLPF's delay and attenuation: exact for motion far below the
    filter's bandwidth (the full chain is exact for any motion). Slow noise terms pass the
    filter unchanged and are drawn at the output rate in both paths.
    """

    settings: Mpu6050Settings = field(default_factory=Mpu6050Settings)
    clock_error_ppm: float = 0.0
    spec: ChipSpec = MPU6050
    saturation: Saturation = field(default_factory=Saturation)

    _full: Mpu6050Chain = field(init=False, repr=False, compare=False)
    _bandwidths: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # the full chain it stands for (validates the settings), and its noise bandwidths, once:
        # digitise runs per block and the bandwidths need a Lyapunov solve
        full = Mpu6050Chain(settings=self.settings, clock_error_ppm=self.clock_error_ppm, spec=self.spec,
                            saturation=self.saturation)
        object.__setattr__(self, "_full", full)
        object.__setattr__(self, "_bandwidths", (dlpf.noise_bandwidth_hz(full.gyro_filter),
                                                 dlpf.noise_bandwidth_hz(full.accel_filter)))
        rho = decimated_noise_correlation(self.settings)
        if max(abs(r) for r in rho) > FAST_PATH_MAX_CORRELATION:
            raise ValueError(
                f"the fast path needs uncorrelated output noise, but at DLPF_CFG "
                f"{self.settings.dlpf_cfg} and SMPLRT_DIV {self.settings.smplrt_div} successive "
                f"samples correlate by {rho[0]:.2f} (gyro) / {rho[1]:.2f} (accel); use the full chain"
            )

    @property
    def gyro_rate_hz(self) -> float:
        return self.settings.output_rate_hz

    @property
    def white_bandwidths_hz(self) -> tuple[float | None, float | None]:
        return self._bandwidths

    def digitise(
        self,
        state: None,
        gyro_rad_s: Array,
        accel_m_s2: Array,
        gyro_add_rad_s: Array | None,
        accel_add_m_s2: Array | None,
        temp_degc: Array,
        *,
        compiled: bool = False,
        white: SamplerWhite | None = None,
    ) -> tuple[DigitalOut, None]:
        full = self._full
        gyro_rad_s, accel_m_s2 = full.front_end(gyro_rad_s, accel_m_s2)  # no filter: clip, then ADC
        return adc(self.spec, gyro_rad_s, accel_m_s2, gyro_add_rad_s, accel_add_m_s2, temp_degc,
                   full.gyro_lsb_per_rad_s, full.accel_lsb_per_m_s2), None


# --------------------------------------------------------------------------- output-rate white noise
#
# docs/adr/0007-output-rate-chain-noise.md. White noise w (sigma per sample, internal rate)
# through the filter's designed sections, state-space (A, B, C, D) (dlpf.noise_state_space):
#     s[i+1] = A s[i] + B w[i],   y[i] = C s[i] + D w[i].
# Only y at the kept internal samples u_0 = 0 < u_1 < ... is wanted. From a kept sample u to
# the next event u + g (the next kept sample or the block end), exactly:
#     y[u] = C s[u] + D w[u],   s[u + g] = A^g s[u] + sum_{j<g} A^(g-1-j) B w[u+j],
# where w[u] enters both: e = (D w[u], state increment) is Gaussian with covariance
#     sigma^2 [[D^2, D v^T], [D v, v v^T + Q_(g-1)]],  v = A^(g-1) B,  Q_m = sum_{j<m} A^j B B^T A^jT,
# independent between events. Its lower-triangular root, output first, makes the output's
# own part |D| sigma z_0 independent of g: a short last block's draws (a prefix of the full
# block's) give its samples exactly. The first block starts stationary: s ~ N(0, sigma^2 P),
# P = A P A^T + B B^T.


def psd_cholesky(s: Array) -> Array:
    """Lower-triangular ``L`` with ``L L^T = s`` for a symmetric positive semi-definite ``s``
    (k, k); a zero pivot (rank deficiency, e.g. a gap of one sample) gives a zero column."""
    k = s.shape[0]
    low = np.zeros((k, k))
    tol = 1e-13 * max(float(np.max(np.abs(np.diag(s)))), 1e-300)
    for j in range(k):  # per matrix row (k <= 3), not per sample
        d = s[j, j] - float(low[j, :j] @ low[j, :j])
        if d <= tol:
            continue
        low[j, j] = math.sqrt(d)
        for i in range(j + 1, k):
            low[i, j] = (s[i, j] - float(low[i, :j] @ low[j, :j])) / low[j, j]
    return low


def white_noise_model(dlpf_cfg: int, sensor: dlpf.Sensor) -> tuple[Array, Array, Array, float, Array]:
    """``(A, B, C, D, P_root)`` of the filtered white noise of the MPU-6050's ``sensor`` at
    ``dlpf_cfg``: :func:`white_noise_model_of` its DLPF."""
    return white_noise_model_of(dlpf.dlpf_design(dlpf_cfg, sensor))


@cache
def white_noise_model_of(filt: dlpf.DigitalFilter) -> tuple[Array, Array, Array, float, Array]:
    """``(A, B, C, D, P_root)`` of white noise through ``filt`` (a cached design, so the
    cache keys on the object): the noise state space and a root of the stationary state
    covariance for unit sigma."""
    a, b, c, d = dlpf.noise_state_space(filt)
    # sim_core.numerics: no scipy.linalg import (~0.15-0.4 s of a short run's start-up; ADR 0004)
    p = discrete_lyapunov(a, np.outer(b, b))
    return a, b, c, d, psd_cholesky(0.5 * (p + p.T))


def white_gap_model(dlpf_cfg: int, sensor: dlpf.Sensor, gap: int) -> tuple[Array, Array]:
    """:func:`white_gap_model_of` the MPU-6050's DLPF of ``sensor`` at ``dlpf_cfg``."""
    return white_gap_model_of(dlpf.dlpf_design(dlpf_cfg, sensor), gap)


@cache
def white_gap_model_of(filt: dlpf.DigitalFilter, gap: int) -> tuple[Array, Array]:
    """``(A^gap (n, n), root (n + 1, n + 1))`` of one event ``gap`` internal samples before
    the next (unit sigma; see the comment above)."""
    if gap < 1:
        raise ValueError(f"gap must be >= 1, got {gap}")
    a, b, _, d, _ = white_noise_model_of(filt)
    n = a.shape[0]
    q = np.zeros((n, n))
    ab = b.copy()  # A^j B
    for _ in range(gap - 1):  # per internal sample of the gap, once per (filter, gap): cached
        q += np.outer(ab, ab)
        ab = a @ ab
    v = ab  # A^(gap-1) B
    cov = np.zeros((n + 1, n + 1))
    cov[0, 0] = d * d
    cov[0, 1:] = cov[1:, 0] = d * v
    cov[1:, 1:] = np.outer(v, v) + q
    return np.linalg.matrix_power(a, gap), psd_cholesky(cov)


def white_events(keep: NDArray[np.int64], n_internal: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Distinct kept samples of a block: ``(inverse (B,), gaps (E,))`` with ``keep = u[inverse]``
    and ``gaps[m]`` the distance from ``u[m]`` to the next one (the last: to ``n_internal``).
    ``keep`` (B,) non-decreasing, starting at 0."""
    u, inverse = np.unique(keep, return_inverse=True)
    if u.shape[0] == 0 or u[0] != 0 or u[-1] >= n_internal:
        raise ValueError("kept samples must start at 0 and stay inside the block")
    return inverse.astype(np.int64), np.diff(np.append(u, n_internal)).astype(np.int64)


def decimated_white_reference(z: Array, kind: NDArray[np.int64], phi: Array, root: Array, c: Array,
                              sigma: Array, state: Array) -> tuple[Array, Array]:
    """The numpy statement of :func:`sim_core.chip.chain_kernels.decimated_white`: the noise
    at each event (E, 3) and the state (n, 3) after the block.

    ``e_m = sigma R[kind[m]] z_m``; ``y_m = C s_m + e_m[0]``; ``s_{m+1} = Phi[kind[m]] s_m +
    e_m[1:]``. The recursion is an inclusive scan of affine maps (Hillis-Steele, log2(E)
    vectorised steps): ``(M, v)`` then ``(M', v')`` compose to ``(M' M, M' v + v')``.
    """
    e = np.einsum("mrq,mqj->mrj", root[kind], z) * sigma  # (E, n + 1, 3)
    mats, vecs = phi[kind].copy(), e[:, 1:, :].copy()  # step m: s_{m+1} = mats[m] s_m + vecs[m]
    off = 1
    while off < mats.shape[0]:
        vecs[off:] = np.einsum("mrq,mqj->mrj", mats[off:], vecs[:-off]) + vecs[off:]
        mats[off:] = np.einsum("mrq,mqp->mrp", mats[off:], mats[:-off])
        off *= 2
    # s_0 = state; s_{m+1} = mats[m] s_0 + vecs[m]
    after = np.einsum("mrq,qj->mrj", mats, state) + vecs
    s = np.concatenate([state[None], after[:-1]], axis=0)
    y = np.einsum("r,mrj->mj", c, s) + e[:, 0, :]
    return y, after[-1].copy()


@lru_cache(maxsize=64)
def _white_plan(filt: dlpf.DigitalFilter, keep: bytes, n_internal: int
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], Array, Array]:
    """The events of a block's kept samples (``keep``: the int64 array's bytes) and their gap
    models: ``(inverse, kind, phi, root)`` (:func:`white_events`, :func:`white_gap_model_of`).
    Cached: every full block of a run has the same kept samples (it was ~40 % of a node-path
    block's time, measured, ADR 0013)."""
    inverse, gaps = white_events(np.frombuffer(keep, dtype=np.int64), n_internal)
    classes, kind = np.unique(gaps, return_inverse=True)
    models = [white_gap_model_of(filt, int(g)) for g in classes]
    # shared by every block of a run and only read; left writable so the kernel keeps the
    # signature kernels.warm() compiles (a read-only array is another numba specialisation)
    return inverse, kind.astype(np.int64), np.stack([m[0] for m in models]), np.stack([m[1] for m in models])


def decimated_white(
    dlpf_cfg: int, sensor: dlpf.Sensor, keep: NDArray[np.int64], n_internal: int, sigma: Array,
    state: Array | None, rng: np.random.Generator | KeyedStream, *, compiled: bool,
) -> tuple[Array, Array]:
    """:func:`decimated_white_of` the MPU-6050's DLPF of ``sensor`` at ``dlpf_cfg``."""
    return decimated_white_of(dlpf.dlpf_design(dlpf_cfg, sensor), keep, n_internal, sigma, state, rng,
                              compiled=compiled)


def decimated_white_of(
    filt: dlpf.DigitalFilter, keep: NDArray[np.int64], n_internal: int, sigma: Array,
    state: Array | None, rng: np.random.Generator | KeyedStream, *, compiled: bool,
) -> tuple[Array, Array]:
    """White noise through ``filt`` (B, 3) at the kept internal samples ``keep`` of a
    block of ``n_internal`` samples, white sigma ``sigma`` (3,) per internal sample, and the
    noise state after the block. ``state`` None: the first block, drawn stationary first.

    Draws from ``rng``: the initial state (n, 3) on the first block, then (E, n + 1, 3),
    E the distinct kept samples, in time order (so a shorter block's draws are a prefix).
    """
    keep = np.ascontiguousarray(keep, dtype=np.int64)
    return _decimated_white_planned(filt, _white_plan(filt, keep.tobytes(), n_internal), sigma, state, rng,
                                    compiled=compiled)


def _decimated_white_planned(
    filt: dlpf.DigitalFilter, plan: tuple[NDArray[np.int64], NDArray[np.int64], Array, Array], sigma: Array,
    state: Array | None, rng: np.random.Generator | KeyedStream, *, compiled: bool,
) -> tuple[Array, Array]:
    """:func:`decimated_white_of` with the block's events already planned (:func:`_white_plan`)."""
    a, _, c, _, p_root = white_noise_model_of(filt)
    n = a.shape[0]
    if state is None:
        state = (p_root @ rng.standard_normal((n, 3))) * sigma
    inverse, kind, phi, root = plan
    z = rng.standard_normal((kind.shape[0], n + 1, 3))
    if compiled:
        s = np.array(state, dtype=np.float64)  # a copy: the kernel updates it in place
        y = np.empty((kind.shape[0], 3))
        chain_kernels.decimated_white(z, kind, phi, root, c, sigma, s, y)
    else:
        y, s = decimated_white_reference(z, kind, phi, root, c, sigma, np.asarray(state, dtype=np.float64))
    return (y if inverse.shape[0] == kind.shape[0] else y[inverse]), s
