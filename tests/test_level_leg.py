"""The ``min_energy_level`` objective: a level leg over a fixed distance, duration free, from and
to steady flight at one free airspeed within the leg's bounds; the baseline aircraft (TP),
coarse (wing 2 x 7, 4 elements)."""

from __future__ import annotations

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.opt import check_optimal_termination

from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.simulate import resimulate
from uav_pyomo.scenarios.airframe import AirframeOptions
from uav_pyomo.scenarios.legs import LevelLeg
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.solver import assert_kkt

LEG = LevelLeg(distance_m=1000.0, airspeed_min_m_s=13.0, airspeed_max_m_s=20.0)


@pytest.mark.parametrize("fields, name", [
    ({"distance_m": 0.0}, "level_leg.distance_m"),
    ({"airspeed_min_m_s": -3.0}, "level_leg.airspeed_min_m_s"),
    ({"altitude_m": 1e5}, "level_leg.altitude_m"),
])
def test_a_level_leg_out_of_its_domain_is_named(fields, name):
    with pytest.raises(ConfigError, match=name):
        LevelLeg(**fields)


def test_a_level_leg_with_no_airspeed_between_its_bounds_is_named():
    with pytest.raises(ConfigError, match="level_leg.airspeed_min_m_s"):
        LevelLeg(airspeed_min_m_s=30.0, airspeed_max_m_s=20.0).resolved(load_config())


@pytest.fixture(scope="module")
def level_leg():
    scenario = Scenario(load_config(), "TP", "min_energy_level",
                        ScenarioOptions(nfe=4, airframe=AirframeOptions(wing_mesh=(2, 7)), level_leg=LEG))
    scenario.initialize()
    return scenario, scenario.solve()


@pytest.mark.slow
def test_the_level_leg_is_a_certified_minimum_energy_flight(level_leg):
    scenario, results = level_leg
    assert check_optimal_termination(results)
    assert_kkt(scenario.model, results)
    phase = scenario.phase
    b = phase.block
    speed, altitude = phase.values("airspeed"), phase.values("altitude")
    distance = phase.values("distance")
    assert distance[-1] - distance[0] == pytest.approx(1000.0, rel=1e-9)
    assert np.ptp(altitude) < 1e-6 and altitude[0] == pytest.approx(scenario.config.mission.cruise.altitude_m)
    assert np.all(speed >= LEG.airspeed_min_m_s - 1e-6) and np.all(speed <= LEG.airspeed_max_m_s + 1e-6)
    assert speed[-1] == pytest.approx(speed[0], rel=1e-9)
    assert pyo.value(b.duration) == pytest.approx(1000.0 / speed.mean(), rel=1e-3)
    # level and (nearly) unaccelerated: lift + T sin(alpha) = W at every node
    aircraft = b.aircraft
    weight = pyo.value(aircraft.mass) * STANDARD_GRAVITY_M_PER_S2
    for t in b.tau:
        normal = pyo.value(aircraft.lift[t] + aircraft.thrust[t] * pyo.sin(b.angle_of_attack[t]))
        assert normal == pytest.approx(weight, rel=1e-3), t
    # the energy is the integral of the battery power: the re-simulation integrates the
    # collocated controls with the numpy twins (aerostructure, electric chain)
    simulation = resimulate(phase, rtol=1e-8)
    energy = simulation.timeseries["battery_energy_used_simulated"].to_numpy()
    assert energy[-1] == pytest.approx(scenario.objective_value(), rel=2e-3)


def test_dp_flies_the_leg_at_the_baseline_airspeed_which_must_lie_in_its_bounds():
    options = ScenarioOptions(nfe=4, airframe=AirframeOptions(wing_mesh=(2, 7)),
                              level_leg=LevelLeg(airspeed_min_m_s=20.0, airspeed_max_m_s=30.0))
    with pytest.raises(ConfigError, match="cruise_airspeed_m_per_s.*20, 30"):
        Scenario(load_config(), "DP", "min_energy_level", options)


@pytest.mark.slow
def test_dp_level_leg_is_certified_at_the_baseline_airspeed_and_beats_the_baseline_design(level_leg):
    """DP frees the design and flies the leg at the baseline cruise airspeed (15 m/s): its
    optimum needs less energy than the baseline design flying the same leg at the TP optimum's
    airspeed (14.7 m/s, within 3 % of it, where the energy per distance is flat)."""
    config = load_config()
    options = ScenarioOptions(nfe=4, airframe=AirframeOptions(wing_mesh=(2, 7)), level_leg=LEG)
    scenario = Scenario(config, "DP", "min_energy_level", options)
    scenario.initialize()
    results = scenario.solve()
    assert check_optimal_termination(results)
    assert_kkt(scenario.model, results)
    speed = scenario.phase.values("airspeed")
    assert speed == pytest.approx(config.mission.baseline_trajectory.cruise_airspeed_m_per_s, rel=1e-12)
    tp, _ = level_leg
    assert abs(tp.phase.values("airspeed")[0] / speed[0] - 1.0) < 0.03
    assert scenario.objective_value() < tp.objective_value()
