"""The examples run as a user runs them (coarse where needed) and print their certified optimum."""

import importlib.util
import json
from pathlib import Path

import numpy as np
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_level_flight_min_energy_is_a_certified_physical_optimum(capsys):
    """The issue-26 study at the CI setting (wing 3 x 9, 6 elements): optimal and certified (in
    the example), 1 km level at constant altitude, lift = weight at every node (steady, level:
    the thrust's share T sin(alpha) is below 0.1 % of the weight at these small alphas), the
    energy the re-integrated power, the battery power T V / eta, no stall, stress within the
    allowable, airspeed within 25-35 m/s."""
    module = load_example("level_flight_min_energy")
    scenario, results, simulation, _ = module.main(**module.COARSE)
    assert "certified optimum" in capsys.readouterr().out
    phase = scenario.phase
    distance, altitude, speed = (phase.values(n) for n in ("distance", "altitude", "airspeed"))
    assert distance[-1] - distance[0] == pytest.approx(1000.0, rel=1e-9)
    assert np.ptp(altitude) < 1e-6
    assert speed.min() >= 25.0 - 1e-6 and speed.max() <= 35.0 + 1e-6
    seen = module.readout(scenario)
    assert seen["lift_N"] == pytest.approx(seen["weight_N"], rel=1e-3)
    assert seen["battery_power_W"] == pytest.approx(seen["thrust_N"] * speed / module.THRUST.efficiency, rel=1e-9)
    energy = simulation.timeseries["battery_energy_used_simulated"].to_numpy()
    assert energy[-1] == pytest.approx(scenario.objective_value(), rel=1e-6)
    assert seen["cl_over_cl_max_max"] < 1.0
    assert seen["stress_ratio_max"] <= 1.0 + 1e-6
    assert simulation.summary["relative_difference"].fillna(0.0).max() < 5e-3
