"""Optional: imutwin against gnss-ins-sim, measured in the same run with the same workload.

gnss-ins-sim (Aceinna, MIT) is not on PyPI: check out its repository anywhere outside this one
and pass the folder (the one holding ``gnss_ins_sim/``) with ``--gnss-ins-sim``; nothing of it
is copied into imutwin. Its workload: ``pathgen.path_gen`` for the rotation (Euler rates
constant per segment, its own per-sample kinematics loop) and ``acc_gen`` / ``gyro_gen`` for
bias, Gauss-Markov bias drift and white noise, at the output rate (it has no DLPF).
imutwin's: bench/bench_core.py's workload (rotation, full error model, white + flicker +
random walk). Both rates are output samples per second; every figure is from one run of
interleaved rounds, with the numpy floor beside it. x-io imusim and imu-error-model (on
PyPI) are not driven here; their figures are printed as QUOTED (bench/bench_core.py).

Run: ``python bench/bench_peers.py --gnss-ins-sim /path/to/gnss-ins-sim [--rounds 3]``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as bench_core (its comment says why)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo, as bench_startup does

from bench.bench_core import (
    ACCEL_BI,
    ACCEL_DENSITY,
    DEG,
    FULL_IMU,
    GYRO_BI,
    GYRO_DENSITY,
    QUOTED_PEERS,
    QUOTED_WHERE,
    Case,
    config,
    machine,
    measure,
    ratio_text,
)
from sim_core.chip.chain import Mpu6050Chain, Mpu6050Settings
from sim_core.simulation import IdealSampling, Sampler, run


def gnss_ins_sim_case(duration_s: float, fs_hz: float) -> Callable[[], int]:
    """One gnss-ins-sim run (path generation, then its accel and gyro error models)."""
    from gnss_ins_sim.pathgen import pathgen  # type: ignore[import-not-found]

    g, a = FULL_IMU.gyro, FULL_IMU.accel
    gyro_err = {"b": np.asarray(g.bias_rad_s), "b_drift": np.full(3, GYRO_BI), "b_corr": np.full(3, 100.0),
                "arw": np.full(3, GYRO_DENSITY / math.sqrt(2))}
    acc_err = {"b": np.asarray(a.bias_m_s2), "b_drift": np.full(3, ACCEL_BI), "b_corr": np.full(3, 100.0),
               "vrw": np.full(3, ACCEL_DENSITY / math.sqrt(2))}

    def go() -> int:
        ini = np.array([32 * DEG, 120 * DEG, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        # type 1: Euler angle rates (deg/s) and body velocity, for duration_s
        motion_def = np.array([[1, 10.0, 5.0, 3.0, 0.0, 0.0, 0.0, duration_s, 0]], dtype=float)
        output_def = np.array([[1.0, fs_hz], [-1.0, 1.0], [-1.0, 1.0]])
        res = pathgen.path_gen(ini, motion_def, output_def, np.array([10.0, 0.5, 2.0]))
        ref = res["imu"]
        pathgen.acc_gen(fs_hz, ref[:, 1:4], acc_err)
        pathgen.gyro_gen(fs_hz, ref[:, 4:7], gyro_err)
        return int(ref.shape[0])
    return go


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gnss-ins-sim", dest="gis", required=True, help="folder holding gnss_ins_sim/")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0, help="peer run length at 1 kHz (s)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(args.gis).resolve()))
    d = args.duration
    n_floor = int(d * 1000)
    rng = np.random.default_rng(0)

    def floor() -> int:
        rng.standard_normal((n_floor, 6))
        return n_floor

    def sim(sampling: Sampler, dur: float) -> Callable[[], int]:
        cfg = config(sampling, dur)
        return lambda: run(cfg, seed=1).n

    cases = [
        Case("floor: numpy, 6 normals per sample", floor),
        Case("gnss-ins-sim, 1 kHz", gnss_ins_sim_case(d, 1000.0)),
        Case("gnss-ins-sim, 100 Hz", gnss_ins_sim_case(d * 10, 100.0)),
        Case("imutwin core, ideal sampling, 1 kHz", sim(IdealSampling(fs_hz=1000.0), d * 10)),
        Case("MPU-6050 chain, DLPF_CFG 0 -> 100 Hz", sim(Mpu6050Chain(
            settings=Mpu6050Settings(dlpf_cfg=0, smplrt_div=79)), d * 10)),
    ]
    for c in cases:  # warm-up (imports, compiled kernels)
        c.fn()
    rates = measure(cases, args.rounds)
    floor_r = rates[cases[0].name]
    print(f"peers: {args.rounds} interleaved rounds, median (min-max) of per-round ratios; "
          f"machine: {machine()}")
    print(f"{'case':40s} {'M samples/s':>12s} {'/ floor':>24s}")
    for c in cases:
        r = rates[c.name]
        print(f"{c.name:40s} {statistics.median(r) / 1e6:12.5f} {ratio_text(r, floor_r):>24s}")
    gis_1k, gis_100 = rates[cases[1].name], rates[cases[2].name]
    print(f"imutwin ideal 1 kHz / gnss-ins-sim 1 kHz:        {ratio_text(rates[cases[3].name], gis_1k)}")
    print(f"MPU-6050 chain -> 100 Hz / gnss-ins-sim 100 Hz:  {ratio_text(rates[cases[4].name], gis_100)} "
          "(target >= 20)")
    print(f"QUOTED, not measured here ({QUOTED_WHERE}):")
    for name, x_floor in QUOTED_PEERS[1:]:
        print(f"  {name:20s} ~{x_floor:.5f} x floor")
    return 0


if __name__ == "__main__":
    sys.exit(main())
