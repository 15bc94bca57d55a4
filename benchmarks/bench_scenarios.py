"""Benchmark of the coupled design-trajectory problems: DTP for each objective.

Each case runs in its own process (peak memory is the child's maximum resident set size) and
reports variables, constraints, IPOPT iterations, and wall time split into model build,
initialization (all stages, including the polar trajectory, the conversion of the NLP and the
trimmed-flight square solve on it), conversion and derivative construction (also reported on
their own), IPOPT and the KKT certificate. At the published resolution the initialization starts
from the default resolution's optimum (``ScenarioOptions.start`` 'auto'); that coarse solve, build
to optimum, is part of the initialization and also reported on its own (``coarse_solve_s``).

Resolutions: ``default`` (the command line's defaults) and ``published`` (wing 7 x 31 nodes, i.e.
6 x 30 panels, tail with a third of the panels in each direction, nfe = 20).

Usage: ``python benchmarks/bench_scenarios.py [--objectives min_energy ...] [--resolutions
default published] [--problem DTP] [--timeout SECONDS]``.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

RESOLUTIONS = {"default": {}, "published": {"nfe": 20, "mesh": (7, 31)}}
# Seconds per case unless --timeout is given: a published-resolution solve has taken 23 min.
TIMEOUTS = {"default": 900.0, "published": 3600.0}
OBJECTIVES = ("min_energy", "min_time", "max_range")


def run_case(problem: str, objective: str, resolution: str) -> dict:
    import pyomo.environ as pyo

    from uav_pyomo.config import load_config
    from uav_pyomo.scenarios.problems import ScenarioOptions
    from uav_pyomo.scenarios.registry import RunOptions
    from uav_pyomo.scenarios.run import prepare
    from uav_pyomo.solver import kkt_certificate

    start = time.perf_counter()
    options = ScenarioOptions.from_run_options(RunOptions(**RESOLUTIONS[resolution]))
    scenario = prepare(load_config(), problem, objective, options)
    results = scenario.solve()
    kkt_start = time.perf_counter()
    certificate = kkt_certificate(scenario.model, results)
    kkt_time = time.perf_counter() - kkt_start
    timing = results.timing
    return {
        "variables": int(timing.get("n_variables", 0)) or sum(
            1 for v in scenario.model.component_data_objects(pyo.Var) if not v.fixed),
        "constraints": sum(1 for _ in scenario.model.component_data_objects(pyo.Constraint, active=True)),
        "conditions": len(scenario.airframe.block.conditions),
        "iterations": results.solver.iterations,
        "optimal": bool(pyo.check_optimal_termination(results)),
        "kkt_passed": certificate.passed(),
        "objective": scenario.objective_value(),
        "build_s": scenario.timings["build"],
        "initialization_s": scenario.timings["initialization"],
        "coarse_solve_s": scenario.timings.get("initialization_coarse_solve", 0.0),
        # converted once, during the initialization (its nlp stage), and reused by the solve
        "conversion_s": scenario.timings["nlp_conversion"] + timing.get("conversion", 0.0),
        "derivatives_s": scenario.timings["nlp_derivatives"] + timing.get("derivatives", 0.0),
        "ipopt_s": timing.get("ipopt", float("nan")),
        "kkt_s": kkt_time,
        "total_s": time.perf_counter() - start,
    }


def child(problem, objective, resolution) -> None:
    result = run_case(problem, objective, resolution)
    result["peak_memory_GB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(json.dumps(result))


def _last_line(process) -> str:
    """The last line of a failed child's stderr, or its exit code when it wrote none (killed)."""
    lines = process.stderr.strip().splitlines()
    return lines[-1] if lines else f"exit code {process.returncode}, no message"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objectives", nargs="+", default=list(OBJECTIVES), choices=OBJECTIVES)
    parser.add_argument("--resolutions", nargs="+", default=list(RESOLUTIONS), choices=list(RESOLUTIONS))
    parser.add_argument("--problem", default="DTP", choices=("DP", "TP", "DTP"))
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per case (default: 900 at the default resolution, 3600 at the published)")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    columns = ("variables", "constraints", "conditions", "iterations", "optimal", "kkt_passed",
               "objective", "build_s", "initialization_s", "coarse_solve_s", "conversion_s", "derivatives_s",
               "ipopt_s", "kkt_s", "total_s", "peak_memory_GB")
    print("| problem | objective | resolution | " + " | ".join(columns) + " |")
    print("|" + "---|" * (3 + len(columns)))
    for resolution in args.resolutions:
        for objective in args.objectives:
            if (args.problem, objective) == ("DP", "min_time"):
                continue
            command = [sys.executable, __file__, "--child", args.problem, objective, resolution]
            timeout = args.timeout if args.timeout is not None else TIMEOUTS[resolution]
            try:
                out = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
                result = json.loads(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else None
                cells = ([f"{result[c]:.4g}" if isinstance(result[c], float) else str(result[c])
                          for c in columns] if result else [f"failed: {_last_line(out)}"])
            except subprocess.TimeoutExpired:
                cells = [f"timed out after {timeout:.0f} s"]
            print(f"| {args.problem} | {objective} | {resolution} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
