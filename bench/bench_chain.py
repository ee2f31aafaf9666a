"""The MPU-6050 chain at DLPF_CFG 0 (gyro 8 kHz inside) -> 100 Hz: speed and memory (not a test).

Every figure is measured in this run, with bench/bench_core.py's workload (rotation, full
error model, white + flicker + random-walk noise, a warming die):

* floor: numpy drawing 6 standard normals per output sample;
* gnss-ins-sim at 100 Hz (optional, ``--gnss-ins-sim PATH``: a checkout outside this repo,
  driven as bench/bench_peers.py does);
* the chain as it runs by default: the motion at nodes (every 10 ms here) and the DLPF's exact
  response between them (``motion_sampling="auto"``, docs/adr/0013-chain-motion-at-nodes.md),
  white noise drawn filtered at the output samples (docs/adr/0007-output-rate-chain-noise.md);
* the chain with the motion at every 8 kHz sample (``motion_sampling="internal"``, the
  reference the node path is tested against), and with the internal-rate white noise too
  (``white_noise="internal"``: model 0.2.0's arithmetic, 3 normals per 8 kHz sample and sensor);
* the statistically equivalent fast path (noise at the output rate, motion not filtered);
* the cost of the motion alone at 8 kHz (the fused Euler-profile kinematics kernel on one
  block's instants), the floor under any chain that filters the real motion at the
  internal rate.

Timing: ``--rounds`` interleaved rounds; ratios are medians (min-max) of per-round ratios.
Memory (tracemalloc, one run each after a warm-up): bytes per output sample at the peak of
``run()`` and held by its result, for the chain and for ideal sampling with the same number
of output samples; the difference between them is the working set of one generation block.

Run: ``python bench/bench_chain.py [--quick] [--rounds N] [--gnss-ins-sim PATH]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tracemalloc
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as bench_core (its comment says why)

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo, as bench_startup does

from bench.bench_core import Case, config, machine, measure, ratio_text
from sim_core.chip.chain import Mpu6050Chain, Mpu6050FastChain, Mpu6050Settings
from sim_core.simulation import IdealSampling, Sampler, Simulation, run

SETTINGS = Mpu6050Settings(dlpf_cfg=0, smplrt_div=79)  # 8 kHz / 80 = 100 Hz


def kinematics_only(duration_s: float) -> Callable[[], int]:
    """The fused kinematics kernel on every 8 kHz instant of ``duration_s`` (block by block, as
    a run evaluates it); returns the *output* samples those instants stand for."""
    from sim_core import kernels
    from sim_core.simulation import _profile_tables

    cfg = config(Mpu6050Chain(settings=SETTINGS), duration_s)
    sim = Simulation(cfg, seed=1)
    law = cfg.motion.attitude
    tables = _profile_tables((law.heading, law.pitch, law.roll))  # type: ignore[attr-defined]
    fine = sim.block_samples * (1 + SETTINGS.smplrt_div)  # internal samples per block
    n_blocks = -(-sim.n_samples // sim.block_samples)
    q, w, f = np.empty((fine, 4)), np.empty((fine, 3)), np.empty((fine, 3))

    def go() -> int:
        for j in range(n_blocks):
            t = (j * fine + np.arange(fine)) / 8000.0
            kernels.euler_profile_kinematics(t, *tables, 9.80665, q, w, f)
        return n_blocks * sim.block_samples
    return go


def memory_per_sample(sampling: Sampler, n: int) -> tuple[float, float]:
    """(peak, held) bytes per output sample of ``run()`` for ``n`` output samples."""
    cfg = config(sampling, n / (sampling.gyro_rate_hz / sampling.decimation))
    run(config(sampling, 1.0), seed=1)  # imports, kernels, filter designs out of the measurement
    tracemalloc.start()
    b = run(cfg, seed=1)
    held, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / b.n, held / b.n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="60 s of motion instead of 600 s")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--gnss-ins-sim", dest="gis", default=None, help="folder holding gnss_ins_sim/")
    args = ap.parse_args(argv)
    d = 60.0 if args.quick else 600.0
    n_out = int(d * 100)
    rng = np.random.default_rng(0)

    def floor() -> int:
        rng.standard_normal((n_out, 6))
        return n_out

    def sim(sampling: Sampler, dur: float) -> Callable[[], int]:
        cfg = config(sampling, dur)
        return lambda: run(cfg, seed=1).n

    cases = [Case("floor: numpy, 6 normals per sample", floor)]
    if args.gis:
        sys.path.insert(0, str(Path(args.gis).resolve()))
        from bench.bench_peers import gnss_ins_sim_case

        cases.append(Case("gnss-ins-sim, 100 Hz", gnss_ins_sim_case(d, 100.0)))
    cases += [
        Case("chain, motion at nodes (the default)", sim(Mpu6050Chain(settings=SETTINGS), d)),
        Case("chain, motion at 8 kHz, white at the output",
             sim(Mpu6050Chain(settings=SETTINGS, motion_sampling="internal"), d)),
        Case("chain, white noise at 8 kHz (0.2.0 path)",
             sim(Mpu6050Chain(settings=SETTINGS, white_noise="internal"), d)),
        Case("fast path (motion not filtered)", sim(Mpu6050FastChain(settings=SETTINGS), d * 4)),
        Case("motion alone at 8 kHz (kinematics kernel)", kinematics_only(d)),
    ]
    for c in cases:  # warm-up: imports, compiled kernels, filter designs
        c.fn()
    rates = measure(cases, args.rounds)
    floor_r = rates[cases[0].name]
    print(f"MPU-6050 chain, DLPF_CFG 0 -> 100 Hz: {d:.0f} s of motion ({n_out} output samples), "
          f"{args.rounds} interleaved rounds, median (min-max) of per-round ratios")
    print(f"machine: {machine()}")
    gis = rates.get("gnss-ins-sim, 100 Hz")
    head = f"{'case':44s} {'k samples/s':>12s} {'/ floor':>24s}"
    print(head + (f" {'/ gnss-ins-sim':>24s}" if gis else ""))
    for c in cases:
        r = rates[c.name]
        line = f"{c.name:44s} {statistics.median(r) / 1e3:12.1f} {ratio_text(r, floor_r):>24s}"
        print(line + (f" {ratio_text(r, gis):>24s}" if gis else ""))
    nodes, new, old = rates[cases[-5].name], rates[cases[-4].name], rates[cases[-3].name]
    print(f"motion at nodes / motion at 8 kHz: {ratio_text(nodes, new)}")
    print(f"output-rate noise / internal-rate noise (both motion at 8 kHz): {ratio_text(new, old)}")
    if gis:
        x = statistics.median([a / b for a, b in zip(nodes, gis, strict=True)])
        cap = statistics.median([a / b for a, b in zip(rates[cases[-1].name], gis, strict=True)])
        print(f"target chain >= 20 x gnss-ins-sim: {'meets' if x >= 20 else 'BELOW'} ({x:.2f}); "
              f"the motion alone at 8 kHz (the internal path's ceiling): {cap:.2f}")

    print(f"\nmemory, run() of {n_out} output samples (tracemalloc): bytes per output sample")
    print(f"{'case':44s} {'peak':>8s} {'held':>8s} {'block working set':>18s}")
    for name, sampling in (("ideal sampling, 100 Hz", IdealSampling(fs_hz=100.0)),
                           ("ideal sampling, 1 kHz", IdealSampling(fs_hz=1000.0)),
                           ("chain, motion at nodes (the default)", Mpu6050Chain(settings=SETTINGS)),
                           ("chain, motion at 8 kHz, white at the output",
                            Mpu6050Chain(settings=SETTINGS, motion_sampling="internal")),
                           ("chain, white noise at 8 kHz (0.2.0 path)",
                            Mpu6050Chain(settings=SETTINGS, white_noise="internal"))):
        peak, held = memory_per_sample(sampling, n_out)
        print(f"{name:44s} {peak:8.0f} {held:8.0f} {(peak - held) * n_out / 1e6:15.2f} MB")
    print("(held: the result's arrays; the chain's carry 14 bytes of counts per sample more)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
