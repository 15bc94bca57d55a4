"""How the stages of the DTP minimum-energy climb grow with the trajectory grid and the wing mesh.

Each case (nfe, wing mesh) runs in a fresh Python process: build the scenario, initialise it
from the polar trajectory (``start='polar'``: a coarse start would add a whole solve at the
default resolution), solve it with IPOPT for at most ``--max-iter`` iterations (the costs per
iteration are what is measured, so an unconverged solve is fine) with IPOPT's timing
statistics written to a file, and compute the KKT certificate. Per case it prints the
variables and constraints, the seconds of the build, of every initialization stage (with the
NLP's conversion to CasADi and its derivatives), of IPOPT per iteration split into function
evaluations (CasADi callbacks) and the linear solver (MUMPS factorizations and back-solves,
from IPOPT's ``print_timing_statistics``), and of the certificate.

Then, per stage, the growth exponent ``p`` of ``seconds ~ size^p``, fitted by least squares in
log-log along each axis: against ``nfe`` at the axis' wing mesh, against the number of wing
panels (half wing) at the axis' nfe.

Usage::

    python benchmarks/bench_scaling.py --quick          # 5 small cases, a few minutes
    python benchmarks/bench_scaling.py                  # nfe 8..40 at 3x11, mesh 3x11..7x31 at nfe 8
    python benchmarks/bench_scaling.py --nfe 8 16 --mesh 3x11 5x21 --max-iter 10

The machine's load changes every number: run it alone, or state ``uptime`` beside the table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

FULL_NFE = (8, 16, 24, 32, 40)
FULL_MESH = ((3, 11), (3, 15), (5, 21), (7, 31))
QUICK_NFE = (8, 16, 24)
QUICK_MESH = ((3, 11), (5, 15), (5, 21))
#: IPOPT's timing-statistics lines (wall seconds) that make up the per-iteration split.
LINEAR_SOLVER_LINES = ("LinearSystemSymbolicFactorization", "LinearSystemFactorization",
                       "LinearSystemBackSolve")
FUNCTION_LINE = "Function Evaluations"
STAGE_COLUMNS = ("build", "initialization_design", "initialization_polar",
                 "initialization_polar_trajectory", "initialization_propulsion",
                 "initialization_aerostructure", "nlp_conversion", "nlp_derivatives",
                 "initialization_trimmed_flight", "ipopt_per_iteration",
                 "function_evaluations_per_iteration", "linear_solver_per_iteration",
                 "certificate")


def ipopt_statistics(text: str) -> dict:
    """Iterations and the wall seconds of the timing-statistics lines of an IPOPT output file."""
    iterations = re.search(r"Number of Iterations\.*:\s*(\d+)", text)
    seconds = {name: float(value) for name, value in
               re.findall(r"^\s*(\w[\w ]*?)\.+:\s*[\d.]+ \(sys:\s*[\d.]+ wall:\s*([\d.]+)\)",
                          text, flags=re.MULTILINE)}
    return {"iterations": int(iterations.group(1)) if iterations else 0, "seconds": seconds}


def run_case(nfe: int, mesh: tuple[int, int], max_iter: int) -> dict:
    """Stage seconds of one case (in this process)."""
    import pyomo.environ as pyo

    from uav_pyomo.config import load_config
    from uav_pyomo.scenarios.airframe import AirframeOptions
    from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
    from uav_pyomo.solver import kkt_certificate

    options = ScenarioOptions(nfe=nfe, airframe=AirframeOptions(wing_mesh=mesh), start="polar")
    scenario = Scenario(load_config(), "DTP", "min_energy", options)
    scenario.initialize()
    result = {key: value for key, value in scenario.timings.items() if key in STAGE_COLUMNS}
    with tempfile.TemporaryDirectory() as folder:
        output = os.path.join(folder, "ipopt.out")
        results = scenario.solve(options={"max_iter": max_iter, "print_timing_statistics": "yes",
                                          "output_file": output, "file_print_level": 3})
        with open(output, encoding="utf-8") as stream:
            statistics = ipopt_statistics(stream.read())
    iterations = max(statistics["iterations"], 1)
    seconds = statistics["seconds"]
    result["ipopt_per_iteration"] = results.timing["ipopt"] / iterations
    result["function_evaluations_per_iteration"] = seconds.get(FUNCTION_LINE, math.nan) / iterations
    result["linear_solver_per_iteration"] = sum(
        seconds.get(name, math.nan) for name in LINEAR_SOLVER_LINES) / iterations
    began = time.perf_counter()
    kkt_certificate(scenario.model, results)
    result["certificate"] = time.perf_counter() - began
    model = scenario.model
    result.update(
        nfe=nfe, mesh=list(mesh), iterations=statistics["iterations"],
        variables=sum(1 for v in model.component_data_objects(pyo.Var) if not v.fixed),
        constraints=sum(1 for _ in model.component_data_objects(pyo.Constraint, active=True)),
        peak_memory_GB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6)
    return result


def wing_panels(mesh) -> int:
    """Panels of the half wing of a full-span mesh ``(num_x, num_y)``."""
    num_x, num_y = mesh
    return (num_x - 1) * ((num_y + 1) // 2 - 1)


def growth_exponent(sizes, seconds) -> float:
    """Slope of log(seconds) against log(size) (NaN with fewer than two usable points)."""
    points = [(math.log(n), math.log(t)) for n, t in zip(sizes, seconds)
              if isinstance(t, float) and t > 0.0 and math.isfinite(t)]
    if len({x for x, _ in points}) < 2:
        return math.nan
    x, y = np.array(points).T
    return float(np.polyfit(x, y, 1)[0])


def run_child(nfe: int, mesh, max_iter: int, timeout: float) -> dict:
    """One case in a fresh process; its result, or ``{"error": ...}``."""
    command = [sys.executable, __file__, "--child", str(nfe), f"{mesh[0]}x{mesh[1]}",
               str(max_iter)]
    try:
        out = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines()
        return {"error": lines[-1] if lines else f"exit code {out.returncode}"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def print_table(cases: list[dict]) -> None:
    header = ["nfe", "mesh", "variables", "iterations"] + list(STAGE_COLUMNS)
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for case in cases:
        if "error" in case:
            print(f"| {case['nfe']} | {case['mesh'][0]}x{case['mesh'][1]} | {case['error']} |")
            continue
        cells = [str(case["nfe"]), f"{case['mesh'][0]}x{case['mesh'][1]}", str(case["variables"]),
                 str(case["iterations"])]
        cells += [f"{case[c]:.3g}" if c in case else "-" for c in STAGE_COLUMNS]
        print("| " + " | ".join(cells) + " |")


def print_exponents(cases: list[dict], nfe_axis_mesh, mesh_axis_nfe) -> None:
    ok = [c for c in cases if "error" not in c]
    along_nfe = [c for c in ok if tuple(c["mesh"]) == tuple(nfe_axis_mesh)]
    along_mesh = [c for c in ok if c["nfe"] == mesh_axis_nfe]
    print(f"\ngrowth exponents p (seconds ~ size^p): against nfe at wing "
          f"{nfe_axis_mesh[0]}x{nfe_axis_mesh[1]}, against wing panels at nfe {mesh_axis_nfe}")
    print("| stage | p (nfe) | p (wing panels) |\n|---|---|---|")
    for column in ("variables",) + STAGE_COLUMNS:
        p_nfe = growth_exponent([c["nfe"] for c in along_nfe],
                                [float(c.get(column, math.nan)) for c in along_nfe])
        p_mesh = growth_exponent([wing_panels(c["mesh"]) for c in along_mesh],
                                 [float(c.get(column, math.nan)) for c in along_mesh])
        print(f"| {column} | {p_nfe:.2f} | {p_mesh:.2f} |")


def parse_mesh(text: str) -> tuple[int, int]:
    num_x, num_y = text.lower().split("x")
    return int(num_x), int(num_y)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"nfe {QUICK_NFE} and meshes {QUICK_MESH} instead of the full grid")
    parser.add_argument("--nfe", type=int, nargs="+", help=f"the nfe axis (default {FULL_NFE})")
    parser.add_argument("--mesh", type=parse_mesh, nargs="+",
                        help="the wing-mesh axis as NUMXxNUMY (default 3x11 3x15 5x21 7x31)")
    parser.add_argument("--max-iter", type=int, default=15, help="IPOPT iterations per case")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per case")
    parser.add_argument("--json", help="also write the cases to this file")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        nfe, mesh, max_iter = args.child
        print(json.dumps(run_case(int(nfe), parse_mesh(mesh), int(max_iter))))
        return
    nfe_axis = args.nfe or (QUICK_NFE if args.quick else FULL_NFE)
    mesh_axis = args.mesh or (QUICK_MESH if args.quick else FULL_MESH)
    nfe_axis_mesh, mesh_axis_nfe = mesh_axis[0], nfe_axis[0]
    grid = [(nfe, nfe_axis_mesh) for nfe in nfe_axis]
    grid += [(mesh_axis_nfe, mesh) for mesh in mesh_axis if (mesh_axis_nfe, mesh) not in grid]
    cases = []
    for nfe, mesh in grid:
        began = time.perf_counter()
        case = {"nfe": nfe, "mesh": list(mesh), **run_child(nfe, mesh, args.max_iter, args.timeout)}
        print(f"nfe {nfe}, wing {mesh[0]}x{mesh[1]}: {time.perf_counter() - began:.1f} s"
              + (f" ({case['error']})" if "error" in case else ""), file=sys.stderr, flush=True)
        cases.append(case)
    print(f"load average at the end: {os.getloadavg()[0]:.2f} (1 min)")
    print_table(cases)
    print_exponents(cases, nfe_axis_mesh, mesh_axis_nfe)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as stream:
            json.dump(cases, stream, indent=2)


if __name__ == "__main__":
    main()
