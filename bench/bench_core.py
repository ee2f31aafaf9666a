"""Throughput of the numerical core, every figure measured in this run (not a test).

Cases, all with one workload (rotation in three planes, the full deterministic error model,
white + flicker (bias instability) + random-walk noise, a warming die):

* floor: numpy drawing 6 standard normals per sample (the white noise of six axes, the least
  any simulator with noise must do);
* paper model, naive numpy: :func:`paper_model_numpy`, the same physics written the plain
  way (rotation matrices, Kholopov's error model, white noise, flicker as a sum of
  Gauss-Markov terms filtered at the full rate, a random walk by cumsum);
* imutwin, ideal sampling at 1 kHz: ``sim_core.simulation.run`` (the whole batch of the
  default fields, t_s, gyro and accel: 56 bytes per sample written), and the same blocks
  iterated and dropped (what a stream or an NPY writer holds);
* ``imutwin simulate`` to NPY, end to end, in a subprocess (start-up, scenario parsing, the
  simulation, encoding and writing the file);
* the MPU-6050 chain at DLPF_CFG 0 (gyro 8 kHz inside) -> 1 kHz and -> 100 Hz output, and
  its statistically equivalent fast path (noise drawn at the output rate) at 100 Hz (a fast
  path block is 32 768 output samples, so it runs 4x the duration).

Timing: ``--rounds`` interleaved rounds (each round measures every case once, in the same
order); each case's ratio to the floor is computed per round, and the median (min-max) over
rounds is printed, so a busy neighbour slows the floor and the case alike. Rates are output
samples per second, by the wall clock and by the CPU time of the process (and of the CLI
case's child): the second leaves out the time a case waited for a core on a shared machine.
Peer simulators (gnss-ins-sim, imusim, imu-error-model) are measured by the optional
``bench/bench_peers.py`` with this workload; this script prints their figures only as QUOTED,
with the date and machine they were measured on.

Run: ``make bench`` (or ``python bench/bench_core.py [--quick] [--rounds N]``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

# One BLAS thread for every case, set before numpy loads OpenBLAS. Every case is single-threaded,
# but the paper model's (n, 3) @ (3, 3) products wake OpenBLAS's helper threads, which keep a
# core busy into the cases after it. Measured, --quick, same machine back to back: ideal 1 kHz
# 0.254x the floor by wall clock and 0.132x by CPU time (the process used more CPU than wall
# time) with them; 0.363x and 0.364x with one thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sim_core.chip.chain import Mpu6050Chain, Mpu6050FastChain, Mpu6050Settings
from sim_core.errors import AccelErrors, GyroErrors
from sim_core.motion import EulerProfileLaw, Motion
from sim_core.noise import AccelNoise, GyroNoise, flicker_terms
from sim_core.profiles import Profile, Sinusoid
from sim_core.simulation import IdealSampling, ImuModel, Sampler, Simulation, SimulationConfig, run
from sim_core.temperature import WarmupTemperature

DEG = math.pi / 180.0
G0 = 9.80665
REPO = Path(__file__).resolve().parent.parent

# the workload: every term of the model on
GYRO_DENSITY = 0.005 * DEG  # rad/s/rtHz (MPU-6050 datasheet)
ACCEL_DENSITY = 400e-6 * G0  # m/s^2/rtHz
GYRO_BI, ACCEL_BI = 5 * DEG / 3600, 5e-4  # rad/s, m/s^2
RRW = 1e-5  # rad/s/rts and m/s^2/rts
FULL_IMU = ImuModel(
    name="bench-full",
    gyro=GyroErrors(bias_rad_s=(0.01, -0.02, 0.005), bias_tempco_rad_s_per_degc=(1e-4, -1e-4, 5e-5),
                    nonorthogonality_rad=(0.001, -0.002, 0.0015, 0.001, -0.001, 0.002),
                    scale_error=(0.01, -0.01, 0.005)),
    accel=AccelErrors(bias_m_s2=(0.1, -0.2, 0.3), bias_tempco_m_s2_per_degc=(1e-3, 1e-3, 2e-3),
                      misalignment_rad=(0.002, -0.001, 0.003), scale_error=(0.01, 0.0, -0.01)),
    gyro_noise=GyroNoise(density_rad_s_rthz=(GYRO_DENSITY,) * 3, bias_instability_rad_s=(GYRO_BI,) * 3,
                         rrw_rad_s_rts=(RRW,) * 3),
    accel_noise=AccelNoise(density_m_s2_rthz=(ACCEL_DENSITY,) * 3, bias_instability_m_s2=(ACCEL_BI,) * 3,
                           rrw_m_s2_rts=(RRW,) * 3),
)
# (amplitude rad, frequency Hz) of heading, pitch, roll
ANGLES = ((1.0, 0.1), (0.3, 0.3), (0.5, 0.2))
MOTION = Motion(attitude=EulerProfileLaw(**{
    axis: Profile(segments=(Sinusoid(amplitude=a, frequency_hz=f, duration_s=math.inf),))
    for axis, (a, f) in zip(("heading", "pitch", "roll"), ANGLES, strict=True)}))
TEMPERATURE = WarmupTemperature(ambient_degc=25.0, rise_degc=10.0, tau_s=300.0)

# Peer figures not measured by this script (bench/bench_peers.py measures them): the issue's
# table (issue 11, 2026-12-16, this 2-core shared machine, 3 interleaved rounds), as the
# ratio of each peer's rate to the floor measured beside it, derived from "imutwin ideal
# 1 kHz = 0.090 x floor = 60 x gnss-ins-sim = 134 x imusim = 374 x imu-error-model".
QUOTED_PEERS = (("gnss-ins-sim", 0.090 / 60), ("x-io imusim", 0.090 / 134),
                ("imu-error-model", 0.090 / 374))
QUOTED_WHERE = "issue 11, measured 2026-12-16 on this 2-core shared machine"


def config(sampling: Sampler, duration_s: float) -> SimulationConfig:
    return SimulationConfig(duration_s=duration_s, sampling=sampling, imu=FULL_IMU, motion=MOTION,
                            temperature=TEMPERATURE)


# ---------------------------------------------------------------------------- the reference

def paper_model_numpy(n: int, fs_hz: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The workload written the plain numpy way: measured (gyro, accel), each (n, 3).

    Rotation (Kholopov's kinematics from Euler angles), the deterministic error model
    (non-orthogonality, scale, bias and its tempco; misalignment for the accel), white noise,
    flicker as the sum of Gauss-Markov terms (each filtered at the full rate) and a random walk.
    The reference the core must beat; not used by imutwin.
    """
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs_hz
    e = np.stack([a * np.sin(2 * np.pi * f * t) for a, f in ANGLES], axis=1)
    de = np.stack([a * 2 * np.pi * f * np.cos(2 * np.pi * f * t) for a, f in ANGLES], axis=1)
    th, ps = e[:, 1], e[:, 2]
    fd, td, pd = de[:, 0], de[:, 1], de[:, 2]
    w = np.stack([td * np.cos(ps) - fd * np.cos(th) * np.sin(ps), pd + fd * np.sin(th),
                  td * np.sin(ps) + fd * np.cos(th) * np.cos(ps)], axis=1)
    f_b = G0 * np.stack([-np.cos(th) * np.sin(ps), np.sin(th), np.cos(ps) * np.cos(th)], axis=1)
    temp = TEMPERATURE.at(t)
    dtemp = (temp - temp[0])[:, None]
    out = []
    g, a = FULL_IMU.gyro, FULL_IMU.accel
    terms = ((w, g.n_matrix(), g.scale_error, g.bias_rad_s, g.bias_tempco_rad_s_per_degc, GYRO_DENSITY,
              GYRO_BI),
             (f_b, a.t_inverse(), a.scale_error, a.bias_m_s2, a.bias_tempco_m_s2_per_degc, ACCEL_DENSITY,
              ACCEL_BI))
    for x_true, m, scale, bias, tempco, density, bi in terms:
        x = (x_true @ m.T) * (1.0 + np.asarray(scale)) + np.asarray(bias) + np.asarray(tempco) * dtemp
        x += density / math.sqrt(2) * math.sqrt(fs_hz) * rng.standard_normal((n, 3))
        tcs, var1 = flicker_terms(1.0, 1000.0)
        sig = 0.664 * bi * math.sqrt(var1)
        for tc in tcs:
            phi = math.exp(-1.0 / (fs_hz * tc))
            x += lfilter([sig * math.sqrt(1 - phi * phi)], [1.0, -phi], rng.standard_normal((n, 3)), axis=0)
        x += np.cumsum(RRW / math.sqrt(fs_hz) * rng.standard_normal((n, 3)), axis=0)
        out.append(x)
    return out[0], out[1]


# ---------------------------------------------------------------------------- the CLI case

def cli_scenario(duration_s: float) -> dict[str, object]:
    """The workload as a scenario document (ideal sampling at 1 kHz, SI output)."""
    def angle(a: float, f: float) -> dict[str, object]:
        return {"segments": [{"type": "sinusoid", "amplitude_deg": a / DEG, "frequency_hz": f,
                              "duration_s": duration_s}]}
    h, p, r = (angle(a, f) for a, f in ANGLES)
    g, ac = FULL_IMU.gyro, FULL_IMU.accel
    return {
        "version": 1, "duration_s": duration_s, "seed": 1,
        "sensor": {
            "preset": "mpu6050", "sampling": "ideal", "ideal_rate_hz": 1000.0,
            "gyro": {"bias_dps": [x / DEG for x in g.bias_rad_s],
                     "bias_tempco_dps_per_degc": [x / DEG for x in g.bias_tempco_rad_s_per_degc],
                     "scale_error_pct": [x * 100 for x in g.scale_error],
                     "nonorthogonality_deg": [x / DEG for x in g.nonorthogonality_rad],
                     "bias_instability_deg_h": [GYRO_BI / DEG * 3600] * 3,
                     "rrw_deg_h_rth": [RRW / DEG * 3600 * 60] * 3},
            "accel": {"bias_mg": [x / G0 * 1e3 for x in ac.bias_m_s2],
                      "bias_tempco_mg_per_degc": [x / G0 * 1e3 for x in ac.bias_tempco_m_s2_per_degc],
                      "scale_error_pct": [x * 100 for x in ac.scale_error],
                      "misalignment_deg": [x / DEG for x in ac.misalignment_rad],
                      "bias_instability_ug": [ACCEL_BI / G0 * 1e6] * 3,
                      "rrw_ug_rts": [RRW / G0 * 1e6] * 3},
        },
        "motion": {"attitude": {"type": "euler_profile", "heading": h, "pitch": p, "roll": r}},
        "temperature": {"type": "warmup", "ambient_degc": 25.0, "rise_degc": 10.0, "tau_s": 300.0},
    }


def cli_case(duration_s: float, workdir: Path) -> Callable[[], int]:
    scen = workdir / "bench-scenario.json"
    scen.write_text(json.dumps(cli_scenario(duration_s)))
    out = workdir / "bench-out.npy"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))

    def go() -> int:
        subprocess.run([sys.executable, "-m", "service.cli", "simulate", str(scen), "-o", str(out), "-q",
                        "--no-progress"], check=True, env=env, cwd=REPO)
        return int(np.load(out, mmap_mode="r").shape[0])
    return go


# ---------------------------------------------------------------------------- timing

@dataclass(frozen=True)
class Case:
    name: str
    fn: Callable[[], int]  # runs once, returns the output samples it made


def cpu_s() -> float:
    """CPU seconds used so far by this process and its finished children (the CLI case), at
    microsecond resolution (``os.times`` counts 10 ms ticks: a floor call takes ~1)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def timed_both(fn: Callable[[], int]) -> tuple[float, float]:
    """Output samples per second of one call, by the wall clock and by the CPU time spent."""
    t0, c0 = time.perf_counter(), cpu_s()
    n = fn()
    return n / (time.perf_counter() - t0), n / max(cpu_s() - c0, 1e-9)


def timed(fn: Callable[[], int]) -> float:
    """Output samples per second of one call."""
    return timed_both(fn)[0]


def measure_both(cases: list[Case], rounds: int) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Rates of every case in ``rounds`` interleaved rounds: (wall clock, CPU time).

    On a shared machine the wall clock also counts the time a case waited for a core; the
    CPU time does not (every case here is single-threaded), so its per-round ratios scatter
    far less when other work runs (measured at load 8-9: 0.32-0.37 against 0.06-0.53)."""
    wall: dict[str, list[float]] = {c.name: [] for c in cases}
    cpu: dict[str, list[float]] = {c.name: [] for c in cases}
    for _ in range(rounds):
        for c in cases:
            w, u = timed_both(c.fn)
            wall[c.name].append(w)
            cpu[c.name].append(u)
    return wall, cpu


def measure(cases: list[Case], rounds: int) -> dict[str, list[float]]:
    """Rates of every case in ``rounds`` interleaved rounds (wall clock)."""
    return measure_both(cases, rounds)[0]


def ratio_text(num: list[float], den: list[float]) -> str:
    """Median of per-round ratios, with their range."""
    r = [a / b for a, b in zip(num, den, strict=True)]
    return f"{statistics.median(r):8.4f} ({min(r):.4f}-{max(r):.4f})"


def machine() -> str:
    return (f"{platform.node()}, {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
            f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")


def core_cases(duration_s: float, workdir: Path) -> list[Case]:
    """The measured cases, the floor first and the paper model second."""
    n_floor = int(duration_s * 1000)
    rng = np.random.default_rng(0)

    def floor() -> int:
        rng.standard_normal((n_floor, 6))
        return n_floor

    def paper() -> int:
        paper_model_numpy(n_floor, 1000.0, 1)
        return n_floor

    def sim(sampling: Sampler, dur: float) -> Callable[[], int]:
        cfg = config(sampling, dur)
        return lambda: run(cfg, seed=1).n

    def blocks(sampling: Sampler, dur: float) -> Callable[[], int]:
        cfg = config(sampling, dur)
        return lambda: sum(b.n for b in Simulation(cfg, seed=1).blocks())

    chain_1k = Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=7))
    chain_100 = Mpu6050Chain(settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=79))
    cases = [
        Case("floor: numpy, 6 normals per sample", floor),
        Case("paper model, plain numpy, 1 kHz", paper),
        Case("imutwin core, ideal sampling, 1 kHz", sim(IdealSampling(fs_hz=1000.0), duration_s)),
        Case("imutwin core, blocks(), nothing kept", blocks(IdealSampling(fs_hz=1000.0), duration_s)),
        Case("imutwin simulate -> NPY, end to end", cli_case(duration_s, workdir)),
        Case("MPU-6050 chain, DLPF_CFG 0 -> 1 kHz", sim(chain_1k, duration_s / 4)),
        Case("MPU-6050 chain, DLPF_CFG 0 -> 100 Hz", sim(chain_100, duration_s)),
        Case("MPU-6050 fast path, DLPF_CFG 0 -> 100 Hz", sim(Mpu6050FastChain(settings=chain_100.settings),
                                                           duration_s * 4)),
    ]
    return cases


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="60 s of motion instead of 600 s")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    args = ap.parse_args(argv)
    duration = 60.0 if args.quick else 600.0
    with tempfile.TemporaryDirectory() as tmp:
        cases = core_cases(duration, Path(tmp))
        cases[0].fn()  # warm-up: imports, page faults, compiled kernels
        for c in cases[1:]:
            c.fn()
        wall, cpu = measure_both(cases, args.rounds)
        load = os.getloadavg()
    print(f"imutwin core benchmark: {duration:.0f} s of motion (chain -> 1 kHz: {duration / 4:.0f} s), "
          f"{args.rounds} interleaved rounds, median (min-max) of per-round ratios")
    print(f"machine: {machine()}; python {platform.python_version()}, numpy {np.__version__}; "
          f"load average at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    for clock, rates in (("wall clock", wall), ("CPU time (the time waited for a core left out)", cpu)):
        floor = rates[cases[0].name]
        paper = rates[cases[1].name]
        print(f"\nrates by {clock}")
        print(f"{'case':40s} {'M samples/s':>12s} {'/ floor':>24s} {'/ paper model':>24s}")
        for c in cases:
            r = rates[c.name]
            print(f"{c.name:40s} {statistics.median(r) / 1e6:12.4f} {ratio_text(r, floor):>24s} "
                  f"{ratio_text(r, paper):>24s}")
        ideal = statistics.median([a / b for a, b in zip(rates[cases[2].name], floor, strict=True)])
        print(f"target: ideal 1 kHz >= 0.33 x floor: {'meets' if ideal >= 1 / 3 else 'BELOW'} ({ideal:.3f})")
    print(f"\nQUOTED, not measured here ({QUOTED_WHERE}); measure them with bench/bench_peers.py:")
    for name, x_floor in QUOTED_PEERS:
        print(f"  {name:20s} ~{x_floor:.5f} x floor")
    return 0


if __name__ == "__main__":
    sys.exit(main())
