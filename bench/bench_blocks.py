"""The compiled engine's cost per generation block at candidate block sizes (not a test).

How the block size of ADR 0001 ("Revised") was chosen: for each candidate
``FINE_BLOCK_TARGET`` (internal samples per block) the whole run of two chip scenarios, in
interleaved rounds (a busy neighbour slows every size alike), best round per size:

* the streams' scenario: DLPF_CFG 3, SMPLRT_DIV 0 -> 1 kHz, no decimation (block = target);
* DLPF_CFG 0, SMPLRT_DIV 7 -> 1 kHz out of 8 kHz inside (the 512-output minimum block).

Prints output samples per second (the batch throughput) and milliseconds per block (what a
stream's first block costs its ``start``). The candidates are set on the module constant,
so this measures exactly the generator the service and the batch use.

Run: ``python bench/bench_blocks.py [--rounds N]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

CANDIDATES = (1024, 2048, 4096, 8192, 32768)
TURNING = {"attitude": {"type": "constant_rates", "heading_rate_dps": 10.0}}
SCENARIOS = {
    "DLPF_CFG 3 -> 1 kHz, 120 s": {"version": 1, "duration_s": 120.0, "seed": 0,
                                   "sensor": {"chip": {"dlpf_cfg": 3, "smplrt_div": 0}}, "motion": TURNING},
    "DLPF_CFG 0 -> 1 kHz (8 kHz inside), 30 s": {"version": 1, "duration_s": 30.0, "seed": 0,
                                                 "sensor": {"chip": {"dlpf_cfg": 0, "smplrt_div": 7}}},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    import sim_core.simulation as simulation
    from service.convert import parse_scenario, scenario_to_config, warm_core

    warm_core()
    print(f"bench_blocks: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"best of {args.rounds} rounds")
    chosen = simulation.FINE_BLOCK_TARGET
    try:
        for name, doc in SCENARIOS.items():
            conv = scenario_to_config(parse_scenario(json.dumps(doc)))
            best: dict[int, tuple[float, float, int]] = {}
            for _ in range(args.rounds):
                for fine in CANDIDATES:
                    simulation.FINE_BLOCK_TARGET = fine
                    sim = simulation.Simulation(conv.config, seed=0)
                    t, blocks = time.perf_counter(), 0
                    for _ in sim.blocks():
                        blocks += 1
                    dt = time.perf_counter() - t
                    rate, per = sim.n_samples / dt, dt / blocks * 1e3
                    if fine not in best or rate > best[fine][0]:
                        best[fine] = (rate, per, sim.block_samples)
            print(name)
            for fine in CANDIDATES:
                rate, per, outs = best[fine]
                mark = "  <- FINE_BLOCK_TARGET" if fine == chosen else ""
                print(f"  {fine:6d} internal samples ({outs:6d} outputs) per block: "
                      f"{rate / 1e6:5.2f} M samples/s, {per:6.2f} ms per block{mark}")
    finally:
        simulation.FINE_BLOCK_TARGET = chosen
    return 0


if __name__ == "__main__":
    sys.exit(main())
