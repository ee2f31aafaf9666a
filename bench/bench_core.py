"""Throughput of the numerical core, printed next to this machine's floor (not a test).

Floor: drawing 6 standard normals per sample with numpy alone (the white noise of six axes
is the least any simulator with noise must do). Target (sim_core issue): the full error model
at 1 kHz for 600 s at no less than a third of the floor. Chip chain figures (digital-chip
issue): MPU-6050 full chain at DLPF_CFG 0 and 3, 100 Hz and 1 kHz output.

Run: ``make bench`` (or ``python bench/bench_core.py [--quick]``). Figures are measured in
one run, so compare the ratios; absolute numbers move with the machine's load.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable

import numpy as np

from sim_core.chip.chain import Mpu6050Chain, Mpu6050FastChain, Mpu6050Settings, decimated_noise_correlation
from sim_core.errors import AccelErrors, GyroErrors
from sim_core.motion import EulerProfileLaw, Motion
from sim_core.noise import AccelNoise, GyroNoise
from sim_core.profiles import Profile, Sinusoid
from sim_core.simulation import IdealSampling, ImuModel, Sampler, SimulationConfig, run
from sim_core.temperature import WarmupTemperature

DEG = math.pi / 180.0

FULL_IMU = ImuModel(
    name="bench-full",
    gyro=GyroErrors(bias_rad_s=(0.01, -0.02, 0.005), bias_tempco_rad_s_per_degc=(1e-4, -1e-4, 5e-5),
                    nonorthogonality_rad=(0.001, -0.002, 0.0015, 0.001, -0.001, 0.002),
                    scale_error=(0.01, -0.01, 0.005)),
    accel=AccelErrors(bias_m_s2=(0.1, -0.2, 0.3), bias_tempco_m_s2_per_degc=(1e-3, 1e-3, 2e-3),
                      misalignment_rad=(0.002, -0.001, 0.003), scale_error=(0.01, 0.0, -0.01)),
    gyro_noise=GyroNoise(density_rad_s_rthz=(0.005 * DEG,) * 3, bias_instability_rad_s=(5 * DEG / 3600,) * 3,
                         rrw_rad_s_rts=(1e-5,) * 3),
    accel_noise=AccelNoise(density_m_s2_rthz=(400e-6 * 9.80665,) * 3, bias_instability_m_s2=(5e-4,) * 3,
                           rrw_m_s2_rts=(1e-5,) * 3),
)

MOTION = Motion(attitude=EulerProfileLaw(
    heading=Profile(segments=(Sinusoid(amplitude=1.0, frequency_hz=0.1, duration_s=math.inf),)),
    pitch=Profile(segments=(Sinusoid(amplitude=0.3, frequency_hz=0.3, duration_s=math.inf),)),
    roll=Profile(segments=(Sinusoid(amplitude=0.5, frequency_hz=0.2, duration_s=math.inf),)),
))


def best_of(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def floor_rate(n: int, repeat: int) -> float:
    rng = np.random.default_rng(0)
    return n / best_of(lambda: rng.standard_normal((n, 6)), repeat)


def sim_rate(sampling: Sampler, duration_s: float, repeat: int) -> tuple[float, int]:
    cfg = SimulationConfig(duration_s=duration_s, sampling=sampling, imu=FULL_IMU, motion=MOTION,
                           temperature=WarmupTemperature(ambient_degc=25.0, rise_degc=10.0, tau_s=300.0))
    n = cfg.n_samples
    return n / best_of(lambda: run(cfg, seed=1), repeat), n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="60 s instead of 600 s of motion")
    args = ap.parse_args(argv)
    duration = 60.0 if args.quick else 600.0
    repeat = 3
    n = int(duration * 1000)
    floor = floor_rate(n, repeat)
    print(f"machine floor: numpy standard_normal, 6 per sample: {floor / 1e6:8.2f} M samples/s")
    full, _ = sim_rate(IdealSampling(fs_hz=1000.0), duration, repeat)
    ratio = full / floor
    verdict = "meets" if ratio >= 1 / 3 else "BELOW"
    print(f"full error model, 1 kHz, {duration:.0f} s, ideal sampling: {full / 1e6:8.2f} M samples/s "
          f"= {ratio:.2f} x floor (target >= 0.33: {verdict}); "
          f"reference: gnss-ins-sim ~0.01 M/s, imusim ~0.004 M/s -> {full / 1e4:.0f}x gnss-ins-sim")
    print("MPU-6050 full chain (noise at the internal rate, DLPF, decimation, ADC):")
    for dlpf_cfg in (0, 3):
        for out_hz in (100.0, 1000.0):
            gyro_hz = 8000.0 if dlpf_cfg == 0 else 1000.0
            div = int(round(gyro_hz / out_hz)) - 1
            s = Mpu6050Settings(dlpf_cfg=dlpf_cfg, smplrt_div=div)
            dur = duration if out_hz == 100.0 else duration / 4
            rate, m = sim_rate(Mpu6050Chain(settings=s), dur, 1 if dlpf_cfg == 0 else repeat)
            internal = rate * (1 + div)  # internal gyro samples per second of compute
            print(f"  DLPF_CFG {dlpf_cfg}, SMPLRT_DIV {div:3d} -> {out_hz:6.0f} Hz: "
                  f"{rate / 1e6:8.3f} M output "
                  f"samples/s ({internal / 1e6:7.2f} M internal gyro samples/s; "
                  f"{rate / out_hz:8.0f} x real time), {m} samples")
    print("fast path (white noise drawn at the output rate with the DLPF's ENBW; where allowed):")
    for dlpf_cfg, div in ((0, 79), (1, 9)):
        s = Mpu6050Settings(dlpf_cfg=dlpf_cfg, smplrt_div=div)
        rho = max(abs(r) for r in decimated_noise_correlation(s))
        # the same long run for both (a fast-path block is 32 768 output samples = 328 s)
        full_rate, _ = sim_rate(Mpu6050Chain(settings=s), 600.0, 1)
        fast_rate, m = sim_rate(Mpu6050FastChain(settings=s), 600.0, repeat)
        print(f"  DLPF_CFG {dlpf_cfg}, SMPLRT_DIV {div:3d} -> {s.output_rate_hz:6.0f} Hz: full "
              f"{full_rate / 1e6:8.3f} M/s, fast {fast_rate / 1e6:8.3f} M/s = {fast_rate / full_rate:6.1f}x "
              f"(output-noise correlation {rho:.3f} < 0.05), {m} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
