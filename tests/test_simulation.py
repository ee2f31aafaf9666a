"""The simulation: block-based reproducibility, outputs, and the model end to end."""

import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest

from sim_core.errors import AccelErrors, GyroErrors
from sim_core.motion import Motion, constant_rates_law
from sim_core.noise import AccelNoise, GyroNoise
from sim_core.recordings import packaged_recording
from sim_core.simulation import (
    FIELDS,
    MOTION_SHARE,
    IdealSampling,
    ImuModel,
    SampleBlock,
    Simulation,
    SimulationConfig,
    block_granule,
    block_samples,
    run,
)
from sim_core.temperature import LinearRampTemperature

FULL_IMU = ImuModel(
    gyro=GyroErrors(bias_rad_s=(0.01, -0.02, 0.005), nonorthogonality_rad=(0.001,) * 6,
                    bias_tempco_rad_s_per_degc=(1e-4, 0, 0), turn_on_bias_sigma_rad_s=(1e-3,) * 3),
    accel=AccelErrors(misalignment_rad=(0.002, -0.001, 0.003), scale_error=(0.01, 0, -0.01)),
    gyro_noise=GyroNoise(density_rad_s_rthz=(8.7e-5,) * 3, bias_instability_rad_s=(2e-5,) * 3,
                         rrw_rad_s_rts=(1e-6,) * 3, gm_sigma_rad_s=(1e-4,) * 3, gm_tau_s=5.0),
    accel_noise=AccelNoise(density_m_s2_rthz=(4e-3,) * 3, bias_instability_m_s2=(1e-4,) * 3),
)


def _config(duration_s=5.3, fs=200.0, imu=FULL_IMU):
    return SimulationConfig(
        duration_s=duration_s, sampling=IdealSampling(fs_hz=fs), imu=imu,
        motion=Motion(attitude=constant_rates_law(euler_rates_rad_s=(0.2, 0.1, -0.3))),
        temperature=LinearRampTemperature(start_degc=20.0, rate_degc_s=0.5))


def _all_arrays(b: SampleBlock):
    return [b.t_s, b.q_nb, b.omega_true_rad_s, b.f_true_m_s2, b.temp_degc, b.gyro_rad_s,
            b.accel_m_s2]


@pytest.mark.parametrize("chunk", [1, 7, 1000])
def test_reads_of_any_size_equal_the_batch_bit_for_bit(chunk):
    cfg = _config(duration_s=25.3)  # 5 060 samples: two whole 2 048-sample blocks and a short one
    batch = run(cfg, seed=42, fields=FIELDS)
    assert batch.n == math.floor(25.3 * 200)
    sim = Simulation(cfg, seed=42, fields=FIELDS)
    parts = []
    while (b := sim.read(chunk)) is not None:
        assert b.n <= chunk
        parts.append(b)
    got = SampleBlock.concatenate(parts)
    for x, y in zip(_all_arrays(got), _all_arrays(batch), strict=True):
        np.testing.assert_array_equal(x, y)
    assert sim.done


def test_simulations_sharing_motion_give_the_unshared_bits_and_compute_each_block_once():
    # three seeds of one config (one motion law): the first computes each block's kinematics,
    # the other two take them; every array equals an unshared run's, bit for bit
    cfg = _config(duration_s=25.3)  # 3 blocks (two whole, one short)
    MOTION_SHARE.clear()
    hits0, misses0 = MOTION_SHARE.hits, MOTION_SHARE.misses
    sims = [Simulation(cfg, seed=s, fields=FIELDS, share_motion=True) for s in (1, 2, 3)]
    blocks: list[list[SampleBlock]] = [[], [], []]
    for _ in range(3):  # in lockstep, as a crowd of streams reads them
        for i, sim in enumerate(sims):
            b = sim.read_block()
            assert b is not None
            blocks[i].append(b)
    assert all(sim.read_block() is None for sim in sims)
    assert (MOTION_SHARE.misses - misses0, MOTION_SHARE.hits - hits0) == (3, 6)
    for seed, got in zip((1, 2, 3), blocks, strict=True):
        want = run(cfg, seed=seed, fields=FIELDS)
        for x, y in zip(_all_arrays(SampleBlock.concatenate(got)), _all_arrays(want), strict=True):
            np.testing.assert_array_equal(x, y)
    shared = blocks[1][0].omega_true_rad_s
    assert shared is blocks[2][0].omega_true_rad_s  # one array, not a copy per simulation
    with pytest.raises(ValueError, match="read-only"):
        shared[0, 0] = 0.0  # a consumer that wrote into it would change the other streams' truth


def test_motion_is_shared_only_by_the_same_law_and_time_grid():
    MOTION_SHARE.clear()
    a, b = _config(duration_s=5.3), _config(duration_s=5.3)  # equal laws, distinct objects
    misses0 = MOTION_SHARE.misses
    for cfg in (a, b):
        Simulation(cfg, seed=0, share_motion=True).read_block()
    assert MOTION_SHARE.misses - misses0 == 2  # identity, not equality: no hash of the law per block
    Simulation(a, seed=0, share_motion=False).read_block()
    assert MOTION_SHARE.misses - misses0 == 2  # unshared simulations never touch it


def test_seed_changes_noise_not_truth():
    a, b = run(_config(), seed=1, fields=FIELDS), run(_config(), seed=2, fields=FIELDS)
    np.testing.assert_array_equal(a.q_nb, b.q_nb)
    assert not np.array_equal(a.gyro_rad_s, b.gyro_rad_s)


_HASH_SNIPPET = """
import hashlib, sys
sys.path.insert(0, {root!r})
from tests.test_simulation import _config
from sim_core.simulation import run
b = run(_config(), seed=9)
print(hashlib.sha256(b.gyro_rad_s.tobytes() + b.accel_m_s2.tobytes()).hexdigest())
"""


def test_same_seed_same_bits_after_process_restart():
    import pathlib

    root = str(pathlib.Path(__file__).resolve().parents[1])
    b = run(_config(), seed=9)
    here = hashlib.sha256(b.gyro_rad_s.tobytes() + b.accel_m_s2.tobytes()).hexdigest()
    out = subprocess.run([sys.executable, "-c", _HASH_SNIPPET.format(root=root)],
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == here


def test_ideal_sensor_measures_truth_exactly():
    b = run(_config(imu=ImuModel()), seed=0, fields=FIELDS)
    np.testing.assert_array_equal(b.gyro_rad_s, b.omega_true_rad_s)
    np.testing.assert_array_equal(b.accel_m_s2, b.f_true_m_s2)
    np.testing.assert_allclose(np.linalg.norm(b.f_true_m_s2, axis=1), 9.80665, rtol=1e-13)


def test_temperature_drives_gyro_bias():
    imu = ImuModel(gyro=GyroErrors(bias_rad_s=(0.01, 0, 0), bias_tempco_rad_s_per_degc=(2e-4, 0, 0)))
    cfg = SimulationConfig(duration_s=20.0, sampling=IdealSampling(fs_hz=50.0), imu=imu,
                           temperature=LinearRampTemperature(start_degc=25.0, rate_degc_s=1.0))
    b = run(cfg, seed=0, fields=FIELDS)
    # at rest: w_x = B(T0) + K_T (T - T0) with T - T0 = t
    np.testing.assert_allclose(b.gyro_rad_s[:, 0], 0.01 + 2e-4 * b.t_s, atol=1e-15)
    np.testing.assert_allclose(b.temp_degc, 25.0 + b.t_s)


def test_white_noise_sigma_follows_datasheet_density():
    # one-sided density N_d: sigma at fs = N_d sqrt(fs / 2); 0.005 deg/s/rtHz at 200 Hz
    nd = math.radians(0.005)
    imu = ImuModel(gyro_noise=GyroNoise(density_rad_s_rthz=(nd,) * 3))
    b = run(SimulationConfig(duration_s=200.0, sampling=IdealSampling(fs_hz=200.0), imu=imu),
            seed=3, fields=FIELDS)
    sd = (b.gyro_rad_s - b.omega_true_rad_s).std(axis=0)
    # 40 000 samples: the sample std is within 3 * 1/sqrt(2N) = 1.1 % of sigma
    np.testing.assert_allclose(sd, nd * math.sqrt(100.0), rtol=0.011)


def test_noise_terms_have_independent_streams():
    base = ImuModel(gyro_noise=GyroNoise(density_rad_s_rthz=(1e-3,) * 3))
    more = ImuModel(gyro_noise=GyroNoise(density_rad_s_rthz=(1e-3,) * 3, rrw_rad_s_rts=(1e-4,) * 3),
                    accel_noise=AccelNoise(density_m_s2_rthz=(1e-3,) * 3))
    a, b = run(_config(imu=base), seed=5, fields=FIELDS), run(_config(imu=more), seed=5, fields=FIELDS)
    # adding a random walk adds to the same white noise: the difference is the (smooth) walk
    d = np.diff(b.gyro_rad_s - a.gyro_rad_s, axis=0)
    assert np.max(np.abs(d)) < 1e-4 * math.sqrt(8 / 200.0) * 6


def test_noise_density_and_arw_are_exclusive():
    with pytest.raises(ValueError, match="either density_rad_s_rthz .* or arw_rad_rts"):
        GyroNoise(density_rad_s_rthz=(1e-3,) * 3, arw_rad_rts=(1e-3,) * 3)
    g = GyroNoise(density_rad_s_rthz=(1e-3,) * 3)
    assert g.params.white_allan[0] == pytest.approx(1e-3 / math.sqrt(2))


def test_playback_of_real_recording():
    rec = packaged_recording()
    imu = ImuModel(recording=rec)
    cfg = SimulationConfig(duration_s=600.0, sampling=IdealSampling(fs_hz=100.0), imu=imu)
    b = run(cfg, seed=4, fields=FIELDS)
    noise = b.gyro_rad_s - b.omega_true_rad_s
    n = rec.n_samples
    # 600 s > 449 s: the playback wraps; mean removed
    np.testing.assert_allclose(noise[:n].mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(noise[:10], noise[n:n + 10])
    off = rec.start_offset(4, 950, b.n)
    np.testing.assert_allclose(noise[0], rec.gyro_rad_s[off])
    # another seed starts elsewhere
    assert rec.start_offset(5, 950, b.n) != off
    # a run no longer than the recording never wraps (a wrap joins distant parts with a step)
    short = 40_000
    assert all(rec.start_offset(s, 950, short) + short <= n for s in range(200))
    # a rate mismatch is an error
    with pytest.raises(ValueError, match="100.0 Hz but the output rate is 200.0 Hz"):
        Simulation(SimulationConfig(duration_s=1.0, sampling=IdealSampling(fs_hz=200.0), imu=imu),
                   seed=0, fields=FIELDS)


def test_bad_seed_and_duration():
    with pytest.raises(ValueError, match="seed"):
        Simulation(_config(), seed=-1, fields=FIELDS)
    with pytest.raises(ValueError, match="duration_s"):
        _config(duration_s=0.0)


def test_block_sizes():
    # part of the reproducibility contract: changing them changes every seeded result
    # (ADR 0001, "Revised": 2 048 internal samples since model 0.2.0)
    assert [block_samples(d) for d in (1, 2, 8, 80, 256)] == [2048, 1024, 512, 512, 160]
    # (ADR 0007, model 0.3.0: at most ~10 240 internal samples where the grids allow; ADR
    # 0013, "Revised", model 0.4.0: ~40 960, 512 outputs at DLPF_CFG 0 -> 100 Hz, since the
    # motion at nodes holds no internal-rate arrays and its per-block cost made 128-output
    # blocks 1.7x slower; the internal grid's fallback holds 6 MB a block again)
    assert [block_samples(d) for d in (20, 40, 81, 100, 160)] == [512, 512, 512, 384, 256]
    # a short last block is rounded up to whole slow-noise samples on both internal grids:
    # 64 internal samples per slow sample, the accel grid 8x coarser at DLPF_CFG 0
    pairs = ((1, 1), (8, 8), (80, 8), (1, 8), (3, 1))
    assert [block_granule(d, r) for d, r in pairs] == [64, 64, 32, 512, 64]


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_a_run_is_the_beginning_of_a_longer_run_bit_for_bit(engine):
    # the last block is computed only as far as the run goes; every stage is causal and each
    # key's draws are a prefix of the full block's, so it equals the full block's beginning
    long = run(_config(duration_s=25.3), seed=5, engine=engine, fields=FIELDS)
    for duration_s in (0.5, 5.3, 10.24, 20.5):  # inside the first block, on a block edge, in the third
        short = run(_config(duration_s=duration_s), seed=5, engine=engine, fields=FIELDS)
        for x, y in zip(_all_arrays(short), _all_arrays(long), strict=True):
            np.testing.assert_array_equal(x, y[:short.n])


def test_a_short_run_computes_about_its_own_length():
    # 1 s at 1 kHz: 1 000 samples computed as 1 024 (16 granules of 64), not a 2 048 block
    sim = Simulation(_config(duration_s=1.0, fs=1000.0), seed=0, fields=FIELDS)
    assert sim.block_samples == 2048 and sim.block_length(0) == 1024
    b = sim.read_block()
    assert b is not None and b.n == 1000 and sim.read_block() is None
    assert sim.samples_computed == 1024
