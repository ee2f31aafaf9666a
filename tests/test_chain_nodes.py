"""The chain's node path (docs/adr/0013-chain-motion-at-nodes.md) against the internal path.

The node path evaluates the motion at nodes and filters the cubic between them exactly; its
only error is the cubic's, bounded from the motion by sim_core/derivative_bounds.py. The
noise is the same on both paths (the same keyed draws: the slow terms at their own samples,
the white noise at the outputs, ADR 0007), so a run with its noise on differs from the
internal path's only by the interpolation error, which must stay within the bound.
"""

import math

import numpy as np
import pytest

from sim_core import derivative_bounds as db
from sim_core.chip import dlpf, nodes
from sim_core.chip.chain import Mpu6050Chain, Mpu6050Settings, Saturation
from sim_core.errors import AccelErrors, GyroErrors
from sim_core.motion import EulerProfileLaw, Motion, constant_rates_law
from sim_core.noise import AccelNoise, GyroNoise
from sim_core.profiles import ConstantSlope, Hold, Profile, RampTo, Sinusoid
from sim_core.simulation import ImuModel, SampleBlock, Simulation, SimulationConfig, run
from sim_core.temperature import TableTemperature, WarmupTemperature

DEG = math.pi / 180.0
S100 = Mpu6050Settings(dlpf_cfg=0, smplrt_div=79)  # gyro 8 kHz, accel 1 kHz -> 100 Hz: D = 80
# the full error model and every noise term (bench/bench_core.py's workload, datasheet densities)
IMU = ImuModel(
    gyro=GyroErrors(bias_rad_s=(0.01, -0.02, 0.005), bias_tempco_rad_s_per_degc=(1e-4, -1e-4, 5e-5),
                    nonorthogonality_rad=(0.001, -0.002, 0.0015, 0.001, -0.001, 0.002),
                    scale_error=(0.01, -0.01, 0.005)),
    accel=AccelErrors(bias_m_s2=(0.1, -0.2, 0.3), bias_tempco_m_s2_per_degc=(1e-3, 1e-3, 2e-3),
                      misalignment_rad=(0.002, -0.001, 0.003), scale_error=(0.01, 0.0, -0.01)),
    gyro_noise=GyroNoise(density_rad_s_rthz=(0.005 * DEG,) * 3, bias_instability_rad_s=(5 * DEG / 3600,) * 3,
                         rrw_rad_s_rts=(1e-5,) * 3),
    accel_noise=AccelNoise(density_m_s2_rthz=(4e-3,) * 3, bias_instability_m_s2=(5e-4,) * 3,
                           rrw_m_s2_rts=(1e-5,) * 3))


def _sines(*angles: tuple[float, float]) -> Motion:
    return Motion(attitude=EulerProfileLaw(**{
        axis: Profile(segments=(Sinusoid(amplitude=a, frequency_hz=f, duration_s=math.inf),) if a else ())
        for axis, (a, f) in zip(("heading", "pitch", "roll"), angles, strict=True)}))


BENCH_MOTION = _sines((1.0, 0.1), (0.3, 0.3), (0.5, 0.2))
# breakpoints: a ramp (the rate steps from 20 deg/s to 0 between two samples), a slope, a
# sinusoid starting mid-run, so some intervals are computed on the internal grid
BREAKS = Motion(attitude=EulerProfileLaw(
    heading=Profile(segments=(Hold(duration_s=0.3), RampTo(target=0.4, slope_limit=20 * DEG),
                              Sinusoid(amplitude=0.2, frequency_hz=0.5, duration_s=math.inf))),
    pitch=Profile(segments=(ConstantSlope(slope=0.05, duration_s=1.234), Hold(duration_s=math.inf))),
    roll=Profile(initial=0.1, segments=(Hold(duration_s=0.777),
                                        Sinusoid(amplitude=0.3, frequency_hz=1.0, duration_s=math.inf)))))
WARMUP = WarmupTemperature(ambient_degc=25.0, rise_degc=10.0, tau_s=300.0)


def _cfg(chain: Mpu6050Chain, motion: Motion, duration_s: float, temperature=WARMUP) -> SimulationConfig:
    return SimulationConfig(duration_s=duration_s, sampling=chain, imu=IMU, motion=motion,
                            temperature=temperature)


def _pre_adc(cfg: SimulationConfig) -> tuple[Simulation, SampleBlock]:
    sim = Simulation(cfg, seed=3, pre_adc=True,
                     fields=("t_s", "gyro_rad_s", "accel_m_s2", "omega_true_rad_s"))
    return sim, SampleBlock.concatenate(list(sim.blocks()))


def _spectral_derivative(f: np.ndarray, period_s: float, order: int) -> np.ndarray:
    """d^order/dt^order of a periodic series sampled over one period (exact for band-limited f)."""
    k = np.fft.rfftfreq(f.shape[0], d=period_s / f.shape[0]) * 2 * math.pi
    return np.fft.irfft(np.fft.rfft(f, axis=0) * ((1j * k) ** order)[:, None], n=f.shape[0], axis=0)


# ---------------------------------------------------------------------------- the bounds


def test_trig_bound_holds_and_is_tight_for_sin_of_a_sinusoid():
    # sin(A sin(w t)): the bound of its 4th derivative is w^4 (A^4 + 6 A^3 + 7 A^2 + A) (the
    # Touchard polynomial: Faa di Bruno with every derivative of sin <= 1); the true maximum
    # comes from the spectral derivative over one period (4096 samples: exact to ~1e-9 here)
    for amp, om in ((0.3, 2.0), (1.0, 1.0), (2.0, 0.5)):
        t = np.arange(4096) * (2 * math.pi / om) / 4096
        f = np.sin(amp * np.sin(om * t))[:, None]
        true4 = float(np.max(np.abs(_spectral_derivative(f, 2 * math.pi / om, 4))))
        bound = db.trig(amp * om ** np.arange(1, 6))[4]
        assert bound == pytest.approx(om ** 4 * (amp ** 4 + 6 * amp ** 3 + 7 * amp ** 2 + amp), rel=1e-12)
        assert true4 <= bound <= 15 * true4  # holds, and within about an order of magnitude


def test_euler_signal_bounds_hold_for_the_bench_motion():
    # the body rate and gravity in the body of bench/bench_core.py's motion (periods 10, 3.3,
    # 5 s: one common period of 10 s), 4th derivatives by the spectral method against the bound
    from sim_core import kernels
    from sim_core.simulation import _profile_tables

    law = BENCH_MOTION.attitude
    n = 8192
    t = np.arange(n) * 10.0 / n
    q, w, f = np.empty((0, 4)), np.empty((n, 3)), np.empty((n, 3))
    tables = _profile_tables((law.heading, law.pitch, law.roll))
    kernels.euler_profile_kinematics(t, *tables, 9.80665, q, w, f)
    bw, bf = db.euler_signal_bounds(law.heading, law.pitch, law.roll, 9.80665)
    w4 = np.max(np.abs(_spectral_derivative(w, 10.0, 4)))
    f4 = np.max(np.abs(_spectral_derivative(f, 10.0, 4)))
    assert w4 <= bw[4] and f4 <= bf[4]
    assert np.max(np.abs(w)) <= bw[0] and np.max(np.abs(f)) <= bf[0]


def test_breakpoints_name_every_derivative_jump():
    rows = db.profile_breakpoints(BREAKS.attitude.heading)
    # hold 0..0.3, ramp 0.3.. (moves 0.4 rad at 20 deg/s = 1.1459 s), sinusoid from the ramp's end
    assert rows.tolist() == pytest.approx([0.0, 0.3, 0.3 + 0.4 / (20 * DEG), 0.3 + 0.4 / (20 * DEG)])
    table = TableTemperature(times_s=(0.0, 5.0, 9.0), temps_degc=(20.0, 30.0, 25.0))
    _, pts = db.temperature_bounds(table, 10.0)
    assert pts.tolist() == [0.0, 5.0, 9.0]


# ---------------------------------------------------------------------------- the filter


def _poly_signal(h: int, n_int: int, d: int, coeffs: np.ndarray, exact_at: tuple[int, ...],
                 rng: np.random.Generator) -> tuple[nodes.NodeSignal, np.ndarray]:
    """A cubic ``sum_p c_p (i / h)^p`` (i the sample, (4, 3) coefficients) at nodes -1 .. n + 1,
    a few intervals replaced by arbitrary samples (a step), random slow sums; and the input
    it stands for, written out sample by sample independently of nodes.node_input."""
    u = np.arange(-1, n_int + 2, dtype=np.float64)
    v = np.stack([np.polyval(coeffs[::-1, a], u) for a in range(3)], axis=1)
    i = np.arange(n_int * h)
    x = np.stack([np.polyval(coeffs[::-1, a], i / h) for a in range(3)], axis=1)
    exact = np.full(n_int, -1, dtype=np.int64)
    xe = np.empty((len(exact_at) * h, 3))
    for e, m in enumerate(exact_at):
        exact[m] = e
        xe[e * h:(e + 1) * h] = np.where(np.arange(h)[:, None] < h // 3, 1.0, -2.0) * coeffs[0]
        x[m * h:(m + 1) * h] = xe[e * h:(e + 1) * h]
    slow = rng.standard_normal((n_int * h // d, 3)) * 1e-3
    prev0 = rng.standard_normal(3) * 1e-3
    s_idx = i // d
    prev = np.vstack([prev0, slow])[s_idx]
    x += prev + (slow[s_idx] - prev) * (((i - s_idx * d) + 1) / d)[:, None]
    return nodes.NodeSignal(v=v, exact=exact, xe=xe, slow=slow, slow_prev=prev0, slow_decimation=d), x


def _split(sig: nodes.NodeSignal, h: int, parts: int) -> list[nodes.NodeSignal]:
    """The signal cut into ``parts`` blocks, as the simulation cuts a run."""
    n = sig.exact.shape[0] // parts
    per_slow = sig.slow_decimation // math.gcd(sig.slow_decimation, h)
    out = []
    for p in range(parts):
        lo = p * n
        ex = sig.exact[lo:lo + n]
        rows = ex[ex >= 0]
        new_ex = np.where(ex >= 0, np.arange(ex.shape[0]), -1)
        new_ex[ex >= 0] = np.arange(rows.shape[0])
        xe = np.concatenate([sig.xe[r * h:(r + 1) * h] for r in rows]) if rows.shape[0] else np.empty((0, 3))
        s_lo = lo * h // sig.slow_decimation
        s_n = n * h // sig.slow_decimation
        out.append(nodes.NodeSignal(v=sig.v[lo:lo + n + 3], exact=new_ex.astype(np.int64), xe=xe,
                                    slow=sig.slow[s_lo:s_lo + s_n],
                                    slow_prev=sig.slow_prev if p == 0 else sig.slow[s_lo - 1],
                                    slow_decimation=sig.slow_decimation))
    assert per_slow >= 1
    return out


@pytest.mark.parametrize(("cfg", "sensor", "h", "step", "d"), [
    (0, "gyro", 80, 80, 64), (0, "gyro", 16, 80, 64), (0, "accel", 10, 10, 8), (3, "gyro", 20, 20, 64),
    (6, "accel", 5, 10, 8)])
def test_node_filter_is_exact_for_cubic_input_across_blocks(cfg, sensor, h, step, d):
    # a cubic through the nodes is the cubic itself, so the node path's output must be the
    # real filter's (dlpf.filter_step, the internal path's realisation) on the written-out
    # input to rounding: 1e-12 of the signal's scale; in 4 blocks with the state carried
    filt = dlpf.dlpf_design(cfg, sensor)
    rng = np.random.default_rng(5)
    n_int = 4 * 3 * 64 * step // h // math.gcd(64, step)  # whole slow samples in each of 4 blocks
    coeffs = np.array([[0.3, -0.2, 0.1], [0.01, 0.02, -0.03], [-1e-4, 2e-4, 1e-4], [1e-6, -2e-6, 3e-6]])
    sig, x = _poly_signal(h, n_int, d, coeffs, (1, 7, n_int // 2), rng)
    y_ref, _ = dlpf.filter_step(filt, dlpf.filter_steady_state(filt, x[0]), x)
    state, got = None, []
    for part in _split(sig, h, 4):
        y, state = nodes.node_filter(filt, part, h, step, state)
        got.append(y)
    y = np.concatenate(got)
    scale = float(np.max(np.abs(x)))
    assert np.max(np.abs(y - y_ref[::step])) <= 1e-12 * scale
    np.testing.assert_allclose(nodes.node_filter_reference(filt, sig, h, step), y_ref[::step], rtol=0,
                               atol=1e-13 * scale)
    np.testing.assert_allclose(nodes.node_input(sig, h), x, rtol=0, atol=1e-14 * scale)


def test_a_wrong_node_weight_fails_the_exactness_check(monkeypatch):
    # the power of the test above: W_q built with A^(h-j) instead of A^(h-1-j) (one sample off)
    filt = dlpf.dlpf_design(0, "gyro")
    good = nodes.node_tables(filt, 80)
    bad = nodes.NodeTables(h=80, a=good.a, b=good.b, c=good.c, dd=good.dd, ah=good.ah, wn=good.wn @ good.a.T,
                           ss=good.ss)
    monkeypatch.setattr(nodes, "node_tables", lambda f, h: bad)
    rng = np.random.default_rng(5)
    coeffs = np.array([[0.3, -0.2, 0.1], [0.01, 0.02, -0.03], [-1e-4, 2e-4, 1e-4], [1e-6, -2e-6, 3e-6]])
    sig, x = _poly_signal(80, 96, 64, coeffs, (), rng)
    y_ref, _ = dlpf.filter_step(filt, dlpf.filter_steady_state(filt, x[0]), x)
    y, _ = nodes.node_filter(filt, sig, 80, 80, None)
    assert np.max(np.abs(y - y_ref[::80])) > 1e-6 * float(np.max(np.abs(x)))


def test_impulse_l1_matches_the_filters_own_impulse_response():
    for cfg in (0, 3, 6):
        for sensor in ("gyro", "accel"):
            filt = dlpf.dlpf_design(cfg, sensor)
            x = np.zeros((16384, 3))
            x[0] = 1.0
            h, _ = dlpf.filter_step(filt, np.zeros(filt.state_shape), x)
            assert nodes.impulse_l1(filt) == pytest.approx(float(np.abs(h[:, 0]).sum()), rel=1e-11)


# ---------------------------------------------------------------------------- the whole chain


@pytest.mark.parametrize(("settings", "motion", "spacing"), [
    (S100, BENCH_MOTION, 80),  # the bench's case: one node per output
    (S100, BREAKS, 80),  # steps in the rate: the intervals next to them on the internal grid
    # 1 kHz inside, 50 Hz out, a 4-sample delay; the 1 Hz roll's bound at 20 ms is ~0.1 LSB
    # (16x the 10 ms one: the fourth power), so the nodes are every 10 ms, 2 per output
    (Mpu6050Settings(dlpf_cfg=3, smplrt_div=19), BREAKS, 10),
])
def test_node_path_matches_the_internal_path_within_its_bound(settings, motion, spacing):
    # noise on (the same draws on both paths): the pre-ADC difference is the interpolation's,
    # at most the bound the simulation derived (plus 1e-9 LSB of rounding in the filters)
    sim, a = _pre_adc(_cfg(Mpu6050Chain(settings=settings), motion, 12.0))
    ref_sim, b = _pre_adc(_cfg(Mpu6050Chain(settings=settings, motion_sampling="internal"), motion, 12.0))
    assert (sim.motion_sampling, sim.node_spacing, ref_sim.motion_sampling) == ("nodes", spacing, "internal")
    bound = sim.node_error_bound_lsb
    assert bound is not None and bound <= nodes.NODE_MAX_ERROR_LSB
    for name in ("gyro_pre_adc_lsb", "accel_pre_adc_lsb"):
        diff = float(np.max(np.abs(getattr(a, name) - getattr(b, name))))
        assert diff <= bound + 1e-9, name
    np.testing.assert_array_equal(a.t_s, b.t_s)
    np.testing.assert_allclose(a.omega_true_rad_s, b.omega_true_rad_s, rtol=0, atol=1e-12)


def test_without_the_exact_intervals_a_rate_step_breaks_the_bound(monkeypatch):
    # the power of the test above: a cubic across the ramp's step in the rate is off by a
    # large part of the step (20 deg/s = 2620 LSB), far beyond the bound
    sim, a = _pre_adc(_cfg(Mpu6050Chain(settings=S100), BREAKS, 3.0))
    monkeypatch.setattr(Simulation, "_exact_intervals", lambda self, m0, n: np.zeros(0, dtype=np.int64))
    _, b = _pre_adc(_cfg(Mpu6050Chain(settings=S100), BREAKS, 3.0))
    assert float(np.max(np.abs(a.gyro_pre_adc_lsb - b.gyro_pre_adc_lsb))) > 100 * sim.node_error_bound_lsb + 1


def test_stream_equals_batch_bit_for_bit_and_a_short_run_is_a_prefix():
    cfg = _cfg(Mpu6050Chain(settings=S100), BREAKS, 9.0)  # 900 samples: 7 blocks of 128 and a short one
    batch = run(cfg, seed=11, fields=("t_s", "gyro_rad_s", "accel_m_s2", "gyro_counts", "temp_degc"))
    for sizes in ((333,), (1, 2, 3, 5, 7), (128,)):
        sim = Simulation(cfg, seed=11, fields=("t_s", "gyro_rad_s", "accel_m_s2", "gyro_counts", "temp_degc"))
        assert sim.motion_sampling == "nodes"
        parts, k = [], 0
        while (b := sim.read(sizes[k % len(sizes)])) is not None:
            parts.append(b)
            k += 1
        got = SampleBlock.concatenate(parts)
        for name in ("t_s", "gyro_rad_s", "accel_m_s2", "gyro_counts", "temp_degc"):
            np.testing.assert_array_equal(getattr(got, name), getattr(batch, name))
    short = run(_cfg(Mpu6050Chain(settings=S100), BREAKS, 2.0), seed=11,
                fields=("t_s", "gyro_rad_s", "accel_m_s2"))
    np.testing.assert_array_equal(short.gyro_rad_s, batch.gyro_rad_s[:short.n])
    np.testing.assert_array_equal(short.accel_m_s2, batch.accel_m_s2[:short.n])


def test_checkpoint_resumes_the_node_path_exactly():
    cfg = _cfg(Mpu6050Chain(settings=S100), BENCH_MOTION, 12.0)  # 1 200 outputs: blocks of 512, 512, 176
    whole = run(cfg, seed=2)
    sim = Simulation(cfg, seed=2)
    first = [sim.read_block(), sim.read_block()]
    again = Simulation(cfg, seed=2, start=sim.checkpoint())
    rest = list(again.blocks())
    got = SampleBlock.concatenate([b for b in first if b is not None] + rest)
    np.testing.assert_array_equal(got.gyro_rad_s, whole.gyro_rad_s)


def test_the_spacing_shrinks_with_faster_motion_and_fast_motion_falls_back():
    def plan(motion: Motion, **kw) -> tuple[str, int | None]:
        sim = Simulation(_cfg(Mpu6050Chain(settings=S100, **kw), motion, 1.0), seed=1)
        return sim.motion_sampling, sim.node_spacing

    assert plan(_sines((0.1, 0.2), (0.1, 0.2), (0.1, 0.2))) == ("nodes", 80)
    mid = plan(_sines((0.0, 0.0), (0.0, 0.0), (0.5, 4.0)))  # 4 Hz roll: a bound of ~0.1 LSB at 10 ms
    assert mid[0] == "nodes" and mid[1] is not None and mid[1] < 80
    assert plan(_sines((0.0, 0.0), (0.0, 0.0), (0.5, 40.0))) == ("internal", None)  # 40 Hz: no spacing fits
    # forced: the smallest spacing, with its (larger) bound made visible
    fast = _sines((0, 0), (0, 0), (0.5, 40.0))
    sim = Simulation(_cfg(Mpu6050Chain(settings=S100, motion_sampling="nodes"), fast, 1.0), seed=1)
    assert sim.node_spacing == 8 and sim.node_error_bound_lsb > nodes.NODE_MAX_ERROR_LSB


def test_fallbacks_keep_the_internal_grid():
    slow = constant_rates_law(euler_rates_rad_s=(0.1, 0.0, 0.0))
    cases = {
        "front-end clip": Mpu6050Chain(settings=S100, saturation=Saturation(mode="front_end")),
        "white noise at the internal rate": Mpu6050Chain(settings=S100, white_noise="internal"),
        "decimation 1 (8 kHz out)": Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=0)),
        # 2 kHz out: no spacing of >= 4 gyro samples that is also whole in accel samples (8 each)
        "decimation 4 at DLPF_CFG 0": Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=3)),
        "asked": Mpu6050Chain(settings=S100, motion_sampling="internal"),
    }
    for name, chain in cases.items():
        cfg = SimulationConfig(duration_s=1.0, sampling=chain, imu=IMU, motion=Motion(attitude=slow))
        assert Simulation(cfg, seed=1).motion_sampling == "internal", name
    cfg = SimulationConfig(duration_s=1.0, sampling=Mpu6050Chain(settings=S100), imu=IMU,
                           motion=Motion(attitude=slow))
    assert Simulation(cfg, seed=1).motion_sampling == "nodes"
    assert Simulation(cfg, seed=1, engine="numpy").motion_sampling == "internal"  # the readable reference
    from sim_core.motion import BodyRateLaw

    body = Motion(attitude=BodyRateLaw(rate_z=Profile(initial=0.1)))  # body rates, integrated: not Euler
    c = SimulationConfig(duration_s=1.0, sampling=Mpu6050Chain(settings=S100), imu=IMU, motion=body)
    assert Simulation(c, seed=1).motion_sampling == "internal"
    forced = SimulationConfig(duration_s=1.0, sampling=Mpu6050Chain(settings=S100, motion_sampling="nodes"),
                              imu=IMU, motion=body)
    with pytest.raises(ValueError, match="motion_sampling 'nodes' is not possible"):
        Simulation(forced, seed=1)
    with pytest.raises(ValueError, match="motion_sampling must be"):
        Mpu6050Chain(settings=S100, motion_sampling="sometimes")  # type: ignore[arg-type]


def test_below_decimation_16_auto_takes_the_nodes_and_with_them_the_output_rate_white_noise():
    # bench/bench_chain_paths.py (ADR 0013, "auto"): at decimation 8 and 10 the node path is
    # ~1.5x the internal one, while the output-rate white draw alone is 0.86-0.96x; so "auto"
    # takes both together where the nodes fit, and keeps the internal-rate white noise (the
    # same random stream as before) where they do not
    s8 = Mpu6050Settings(dlpf_cfg=0, smplrt_div=7)
    auto = Simulation(_cfg(Mpu6050Chain(settings=s8), BENCH_MOTION, 2.0), seed=4)
    assert not Mpu6050Chain(settings=s8).white_noise_in_sampler  # the chain alone would not
    assert (auto.motion_sampling, auto.node_spacing, auto._white_in_sampler) == ("nodes", 8, True)
    from sim_core.motion import BodyRateLaw

    body = Motion(attitude=BodyRateLaw(rate_z=Profile(initial=0.1)))
    a = run(_cfg(Mpu6050Chain(settings=s8), body, 2.0), seed=4)
    b = run(_cfg(Mpu6050Chain(settings=s8, white_noise="internal"), body, 2.0), seed=4)
    np.testing.assert_array_equal(a.gyro_rad_s, b.gyro_rad_s)
    # and at decimation 8 the node path is within its bound of the internal path, noise drawn
    # the same way (white at the outputs) on both
    _, x = _pre_adc(_cfg(Mpu6050Chain(settings=s8), BENCH_MOTION, 4.0))
    _, y = _pre_adc(_cfg(Mpu6050Chain(settings=s8, white_noise="output", motion_sampling="internal"),
                         BENCH_MOTION, 4.0))
    assert float(np.max(np.abs(x.gyro_pre_adc_lsb - y.gyro_pre_adc_lsb))) <= auto.node_error_bound_lsb + 1e-9



def test_the_slow_noise_terms_pass_the_node_path_exactly():
    # only the slow terms (flicker's Gauss-Markov sum and random walks, no white noise, no
    # motion, no errors): their line between slow samples is filtered exactly on its own slow
    # intervals (64 gyro samples, 8 accel), so the node path equals the internal path to
    # rounding, not merely within the cubic's bound (here 0: a level chip has no derivatives)
    slow_only = ImuModel(
        gyro_noise=GyroNoise(bias_instability_rad_s=(5 * DEG / 3600,) * 3, rrw_rad_s_rts=(1e-3,) * 3),
        accel_noise=AccelNoise(bias_instability_m_s2=(5e-4,) * 3, rrw_m_s2_rts=(1e-3,) * 3))
    level = Motion(attitude=EulerProfileLaw())
    runs = []
    for ms in ("auto", "internal"):
        cfg = SimulationConfig(duration_s=30.0, sampling=Mpu6050Chain(settings=S100, motion_sampling=ms),
                               imu=slow_only, motion=level)
        runs.append(_pre_adc(cfg))
    (sim, a), (_, b) = runs
    assert sim.motion_sampling == "nodes" and sim.node_error_bound_lsb == 0.0
    for name in ("gyro_pre_adc_lsb", "accel_pre_adc_lsb"):
        x, y = getattr(a, name), getattr(b, name)
        walk = float(np.max(np.abs(y - y[0])))  # the slow terms move the output by this much
        assert walk > 1.0  # LSB: a random walk of 1e-3 per root second over 30 s
        assert float(np.max(np.abs(x - y))) <= 1e-9 * max(1.0, float(np.max(np.abs(y)))), name


def test_the_compiled_adc_gives_the_numpy_adcs_bits():
    # chain_kernels.adc_counts (the node path's ADC): the same products, ties to even, int16
    # saturation and decoding as adc's numpy arithmetic, bit for bit (ties and a clip included)
    from sim_core.chip.chain import adc

    ch = Mpu6050Chain()
    rng = np.random.default_rng(1)
    g, a = rng.standard_normal((4000, 3)) * 5.0, rng.standard_normal((4000, 3)) * 30.0
    g[0] = np.array([0.5, -0.5, 2.5]) / ch.gyro_lsb_per_rad_s  # exact ties: 0, -0, 2
    a[0] = np.array([1.5, -2.5, 1e9]) / ch.accel_lsb_per_m_s2  # 2, -2, saturated
    t = np.full(4000, 30.0)
    x = adc(ch.spec, g, a, None, None, t, ch.gyro_lsb_per_rad_s, ch.accel_lsb_per_m_s2)
    y = adc(ch.spec, g, a, None, None, t, ch.gyro_lsb_per_rad_s, ch.accel_lsb_per_m_s2, compiled=True)
    for name in ("gyro_rad_s", "accel_m_s2", "gyro_counts", "accel_counts", "temp_counts", "gyro_pre_adc_lsb",
                 "accel_pre_adc_lsb"):
        u, v = getattr(x, name), getattr(y, name)
        assert u.dtype == v.dtype and np.array_equal(u, v), name
    assert y.accel_counts[0].tolist() == [2, -2, 32767] and y.gyro_counts[0].tolist() == [0, 0, 2]
