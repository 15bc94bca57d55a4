"""The mission's physical requirements checked on the configured aircraft before the trajectory
stages (issue 26, item 2): the defaults pass, an aircraft that cannot fly its mission fails in
the ``requirements`` stage with the requirement named."""

import re

import pyomo.environ as pyo
import pytest

from uav_pyomo.config import OBJECTIVES, load_config
from uav_pyomo.scenarios.initialization import InitializationError, fit_polar
from uav_pyomo.scenarios.problems import Scenario
from uav_pyomo.scenarios.registry import posable_problems
from uav_pyomo.scenarios.requirements_check import check_requirements
from uav_pyomo.scenarios.run import prepare

#: The issue's peer study posed by overrides: a 7.2 kg aircraft on a 3 m x 0.45 m straight wing,
#: launched at 30 m/s within a 25-35 m/s envelope, with the baseline's 4 kg-class drive chain.
PEER_OVERRIDES = {
    "mass.mtow_kg": 7.5, "mass.empty_mass_kg": 4.5,
    "mission.limits.airspeed_min_m_per_s": 25.0, "mission.limits.airspeed_max_m_per_s": 35.0,
    "mission.initial_state.airspeed_m_per_s": 30.0, "mission.baseline_trajectory.cruise_airspeed_m_per_s": 30.0,
    "wing.span_m": 3.0, "wing.root_chord_m": 0.45, "wing.taper": 1.0, "wing.sweep_deg": 0.0,
    "wing.spar.radius_cp_m": [0.012, 0.012], "wing.thickness_to_chord": 0.12,
}


def polar_of(config, objective):
    """The ``polar`` stage's baseline polar and the flight mass of the configured aircraft."""
    scenario = Scenario(config, "DTP", objective)
    scenario.airframe.initialize_design()
    mission = config.mission
    if objective == "max_range":
        altitude, speed = mission.cruise.altitude_m, mission.baseline_trajectory.cruise_airspeed_m_per_s
    else:
        altitude = 0.5 * (mission.initial_state.altitude_m + mission.climb.target_altitude_m)
        speed = mission.initial_state.airspeed_m_per_s
    return fit_polar(scenario.airframe, altitude, speed), float(pyo.value(scenario.airframe.block.mass.total_mass))


@pytest.fixture(scope="module")
def default_polars():
    config = load_config()
    return config, {objective: polar_of(config, objective) for objective in ("min_energy", "max_range")}


@pytest.mark.slow  # builds a scenario
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_no_default_problem_has_an_unmet_requirement(default_polars, objective):
    config, polars = default_polars
    polar, mass = polars["max_range" if objective == "max_range" else "min_energy"]
    for problem in posable_problems(objective):
        findings = check_requirements(config, polar, mass, problem, objective)
        assert {f.name for f in findings} >= {"launch stall", "energy"}
        assert all(f.met for f in findings), [f.message for f in findings if not f.met]
        assert all(f.required > 0.0 and f.available > 0.0 for f in findings)


@pytest.mark.slow  # builds a scenario
def test_a_launch_below_the_stall_speed_is_named(default_polars):
    """The 3.9 kg baseline stalls at about 11 m/s (its polar at the 12 deg alpha limit):
    launched at 10 m/s it cannot fly level."""
    config, polars = default_polars
    slow = config.with_overrides({"mission.initial_state.airspeed_m_per_s": 10.0})
    stall = next(f for f in check_requirements(slow, *polars["min_energy"], "TP", "min_energy")
                 if f.name == "launch stall")
    assert not stall.met and stall.required > 10.5
    assert re.search(r"1 g stall speed 1\d(\.\d)? m/s .* is above the start's airspeed 10 m/s", stall.message)


@pytest.mark.slow  # builds a scenario
def test_an_energy_budget_beyond_the_usable_battery_is_named(default_polars):
    config, polars = default_polars
    greedy = config.with_overrides({"mission.cruise.energy_budget_Wh": 300.0})
    energy = next(f for f in check_requirements(greedy, *polars["max_range"], "DTP", "max_range")
                  if f.name == "energy")
    assert not energy.met and energy.available == pytest.approx(0.8 * 315.0)
    assert "usable energy 252 Wh" in energy.message and "energy budget, 300 Wh" in energy.message


@pytest.mark.slow  # builds a scenario
def test_the_issues_aircraft_fails_in_the_requirements_stage_naming_the_drive_chain():
    """The peer's 7.2 kg aircraft at 30 m/s needs more shaft power than the 4 kg-class chain
    delivers there: the initialization stops before the trajectory stages (without the check
    its polar trajectory ended locally infeasible after 25 s, residuals of voltage balances)."""
    config = load_config(overrides=PEER_OVERRIDES)
    with pytest.raises(InitializationError) as caught:
        prepare(config, "DTP", "min_energy")
    assert caught.value.stage == "requirements"
    assert re.search(r"the drive chain's maximum shaft power \d+ W \(full throttle\) is below the \d+ W "
                     r"needed for level flight at 30 m/s \(launch, 0 m\)", str(caught.value))
