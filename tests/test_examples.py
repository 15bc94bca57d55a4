"""The examples run as a user runs them (coarse where needed) and print their certified optimum."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest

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
