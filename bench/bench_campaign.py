"""Throughput of a Monte Carlo campaign on Dask distributed, every figure measured in this run.

The campaign: ``--units`` MPU-6050 units (unit seeds 0..N-1: each one a different draw from
the preset's tolerances) of ``--duration`` seconds at 1 kHz (DLPF_CFG 3: gyro 1 kHz inside,
the datasheet's 44 Hz filter), rotating in three planes, columns ``si`` in float64, written
as a Parquet dataset (``--compression``, default zstd) to a temporary folder (deleted after
each run). Default: the issue's size, 100 units x 600 s (60 M samples).

Cases, in one run:

* floor: numpy drawing 6 standard normals per sample (bench/bench_core.py's floor: the
  least any simulator with noise must do), to read the machine's speed;
* core in process: ``sim_core.simulation.run`` of the campaign's first ``--core-units``
  units, one after the other (no Dask, no Parquet): the rate one worker could reach;
* the campaign on a LocalCluster of 1 and of 2 single-threaded worker processes (the
  cluster is started and warmed up before the clock starts: one tiny campaign loads the
  compiled kernels and pyarrow in every worker).

Timing: ``--rounds`` interleaved rounds, each measuring every case once (both clusters
stay up between rounds); ratios are computed per round, the median (min-max) printed, so
a busy neighbour slows the cases of a round alike. Printed: samples/s of each, the
2-worker / 1-worker ratio (target >= 1.7), each campaign's rate per worker / the in-process
core rate (target >= 0.8), the floor, and the load average before and after (the machine
is shared: read the ratios, not the absolute rates).

Run: ``python bench/bench_campaign.py`` (full size: ~3 min per round on 2 quiet cores) or
``python bench/bench_campaign.py --units 8 --duration 120 --rounds 3`` (a quick look).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from service.campaigns.plan import CampaignPlan, parse_campaign
from service.campaigns.runner import dask_client, run_campaign
from sim_core.campaign import PieceTask, run_piece
from sim_core.simulation import run


def campaign_spec(units: int, duration_s: float, compression: str = "zstd") -> dict[str, Any]:
    def sine(amplitude_deg: float, f_hz: float) -> dict[str, Any]:
        return {"segments": [{"type": "sinusoid", "amplitude_deg": amplitude_deg, "frequency_hz": f_hz,
                              "duration_s": duration_s}]}
    return {
        "version": 1, "name": "bench",
        "scenario": {"version": 1, "duration_s": duration_s,
                     "sensor": {"preset": "mpu6050", "chip": {"dlpf_cfg": 3}},
                     "motion": {"attitude": {"type": "euler_profile", "heading": sine(57.3, 0.1),
                                             "pitch": sine(17.2, 0.3), "roll": sine(28.6, 0.2)}},
                     "temperature": {"type": "warmup", "ambient_degc": 25.0, "rise_degc": 10.0,
                                     "tau_s": 300.0}},
        "sweep": {"unit_seeds": {"count": units}},
        "output": {"dtype": "float64", "compression": compression},
    }


def floor_rate(n: int = 2_000_000, rounds: int = 3) -> float:
    rng = np.random.default_rng(0)
    best = 0.0
    for _ in range(rounds):
        t = time.perf_counter()
        rng.standard_normal((n, 6))
        best = max(best, n / (time.perf_counter() - t))
    return best


def core_rate(plan: CampaignPlan, n_units: int) -> float:
    units = plan.units[:n_units]
    run(units[0].converted.config, seed=units[0].converted.seed)  # warm-up: compiled kernels
    t = time.perf_counter()
    n = sum(run(u.converted.config, seed=u.converted.seed).n for u in units)
    return n / (time.perf_counter() - t)


def warm_up(task: PieceTask) -> int:
    """Run on every worker before the clock starts: loads the compiled kernels, pyarrow and
    its zstd codec (the first Parquet write of a process costs ~1 s)."""
    run_piece(replace(task, root=f"{task.root}/{os.getpid()}"), None)
    return os.getpid()


def timed_campaign(plan: CampaignPlan, client: Any, out: Path, campaign_id: str) -> tuple[float, float]:
    """(samples/s, seconds) of the campaign on ``client``'s cluster (warmed up already)."""
    t = time.perf_counter()
    final = run_campaign(plan, str(out), client=client, campaign_id=campaign_id)
    dt = time.perf_counter() - t
    if final["state"] != "complete":
        raise SystemExit(f"campaign {campaign_id} ended {final['state']}: {final['errors']}")
    shutil.rmtree(out)
    return plan.n_samples / dt, dt


def warm(client: Any, plan: CampaignPlan, workdir: Path, name: str) -> None:
    u = plan.units[0]
    task = PieceTask(root=str(workdir / "warm"), unit=0, piece=0, n_pieces=1, config=u.converted.config,
                     seed=u.converted.seed, first_block=0, n_blocks=1, columns=plan.columns)
    client.run(warm_up, task)
    run_campaign(plan, str(workdir / f"warm-{name}"), client=client, campaign_id=f"warm-{name}")


def loadavg() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--units", type=int, default=100, help="units in the campaign (default 100)")
    ap.add_argument("--duration", type=float, default=600.0, help="seconds per unit (default 600)")
    ap.add_argument("--core-units", type=int, default=3, help="units run in process for the core rate")
    ap.add_argument("--compression", choices=("zstd", "snappy", "gzip", "none"), default="zstd",
                    help="the dataset's compression (default zstd, the spec's default; none: fastest)")
    ap.add_argument("--rounds", type=int, default=1, help="interleaved rounds (default 1)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON line as well")
    args = ap.parse_args(argv)
    plan = parse_campaign(json.dumps(campaign_spec(args.units, args.duration, args.compression)))
    warm_plan = parse_campaign(json.dumps({**campaign_spec(4, 40.0), "name": "warm-up"}))
    load0 = loadavg()
    n_core = min(args.core_units, args.units)
    rounds: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory(prefix="imutwin-bench-campaign-") as tmp, \
            dask_client(None, 1) as one, dask_client(None, 2) as two:
        work = Path(tmp)
        warm(one, warm_plan, work, "1")
        warm(two, warm_plan, work, "2")
        for i in range(args.rounds):  # interleaved: a busy neighbour slows every case of a round
            r: dict[str, float] = {"floor": floor_rate(), "core": core_rate(plan, n_core)}
            r["w1"], r["t1"] = timed_campaign(plan, one, work / f"r{i}-1", f"r{i}w1")
            r["w2"], r["t2"] = timed_campaign(plan, two, work / f"r{i}-2", f"r{i}w2")
            rounds.append(r)
    load1 = loadavg()
    print(f"imutwin campaign benchmark: {args.units} units x {args.duration:.0f} s at 1 kHz "
          f"({plan.n_samples / 1e6:.1f} M samples, {plan.n_pieces} pieces), MPU-6050 DLPF_CFG 3, si float64, "
          f"{args.compression}; "
          f"{args.rounds} interleaved round(s), median (min-max) over rounds")
    print(f"machine: {platform.node()}, {os.cpu_count()} cores; python {platform.python_version()}; "
          f"load average before {load0}, after {load1}")

    def med(key: str) -> float:
        return statistics.median(r[key] for r in rounds)

    def ratio(num: str, den: str, k: float = 1.0) -> str:
        x = [r[num] / k / r[den] for r in rounds]
        return f"{statistics.median(x):.3f} ({min(x):.3f}-{max(x):.3f})"

    print(f"{'case':40s} {'M samples/s':>12s} {'seconds':>9s} {'/ floor':>22s}")
    for name, key, sec in (("floor: numpy, 6 normals per sample", "floor", None),
                           (f"core in process ({n_core} units, run())", "core", None),
                           ("campaign, 1 Dask worker", "w1", "t1"), ("campaign, 2 Dask workers", "w2", "t2")):
        secs = "" if sec is None else f"{med(sec):9.1f}"
        print(f"{name:40s} {med(key) / 1e6:12.4f} {secs:>9s} {ratio(key, 'floor'):>22s}")
    scaling = statistics.median(r["w2"] / r["w1"] for r in rounds)
    per1 = statistics.median(r["w1"] / r["core"] for r in rounds)
    per2 = statistics.median(r["w2"] / 2 / r["core"] for r in rounds)
    verdict = "meets" if scaling >= 1.7 else "BELOW"
    print(f"target: 2 workers / 1 worker >= 1.7: {verdict} ({ratio('w2', 'w1')})")
    print(f"target: per worker / core in process >= 0.8: 1 worker {ratio('w1', 'core')}, "
          f"2 workers {ratio('w2', 'core', 2.0)} ({'meets' if min(per1, per2) >= 0.8 else 'BELOW'})")
    if args.json:
        print(json.dumps({"units": args.units, "duration_s": args.duration, "samples": plan.n_samples,
                          "rounds": rounds, "scaling": scaling, "per_worker_1": per1, "per_worker_2": per2,
                          "load_before": load0, "load_after": load1}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
