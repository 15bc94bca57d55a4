"""Benchmark of trade studies on Dask: an 8-point sweep with 1 and 2 workers, with and without
warm starts, and the energy-time front of the DTP climb.

- Speed-up: the same 8-point sweep (battery mass 1.0 to 1.35 kg, DTP minimum energy, by default
  at the default resolution) on a LocalCluster of 1 worker and of 2 workers (processes, one
  thread each), each into a fresh study folder; wall time from the first submission to the last
  row (cluster start-up excluded, reported apart).
- Warm starts: the same sweep with ``warm_start=True`` on 2 workers (two chains outward from
  the middle value): IPOPT iterations per point against the cold sweep's.
- Front: minimum energy against minimum time for the DTP climb in ``--front-points`` points on
  2 workers: duration, energy, d energy / d allowed time (adjoint and finite difference),
  iterations and certificate per point.

The machine's load average is printed before and after each part: the numbers depend on what
else runs.

Usage: ``python benchmarks/bench_sweep.py [--out DIR] [--mesh NX NY] [--nfe N] [--points 8]
[--front-points 5] [--skip-front] [--skip-sweeps]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def timed_sweep(out: Path, points, workers: int) -> tuple[float, float, object]:
    from uav_pyomo.scenarios import studies

    shutil.rmtree(out, ignore_errors=True)
    began = time.perf_counter()
    cluster, client = studies.local_cluster(workers)
    started = time.perf_counter()
    try:
        table = studies.sweep(out, points, client=client, progress=print)
    finally:
        client.close()
        cluster.close()
    return started - began, time.perf_counter() - started, table


def main() -> None:
    from uav_pyomo.config import load_config
    from uav_pyomo.scenarios import studies
    from uav_pyomo.scenarios.registry import RunOptions

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/bench_sweep")
    parser.add_argument("--mesh", type=int, nargs=2, default=None)
    parser.add_argument("--nfe", type=int, default=None)
    parser.add_argument("--points", type=int, default=8)
    parser.add_argument("--front-points", type=int, default=5)
    parser.add_argument("--skip-front", action="store_true")
    parser.add_argument("--skip-sweeps", action="store_true")
    args = parser.parse_args()
    out = Path(args.out)
    options = RunOptions(nfe=args.nfe, mesh=tuple(args.mesh) if args.mesh else None)
    base = load_config()
    high = 1.0 + 0.05 * (args.points - 1)
    axis = studies.SweepAxis.parse(f"battery.mass_kg=1.0:{high:.4g}:{args.points}")
    shown = ["point", "battery.mass_kg", "outcome", "iterations", "objective_value",
             "started_from", "total_s"]
    if not args.skip_sweeps:
        cold = studies.sweep_points(base, "dtp", "min-energy", [axis], options)
        walls = {}
        for workers in (1, 2):
            print(load())
            startup, wall, table = timed_sweep(out / f"cold_{workers}_workers", cold, workers)
            walls[workers] = wall
            print(f"{workers} worker(s): {wall:.1f} s for {len(cold)} points "
                  f"(cluster start-up {startup:.1f} s)")
            print(table[shown].to_string(index=False))
        print(f"speed-up with 2 workers: {walls[1] / walls[2]:.2f}")
        print(load())
        warm = studies.sweep_points(base, "dtp", "min-energy", [axis], options, warm_start=True)
        startup, wall, warm_table = timed_sweep(out / "warm_2_workers", warm, 2)
        print(f"warm starts, 2 workers: {wall:.1f} s")
        print(warm_table[shown].to_string(index=False))
        print(f"iterations: cold {int(table['iterations'].sum())} "
              f"(mean {table['iterations'].mean():.1f}), warm "
              f"{int(warm_table['iterations'].sum())} (mean {warm_table['iterations'].mean():.1f})")
    if not args.skip_front:
        print(load())
        shutil.rmtree(out / "front", ignore_errors=True)
        cluster, client = studies.local_cluster(2)
        began = time.perf_counter()
        try:
            front = studies.pareto_study(out / "front", base, "dtp", args.front_points, options,
                                         client=client, progress=print)
        finally:
            client.close()
            cluster.close()
        studies.write_front_outputs(out / "front", front)
        print(f"front of {args.front_points} points: {time.perf_counter() - began:.1f} s")
        print(studies.front_check(front).to_string(index=False))
        print(front[["point", "objective", "iterations", "started_from", "wing_span_m",
                     "total_s"]].to_string(index=False))
        print(load())


if __name__ == "__main__":
    main()
