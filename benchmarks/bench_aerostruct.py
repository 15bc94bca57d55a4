"""Benchmark of the single-point aerostructural spar-mass optimization, build to certified optimum.

OpenAeroStruct's problem of ``optimization.json`` (wing (a): span 2 m, chord 0.25 m; aluminium
tube of outer radius 6 mm at 0.35 chord; V = 18 m/s, rho = 1.225 kg/m^3; viscous drag): minimise
the spar mass over 3 twist control points (+-5 deg), 3 wall-thickness control points
(0.1 mm .. 0.9 r) and alpha (-10 .. 20 deg) subject to KS failure <= 0, t <= r and
L = 3 (W0 + m_spar) g, W0 = 2.5 kg; nonlinear coupling (VLM on the deformed mesh). Each mesh runs
in its own process (peak memory is the child's maximum resident set size); the KKT certificate
(:func:`uav_pyomo.solver.assert_kkt`) is part of the timed run.

With ``--oas-python PATH`` each mesh is also solved by OpenAeroStruct's own SLSQP
(``benchmarks/oas_spar_mass_slsqp.py`` run in that interpreter, e.g. a separate virtual environment
with openaerostruct installed; OpenAeroStruct is never a dependency of this project), right after
our run, and a second table compares the wall times (speed-up = OAS setup + optimization over our
build-to-certificate total), optimum masses and peak memory. The load average is printed first.

Usage: ``python benchmarks/bench_aerostruct.py [--timeout SECONDS] [--oas-python PATH]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

OAS_SCRIPT = Path(__file__).with_name("oas_spar_mass_slsqp.py")
MESHES = [(2, 11), (3, 31)]
FLIGHT = dict(airspeed=18.0, density=1.225, reynolds_per_length=1232256.622331508, mach=0.05289543747465427)
EMPTY_MASS_KG, GRAVITY, LOAD_FACTOR = 2.5, 9.80665, 3.0
RADIUS_M, THICKNESS_BOUNDS_M = 0.006, (1e-4, 0.9 * 0.006)


def build_model(num_x, num_y, coupling="nonlinear"):
    """The initialised, scaled spar-mass optimization of one mesh (see the module docstring).

    Parameters
    ----------
    num_x, num_y : int
        Chordwise and spanwise wing nodes (``num_y`` odd).
    coupling : str
        Aerostructural coupling of :class:`~uav_pyomo.blocks.aerostructure.AerostructureConfig`,
        'nonlinear' (the benchmark's) or 'linear'.

    Returns
    -------
    pyomo ConcreteModel
        The wing aerostructure in ``m.aero``, ``lift_balance`` and ``spar_mass_objective`` (kg).
    """
    import pyomo.environ as pyo

    import uav_pyomo  # noqa: F401
    from uav_pyomo.blocks.aerostructure import AerostructureConfig, build_aerostructure, initialize_aerostructure
    from uav_pyomo.blocks.geometry import LiftingSurfaceConfig
    from uav_pyomo.blocks.structures import SparMaterial, TubeSparConfig

    u = pyo.units
    aluminium = SparMaterial(70e9, 30e9, 3000.0, 500e6, 2.5)
    config = AerostructureConfig(
        wing=LiftingSurfaceConfig(num_x, num_y, num_twist_cp=3),
        spar=TubeSparConfig(num_nodes=(num_y + 1) // 2, material=aluminium, num_radius_cp=1, num_thickness_cp=3,
                            failure="ks", ks_rho=100.0),
        coupling=coupling, spar_within_airfoil=False)
    m = pyo.ConcreteModel()
    m.aero = pyo.Block()
    a = build_aerostructure(m.aero, ["point"], config)
    w, s, v = a.wing, a.spar, a.vlm
    for var, value in ((w.span, 2.0), (w.root_chord, 0.25), (w.taper, 1.0), (w.sweep, 0.0), (w.dihedral, 0.0),
                       (w.t_over_c, 0.12), (w.spar_position, 0.35), (w.x_offset, 0.0), (w.z_offset, 0.0),
                       (v.cd0, 0.0), (s.radius_cp[0], RADIUS_M), (a.load_factor["point"], LOAD_FACTOR)):
        var.fix(value)
    s.max_radius.fix(1.0)
    v.moment_reference.fix(0.0)
    for name, value in FLIGHT.items():
        getattr(v, name)["point"].fix(value)
    for var in w.twist_cp.values():
        var.setlb(math.radians(-5.0))
        var.setub(math.radians(5.0))
        var.set_value(0.0)
    for var in s.thickness_cp.values():
        var.setlb(THICKNESS_BOUNDS_M[0])
        var.setub(THICKNESS_BOUNDS_M[1])
        var.set_value(0.5 * sum(THICKNESS_BOUNDS_M))
    v.alpha["point"].setlb(math.radians(-10.0))
    v.alpha["point"].setub(math.radians(20.0))
    v.alpha["point"].set_value(math.radians(5.0))
    weight = (EMPTY_MASS_KG * u.kg + s.spar_mass) * GRAVITY * u.m / u.s**2
    m.lift_balance = pyo.Constraint(expr=v.lift["point"] == LOAD_FACTOR * weight, doc="L = n W")
    m.spar_mass_objective = pyo.Objective(expr=s.spar_mass / u.kg, doc="spar mass (kg)")
    target = LOAD_FACTOR * GRAVITY * (EMPTY_MASS_KG + pyo.value(s.spar_mass))
    initialize_aerostructure(a, lift_target={"point": target})
    m.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    m.scaling_factor[m.lift_balance] = 1.0 / target
    return m


def run_case(num_x, num_y):
    """Build, solve and certify one mesh; return its timings, size, optimum and peak memory."""
    import pyomo.environ as pyo

    import uav_pyomo.blocks.aerostructure  # noqa: F401  (module imports stay outside the timed build)
    from uav_pyomo.solver import assert_kkt, solve

    start = time.perf_counter()
    m = build_model(num_x, num_y)
    s = m.aero.spar
    build_time = time.perf_counter() - start
    results = solve(m, options={"tol": 1e-9})
    solved = time.perf_counter()
    assert_kkt(m, results)
    end = time.perf_counter()
    timing = results.timing
    return {
        "build_s": build_time, "conversion_s": timing.get("conversion"), "derivatives_s": timing.get("derivatives"),
        "ipopt_s": timing.get("ipopt"), "kkt_s": end - solved, "total_s": end - start,
        "optimal": bool(pyo.check_optimal_termination(results)),
        "n_variables": results.problem.number_of_variables,
        "spar_mass_kg": pyo.value(s.spar_mass),
        "peak_memory_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def run_child(command, timeout):
    """Last stdout line of ``command`` as JSON, or an error string."""
    try:
        out = subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=True)
    except subprocess.TimeoutExpired:
        return f"timeout (> {timeout:.0f} s)"
    except subprocess.CalledProcessError as err:
        lines = err.stderr.strip().splitlines()
        return f"failed: {lines[-1] if lines else err.returncode}"
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per case")
    parser.add_argument("--oas-python", metavar="PATH",
                        help="interpreter with openaerostruct installed: also run OAS's SLSQP on each mesh and compare")
    parser.add_argument("--case", nargs=2, metavar=("NX", "NY"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:
        print(json.dumps(run_case(int(args.case[0]), int(args.case[1]))))
        return
    print("load average " + " ".join(f"{v:.2f}" for v in os.getloadavg()) + f" on {os.cpu_count()} cores; times in s")
    print(f"{'mesh':>6} {'n_var':>6} {'build':>7} {'convert':>8} {'derivs':>7} {'ipopt':>7} {'kkt':>6} "
          f"{'total':>7} {'mem MB':>7} {'mass kg':>9} opt")
    comparisons = []
    for num_x, num_y in MESHES:
        label = f"{num_x}x{num_y:<3}"
        r = run_child([sys.executable, __file__, "--case", str(num_x), str(num_y)], args.timeout)
        if isinstance(r, str):
            print(f"{label} {r}", flush=True)
        else:
            print(f"{label:>6} {r['n_variables']:>6} {r['build_s']:>7.2f} {r['conversion_s']:>8.2f} "
                  f"{r['derivatives_s']:>7.2f} {r['ipopt_s']:>7.2f} {r['kkt_s']:>6.2f} {r['total_s']:>7.2f} "
                  f"{r['peak_memory_MB']:>7.0f} {r['spar_mass_kg']:>9.5f} {'yes' if r['optimal'] else 'NO'}",
                  flush=True)
        if args.oas_python:
            oas = run_child([args.oas_python, str(OAS_SCRIPT), "--num-x", str(num_x), "--num-y", str(num_y)],
                            args.timeout)
            comparisons.append((label, r, oas))
    if not comparisons:
        return
    print("\nOpenAeroStruct SLSQP (" + args.oas_python + "); load average "
          + " ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"{'mesh':>6} {'setup':>7} {'optim':>7} {'total':>7} {'iter':>5} {'mem MB':>7} {'OAS mass kg':>12} "
          f"{'our mass kg':>12} {'rel diff':>9} {'ours':>7} {'speed-up':>8}")
    for label, r, oas in comparisons:
        if isinstance(oas, str):
            print(f"{label:>6} OAS {oas}", flush=True)
            continue
        mine = None if isinstance(r, str) else r
        line = (f"{label:>6} {oas['setup_s']:>7.2f} {oas['optimize_s']:>7.2f} {oas['total_s']:>7.2f} "
                f"{oas['slsqp_iterations']:>5} {oas['peak_memory_MB']:>7.0f} {oas['spar_mass_kg']:>12.8f}")
        if mine is not None:
            rel = mine["spar_mass_kg"] / oas["spar_mass_kg"] - 1.0
            line += (f" {mine['spar_mass_kg']:>12.8f} {rel:>9.1e} {mine['total_s']:>7.2f} "
                     f"{oas['total_s'] / mine['total_s']:>7.1f}x")
        print(line + ("" if oas["success"] else "  (SLSQP: " + oas["message"] + ")"), flush=True)


if __name__ == "__main__":
    main()
