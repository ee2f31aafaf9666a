"""Where the chain's output-rate white noise and its motion at nodes pay (not a test).

``white_noise="auto"`` draws the white noise at the output samples (ADR 0007) where the chain
keeps one internal sample in at least ``OUTPUT_DRAW_MIN_DECIMATION``, and
``motion_sampling="auto"`` evaluates the motion at nodes (ADR 0013), with the white noise at
the outputs, wherever a node spacing fits. This measures, per decimation,
30 s runs of bench/bench_core.py's workload through the three paths, interleaved in one
process:

* ``internal``: white noise and motion at the internal rate (``white_noise="internal"``);
* ``white out``: white noise at the outputs, motion at the internal rate;
* ``nodes``: white noise at the outputs and the motion at nodes (``motion_sampling="nodes"``,
  where a node spacing fits the decimation; its error bound is printed).

Each case's time is the median over ``--rounds`` rounds, with the floor (numpy drawing 6
normals per output sample) measured in the same rounds; ratios are medians of per-round ratios.

Run: ``python bench/bench_chain_paths.py [--quick] [--rounds N]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as bench_core and bench_chain

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repo, as bench_startup does

from bench.bench_core import config, machine  # noqa: E402
from sim_core.chip.chain import OUTPUT_DRAW_MIN_DECIMATION, Mpu6050Chain, Mpu6050Settings  # noqa: E402
from sim_core.simulation import Simulation, run  # noqa: E402

CASES = ((0, 0), (0, 7), (3, 9), (0, 15), (0, 39), (0, 79))  # (DLPF_CFG, SMPLRT_DIV): D 1, 8, 10, 16, 40, 80


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="10 s runs instead of 30 s")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    args = ap.parse_args(argv)
    dur = 10.0 if args.quick else 30.0
    rows = []
    for cfg_, div in CASES:
        s = Mpu6050Settings(dlpf_cfg=cfg_, smplrt_div=div)
        paths = {"internal": Mpu6050Chain(settings=s, white_noise="internal"),
                 "white out": Mpu6050Chain(settings=s, white_noise="output", motion_sampling="internal")}
        nodes_chain = Mpu6050Chain(settings=s, white_noise="output", motion_sampling="nodes")
        try:
            sim = Simulation(config(nodes_chain, dur), seed=1)
            paths["nodes"] = nodes_chain
            note = f"h {sim.node_spacing}, bound {sim.node_error_bound_lsb:.1e} LSB"
        except ValueError:
            note = "no node spacing fits"
        rows.append((s, paths, note))
    n_max = max(int(dur * s.output_rate_hz) for s, _, _ in rows)
    rng = np.random.default_rng(0)

    def timed(fn) -> float:  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        fn()
        return time.perf_counter() - t

    for _, paths, _ in rows:  # warm-up: imports, compiled kernels, filter designs
        for chain in paths.values():
            run(config(chain, 1.0), seed=1)
    times: dict[tuple[int, str], list[float]] = {}
    floor: list[float] = []
    for _ in range(args.rounds):
        floor.append(timed(lambda: rng.standard_normal((n_max, 6))) / n_max)
        for i, (_, paths, _) in enumerate(rows):
            for name, chain in paths.items():
                cfg = config(chain, dur)
                times.setdefault((i, name), []).append(timed(lambda cfg=cfg: run(cfg, seed=1)))
    print(f"chain paths, {dur:.0f} s runs, {args.rounds} interleaved rounds, one process; "
          f"machine: {machine()}")
    print(f"floor (numpy, 6 normals per output sample): {statistics.median(floor) * 1e9:.1f} ns per sample")
    print(f"auto: the nodes (and with them the output-rate draw) wherever a spacing fits and the motion is "
          f"analytic; the output-rate draw alone from decimation {OUTPUT_DRAW_MIN_DECIMATION}")
    print(f"{'DLPF_CFG/DIV':>12s} {'D':>3s} {'out Hz':>7s} {'internal ms':>12s} {'white out ms':>13s} "
          f"{'nodes ms':>9s} {'internal/white out':>19s} {'internal/nodes':>15s}  nodes")
    for i, (s, paths, note) in enumerate(rows):
        med = {k: statistics.median(times[(i, k)]) * 1e3 for k in paths}
        base = times[(i, "internal")]
        r_w = statistics.median([a / b for a, b in zip(base, times[(i, "white out")], strict=True)])
        r_n = (statistics.median([a / b for a, b in zip(base, times[(i, "nodes")], strict=True)])
               if "nodes" in paths else float("nan"))
        print(f"{s.dlpf_cfg:>7d}/{s.smplrt_div:<4d} {s.decimation:3d} {s.output_rate_hz:7.0f} "
              f"{med['internal']:12.1f} {med['white out']:13.1f} {med.get('nodes', float('nan')):9.1f} "
              f"{r_w:19.2f} {r_n:15.2f}  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
