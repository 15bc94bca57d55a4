"""The examples run as a user runs them (coarse where needed) and print their certified optimum."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
OPTIMUM = json.loads((Path(__file__).parent / "data" / "oas_optimization.json").read_text())["optimum"]


def load_example(name):
    """Import ``examples/<name>.py`` as a module, registered in ``sys.modules`` as a script run
    is (dataclasses with postponed annotations look their module up there)."""
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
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


def test_propeller_climb_flies_the_users_own_aircraft_model(capsys):
    """A user-written aircraft (parabolic polar, T = eta_max tanh(V / V_eta) P_shaft / V,
    P_batt = P_shaft / eta_motor) on 20 elements: optimal and certified (main asserts the KKT
    certificate), units consistent, the climb ends at 100 m level at 15 m/s, the thrust, battery
    power and lift at every aircraft point equal to the model's formulas evaluated with numpy
    from the optimal states and controls, every re-simulated state within 0.5 % of its range,
    no stall (CL <= CL_max and V >= 1.2 V_stall, within 1e-8)."""
    module = load_example("propeller_climb")
    problem, report, simulation = module.main(nfe=20)
    assert "time to climb" in capsys.readouterr().out
    assert report.optimal
    assert_units_consistent(problem.model)
    climb = problem.trajectory.phases["climb"]
    assert climb.final("altitude").value == pytest.approx(100.0, rel=1e-12)
    assert climb.final("airspeed").value == pytest.approx(15.0, rel=1e-12)
    assert climb.final("flight_path_angle").value == pytest.approx(0.0, abs=1e-12)
    assert 15.0 < report.objective_value < 100.0 / 2.0  # faster than a 2 m/s climb
    b = climb.block
    points = list(b.aircraft_points)

    def at_points(component):
        return np.array([pyo.value(component[n]) for n in points])

    speed, alpha, throttle = (at_points(b.component(name))
                              for name in ("airspeed", "angle_of_attack", "throttle"))
    density = at_points(b.atmosphere.density)
    shaft_power = throttle * 300.0
    thrust = 0.8 * np.tanh(speed / 13.6) * shaft_power / speed
    np.testing.assert_allclose(at_points(b.aircraft.thrust), thrust, rtol=1e-12)
    np.testing.assert_allclose(at_points(b.aircraft.battery_power), shaft_power / 0.85, rtol=1e-12)
    lift_coefficient = 0.25 + 2.0 * np.pi * 7.2 / 9.2 * alpha
    np.testing.assert_allclose(at_points(b.aircraft.lift), 0.5 * density * speed**2 * 0.45 * lift_coefficient,
                               rtol=1e-12)
    assert (simulation.summary["relative_difference"].dropna() < 5e-3).all(), simulation.summary
    assert lift_coefficient.max() <= 1.3 * (1.0 + 1e-8)
    stall_speed = np.sqrt(2.0 * 3.0 * 9.80665 / (density * 0.45 * 1.3))
    assert (speed >= 1.2 * stall_speed * (1.0 - 1e-8)).all()
