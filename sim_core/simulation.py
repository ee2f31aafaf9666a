"""The simulation: a config and a seed in, fixed-size blocks of samples out.

Pipeline per block (docs/chip.md, "The chain"):

    motion -> kinematics -> ideal signals (sensor frame) -> error model + synthetic noise at
    the internal rate -> sampler (ideal sampling, or the chip's DLPF, decimation, ADC) with
    recorded noise added at the output rate -> outputs

Blocks are always cut the same way (:func:`block_samples` output samples), whatever the
consumer asks for, and every random draw is keyed by ``(stream, block_index, seed)``; so a
batch, a stream, and any sequence of ``read(n)`` calls give the same samples bit for bit,
in this process or another. The last block of a run is computed only as far as the run
goes (rounded up to :func:`block_granule`): every stage is causal and each key's draws are
a prefix of the full block's, so it is the full block's beginning, bit for bit, and a run's
samples are the beginning of any longer run's (docs/adr/0001-blocks-and-randomness.md).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, fields
from dataclasses import fields as fields_of
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from sim_core import MODEL_VERSION
from sim_core import rotation as rot
from sim_core.environment import Environment
from sim_core.errors import ZERO3, AccelErrors, GyroErrors, apply_accel_errors, apply_gyro_errors
from sim_core.ideal import Mounting, ideal_signals
from sim_core.magnetometer import Magnetometer, field_in_sensor
from sim_core.magnetometer import measure as measure_mag
from sim_core.motion import EulerProfileLaw, Kinematics, Motion
from sim_core.noise import AccelNoise, GyroNoise, NoiseGenerator, NoiseRecording
from sim_core.normals import KeyedStream, block_key
from sim_core.profiles import Profile
from sim_core.temperature import ConstantTemperature, TemperatureProfile

Array = NDArray[np.float64]
Engine = Literal["compiled", "numpy"]
"""``compiled``: the numba kernels of :mod:`sim_core.kernels` (the default);
``numpy``: the readable reference path the kernels are tested against."""

FINE_BLOCK_TARGET = 2048  # internal samples per generation block, about (ADR 0001, "Revised": measured)
FINE_BLOCK_MAX = 40_960  # internal samples a decimating block holds at most, where it can (ADR 0007, 0013)


def block_samples(decimation: int) -> int:
    """Output samples per generation block for a sampler decimating by ``decimation``.

    Part of the reproducibility contract (the random keys are per block): a multiple of 512
    near ``FINE_BLOCK_TARGET / decimation``, at least 512, so every internal grid (gyro,
    accel at 1/8 of it, slow noise at 1/64) has whole samples in every block; except that a
    block of more than ``FINE_BLOCK_MAX`` internal samples (decimation > 80) is cut to the
    largest multiple of ``512 / gcd(512, decimation)`` (whole samples on every grid, still)
    within it: 512 outputs at DLPF_CFG 0 -> 100 Hz (40 960 internal samples; ADR 0013, "Revised").
    """
    base = max(512, (FINE_BLOCK_TARGET // decimation) // 512 * 512)
    if base * decimation <= FINE_BLOCK_MAX:
        return base
    unit = 512 // math.gcd(512, decimation)
    return max(unit, (FINE_BLOCK_MAX // decimation) // unit * unit)


def block_granule(decimation: int, accel_ratio: int) -> int:
    """Output samples a short last block is rounded up to: the fewest whose internal samples
    give whole slow-noise samples (64 per slow sample) on both internal grids, the gyro's
    and the accel's (``accel_ratio`` times coarser). ``block_samples(decimation)`` is a
    multiple of it for every sampler the core has (checked by ``Simulation``)."""
    fine = math.lcm(64 * accel_ratio, decimation)
    return fine // decimation


MAX_SEED = 2**63 - 1

FIELDS = ("t_s", "t_true_s", "q_nb", "euler_rad", "omega_true_rad_s", "f_true_m_s2", "temp_degc",
          "gyro_rad_s", "accel_m_s2", "gyro_counts", "accel_counts", "temp_counts",
          "a_n_m_s2", "v_n_m_s", "p_n_m", "mag_ut", "mag_true_ut", "mag_counts", "mag_hofl")
"""Every array a :class:`SampleBlock` can hold (``fields=`` of :class:`Simulation` and :func:`run`);
``t_s`` is always there. The counts exist only for a chip sampler (``None`` otherwise); the
navigation-frame velocity and position only for recorded positions; the magnetometer's
arrays only with a ``magnetometer`` and a field model (``Environment.magnetic_field_n_ut``)."""
DEFAULT_FIELDS = ("t_s", "gyro_rad_s", "accel_m_s2")
"""What a scenario's output holds by default (``output.fields = ["si"]``): time and the measured
gyro and accel. 56 bytes per sample in float64, 28 in float32."""


def check_fields(fields: Any) -> frozenset[str]:
    """``fields`` (names of :data:`FIELDS`) as a set, with ``t_s`` added; ValueError naming a bad one."""
    if isinstance(fields, str):
        raise ValueError(f"fields must be a sequence of names, got the string {fields!r}")
    got = frozenset(fields)
    bad = sorted(got - set(FIELDS))
    if bad:
        raise ValueError(f"fields: unknown {', '.join(map(repr, bad))}; known: {', '.join(FIELDS)}")
    return got | {"t_s"}

_STREAM_ACCEL = 100
_STREAM_GYRO = 200
_STREAM_MAG = 300
_STREAM_TURN_ON = 900
_STREAM_PLAYBACK = 950


@dataclass(frozen=True, kw_only=True)
class ImuModel:
    """Everything about the sensor that is not the chip's digital interface."""

    name: str = "custom"
    accel: AccelErrors = field(default_factory=AccelErrors)
    gyro: GyroErrors = field(default_factory=GyroErrors)
    accel_noise: AccelNoise = field(default_factory=AccelNoise)
    gyro_noise: GyroNoise = field(default_factory=GyroNoise)
    recording: NoiseRecording | None = None


@dataclass(frozen=True, kw_only=True)
class DigitalOut:
    """What a sampler returns for one block of output samples."""

    gyro_rad_s: Array
    accel_m_s2: Array
    gyro_counts: NDArray[np.int16] | None = None
    accel_counts: NDArray[np.int16] | None = None
    temp_counts: NDArray[np.int16] | None = None
    gyro_pre_adc_lsb: Array | None = None  # (B, 3) what the ADC rounded, in LSB (a chip only)
    accel_pre_adc_lsb: Array | None = None


@dataclass(frozen=True, kw_only=True)
class SamplerWhite:
    """The white noise of one block, for a sampler that draws it itself
    (``Sampler.white_noise_in_sampler``): per sensor the normals keyed for this block
    (the white stream of ADR 0001) and the per-sample sigma (3,) at the internal rate."""

    gyro_rng: KeyedStream
    accel_rng: KeyedStream
    gyro_sigma: Array
    accel_sigma: Array


class Sampler(Protocol):
    """How the analog signals become output samples (ideal sampling or a chip chain)."""

    @property
    def gyro_rate_hz(self) -> float: ...  # nominal internal gyro rate
    @property
    def accel_ratio(self) -> int: ...  # internal gyro samples per internal accel sample
    @property
    def decimation(self) -> int: ...  # internal gyro samples per output sample
    @property
    def clock_scale(self) -> float: ...  # true rate / nominal rate
    @property
    def white_bandwidths_hz(self) -> tuple[float | None, float | None]: ...
    # (gyro, accel): None = white noise up to the internal Nyquist rate; a number = the
    # equivalent noise bandwidth of a filter the noise is taken to have passed already
    @property
    def white_noise_in_sampler(self) -> bool: ...
    # True: no white noise is added at the internal rate; digitise draws it (``white``)

    def initial_state(self) -> Any: ...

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
        """Internal-rate analog gyro (Bf, 3) and accel (Bf / accel_ratio, 3) to B outputs.

        ``*_add`` (B, 3) are added at the output rate before quantisation (recorded noise);
        ``temp_degc`` (B,) is the die temperature at the output instants. ``compiled``: use
        the compiled kernels (sim_core.kernels) where the sampler has any. ``white``: given
        only to a sampler with ``white_noise_in_sampler``.
        """
        ...


class DirectSampling:
    """Shared parts of samplers that compute at their output rate (no internal rate, no
    decimation): subclasses give ``gyro_rate_hz`` and ``digitise``, and may have a
    ``clock_error_ppm`` field."""

    @property
    def accel_ratio(self) -> int:
        return 1

    @property
    def decimation(self) -> int:
        return 1

    @property
    def clock_scale(self) -> float:
        return 1.0 + float(getattr(self, "clock_error_ppm", 0.0)) * 1e-6

    @property
    def white_bandwidths_hz(self) -> tuple[float | None, float | None]:
        return (None, None)

    @property
    def white_noise_in_sampler(self) -> bool:
        return False

    def initial_state(self) -> None:
        return None


def add_output_noise(
    gyro_rad_s: Array, accel_m_s2: Array, gyro_add_rad_s: Array | None, accel_add_m_s2: Array | None
) -> tuple[Array, Array]:
    """Signals plus the recorded noise added at the output rate (when there is one)."""
    g = gyro_rad_s if gyro_add_rad_s is None else gyro_rad_s + gyro_add_rad_s
    a = accel_m_s2 if accel_add_m_s2 is None else accel_m_s2 + accel_add_m_s2
    return g, a


@dataclass(frozen=True, kw_only=True)
class IdealSampling(DirectSampling):
    """No chip: the analog signal is sampled at ``fs_hz``, noise white up to fs/2."""

    fs_hz: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fs_hz) and 0 < self.fs_hz <= 100_000):
            raise ValueError(f"fs_hz must be in (0, 100000], got {self.fs_hz!r}")

    @property
    def gyro_rate_hz(self) -> float:
        return self.fs_hz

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
        g, a = add_output_noise(gyro_rad_s, accel_m_s2, gyro_add_rad_s, accel_add_m_s2)
        return DigitalOut(gyro_rad_s=g, accel_m_s2=a), None


@dataclass(frozen=True, kw_only=True)
class SimulationConfig:
    """A whole scenario in core terms (SI units)."""

    duration_s: float
    sampling: Sampler
    imu: ImuModel = field(default_factory=ImuModel)
    motion: Motion = field(default_factory=Motion)
    environment: Environment = field(default_factory=Environment)
    mounting: Mounting = field(default_factory=Mounting)
    temperature: TemperatureProfile = field(default_factory=ConstantTemperature)
    magnetometer: Magnetometer | None = None  # a 9-axis part's (sim_core/magnetometer.py)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be > 0, got {self.duration_s!r}")
        if self.magnetometer is not None and self.environment.magnetic_field_n_ut is None:
            raise ValueError("a magnetometer needs a field model: environment.magnetic_field_n_ut is None")

    @property
    def output_rate_hz(self) -> float:
        """Nominal output sample rate."""
        return self.sampling.gyro_rate_hz / self.sampling.decimation

    @property
    def n_samples(self) -> int:
        """Output samples in ``duration_s`` (``floor(duration * rate)``, at least 1)."""
        return max(1, int(math.floor(self.duration_s * self.output_rate_hz + 1e-9)))


@dataclass(frozen=True, kw_only=True)
class SampleBlock:
    """Output samples ``index0 .. index0 + n - 1``; every array is time-major.

    ``t_s`` is the nominal time (sample index / nominal rate), ``t_true_s`` the time of the
    chip's own clock at which the world was sampled. Truth is in the sensor frame except the
    attitude, which is the body's (``q_nb``, Euler angles [heading, pitch, roll]). An array
    not among the simulation's ``fields`` is ``None`` (it was never computed).
    """

    index0: int
    t_s: Array
    t_true_s: Array | None = None
    q_nb: Array | None = None
    euler_rad: Array | None = None
    omega_true_rad_s: Array | None = None
    f_true_m_s2: Array | None = None
    temp_degc: Array | None = None
    gyro_rad_s: Array | None = None
    accel_m_s2: Array | None = None
    gyro_counts: NDArray[np.int16] | None = None
    accel_counts: NDArray[np.int16] | None = None
    temp_counts: NDArray[np.int16] | None = None
    # the chip's pre-ADC values in LSB (float, before rounding and saturation), kept only by a
    # Simulation(pre_adc=True): a register-level device's truth per read
    gyro_pre_adc_lsb: Array | None = None
    accel_pre_adc_lsb: Array | None = None
    # navigation-frame truth of the body origin (rotation centre): its acceleration always,
    # velocity and position where the motion defines them (recorded positions), else None
    a_n_m_s2: Array | None = None
    v_n_m_s: Array | None = None
    p_n_m: Array | None = None
    # a 9-axis part's magnetometer (sim_core/magnetometer.py): the reading and the true field
    # in the sensor frame (uT), the raw counts in the AK8963's axes and its overflow flag HOFL
    mag_ut: Array | None = None
    mag_true_ut: Array | None = None
    mag_counts: NDArray[np.int16] | None = None
    mag_hofl: NDArray[np.bool_] | None = None
    mag_pre_adc_ut: Array | None = None  # Simulation(pre_adc=True): the AK8963's ADC input, its axes

    @property
    def n(self) -> int:
        return int(self.t_s.shape[0])

    def slice(self, start: int, stop: int) -> SampleBlock:
        """Samples ``start:stop`` of this block (local indices)."""
        kw: dict[str, Any] = {}
        for name in _block_fields():  # fields() per call was most of a device's per-sample cost
            v = getattr(self, name)
            kw[name] = v[start:stop] if isinstance(v, np.ndarray) else v
        kw["index0"] = self.index0 + start
        return SampleBlock(**kw)

    @staticmethod
    def concatenate(blocks: list[SampleBlock]) -> SampleBlock:
        if not blocks:
            raise ValueError("blocks must not be empty")
        kw: dict[str, Any] = {"index0": blocks[0].index0}
        for f in fields(SampleBlock):
            if f.name == "index0":
                continue
            vals = [getattr(b, f.name) for b in blocks]
            kw[f.name] = None if vals[0] is None else np.concatenate(vals, axis=0)
        return SampleBlock(**kw)


_MAG_FIELDS = frozenset({"mag_ut", "mag_true_ut", "mag_counts", "mag_hofl"})


@functools.cache
def _block_fields() -> tuple[str, ...]:
    return tuple(f.name for f in fields(SampleBlock))


@dataclass(frozen=True, kw_only=True)
class Resume:
    """Where a continuation starts: time, random-key offset and the carried states."""

    start_s: float
    key_base: int
    motion_state: Any
    gyro_state: Any
    accel_state: Any


@dataclass(frozen=True, kw_only=True)
class Checkpoint:
    """Everything a :class:`Simulation` carries from one generation block to the next, taken
    at a block boundary: a Simulation of the same config and seed started from it computes
    the following blocks exactly as the original would (same block index, so the same random
    keys, times and states; docs/adr/0006-campaigns-on-dask.md). Picklable (numpy arrays,
    tuples, plain numbers), so it can travel between processes."""

    block_index: int
    t0_s: float
    key_base: int
    motion_state: Any
    gyro_state: Any
    accel_state: Any
    sampler_state: Any


def block_column(block: SampleBlock, attr: str, axis: int | None = None, scale: float = 1.0) -> NDArray[Any]:
    """One column of a block: the array ``attr`` (``gyro_rad_s``, ``temp_counts``...), its
    component ``axis`` for a triad or quaternion, times ``scale`` (an edge unit, e.g. deg/s).

    ``ValueError`` when the block has no such array (counts from an ideal sampler)."""
    v = getattr(block, attr)
    if v is None:
        raise ValueError(f"this sampler gives no {attr}")
    col = v if axis is None else v[:, axis]
    return col if scale == 1.0 else col * scale


class NonFiniteOutputError(ValueError):
    """A block came out with NaN or infinite values: some parameter is too large for the
    float64 arithmetic of the model (an overflow), so the run cannot go on. ``quantities``
    names the block's arrays at fault, in pipeline order (motion, temperature, sensor)."""

    def __init__(self, quantities: tuple[str, ...], index0: int) -> None:
        super().__init__(f"the simulation gave non-finite {', '.join(quantities)} in the block from "
                         f"sample {index0}: a parameter too large for float64 arithmetic")
        self.quantities = quantities
        self.index0 = index0


def _check_finite(index0: int, arrays: tuple[tuple[str, Array | None], ...]) -> None:
    """Raise NonFiniteOutputError if any array has a NaN or inf (one pass over each array:
    a few percent of a block's generation time); ``None`` (not computed) or empty is skipped."""
    bad = tuple(name for name, a in arrays if a is not None and a.size and not np.isfinite(a).all())
    if bad:
        raise NonFiniteOutputError(bad, index0)


def check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be an integer in [0, 2^63 - 1], got {seed!r}")
    return int(seed)


class MotionShare:
    """The kinematics of the last ``size`` blocks computed by simulations that share motion
    (``Simulation(share_motion=True)``), by motion law (identity) and time grid.

    The fused kinematics of a block - true rate, specific force, attitude - depend on the law
    and the block's time grid only, not on the seed nor on the sensor, so a crowd of streams
    of one scenario (the service converts a scenario once for all its seeds) computes each
    block's kinematics once instead of once per stream: about a third of a 1 kHz chip
    stream's generation, measured (docs/adr/0008-stream-cpu-and-memory.md, "Revised").
    The arrays are read-only (a block that kept one as a truth column shares it too). Used
    from several threads (a lock around the dictionary; a block two threads miss together
    is computed twice, the same bits).
    """

    def __init__(self, size: int = 32) -> None:
        self.size = size
        self._items: OrderedDict[tuple[Any, ...], tuple[Any, tuple[Array, Array, Array]]] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = self.misses = 0

    def get(self, law: Any, key: tuple[Any, ...],
            compute: Callable[[], tuple[Array, Array, Array]]) -> tuple[Array, Array, Array]:
        with self._lock:
            item = self._items.get(key)
            if item is not None and item[0] is law:  # the same law, not a new one at a reused id
                self._items.move_to_end(key)
                self.hits += 1
                return item[1]
        arrays = compute()
        for a in arrays:
            a.setflags(write=False)
        with self._lock:
            self.misses += 1
            self._items[key] = (law, arrays)  # holds the law: its id is not reused while here
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return arrays

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


MOTION_SHARE = MotionShare()


class Simulation:
    """A running simulation: yields fixed-size blocks, carrying filter, noise and motion state.

    ``blocks()`` iterates over the generation blocks; ``read(n)`` returns the next ``n``
    samples (fewer at the end, ``None`` when done) in any pattern of sizes. Both give the
    same samples as :func:`run`. ``fields`` (names of :data:`FIELDS`; default
    :data:`DEFAULT_FIELDS`) are the arrays the blocks hold; the others are not computed and
    are ``None``. The samples of a field do not depend on which other fields are asked for.
    ``share_motion``: take each block's kinematics from :data:`MOTION_SHARE` when another
    simulation of the same motion law computed them (:class:`MotionShare`; the same bits).
    """

    def __init__(self, config: SimulationConfig, *, seed: int, resume: Resume | None = None,
                 engine: Engine = "compiled", dtype: type[np.floating[Any]] = np.float64,
                 start: Checkpoint | None = None, pre_adc: bool = False,
                 fields: Iterable[str] = DEFAULT_FIELDS, share_motion: bool = False) -> None:
        if engine not in ("compiled", "numpy"):
            raise ValueError(f"engine must be 'compiled' or 'numpy', got {engine!r}")
        if np.dtype(dtype) not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise ValueError(f"dtype must be float64 or float32, got {dtype!r}")
        self.config = config
        self.seed = check_seed(seed)
        self.engine: Engine = engine
        self.dtype = np.dtype(dtype)
        self.fields = check_fields(fields)
        self.pre_adc = pre_adc  # keep the chip's pre-ADC values in the blocks (SampleBlock)
        self.model_version = MODEL_VERSION
        s = config.sampling
        self._decim = int(s.decimation)
        self._ratio = int(s.accel_ratio)
        self.block_samples = block_samples(self._decim)
        self._fine_block = self.block_samples * self._decim
        if self._fine_block % self._ratio or (self._fine_block // self._ratio) % 64:
            raise ValueError("sampler rates do not fit the generation block")  # pragma: no cover
        self._granule = block_granule(self._decim, self._ratio)
        if self.block_samples % self._granule:
            raise ValueError("sampler rates do not fit the generation block")  # pragma: no cover
        fs_g = s.gyro_rate_hz
        self._fs_fine_true = fs_g * s.clock_scale
        imu = config.imu
        bw_g, bw_a = s.white_bandwidths_hz
        gp, ap = imu.gyro_noise.params, imu.accel_noise.params
        self._needs_alpha = any(x != 0.0 for x in config.mounting.lever_arm_b_m)
        self._want_mag = config.magnetometer is not None and (bool(self.fields & _MAG_FIELDS) or pre_adc)
        env, mnt = config.environment, config.mounting
        # the fused kinematics kernel covers Euler-angle profiles with gravity only, the
        # sensor aligned with the body; any other motion takes the numpy kinematics
        self._analytic_motion = (
            isinstance(config.motion.attitude, EulerProfileLaw)
            and config.motion.linear is None and config.motion.angular_vibration is None
            and not self._needs_alpha
            and not np.any(env.omega_ie_n_rad_s) and np.array_equal(mnt.r_bs, np.eye(3)))
        self._fused_kinematics = engine == "compiled" and self._analytic_motion
        if self._fused_kinematics:
            law = config.motion.attitude
            assert isinstance(law, EulerProfileLaw)
            self._profile_tables = _profile_tables((law.heading, law.pitch, law.roll))
        self._t0_s = 0.0 if resume is None else resume.start_s
        if start is not None:
            self._t0_s = start.t0_s
        self.node_spacing: int | None = None  # internal gyro samples per node (the node path), or None
        self.node_error_bound_lsb: float | None = None  # that path's error bound (ADR 0013)
        self._plan_nodes()
        # the node path draws the white noise at the outputs (it needs the linear chain: ADR 0013),
        # and so does the numpy engine where the compiled one takes the nodes (the same draws)
        self._white_in_sampler = bool(s.white_noise_in_sampler) or self._node_white
        if self._white_in_sampler:
            # the sampler draws the white noise (filtered, at its output samples: ADR 0007) with
            # the white streams and these internal-rate sigmas; the generators keep the slow terms
            self._white_sigma = (
                NoiseGenerator(params=gp, fs_hz=fs_g, stream_base=_STREAM_GYRO).white_sigma,
                NoiseGenerator(params=ap, fs_hz=fs_g / self._ratio, stream_base=_STREAM_ACCEL).white_sigma)
            gp, ap = dataclasses.replace(gp, white_allan=ZERO3), dataclasses.replace(ap, white_allan=ZERO3)
        self._gyro_noise = NoiseGenerator(params=gp, fs_hz=fs_g,
                                          stream_base=_STREAM_GYRO, white_bandwidth_hz=bw_g)
        self._accel_noise = NoiseGenerator(params=ap, fs_hz=fs_g / self._ratio,
                                           stream_base=_STREAM_ACCEL, white_bandwidth_hz=bw_a)
        if imu.recording is not None:
            imu.recording.check_rate(config.output_rate_hz)
            self._playback_offset = imu.recording.start_offset(self.seed, _STREAM_PLAYBACK,
                                                              config.n_samples)
        rng = np.random.default_rng([_STREAM_TURN_ON, 0, self.seed])
        self.turn_on_bias_rad_s = np.asarray(imu.gyro.turn_on_bias_sigma_rad_s) * rng.standard_normal(3)
        self.turn_on_bias_m_s2 = np.asarray(imu.accel.turn_on_bias_sigma_m_s2) * rng.standard_normal(3)
        self.temp0_degc = float(config.temperature.at(np.zeros(1))[0])
        self.n_samples = config.n_samples
        self.output_rate_hz = config.output_rate_hz
        self._block_index = 0
        self.samples_computed = 0  # output samples computed so far (a short last block: its length)
        self._motion_state = config.motion.initial_state()
        self._nav: tuple[Array, Array | None, Array | None] = (np.zeros((0, 3)), None, None)
        self._gyro_state = self._gyro_noise.initial_state(self.seed)
        self._accel_state = self._accel_noise.initial_state(self.seed)
        self._sampler_state = s.initial_state()
        self._pending: SampleBlock | None = None
        if engine == "compiled":
            from sim_core import kernels

            g, a = imu.gyro, imu.accel
            self._gyro_terms = _sensor_terms(
                self._gyro_noise, g.n_matrix(), g.nonlinearity_per_rad_s, g.scale_error,
                g.scale_tempco_per_degc, np.asarray(g.bias_rad_s) + self.turn_on_bias_rad_s,
                g.bias_tempco_rad_s_per_degc, np.asarray(g.g_sensitivity_rad_s_per_m_s2, dtype=np.float64))
            self._accel_terms = _sensor_terms(
                self._accel_noise, a.t_inverse(), a.nonlinearity_per_m_s2, a.scale_error,
                a.scale_tempco_per_degc, np.asarray(a.bias_m_s2) + self.turn_on_bias_m_s2,
                a.bias_tempco_m_s2_per_degc, np.zeros((3, 3)))

            # a short run in a process that never compiled runs the same kernels interpreted
            # (the same bits, without numba's start-up: ADR 0004, "Short runs")
            kernels.for_samples(self.n_samples * self._decim)
        self._t0_s = 0.0
        self._key_base = 0
        # simulations of one motion law in one process compute each block's kinematics once
        # (a crowd of streams of one scenario with their own seeds: MotionShare); only the
        # stateless fused path, whose blocks depend on nothing but the law and the time grid
        self._share = MOTION_SHARE if share_motion and self._fused_kinematics else None
        if resume is not None:
            self._t0_s = resume.start_s
            self._key_base = resume.key_base
            self._motion_state = resume.motion_state
            self._gyro_state = resume.gyro_state
            self._accel_state = resume.accel_state
        if start is not None:
            if resume is not None:
                raise ValueError("give resume or start, not both")
            self._restore(start)

    @property
    def motion_sampling(self) -> Literal["nodes", "internal"]:
        """Where this run evaluates the motion: at nodes, the DLPF's exact response between
        them (a chain's ``motion_sampling``, sim_core/chip/nodes.py), or on the internal grid."""
        return "internal" if self.node_spacing is None else "nodes"

    def _plan_nodes(self) -> None:
        """Choose the node path and its spacing from the settings alone (ADR 0013), so a stream
        and a batch of one scenario take the same one: a chain's ``motion_sampling`` "auto"
        takes it where the chain can draw its white noise at the output samples (linear: no
        front-end clip, ``white_noise`` not "internal"; the node path then draws it there
        whatever the decimation), the motion is on the fused analytic path (Euler profiles), a
        node spacing fits the decimation and its error bound is at most ``NODE_MAX_ERROR_LSB``;
        "nodes" forces it (the largest spacing within the bound, else the smallest) and says
        why where it cannot."""
        s = self.config.sampling
        mode = getattr(s, "motion_sampling", "internal")
        self._node_white = False
        if mode == "internal":
            return
        from sim_core import derivative_bounds as db
        from sim_core.chip import nodes

        cands = nodes.spacings(self._decim, self._ratio)
        why = None
        if not self._analytic_motion:
            why = ("the motion is not Euler-angle profiles with gravity only "
                   "(trajectories, vibration, lever arms and recordings keep the internal grid)")
        elif mode == "nodes" and self.engine != "compiled":
            why = "the numpy engine is the readable reference: it keeps the internal grid"
        elif not getattr(s, "output_white_allowed", False):
            why = ("the chain's white noise enters at the internal rate (white_noise 'internal' or a "
                   "front-end clip)")
        elif not cands:
            why = f"no node spacing of at least {nodes.NODE_MIN_SPACING} fits decimation {self._decim}"
        if why is not None:
            if mode == "nodes":
                raise ValueError(f"motion_sampling 'nodes' is not possible here: {why}")
            return
        cfg = self.config
        law = cfg.motion.attitude
        assert isinstance(law, EulerProfileLaw)
        t_max = abs(self._t0_s) + cfg.duration_s * 1.1 + 1.0
        dtemp, temp_breaks = db.temperature_bounds(cfg.temperature, t_max)
        w, f = db.euler_signal_bounds(law.heading, law.pitch, law.roll, float(-cfg.environment.g_n_m_s2[2]))
        g, a = cfg.imu.gyro, cfg.imu.accel
        u_g = db.error_model_bound(w, g.n_matrix(), np.asarray(g.nonlinearity_per_rad_s),
                                   1.0 + np.asarray(g.scale_error), np.asarray(g.scale_tempco_per_degc),
                                   np.asarray(g.bias_tempco_rad_s_per_degc), dtemp,
                                   np.asarray(g.g_sensitivity_rad_s_per_m_s2, dtype=np.float64), f)
        u_a = db.error_model_bound(f, a.t_inverse(), np.asarray(a.nonlinearity_per_m_s2),
                                   1.0 + np.asarray(a.scale_error), np.asarray(a.scale_tempco_per_degc),
                                   np.asarray(a.bias_tempco_m_s2_per_degc), dtemp)
        chosen, bound = None, math.inf
        chip: Any = s  # a chain with motion_sampling: its filters and LSB (sim_core/chip/chain.py)
        for h in cands:  # largest first
            dt = h / self._fs_fine_true
            b = max(nodes.error_bound_lsb(float(u_g[4]), dt, chip.gyro_filter, chip.gyro_lsb_per_rad_s),
                    nodes.error_bound_lsb(float(u_a[4]), dt, chip.accel_filter, chip.accel_lsb_per_m_s2))
            if b <= nodes.NODE_MAX_ERROR_LSB or (mode == "nodes" and h == cands[-1]):
                chosen, bound = h, b
                break
        if chosen is None:
            return
        self._node_white = True  # on either engine: the random streams do not depend on it
        if self.engine != "compiled":
            return
        self.node_spacing, self.node_error_bound_lsb = chosen, bound
        breaks = np.concatenate([db.profile_breakpoints(p) for p in (law.heading, law.pitch, law.roll)]
                                + [temp_breaks])
        kb = (breaks - self._t0_s) * self._fs_fine_true / chosen  # in global node numbers
        # interval m (nodes m .. m + 1) is computed on the internal grid when its stencil, nodes
        # m - 1 .. m + 2, holds a breakpoint (one node of margin for the rounding of kb)
        lo, hi = np.floor(kb) - 2, np.ceil(kb) + 1
        order = np.argsort(lo)
        self._node_breaks = (lo[order], hi[order])
        self._node_breaks_end = float(np.max(hi)) if hi.size else -math.inf

    def checkpoint(self) -> Checkpoint:
        """The carried state at the next block boundary (a copy: later blocks do not change
        it). Only between blocks: after ``read(n)`` that left part of a block unread, the
        state is already past that block, and this raises ``ValueError``."""
        if self._pending is not None:
            raise ValueError("checkpoint() needs a block boundary; a partly read block is pending")
        return copy.deepcopy(Checkpoint(
            block_index=self._block_index, t0_s=self._t0_s, key_base=self._key_base,
            motion_state=self._motion_state, gyro_state=self._gyro_state,
            accel_state=self._accel_state, sampler_state=self._sampler_state))

    def _restore(self, c: Checkpoint) -> None:
        if not (isinstance(c.block_index, int) and 0 <= c.block_index * self.block_samples <= self.n_samples):
            raise ValueError(f"start block {c.block_index!r} is not a block of this run "
                             f"({self.n_samples} samples in blocks of {self.block_samples})")
        c = copy.deepcopy(c)  # the caller's checkpoint stays as it was (a retried task reuses it)
        self._block_index, self._t0_s, self._key_base = c.block_index, c.t0_s, c.key_base
        self._motion_state, self._gyro_state = c.motion_state, c.gyro_state
        self._accel_state, self._sampler_state = c.accel_state, c.sampler_state

    def resume_state(self, at_sample: int, key_base: int) -> Resume:
        """What a simulation with other sampler settings needs to continue this one from
        output sample ``at_sample`` (same power-on: same turn-on bias, same T0, same motion).

        ``key_base`` offsets the block index of every random key, so the continuation's noise
        is new, not a replay of this run's first blocks.
        """
        true_rate_hz = self.output_rate_hz * self.config.sampling.clock_scale
        return Resume(start_s=self._t0_s + at_sample / true_rate_hz,
                      key_base=key_base, motion_state=self._motion_state,
                      gyro_state=self._gyro_state, accel_state=self._accel_state)

    @property
    def done(self) -> bool:
        return self._block_index * self.block_samples >= self.n_samples and self._pending is None

    def _kinematics(self, t_fine: Array) -> tuple[Array | None, Array, Array]:
        """``q_nb`` (Bf, 4; ``None`` from the fused kernel when no field needs it) and the true
        signals in the sensor frame (Bf, 3) at ``t_fine``; the navigation-frame truth of the
        block is left in ``self._nav`` (a, v, p)."""
        cfg = self.config
        if self._fused_kinematics:
            n = t_fine.shape[0]
            want_q = bool(self.fields & {"q_nb", "euler_rad"}) or self._want_mag
            share = self._share
            if share is None:
                q, w, f = self._fused(t_fine, want_q)
                self._nav = (np.zeros((n, 3)), None, None)  # no linear motion on this path
            else:
                key = (id(cfg.motion), float(cfg.environment.g_n_m_s2[2]), self._t0_s, self._fs_fine_true,
                       self._fine_block, self._block_index, n, want_q)
                q, w, f = share.get(cfg.motion, key, lambda: self._fused(t_fine, want_q))
                self._nav = (_zeros3(n), None, None)
            return (q if want_q else None), w, f
        kin: Kinematics
        kin, self._motion_state = cfg.motion.evaluate(t_fine, self._motion_state, self._needs_alpha)
        self._nav = (kin.a_n_m_s2, kin.v_n_m_s, kin.p_n_m)
        omega_s, f_s = ideal_signals(kin, cfg.environment, cfg.mounting)
        return kin.q_nb, omega_s, f_s

    def _fused(self, t_fine: Array, want_q: bool) -> tuple[Array, Array, Array]:
        from sim_core import kernels

        n = t_fine.shape[0]
        q, w, f = np.empty((n if want_q else 0, 4)), np.empty((n, 3)), np.empty((n, 3))
        kernels.euler_profile_kinematics(t_fine, *self._profile_tables,
                                         float(-self.config.environment.g_n_m_s2[2]), q, w, f)
        return q, w, f

    def _sensors(self, key: int, omega_s: Array, f_s: Array, dtemp: Array) -> tuple[Array, Array]:
        """Measured gyro (Bf, 3) and accel (Bf / ratio, 3): error model plus noise."""
        cfg, bf, r = self.config, omega_s.shape[0], self._ratio
        if self.engine == "numpy":
            gyro = apply_gyro_errors(cfg.imu.gyro, omega_s, f_s, dtemp, self.turn_on_bias_rad_s)
            gn, self._gyro_state = self._gyro_noise.block(self._gyro_state, key, bf, self.seed)
            gyro += gn
            acc_sel = slice(None, None, r)
            accel = apply_accel_errors(cfg.imu.accel, f_s[acc_sel], dtemp[acc_sel], self.turn_on_bias_m_s2)
            an, self._accel_state = self._accel_noise.block(self._accel_state, key, bf // r, self.seed)
            accel += an
            return gyro, accel
        from sim_core import kernels

        gyro = np.empty((bf, 3))
        self._gyro_state = _compiled_sensor(kernels, gyro, self._gyro_noise, self._gyro_terms,
                                            self._gyro_state, key, self.seed, omega_s, f_s, 1, dtemp)
        accel = np.empty((bf // r, 3))
        self._accel_state = _compiled_sensor(kernels, accel, self._accel_noise, self._accel_terms,
                                             self._accel_state, key, self.seed, f_s, f_s, r, dtemp)
        return gyro, accel

    def block_length(self, j: int) -> int:
        """Output samples computed for block ``j``: ``block_samples``, or for the last block
        what the run still needs rounded up to the granule (the rest is never computed)."""
        left = self.n_samples - j * self.block_samples
        g = self._granule
        return min(self.block_samples, -(-left // g) * g)

    def _next_block(self) -> SampleBlock:
        cfg, j = self.config, self._block_index
        d = self._decim
        nb = self.block_length(j)  # output samples computed (the block's beginning when short)
        bf = nb * d
        self.samples_computed += nb
        key = self._key_base + j
        index0 = j * self.block_samples
        g_add = a_add = None
        rec = cfg.imu.recording
        if rec is not None:
            a_add, g_add = rec.playback(self._playback_offset, index0, nb)
        want = self.fields
        compiled = self.engine == "compiled"
        white = None
        if self._white_in_sampler:
            white = SamplerWhite(
                gyro_rng=KeyedStream(block_key(_STREAM_GYRO + 1, key, self.seed)),
                accel_rng=KeyedStream(block_key(_STREAM_ACCEL + 1, key, self.seed)),
                gyro_sigma=self._white_sigma[0], accel_sigma=self._white_sigma[1])
        keep: Callable[[Array], Array]
        if self.node_spacing is not None:
            t_fine, q_fine, omega_s, f_s, temp_out, dig, keep = self._node_block(
                j, bf, key, index0, g_add, a_add, white)
        else:
            fine_idx = j * self._fine_block + np.arange(bf)
            t_fine = self._t0_s + fine_idx / self._fs_fine_true
            q_fine, omega_s, f_s = self._kinematics(t_fine)
            temp = cfg.temperature.at(t_fine)
            dtemp = temp - self.temp0_degc
            gyro, accel = self._sensors(key, omega_s, f_s, dtemp)
            _check_finite(index0, (("q_nb", q_fine), ("omega_true_rad_s", omega_s), ("f_true_m_s2", f_s),
                                   ("temp_degc", temp), ("gyro_rad_s", gyro), ("accel_m_s2", accel)))
            if d == 1:
                def keep(x: Array) -> Array:
                    return x
            else:  # copies: a kept view would hold the whole internal-rate array
                def keep(x: Array) -> Array:
                    return np.ascontiguousarray(x[::d])
            temp_out = keep(temp)
            dig, self._sampler_state = cfg.sampling.digitise(
                self._sampler_state, gyro, accel, g_add, a_add, temp_out, compiled=compiled, white=white)
        a_n, v_n, p_n = self._nav
        self._block_index += 1
        idx = index0 + np.arange(nb)
        q = euler = None
        if want & {"q_nb", "euler_rad"} or self._want_mag:
            assert q_fine is not None
            q = keep(q_fine)
        mag = self._magnetometer(key, q, nb) if self._want_mag else None
        if "euler_rad" in want:
            assert q is not None
            if compiled:
                from sim_core import kernels

                euler = np.empty((q.shape[0], 3))
                kernels.quat_to_euler(q, euler)
            else:
                euler = rot.quat_to_euler(q)
        ft = self.dtype.type

        def out(name: str, x: Array | None, keep_it: Callable[[Array], Array] = lambda x: x) -> Array | None:
            if name not in want or x is None:
                return None
            y = keep_it(x)
            return y if ft is np.float64 else y.astype(ft)

        def counts(name: str, x: NDArray[np.int16] | None) -> NDArray[np.int16] | None:
            return x if name in want else None

        block = SampleBlock(
            index0=index0,
            t_s=self._cast(self._t0_s + idx / self.output_rate_hz),
            t_true_s=out("t_true_s", t_fine, keep),
            q_nb=out("q_nb", q),
            euler_rad=out("euler_rad", euler),
            omega_true_rad_s=out("omega_true_rad_s", omega_s, keep),
            f_true_m_s2=out("f_true_m_s2", f_s, keep),
            temp_degc=out("temp_degc", temp_out),
            gyro_rad_s=out("gyro_rad_s", dig.gyro_rad_s),
            accel_m_s2=out("accel_m_s2", dig.accel_m_s2),
            gyro_counts=counts("gyro_counts", dig.gyro_counts),
            accel_counts=counts("accel_counts", dig.accel_counts),
            temp_counts=counts("temp_counts", dig.temp_counts),
            gyro_pre_adc_lsb=dig.gyro_pre_adc_lsb if self.pre_adc else None,
            accel_pre_adc_lsb=dig.accel_pre_adc_lsb if self.pre_adc else None,
            a_n_m_s2=out("a_n_m_s2", a_n, keep), v_n_m_s=out("v_n_m_s", v_n, keep),
            p_n_m=out("p_n_m", p_n, keep),
            mag_ut=None if mag is None else out("mag_ut", mag[0]),
            mag_true_ut=None if mag is None else out("mag_true_ut", mag[1]),
            mag_counts=None if mag is None else counts("mag_counts", mag[2]),
            mag_hofl=None if mag is None or "mag_hofl" not in want else mag[3],
            mag_pre_adc_ut=mag[4] if mag is not None and self.pre_adc else None,
        )
        remaining = self.n_samples - index0
        return block if remaining >= nb else block.slice(0, remaining)

    def _node_block(
        self, j: int, bf: int, key: int, index0: int, g_add: Array | None, a_add: Array | None,
        white: SamplerWhite | None,
    ) -> tuple[Array, Array | None, Array, Array, Array, DigitalOut, Callable[[Array], Array]]:
        """The node path's block (ADR 0013; sim_core/chip/nodes.py): the motion, temperature and
        error model at the block's nodes (and on the internal grid in the intervals next to a
        breakpoint), the slow terms at their own samples, and the chain's exact filtering of
        their interpolation. Returns the node instants, attitude, true signals and the output
        temperature, the digitised outputs, and how a node array is read at the outputs."""
        from sim_core import kernels
        from sim_core.chip import nodes

        cfg, h, r = self.config, self.node_spacing, self._ratio
        assert h is not None
        n_int = bf // h
        m0 = j * self._fine_block // h  # the block's first node, global
        t_nodes = self._t0_s + ((m0 + np.arange(-1, n_int + 2)) * h) / self._fs_fine_true
        want_q = bool(self.fields & {"q_nb", "euler_rad"}) or self._want_mag
        q, w, f = self._fused(t_nodes, want_q)
        temp = cfg.temperature.at(t_nodes)
        vg, va = self._node_model(kernels, w, f, temp - self.temp0_degc, 1)
        ex = self._exact_intervals(m0, n_int)
        if not ex.shape[0]:  # most blocks: no breakpoint near (shared read-only arrays)
            exact, xg, xa = _no_exact(n_int), _NO_SLOW, _NO_SLOW
        else:  # runs of consecutive intervals, each a uniform grid for the kinematics
            exact = np.full(n_int, -1, dtype=np.int64)
            exact[ex] = np.arange(ex.shape[0])
            xg, xa = np.empty((ex.shape[0] * h, 3)), np.empty((ex.shape[0] * (h // r), 3))
            cuts = np.flatnonzero(np.diff(ex) != 1) + 1
            for run in np.split(ex, cuts):
                lo = int(run[0])
                idx = j * self._fine_block + lo * h + np.arange(run.shape[0] * h)
                t_run = self._t0_s + idx / self._fs_fine_true
                _, w_run, f_run = self._fused(t_run, False)
                g_run, a_run = self._node_model(kernels, w_run, f_run,
                                                cfg.temperature.at(t_run) - self.temp0_degc, r)
                e0 = int(exact[lo])
                xg[e0 * h:(e0 + run.shape[0]) * h] = g_run
                xa[e0 * (h // r):(e0 + run.shape[0]) * (h // r)] = a_run
        slow_g, self._gyro_state = self._slow_noise(kernels, self._gyro_noise, self._gyro_terms,
                                                    self._gyro_state, key, bf)
        slow_a, self._accel_state = self._slow_noise(kernels, self._accel_noise, self._accel_terms,
                                                     self._accel_state, key, bf // r)
        _check_finite(index0, (("q_nb", q), ("omega_true_rad_s", w), ("f_true_m_s2", f), ("temp_degc", temp),
                               ("gyro_rad_s", vg), ("accel_m_s2", va), ("gyro_rad_s", xg),
                               ("accel_m_s2", xa)))
        every = self._decim // h

        def keep(x: Array) -> Array:  # node m at row m + 1; outputs at every ``every``-th node
            return np.ascontiguousarray(x[1:n_int + 1:every])

        gyro = nodes.NodeSignal(v=vg, exact=exact, xe=xg, slow=slow_g[0], slow_prev=slow_g[1],
                                slow_decimation=self._gyro_noise.slow_decimation)
        accel = nodes.NodeSignal(v=va, exact=exact, xe=xa, slow=slow_a[0], slow_prev=slow_a[1],
                                 slow_decimation=self._accel_noise.slow_decimation)
        temp_out = keep(temp)
        dig, self._sampler_state = cfg.sampling.digitise_nodes(  # type: ignore[attr-defined]
            self._sampler_state, gyro, accel, h, g_add, a_add, temp_out, white=white,
            compiled=self.engine == "compiled")
        self._nav = (_zeros3(t_nodes.shape[0]), None, None)
        return t_nodes, (q if want_q else None), w, f, temp_out, dig, keep

    def _node_model(self, kernels: Any, w: Array, f: Array, dtemp: Array, stride: int) -> tuple[Array, Array]:
        """The error model without noise (kernels.errors_and_noise with no noise terms): the gyro
        at every sample of ``w``, the accel at every ``stride``-th of ``f`` (the accel's grid)."""
        outs = []
        for terms, x, st in ((self._gyro_terms, w, 1), (self._accel_terms, f, stride)):
            n = x.shape[0] // st
            out = np.empty((n, 3))
            t = terms
            kernels.errors_and_noise(out, x, f, st, t.m, t.c2, t.k1, t.k_t, t.b1, t.b_t, t.g_sens, dtemp,
                                     _NO_WHITE, t.ws, _NO_E_SLOW, _NO_SLOW, _NO_PHI, _NO_WALK, _NO_SLOW, 1)
            outs.append(out)
        return outs[0], outs[1]

    def _slow_noise(self, kernels: Any, noise: NoiseGenerator, terms: _SensorTerms, state: tuple[Array, ...],
                    key: int, n: int) -> tuple[tuple[Array, Array], tuple[Array, ...]]:
        """The slow terms' sums at the slow samples of a block of ``n`` samples and their sum
        before it (kernels.slow_sums, the draws of the internal path), and the new state."""
        _, slow_e = noise.draws(key, n, self.seed)
        k_terms = slow_e.shape[1]
        st = np.array(state, dtype=np.float64).reshape(k_terms, 3)
        slow, last = np.zeros((n // noise.slow_decimation, 3)), np.zeros(3)
        kernels.slow_sums(slow_e, terms.c_slow, terms.phi, terms.walk, st, slow, last)
        return (slow, last), tuple(st)  # rows of a fresh array: nothing else writes to it

    def _exact_intervals(self, m0: int, n_int: int) -> NDArray[np.int64]:
        """The block's intervals (local, sorted) computed on the internal grid: those whose
        stencil holds a breakpoint (:meth:`_plan_nodes`)."""
        if m0 > self._node_breaks_end:  # past the last breakpoint (most blocks of a run)
            return _NO_INTERVALS
        lo, hi = self._node_breaks
        sel = (hi >= m0) & (lo <= m0 + n_int - 1)
        if not np.any(sel):
            return np.zeros(0, dtype=np.int64)
        parts = [np.arange(max(int(a), m0), min(int(b), m0 + n_int - 1) + 1) for a, b in zip(lo[sel], hi[sel],
                                                                                          strict=True)]
        return (np.unique(np.concatenate(parts)) - m0).astype(np.int64)

    def _magnetometer(self, key: int, q_nb: Array | None, nb: int
                      ) -> tuple[Array, Array, NDArray[np.int16], NDArray[np.bool_], Array]:
        """The magnetometer at the block's ``nb`` output samples (attitudes ``q_nb``): reading,
        true field, counts, HOFL, ADC input. Its noise has its own stream, keyed like every
        other draw."""
        cfg = self.config
        assert cfg.magnetometer is not None and cfg.environment.magnetic_field_n_ut is not None
        assert q_nb is not None
        b_s = field_in_sensor(q_nb, np.asarray(cfg.environment.magnetic_field_n_ut), cfg.mounting.r_bs)
        rng = KeyedStream(block_key(_STREAM_MAG, key, self.seed))  # keyed normals, as every other draw
        read, counts, hofl, m_k = measure_mag(b_s, cfg.magnetometer, rng=rng)
        return read, b_s, counts, hofl, m_k

    def _cast(self, x: Array) -> Array:
        return x if self.dtype == np.float64 else x.astype(self.dtype)

    def blocks(self) -> Iterator[SampleBlock]:
        """The remaining generation blocks (the last one may be short)."""
        while True:
            b = self.read_block()
            if b is None:
                return
            yield b

    def read_block(self) -> SampleBlock | None:
        """The next generation block (or what is left of a partly read one)."""
        if self._pending is not None:
            b, self._pending = self._pending, None
            return b
        if self._block_index * self.block_samples >= self.n_samples:
            return None
        return self._next_block()

    def read(self, n: int) -> SampleBlock | None:
        """The next ``n`` samples (fewer at the end), or ``None`` when the run is over."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        parts: list[SampleBlock] = []
        have = 0
        while have < n:
            b = self.read_block()
            if b is None:
                break
            take = min(n - have, b.n)
            parts.append(b.slice(0, take))
            if take < b.n:
                self._pending = b.slice(take, b.n)
            have += take
        if not parts:
            return None
        return parts[0] if len(parts) == 1 else SampleBlock.concatenate(parts)


def _profile_tables(profiles: tuple[Profile, Profile, Profile]) -> tuple[Array, Any, Any, Array]:
    """Three profiles' segment tables, padded to one shape, for kernels.euler_profile_kinematics."""
    tabs = [p.segment_table() for p in profiles]
    s = max(1, max(t[0].shape[1] for t in tabs))
    tb = np.zeros((3, 8, s))
    kind = np.zeros((3, s), dtype=np.int64)
    for a, (rows, k, _) in enumerate(tabs):
        tb[a, :, :rows.shape[1]] = rows
        kind[a, :k.shape[0]] = k
    nseg = np.array([t[0].shape[1] for t in tabs], dtype=np.int64)
    return tb, kind, nseg, np.array([t[2] for t in tabs], dtype=np.float64)


@dataclass(frozen=True)
class _SensorTerms:
    """One sensor's error model and noise as the arguments of ``kernels.errors_and_noise``,
    built once per simulation (not per block: ~20 us of small-array work per block)."""

    m: Array
    c2: Array
    k1: Array
    k_t: Array
    b1: Array
    b_t: Array
    g_sens: Array
    ws: Array
    c_slow: Array
    phi: Array
    walk: NDArray[np.bool_]


def _sensor_terms(noise: NoiseGenerator, m: Array, c2: tuple[float, ...], scale: tuple[float, ...],
                  scale_tempco: tuple[float, ...], bias: Array, bias_tempco: tuple[float, ...],
                  g_sens: Array) -> _SensorTerms:
    terms = noise.slow_terms
    c = np.array([t.sigma if t.walk else t.sigma * math.sqrt(1.0 - t.phi * t.phi) for t in terms])
    return _SensorTerms(
        m=np.ascontiguousarray(m, dtype=np.float64), c2=np.asarray(c2, dtype=np.float64),
        k1=1.0 + np.asarray(scale, dtype=np.float64), k_t=np.asarray(scale_tempco, dtype=np.float64),
        b1=np.asarray(bias, dtype=np.float64), b_t=np.asarray(bias_tempco, dtype=np.float64),
        g_sens=np.ascontiguousarray(g_sens, dtype=np.float64), ws=noise.white_sigma,
        c_slow=c.reshape(len(terms), 3), phi=np.array([t.phi for t in terms], dtype=np.float64),
        walk=np.array([t.walk for t in terms], dtype=np.bool_))


def _compiled_sensor(
    kernels: Any, out: Array, noise: NoiseGenerator, terms: _SensorTerms, state: tuple[Array, ...], key: int,
    seed: int, x_true: Array, f_true: Array, stride: int, dtemp: Array,
) -> tuple[Array, ...]:
    """One sensor through ``kernels.errors_and_noise`` into ``out``; returns the new noise state."""
    white, slow_e = noise.draws(key, out.shape[0], seed)
    k_terms = slow_e.shape[1]
    st = np.array(state, dtype=np.float64).reshape(k_terms, 3)
    t = terms
    kernels.errors_and_noise(
        out, x_true, f_true, stride, t.m, t.c2, t.k1, t.k_t, t.b1, t.b_t, t.g_sens, dtemp,
        white if white is not None else _NO_WHITE, t.ws, slow_e, t.c_slow, t.phi, t.walk, st,
        noise.slow_decimation)
    return tuple(st[i].copy() for i in range(k_terms))


_NO_WHITE = np.zeros((0, 3))


@functools.lru_cache(maxsize=8)
def _no_exact(n: int) -> NDArray[np.int64]:
    """An (n,) array of -1, shared: a node-path block with no interval on the internal grid (the
    kernels only read it; writable, so they keep the signature warm() compiled)."""
    return np.full(n, -1, dtype=np.int64)


@functools.lru_cache(maxsize=8)
def _zeros3(n: int) -> Array:
    """A read-only (n, 3) zero array, shared: the navigation acceleration of the fused
    kinematics' blocks (shared motion and the node path: no linear motion there)."""
    z = np.zeros((n, 3))
    z.setflags(write=False)
    return z

_NO_SLOW = np.zeros((0, 3))
_NO_E_SLOW = np.zeros((0, 0, 3))  # no slow terms' normals (errors_and_noise reads none)
_NO_INTERVALS = np.zeros(0, dtype=np.int64)
_NO_PHI = np.zeros(0)
_NO_WALK = np.zeros(0, dtype=np.bool_)


def run(config: SimulationConfig, *, seed: int, engine: Engine = "compiled",
        dtype: type[np.floating[Any]] = np.float64, fields: Iterable[str] = DEFAULT_FIELDS) -> SampleBlock:
    """The whole batch: the simulation's blocks copied into arrays allocated once.

    ``fields`` as for :class:`Simulation` (default :data:`DEFAULT_FIELDS`: ``t_s``, the
    measured gyro and accel, 56 bytes per sample in float64, 28 in float32; all of
    :data:`FIELDS`: 176 / 88, plus 14 bytes of counts for a chip). Memory is those arrays and
    one block; iterate over ``Simulation(...).blocks()`` to hold one block at a time.
    """
    sim = Simulation(config, seed=seed, engine=engine, dtype=dtype, fields=fields)
    n = sim.n_samples
    arrays: dict[str, Any] = {}
    for b in sim.blocks():
        if not arrays:
            for f in fields_of(SampleBlock):
                if f.name == "index0":
                    continue
                v = getattr(b, f.name)
                is_array = isinstance(v, np.ndarray)
                arrays[f.name] = np.empty((n,) + v.shape[1:], dtype=v.dtype) if is_array else None
        lo = b.index0
        for name, a in arrays.items():
            if a is not None:
                a[lo:lo + b.n] = getattr(b, name)
    return SampleBlock(index0=0, **arrays)
