"""The compiled path (sim_core.kernels) against the numpy reference, run() memory, float32.

Tolerance: 1e-12 relative to each field's largest magnitude. The kernels follow the
reference's arithmetic step by step; what differs is the rounding of a few operations (a
3x3 product summed in another order, libm's atan2 / asin against numpy's, cos/sin of the
pitch and roll from their half angles): each a few ulp, i.e. ~1e-15 relative, so 1e-12
passes any correct kernel and fails any wrong term (an error-model or noise term is >= 1e-6
of the signal here).
"""

import dataclasses
import math
import pathlib
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from sim_core import kernels
from sim_core.chip.chain import Mpu6050Chain, Mpu6050Settings
from sim_core.environment import Environment
from sim_core.errors import AccelErrors, GyroErrors
from sim_core.ideal import Mounting
from sim_core.motion import BodyRateLaw, EulerProfileLaw, LinearAccelLaw, Motion
from sim_core.noise import AccelNoise, GyroNoise
from sim_core.profiles import ConstantSlope, Hold, Profile, RampTo, Sinusoid
from sim_core.simulation import (
    DEFAULT_FIELDS,
    FIELDS,
    IdealSampling,
    ImuModel,
    SampleBlock,
    Simulation,
    SimulationConfig,
    run,
)
from sim_core.temperature import WarmupTemperature

REL = 1e-12

EVERY_TERM = ImuModel(
    gyro=GyroErrors(bias_rad_s=(0.01, -0.02, 0.005), bias_tempco_rad_s_per_degc=(1e-4, -1e-4, 5e-5),
                    turn_on_bias_sigma_rad_s=(1e-3,) * 3, scale_error=(0.01, -0.01, 0.005),
                    scale_tempco_per_degc=(1e-4, 0.0, -1e-4),
                    nonorthogonality_rad=(0.001, -0.002, 0.0015, 0.001, -0.001, 0.002),
                    g_sensitivity_rad_s_per_m_s2=((1e-4, 0, 0), (0, 2e-4, 0), (0, 0, -1e-4)),
                    nonlinearity_per_rad_s=(1e-3, 0.0, -1e-3)),
    accel=AccelErrors(bias_m_s2=(0.1, -0.2, 0.3), bias_tempco_m_s2_per_degc=(1e-3, 1e-3, 2e-3),
                      turn_on_bias_sigma_m_s2=(0.01,) * 3, scale_error=(0.01, 0.0, -0.01),
                      misalignment_rad=(0.002, -0.001, 0.003), nonlinearity_per_m_s2=(1e-4, 0, 0)),
    gyro_noise=GyroNoise(density_rad_s_rthz=(8.7e-5,) * 3, bias_instability_rad_s=(2e-5,) * 3,
                         rrw_rad_s_rts=(1e-6,) * 3, gm_sigma_rad_s=(1e-4,) * 3, gm_tau_s=5.0),
    accel_noise=AccelNoise(density_m_s2_rthz=(4e-3,) * 3, bias_instability_m_s2=(1e-4,) * 3,
                           rrw_m_s2_rts=(1e-5,) * 3),
)

# every segment kind, the value holding after the end, one angle with no segment at all
SEGMENTS = EulerProfileLaw(
    heading=Profile(initial=0.3, segments=(Hold(duration_s=0.4), ConstantSlope(slope=0.5, duration_s=0.7),
                                           RampTo(target=-1.0, slope_limit=2.0, duration_s=1.5),
                                           Sinusoid(amplitude=0.8, frequency_hz=1.3, duration_s=2.0,
                                                    phase_rad=0.4, offset=0.1))),
    pitch=Profile(segments=(Sinusoid(amplitude=0.3, frequency_hz=0.3, duration_s=math.inf),)),
)
SINES = EulerProfileLaw(**{
    a: Profile(segments=(Sinusoid(amplitude=amp, frequency_hz=f, duration_s=math.inf),))
    for a, amp, f in (("heading", 1.0, 0.1), ("pitch", 0.3, 0.3), ("roll", 0.5, 0.2))})
FLOATS = ("t_s", "t_true_s", "q_nb", "euler_rad", "omega_true_rad_s", "f_true_m_s2", "temp_degc",
          "gyro_rad_s", "accel_m_s2")


def _cfg(sampling=None, duration_s=6.0, **kw):
    base = {"imu": EVERY_TERM, "motion": Motion(attitude=SEGMENTS),
            "temperature": WarmupTemperature(ambient_degc=25.0, rise_degc=10.0, tau_s=3.0)}
    base.update(kw)
    return SimulationConfig(duration_s=duration_s, sampling=sampling or IdealSampling(fs_hz=400.0), **base)


def _assert_close(a: SampleBlock, b: SampleBlock) -> None:
    assert a.n == b.n
    for name in FLOATS:
        x, y = getattr(a, name), getattr(b, name)
        scale = max(float(np.max(np.abs(y))), 1e-300)
        err = float(np.max(np.abs(x - y))) / scale
        assert err <= REL, f"{name}: {err:.3g} relative"


@pytest.mark.parametrize("motion", [
    Motion(attitude=SEGMENTS),
    Motion(attitude=SINES),
    # the numpy kinematics (not fused), the compiled error model and noise
    Motion(attitude=BodyRateLaw(rate_x=Profile(segments=(Sinusoid(amplitude=0.5, frequency_hz=0.7,
                                                                  duration_s=math.inf),)))),
    Motion(attitude=SINES, linear=LinearAccelLaw(vibration=((0, 0.5, 3.0, 0.0),))),
], ids=["segments", "sines", "body-rates", "linear-motion"])
def test_compiled_path_equals_the_numpy_reference(motion):
    cfg = _cfg(motion=motion)
    _assert_close(run(cfg, seed=5, fields=FIELDS), run(cfg, seed=5, engine="numpy", fields=FIELDS))


@pytest.mark.parametrize(("t0_s", "fs_hz"), [(0.0, 400.0), (0.37, 8000.0), (86_400.0, 1000.0)])
def test_profile_series_equals_the_profile_at_every_sample(t0_s, fs_hz):
    # the sinusoid's phase is rotated sample to sample (exact again every SINE_RESYNC samples
    # and at each segment start): every segment kind, their boundaries, the hold after the end.
    # Both evaluate the phase from the rounded t, so beside 1e-12 of the amplitude they may
    # differ by a few ulp of t times omega (1.6e-10 rad at one day: the reference's own rounding)
    prof = SEGMENTS.heading
    n = int(5.0 * fs_hz)  # past the sinusoid's end (4.6 s after t0)
    t = t0_s + np.arange(n) / fs_hz
    shift = Profile(initial=prof.initial, segments=(Hold(duration_s=t0_s),) + prof.segments) if t0_s else prof
    rows, kind, (initial, end_t, end_v) = shift.segment_table()
    val, der = np.empty(n), np.empty(n)
    kernels._profile_series(rows, kind, rows.shape[1], initial, end_t, end_v, t,
                            (t[-1] - t[0]) / (n - 1), val, der)
    ref_v, ref_d, _ = shift.evaluate(t, order=1)
    omega = 2 * math.pi * 1.3
    tol = max(REL, 8 * float(np.spacing(t[-1])) * omega)
    assert np.max(np.abs(val - ref_v)) <= tol * np.max(np.abs(ref_v))
    assert np.max(np.abs(der - ref_d)) <= tol * np.max(np.abs(ref_d))
    assert np.count_nonzero(kind == 3) == 1 and np.ptp(ref_d) > 1.0  # the sinusoid was crossed


def test_profile_series_gives_profile_at_bits_outside_sinusoids():
    # holds, slopes and ramps are evaluated a segment's run of samples at a time with
    # _profile_at's own operations: the same bits at every sample, the boundaries, a segment
    # of one or two samples and the hold after the end included
    prof = Profile(initial=0.3, segments=(Hold(duration_s=0.4), ConstantSlope(slope=0.5, duration_s=0.7),
                                          ConstantSlope(slope=-2.0, duration_s=0.0013),
                                          RampTo(target=-1.0, slope_limit=2.0, duration_s=1.5),
                                          Hold(duration_s=0.25), ConstantSlope(slope=0.1, duration_s=0.3)))
    for t0_s, fs_hz in ((0.0, 1000.0), (0.37, 8000.0), (-0.5, 400.0)):
        n = int(4.0 * fs_hz)  # past the end (3.15 s)
        t = t0_s + np.arange(n) / fs_hz
        rows, kind, (initial, end_t, end_v) = prof.segment_table()
        assert not np.any(kind == 3)
        val, der = np.empty(n), np.empty(n)
        kernels._profile_series(rows, kind, rows.shape[1], initial, end_t, end_v, t,
                                (t[-1] - t[0]) / (n - 1), val, der)
        ref = np.array([kernels._profile_at(rows, kind, rows.shape[1], initial, end_t, end_v, x) for x in t])
        assert np.array_equal(val, ref[:, 0]) and np.array_equal(der, ref[:, 1])
        assert len(set(der.tolist())) >= 4  # holds, both slopes and the ramp's were crossed


def test_held_angles_reuse_their_trigonometry_bit_for_bit():
    # euler_kinematics caches cos/sin of an angle held from one sample to the next: every row
    # must be what the row alone gives (no cache), through signed zeros (sin(-0.0) = -0.0),
    # NaN (never equal to itself) and an angle that comes back after another
    e = np.array([[0.1, 0.2, -0.0], [0.1, 0.2, 0.0], [0.1, 0.2, 0.0], [0.2, -0.0, 0.0],
                  [0.2, 0.0, 0.3], [0.3, math.nan, 0.3], [0.3, math.nan, 0.3], [0.4, 0.2, 0.3],
                  [0.4, 0.2, -0.3], [0.4, 0.2, -0.3]])
    d1 = np.tile([0.5, -0.25, 0.125], (e.shape[0], 1))
    n = e.shape[0]
    q, w, f = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3))
    kernels.euler_kinematics(e, d1, 9.8, q, w, f)
    for i in range(n):
        qi, wi, fi = np.empty((1, 4)), np.empty((1, 3)), np.empty((1, 3))
        kernels.euler_kinematics(e[i:i + 1], d1[i:i + 1], 9.8, qi, wi, fi)
        for got, want in ((q[i], qi[0]), (w[i], wi[0]), (f[i], fi[0])):
            assert got.tobytes() == want.tobytes(), i  # bits: -0.0 and NaN included
    assert math.copysign(1.0, f[0, 0]) != math.copysign(1.0, f[1, 0])  # the signed zero mattered


def test_dlpf_filters_the_three_axes_independently():
    # sos_filter_keep runs the axes interleaved: each axis must come out as it does alone
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3000, 3))
    sos = np.array([[0.2, 0.3, 0.1, 1.0, -0.5, 0.1], [1.0, -0.4, 0.2, 1.0, 0.3, 0.05],
                    [0.5, 0.5, 0.0, 1.0, -0.2, 0.0]])
    stage_end, complement = np.array([2, 3], dtype=np.int64), np.array([True, False])
    keep = np.arange(0, 3000, 7, dtype=np.int64)
    zi0 = rng.normal(size=(3, 2, 3))
    zi, y = zi0.copy(), np.empty((keep.shape[0], 3))
    kernels.sos_filter_keep(x, zi, sos, stage_end, complement, keep, y)
    for j in range(3):
        xa, za = np.zeros_like(x), np.zeros_like(zi0)
        xa[:, 0], za[:, :, 0] = x[:, j], zi0[:, :, j]
        ya = np.empty_like(y)
        kernels.sos_filter_keep(xa, za, sos, stage_end, complement, keep, ya)
        assert np.array_equal(y[:, j], ya[:, 0]) and np.array_equal(zi[:, :, j], za[:, :, 0])
    assert np.std(y[:, 0]) > 0.1  # the filter passed something


def test_compiled_path_with_mounting_lever_arm_and_earth_rate():
    cfg = _cfg(mounting=Mounting(sensor_euler_rad=(0.1, 0.2, -0.3), lever_arm_b_m=(0.1, 0.0, 0.05)),
               environment=Environment(earth_rotation=True, latitude_rad=0.8))
    _assert_close(run(cfg, seed=2, fields=FIELDS), run(cfg, seed=2, engine="numpy", fields=FIELDS))


@pytest.mark.parametrize(("dlpf_cfg", "div"), [(0, 79), (0, 7), (3, 9), (6, 0)])
def test_compiled_chain_equals_the_numpy_reference(dlpf_cfg, div):
    cfg = _cfg(Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=dlpf_cfg, smplrt_div=div)), duration_s=8.0)
    a, b = run(cfg, seed=3, fields=FIELDS), run(cfg, seed=3, engine="numpy", fields=FIELDS)
    for name in ("t_s", "t_true_s", "q_nb", "omega_true_rad_s", "f_true_m_s2", "temp_degc"):
        x, y = getattr(a, name), getattr(b, name)
        assert float(np.max(np.abs(x - y))) <= REL * float(np.max(np.abs(y))), name
    # counts: a ~1e-15 difference before rounding flips a count only at a near-exact tie
    for x, y in ((a.gyro_counts, b.gyro_counts), (a.accel_counts, b.accel_counts)):
        d = np.abs(x.astype(np.int32) - y)
        assert d.max() <= 1 and np.count_nonzero(d) <= max(1, d.size // 10_000)
    np.testing.assert_array_equal(a.temp_counts, b.temp_counts)


def test_compiled_stream_equals_batch_bit_for_bit():
    cfg = _cfg(Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=79)), duration_s=12.0)
    batch = run(cfg, seed=8, fields=FIELDS)
    sim = Simulation(cfg, seed=8, fields=FIELDS)
    parts = []
    while (b := sim.read(333)) is not None:
        parts.append(b)
    got = SampleBlock.concatenate(parts)
    for name in FLOATS:
        np.testing.assert_array_equal(getattr(got, name), getattr(batch, name))


def test_float32_is_the_float64_run_rounded():
    cfg = _cfg()
    a, b = run(cfg, seed=4, dtype=np.float32, fields=FIELDS), run(cfg, seed=4, fields=FIELDS)
    for name in FLOATS:
        x = getattr(a, name)
        assert x.dtype == np.float32
        np.testing.assert_array_equal(x, getattr(b, name).astype(np.float32))


def test_bad_engine_and_dtype():
    with pytest.raises(ValueError, match="engine"):
        Simulation(_cfg(), seed=0, engine="fortran")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dtype"):
        Simulation(_cfg(), seed=0, dtype=np.int16)  # type: ignore[arg-type]


def test_chain_blocks_hold_no_internal_rate_arrays():
    # DLPF_CFG 0 -> 100 Hz: a block of 128 outputs is computed from 10 240 internal samples; a
    # kept view of those would hold 80x its own size (issue 11: 3.9 MB per 512 samples)
    cfg = _cfg(Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=79)), duration_s=10.0)
    for engine in ("compiled", "numpy"):
        b = Simulation(cfg, seed=1, engine=engine, fields=FIELDS).read_block()
        assert b is not None
        for f in dataclasses.fields(b):
            v = getattr(b, f.name)
            if isinstance(v, np.ndarray):
                owner = v if v.base is None else v.base
                assert owner.nbytes <= 2 * v.nbytes, (engine, f.name, owner.nbytes, v.nbytes)


def test_run_allocates_only_the_fields_asked_for_once():
    # 300 000 samples. Every float field: 176 bytes per sample in float64, 88 in float32; the
    # default fields (t_s, gyro, accel: a scenario's default output) 56 and 28. Beside them a
    # run holds one generation block while it works (2 048 samples: ~1-2 MB), so 24 MiB of
    # slack for all fields; for the default fields issue 11's bound itself, 100 bytes per
    # sample in all (30 MB here). The old run() built all 22 columns and concatenated them at
    # the end: 360 bytes per sample measured.
    cfg = SimulationConfig(duration_s=300.0, sampling=IdealSampling(fs_hz=1000.0), imu=EVERY_TERM,
                           motion=Motion(attitude=SINES))
    run(cfg, seed=0, dtype=np.float32, engine="compiled")  # kernels and imports out of the measurement
    for fields, dtype, out_bytes in ((FLOATS, np.float64, 176), (FLOATS, np.float32, 88),
                                     (DEFAULT_FIELDS, np.float64, 56), (DEFAULT_FIELDS, np.float32, 28)):
        tracemalloc.start()
        b = run(cfg, seed=0, dtype=dtype, fields=fields)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        held = [n for n in FIELDS if getattr(b, n) is not None]
        assert tuple(held) == tuple(n for n in FIELDS if n in fields)
        assert sum(getattr(b, n).nbytes for n in held) == out_bytes * b.n
        assert peak <= out_bytes * b.n + 24 * 2**20, (dtype, peak / b.n)
        if fields == DEFAULT_FIELDS:
            assert peak <= 100 * b.n, (dtype, peak / b.n)


def test_a_field_does_not_depend_on_the_others_asked_for():
    # the fused kinematics skip the attitude when no field needs it; the rate and the force
    # (hence gyro and accel) are computed the same way either way: the same bits
    cfg = _cfg(motion=Motion(attitude=SINES), duration_s=3.0)
    every = run(cfg, seed=6, fields=FIELDS)
    for fields in (DEFAULT_FIELDS, ("gyro_rad_s",), ("euler_rad", "accel_m_s2"), ("omega_true_rad_s",)):
        b = run(cfg, seed=6, fields=fields)
        for name in FIELDS:
            v = getattr(b, name)
            if name in fields or name == "t_s":
                np.testing.assert_array_equal(v, getattr(every, name), err_msg=name)
            else:
                assert v is None, name
    with pytest.raises(ValueError, match="unknown 'gyro'"):
        Simulation(cfg, seed=0, fields=("gyro",))
    with pytest.raises(ValueError, match="sequence of names"):
        run(cfg, seed=0, fields="gyro_rad_s")


def test_warm_compiles_every_kernel_and_each_releases_the_gil_and_is_cached():
    from sim_core import normals

    kernels.warm()
    for k in (kernels.euler_kinematics, kernels.euler_profile_kinematics, kernels.quat_to_euler,
              kernels.errors_and_noise, kernels.sos_filter_keep, normals.fill):
        assert k.signatures, k
        assert k.targetoptions["nogil"] is True, k  # generation threads run beside the event loop
        assert type(k._cache).__name__ == "FunctionCache", k  # compiled once per machine


def test_the_image_compiles_the_kernels_at_build_time_into_a_writable_cache():
    # the installed package is read-only for the service user and it has no home directory:
    # without NUMBA_CACHE_DIR numba has nowhere to cache and the first request compiles (~10 s)
    text = (pathlib.Path(__file__).resolve().parents[1] / "Dockerfile").read_text()
    assert "ENV NUMBA_CACHE_DIR=" in text
    assert "kernels.warm()" in text and 'chown -R imutwin "$NUMBA_CACHE_DIR"' in text


def test_importing_the_core_imports_neither_scipy_signal_nor_numba():
    # start-up time (issue 11: the CLI spent 2-4 s before its first sample, mostly importing
    # scipy.signal); they are imported by the first block that needs them
    code = ("import sys, sim_core.simulation, sim_core.chip.chain, sim_core.motion, sim_core.noise;"
            "print(sorted(m for m in ('scipy.signal', 'scipy.optimize', 'scipy.interpolate', 'numba')"
            " if m in sys.modules))")
    root = pathlib.Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root)
    assert out.stdout.strip() == "[]"


# Short runs execute the kernels interpreted (ADR 0004, "Short runs"). The sampler cases:
# ideal sampling with the fused Euler kinematics, the numpy kinematics (body rates), and the
# chip at 8 kHz inside (DLPF_CFG 0) and 1 kHz (DLPF_CFG 3), each <= 4 096 internal samples.
_SHORT = """
import sys, math, numpy as np
sys.path.insert(0, {root!r})
from tests.test_kernels import short_runs
from sim_core import kernels
from sim_core.simulation import FIELDS
out = {{}}
for name, cfg in short_runs():
    b = __import__("sim_core.simulation", fromlist=["run"]).run(cfg, seed=11, fields=FIELDS)
    for f, v in vars(b).items():
        if isinstance(v, np.ndarray):
            out[name + "/" + f] = v
assert not kernels.is_compiled() and "numba" not in sys.modules, "a short run compiled"
np.savez({path!r}, **out)
"""


def short_runs():
    chip0 = Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=7))
    chip3 = Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=3, smplrt_div=9))
    body = Motion(attitude=BodyRateLaw(rate_x=Profile(segments=(Sinusoid(amplitude=0.5, frequency_hz=0.7,
                                                                       duration_s=math.inf),))))
    return [("ideal", _cfg(duration_s=4.0)), ("body-rates", _cfg(motion=body, duration_s=2.0)),
            ("dlpf0", _cfg(chip0, duration_s=0.3)), ("dlpf3", _cfg(chip3, duration_s=2.0))]


def test_a_short_run_interpreted_gives_the_compiled_bits(tmp_path):
    # the interpreter runs the kernels' own code: the same IEEE operations in the same order
    # and the same libm calls as numba's machine code (no fastmath, so no FMA contraction
    # nor reassociation), hence the same bits; a fresh process runs them interpreted
    root = str(pathlib.Path(__file__).resolve().parents[1])
    path = str(tmp_path / "short.npz")
    subprocess.run([sys.executable, "-c", _SHORT.format(root=root, path=path)], check=True, cwd=root)
    kernels.compile_all()
    got = np.load(path)
    n = 0
    for name, cfg in short_runs():
        b = run(cfg, seed=11, fields=FIELDS)
        for f, v in vars(b).items():
            if isinstance(v, np.ndarray):
                np.testing.assert_array_equal(got[name + "/" + f], v, err_msg=f"{name}/{f}")
                n += 1
    assert n == len(got.files)


def test_a_kernel_runs_while_another_thread_holds_the_interpreter():
    # nogil=True: while one thread is inside a kernel, a second thread keeps executing Python.
    # The kernel gets ~0.1-0.5 s of work (the DLPF over 2 M samples); the counter thread must
    # advance in the middle half of the call. Holding the GIL, the call (one bytecode) would
    # keep the counter out from its start to its end: no tick there at all.
    import threading
    import time

    from sim_core.chip import dlpf

    kernels.warm()

    sos, stage_end, complement = dlpf.realisation(dlpf.dlpf_design(0, "gyro"))
    n = 2_000_000
    x = np.random.default_rng(0).normal(size=(n, 3))
    keep = np.arange(0, n, 8, dtype=np.int64)
    out = np.empty((keep.size, 3))
    inside = threading.Event()
    done = threading.Event()
    ticks_inside = []

    def count() -> None:
        inside.wait()
        k = 0
        while not done.is_set():
            k += 1
            if k % 1000 == 0:
                ticks_inside.append(time.perf_counter())

    t = threading.Thread(target=count)
    t.start()
    zi = np.zeros((sos.shape[0], 2, 3))
    t0 = time.perf_counter()
    inside.set()
    kernels.sos_filter_keep(x, zi, sos, stage_end, complement, keep, out)
    t1 = time.perf_counter()
    done.set()
    t.join()
    lo, hi = t0 + 0.25 * (t1 - t0), t0 + 0.75 * (t1 - t0)
    during = [s for s in ticks_inside if lo < s < hi]
    assert len(during) >= 10, (len(during), t1 - t0)
