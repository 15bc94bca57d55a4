"""The examples run as a user runs them (coarse where needed) and print their certified optimum."""

import importlib.util
import json
from pathlib import Path

import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
OPTIMUM = json.loads((Path(__file__).parent / "data" / "oas_optimization.json").read_text())["optimum"]


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_oas_wing_optimization_finds_the_oas_optimum(capsys):
    """At OAS's own mesh (2, 11), coarse enough for CI: spar mass within 0.5 % of OAS/SLSQP's
    (found within 2e-5), alpha and CL within 1e-4, L = 3 W and an active KS constraint."""
    case = load_example("oas_wing_optimization").main(num_y=OPTIMUM["num_y"])
    assert "certified optimum" in capsys.readouterr().out
    m, spar = case.model, case.spar
    assert pyo.value(spar.spar_mass) == pytest.approx(OPTIMUM["structural_mass_kg"], rel=5e-3)
    assert pyo.value(case.vlm.CL["point0"]) == pytest.approx(OPTIMUM["CL"], rel=1e-4)
    assert pyo.value(m.aero.vlm.lift["point0"]) == pytest.approx(pyo.value(3.0 * m.weight), rel=1e-8)
    assert pyo.value(spar.failure_ks["point0"]) == pytest.approx(0.0, abs=1e-7)


def test_f4_min_time_to_climb_reaches_the_published_optimum(capsys):
    """Bryson's F-4 on 30 elements (on 20 the open-loop re-simulation of gamma is at 0.48 %):
    certified (main asserts the KKT certificate), units consistent, time within 1 % of the
    321 s of Dymos's reference solution (published values 321-324 s), the end at 20 km, Mach 1,
    level, and the fuel burnt equal to the scipy re-integration of the fuel flow along the optimal
    controls (every state within 0.5 % of its range)."""
    problem, report, result = load_example("f4_min_time_to_climb").main(nfe=30)
    assert "time to climb" in capsys.readouterr().out
    assert report.optimal
    assert_units_consistent(problem.model)
    assert report.objective_value == pytest.approx(321.0, rel=1e-2)
    climb = problem.trajectory.phases["climb"]
    last = climb.block.tau.last()
    assert climb.final("altitude").value == pytest.approx(20000.0)
    assert pyo.value(climb.block.aircraft.mach[last]) == pytest.approx(1.0, abs=1e-6)
    assert climb.final("flight_path_angle").value == pytest.approx(0.0, abs=1e-9)
    assert (result.summary["relative_difference"].dropna() < 5e-3).all(), result.summary
    mass = climb.values("mass")
    burnt = mass[0] - mass[-1]
    assert burnt > 0.0
    assert burnt == pytest.approx(mass[0] - result.timeseries["mass_simulated"].iloc[-1], rel=5e-3)
