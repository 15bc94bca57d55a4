"""Robustness of the main job's solve: the default DTP minimum-energy climb from perturbed starts.

Each case perturbs the staged initialization's guess after its trajectory stage
(``Scenario.initialize(adjust_guess=...)``), with a seeded generator, by these documented amounts:

- every free design variable: lengths, radii, wall thicknesses and taper by a factor
  ``1 + 0.10 u``, twist control points by ``1 deg * u`` (``u`` uniform in [-1, 1]), clipped into
  their bounds; the design-dependent guesses (masses, geometry scaling) are then recomputed;
- the trajectory, as whole profiles (the trimmed-flight stage holds the airspeed and
  flight-path-angle histories, and a jagged history is no flight path): the airspeed history
  by a factor ``1 + 0.05 u``, the flight-path-angle history by ``1 + 0.20 u``, the duration by
  ``1 + 0.10 u``, each value clipped into its bounds.

The later stages (electric chain, aerostructure, trimmed flight, scaling) make the point
consistent again, then IPOPT solves. A case counts when it ends optimal, passes the independent
KKT certificate and reaches the unperturbed case's objective to 1e-6 relative.

Usage: ``python benchmarks/bench_robustness.py [--cases 20] [--seed 0]``; prints one line per
case and the summary (cases at the same certified optimum, iteration spread).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

DESIGN_FACTOR, TWIST_DEG = 0.10, 1.0
AIRSPEED_FACTOR, FLIGHT_PATH_FACTOR, DURATION_FACTOR = 0.05, 0.20, 0.10
SAME_OPTIMUM = 1e-6


def _clip(var, value):
    low, high = var.bounds
    return min(max(value, -math.inf if low is None else low), math.inf if high is None else high)


def perturbation(rng):
    """The ``adjust_guess`` hook of one case."""

    def adjust(scenario):
        import pyomo.environ as pyo

        for name, var, _ in scenario.airframe.design_variables():
            if var.fixed:
                continue
            if pyo.units.get_units(var) == pyo.units.rad:
                value = var.value + math.radians(TWIST_DEG) * rng.uniform(-1, 1)
            else:
                value = var.value * (1 + DESIGN_FACTOR * rng.uniform(-1, 1))
            var.set_value(_clip(var, value))
        scenario.airframe.initialize_design()
        phase = scenario.phase
        for name, amount in (("airspeed", AIRSPEED_FACTOR), ("flight_path_angle", FLIGHT_PATH_FACTOR)):
            state, factor = phase.state(name), 1 + amount * rng.uniform(-1, 1)
            for t in phase.block.tau:
                if not state[t].fixed:
                    state[t].set_value(_clip(state[t], factor * state[t].value))
        duration = phase.block.duration
        duration.set_value(_clip(duration, duration.value * (1 + DURATION_FACTOR * rng.uniform(-1, 1))))

    return adjust


def run_case(adjust=None) -> dict:
    import pyomo.environ as pyo

    from uav_pyomo.config import load_config
    from uav_pyomo.scenarios.initialization import InitializationError
    from uav_pyomo.scenarios.problems import Scenario
    from uav_pyomo.solver import kkt_certificate

    began = time.perf_counter()
    scenario = Scenario(load_config(), "DTP", "min_energy")
    try:
        scenario.initialize(adjust_guess=adjust)
    except InitializationError as err:
        return {"outcome": f"initialization failed ({err.stage})", "seconds": time.perf_counter() - began}
    results = scenario.solve()
    optimal = bool(pyo.check_optimal_termination(results))
    certified = optimal and kkt_certificate(scenario.model, results).passed()
    return {"outcome": "certified" if certified else ("optimal, not certified" if optimal
                                                      else str(results.solver.termination_condition)),
            "objective": scenario.objective_value(), "iterations": results.solver.iterations,
            "seconds": time.perf_counter() - began}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    reference = run_case()
    print(f"unperturbed: {reference['outcome']}, {reference['objective']:.10g} J, "
          f"{reference['iterations']} iterations, {reference['seconds']:.1f} s", flush=True)
    same, iterations = 0, []
    for case in range(args.cases):
        result = run_case(perturbation(np.random.default_rng(args.seed + case)))
        hit = (result["outcome"] == "certified" and abs(result["objective"] - reference["objective"])
               <= SAME_OPTIMUM * abs(reference["objective"]))
        same += hit
        if "iterations" in result:
            iterations.append(result["iterations"])
        objective = f"{result['objective']:.10g} J" if "objective" in result else "-"
        print(f"case {case:2d}: {result['outcome']:<22} {objective:>18} "
              f"{result.get('iterations', '-'):>4} iterations {result['seconds']:6.1f} s"
              f"{'' if hit else '  (not the same certified optimum)'}", flush=True)
    spread = (f"iterations min {min(iterations)}, median {statistics.median(iterations):g}, "
              f"max {max(iterations)}" if iterations else "no solve ran")
    print(f"{same} of {args.cases} cases reached the same certified optimum; {spread}")


if __name__ == "__main__":
    main()
