"""A mission as a list of legs (issue 26): a TP climb then cruise for range, one phase per leg,
one airframe, posed from the shipped description ``tp_climb_then_range`` at a coarse setting
(wing 2 x 7, 8 elements per leg, a 10 Wh budget: a 7-minute cruise), solved and certified,
and checked against the single-leg range cruise; the same mission as DTP, certified, flyable and
no shorter than TP's; a TP climb then 1 km level flight for minimum
energy, checked against the single-leg minimum-energy climb, and against the same mission flown
for the least time (an objective over the mission); a climb then 60 s level flight, the objective
a final quantity at a named leg; the requirements stages of a mission that cannot be flown (a leg,
the whole mission's energy, a descent steeper than the glide); a climb then a descent, steady
near idle; the leg list's and the mission objective's validation."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.opt import check_optimal_termination

from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.simulate import resimulate
from uav_pyomo.scenarios.airframe import AirframeOptions
from uav_pyomo.scenarios.legs import DESCENT_ANGLE_DEG, ClimbLeg, DescentLeg, LevelLeg, RangeLeg, resolve_legs
from uav_pyomo.scenarios.flight_worthiness import check_limits
from uav_pyomo.scenarios.mission import LegView, MissionOptions, MissionScenario, objective_leg
from uav_pyomo.scenarios.objectives import ObjectiveSpec
from uav_pyomo.scenarios.problems import ScenarioOptions
from uav_pyomo.scenarios.run import prepare
from uav_pyomo.scenarios.study_description import Study, load_study
from uav_pyomo.solver import assert_kkt

#: Elements per leg: at 4 the climb's zoom re-integrates its airspeed to 15 % of its range, at 8
#: to 0.9 % (measured).
NFE = 8
MESH = (2, 7)
BUDGET_WH = 10.0
TEST_BUDGET = {"mission.cruise.energy_budget_Wh": BUDGET_WH}
BASE = {"problem": "TP", "objective": "max_range"}


@pytest.fixture(scope="module")
def mission_run():
    """The shipped description run through the run pipeline (as ``uav-pyomo run --study``)."""
    study = load_study("tp_climb_then_range").with_resolution(nfe=NFE, wing_mesh=MESH)
    return study.run(load_config(overrides=TEST_BUDGET))


@pytest.fixture(scope="module")
def mission(mission_run):
    return mission_run.problem, mission_run.problem.results


@pytest.fixture(scope="module")
def dtp_mission():
    """The same mission posed as DTP (the design free within its data bounds)."""
    study = dataclasses.replace(load_study("tp_climb_then_range").with_resolution(nfe=NFE, wing_mesh=MESH),
                                problem="DTP")
    scenario = MissionScenario(study.config(overrides=TEST_BUDGET), study.problem, study.scenario_options())
    scenario.initialize()
    return scenario, scenario.solve()


@pytest.fixture(scope="module")
def single_range(mission):
    """The single-leg TP range cruise from the same altitude on the budget the mission's climb
    leaves, at the same resolution."""
    scenario, _ = mission
    climb_Wh = scenario.summary()["legs"][0]["battery_energy_used_Wh"]
    config = load_config(overrides={"mission.cruise.energy_budget_Wh": BUDGET_WH - climb_Wh,
                                    "mission.problem": "TP", "mission.objective": "max_range"})
    single = prepare(config, "TP", "max_range",
                     ScenarioOptions(nfe=NFE, airframe=AirframeOptions(wing_mesh=MESH), start="polar"))
    return single, single.solve()


@pytest.mark.slow
def test_the_climb_then_range_mission_is_a_certified_optimum(mission):
    scenario, results = mission
    assert check_optimal_termination(results)
    assert_kkt(scenario.model, results)
    assert list(scenario.phases) == ["leg1_climb", "leg2_range"]
    # one airframe: the aerostructure at every node of both legs, the launch and the sizing point
    nodes = sum(len(phase.block.nodes) for phase in scenario.phases.values())
    assert len(scenario.airframe.flown_conditions) == nodes + 2
    assert scenario.objective_value() == pytest.approx(scenario.summary()["legs"][1]["distance_m"], rel=1e-12)
    # a flyable mission: every requirement of every leg and of the whole mission met
    stages = scenario.requirement_findings
    assert list(stages) == ["leg1_climb requirements", "leg2_range requirements", "mission requirements"]
    assert all(finding.met for findings in stages.values() for finding in findings)
    assert {f.name for f in stages["leg1_climb requirements"]} == {
        "launch stall", "level flight at launch", "level flight at leg1_climb arrival", "climb"}
    assert {f.name for f in stages["mission requirements"]} == {"mission energy", "energy"}


@pytest.mark.slow
def test_the_run_records_each_stage_of_the_missions_initialization(mission_run):
    """The summary's timings split the initialization by stage, each leg's in flight order,
    the nlp stage as its conversion and derivatives (as a single-leg scenario's)."""
    assert mission_run.outcome == "optimal" and mission_run.summary["kkt"]["passed"]
    timings = mission_run.summary["timings_s"]
    stages = [key.removeprefix("initialization_") for key in timings if key.startswith("initialization_")]
    assert stages == ["design", "leg1_climb_polar", "leg1_climb_requirements", "leg2_range_polar",
                      "leg2_range_requirements", "mission_requirements", "leg1_climb_polar_trajectory",
                      "leg2_range_polar_trajectory", "propulsion", "aerostructure", "nlp_conversion",
                      "nlp_derivatives", "scaling"]
    assert all(timings[f"initialization_{stage}"] >= 0.0 for stage in stages)
    mission = mission_run.problem
    assert timings["initialization_nlp_conversion"] + timings["initialization_nlp_derivatives"] <= \
        mission.timings["initialization_nlp"] * (1.0 + 1e-9)
    assert mission_run.summary["details"]["requirements"]["mission requirements"][0]["met"]


@pytest.mark.slow
def test_the_states_are_continuous_across_the_link(mission):
    scenario, _ = mission
    climb, cruise = scenario.phases.values()
    for name in climb.state_names:
        end, start = pyo.value(climb.final(name)), pyo.value(cruise.initial(name))
        assert start == pytest.approx(end, rel=1e-9, abs=1e-9), name
    table = scenario.trajectory_table()
    assert list(table["leg"].unique()) == ["leg1_climb", "leg2_range"]
    link = table[(table["leg"] == "leg2_range") & (table["point"] == "initial state")].iloc[0]
    assert link["time_s"] == pytest.approx(climb.duration_value(), rel=1e-12)
    assert np.all(np.diff(table["time_s"].to_numpy()) >= 0.0)


@pytest.mark.slow
def test_the_climb_ends_level_at_the_cruise_altitude_and_the_mission_keeps_its_budget(mission):
    scenario, _ = mission
    climb, cruise = scenario.phases.values()
    cruise_altitude = scenario.config.mission.cruise.altitude_m
    assert pyo.value(climb.final("altitude")) == pytest.approx(cruise_altitude, abs=1e-9)
    assert pyo.value(climb.final("flight_path_angle")) == 0.0
    rates = climb.endpoint_rates()
    assert abs(rates[("final", "airspeed")]) < 1e-8 and abs(rates[("final", "flight_path_angle")]) < 1e-8
    assert np.ptp(cruise.values("altitude")) < 1e-6
    assert cruise.values("altitude")[0] == pytest.approx(cruise_altitude, abs=1e-9)
    # the whole mission on the budget, all of it used (more range for every joule)
    used = pyo.value(cruise.final("battery_energy_used"))
    assert used <= BUDGET_WH * 3600.0 * (1.0 + 1e-8)
    assert used == pytest.approx(BUDGET_WH * 3600.0, rel=1e-6)
    summary = scenario.summary()
    assert sum(leg["battery_energy_used_Wh"] for leg in summary["legs"]) == pytest.approx(BUDGET_WH, rel=1e-6)
    assert summary["flight_worthiness"]["launch_airspeed_over_stall_speed"] >= 1.2 - 1e-6


@pytest.mark.slow
def test_a_watt_hour_more_of_budget_flies_the_cruise_further_by_its_airspeed_over_power(mission):
    """The sensitivity of the range to the energy budget (the bound's multiplier) is the
    distance one more joule flies at the best-range point, V / P_battery in the middle of the
    cruise (within 1 %: the multiplier also carries the transients at the leg's ends); the
    launch airspeed's is positive (kinetic energy the cruise need not buy)."""
    from uav_pyomo.results.sensitivity import sensitivity_table

    scenario, results = mission
    table = sensitivity_table(scenario.model, results, scenario.requirements()).set_index("configuration_key")
    per_Wh = table.loc["mission.cruise.energy_budget_Wh", "d_objective_d_parameter"]
    cruise = scenario.trajectory_table()
    cruise = cruise[(cruise["leg"] == "leg2_range") & (cruise["point"] == "collocation")]
    middle = cruise.iloc[len(cruise) // 2]
    assert per_Wh == pytest.approx(3600.0 * middle["airspeed_m_per_s"] / middle["battery_power_W"], rel=1e-2)
    assert table.loc["mission.initial_state.airspeed_m_per_s", "d_objective_d_parameter"] > 0.0
    figures = scenario.figures()
    assert [line.get_label() for line in figures["trajectory_plot"].axes[0].get_lines()] == list(scenario.phases)


@pytest.mark.slow
def test_lift_balances_weight_along_the_cruise(mission):
    """Level flight (gamma = 0 at every point): L + T sin(alpha) = W at every cruise node."""
    scenario, _ = mission
    b = scenario.phases["leg2_range"].block
    weight = pyo.value(scenario.airframe.block.flight_weight)
    for n in b.aircraft_points:
        normal = pyo.value(b.aircraft.lift[n] + b.aircraft.thrust[n] * pyo.sin(b.angle_of_attack[n]))
        assert normal == pytest.approx(weight, rel=1e-6), n
    assert weight == pytest.approx(pyo.value(scenario.airframe.block.flight_mass) * STANDARD_GRAVITY_M_PER_S2)


@pytest.mark.slow
def test_each_leg_resimulates_with_scipy(mission):
    """scipy re-integration of each leg's collocated controls with the airframe's numpy twin,
    open loop from the leg's collocated start. The climb (a zoom: 20 m/s and 35 deg, a 0.5 g
    pushover over the top) within 1 % of each state's range. The cruise: its figures of merit,
    distance and energy, within 0.1 % of the range and of the budget, the level path within a
    metre, the airspeed within 5 % of the cruise airspeed: its transients at the leg's ends (the
    acceleration from the top of the climb, 11 to 14.7 m/s in about 20 s, and the deceleration
    to the alpha limit at the end) are coarse on 8 elements of a 7-minute cruise (measured: 0.57
    m/s; 20 elements: 2.8 % of the airspeed's range, element by element)."""
    scenario, _ = mission
    climb, cruise = scenario.phases.values()
    for phase in (climb, cruise):
        phase.aircraft.reset_twin()
    summary = resimulate(climb, rtol=1e-8).summary
    assert (summary["relative_difference"].dropna() < 1e-2).all(), summary
    summary = resimulate(cruise, rtol=1e-8).summary
    assert summary.loc["distance", "max_abs_difference"] < 1e-3 * scenario.objective_value(), summary
    assert summary.loc["battery_energy_used", "max_abs_difference"] < 1e-3 * BUDGET_WH * 3600.0, summary
    assert summary.loc["altitude", "max_abs_difference"] < 1.0, summary
    assert summary.loc["airspeed", "max_abs_difference"] < 0.05 * np.median(cruise.values("airspeed")), summary


@pytest.mark.slow
def test_the_cruise_is_the_single_leg_range_short_of_the_kinetic_energy_it_must_regain(mission, single_range):
    """Independent check. The single-leg range cruise from 100 m on the energy the mission's
    climb leaves starts at the baseline's 15 m/s; the mission's cruise starts where the climb
    leaves it, slower (11 m/s: the climb arrives at the alpha limit), and both cruise at the
    same best-range airspeed. So the mission's cruise is shorter, by about the extra kinetic
    energy bought from the battery at the cruise's propulsive efficiency and spent at its energy
    per metre: dx = (m/2)(V_single^2 - V_mission^2) / eta / (P/V). Within 25 %: the acceleration
    is flown at other throttle and efficiency than mid-cruise."""
    scenario, _ = mission
    single, single_results = single_range
    assert check_optimal_termination(single_results)
    mission_range, single_range_m = scenario.objective_value(), single.objective_value()
    assert mission_range < single_range_m
    cruise = scenario.trajectory_table()
    cruise = cruise[(cruise["leg"] == "leg2_range") & (cruise["point"] == "collocation")]
    middle = cruise.iloc[len(cruise) // 2]
    mass = pyo.value(scenario.airframe.block.flight_mass)
    v_mission = pyo.value(scenario.phases["leg2_range"].initial("airspeed"))
    v_single = pyo.value(single.phase.initial("airspeed"))
    kinetic = 0.5 * mass * (v_single**2 - v_mission**2)
    per_metre = middle["battery_power_W"] / middle["airspeed_m_per_s"]
    expected = kinetic / middle["propulsive_efficiency"] / per_metre
    assert single_range_m - mission_range == pytest.approx(expected, rel=0.25)
    # the same best-range airspeed in the middle of both cruises
    single_middle = single.phase.values("airspeed")[len(single.phase.values("airspeed")) // 2]
    assert middle["airspeed_m_per_s"] == pytest.approx(single_middle, rel=1e-3)


@pytest.mark.slow
def test_the_dtp_mission_is_a_certified_flyable_optimum_no_shorter_than_tp(mission, dtp_mission):
    """DTP's feasible set holds TP's (TP is DTP with the design fixed at the baseline), so on the
    same mission, budget and resolution its range is no shorter (to IPOPT's relative tolerance);
    its optimum keeps every flight-worthiness limit of the data at every node of both legs."""
    tp, _ = mission
    dtp, results = dtp_mission
    assert check_optimal_termination(results)
    assert_kkt(dtp.model, results)
    assert dtp.objective_value() >= tp.objective_value() * (1.0 - 1e-8)
    first = LegView(dtp.config, dtp.airframe, dtp.phases["leg1_climb"])
    values = dtp.flight_worthiness().values
    assert check_limits(first, values) == [], values
    assert all(finding.met for findings in dtp.requirement_findings.values() for finding in findings)
    used = pyo.value(dtp.last_phase.final("battery_energy_used"))
    assert used == pytest.approx(BUDGET_WH * 3600.0, rel=1e-6)


#: Climb to 100 m, then level between 13 and 20 m/s (8 climb elements, 4 level ones).
CLIMB_THEN_LEVEL_NFE = (8, 4)
LEVEL_AIRSPEEDS = {"airspeed_min_m_s": 13.0, "airspeed_max_m_s": 20.0}


def climb_then_level(level: LevelLeg, spec: ObjectiveSpec | None = None) -> MissionScenario:
    """The TP mission climb to 100 m then ``level``, initialised (``spec``: its objective)."""
    options = MissionOptions(legs=(ClimbLeg(100.0), level), nfe=CLIMB_THEN_LEVEL_NFE,
                             airframe=AirframeOptions(wing_mesh=MESH), objective_spec=spec)
    mission = MissionScenario(load_config(), "TP", options)
    mission.initialize()
    return mission


@pytest.fixture(scope="module")
def min_energy_climb_then_km(solve_and_certify):
    """Climb to 100 m then 1 km level, the mission's energy minimised: solved and certified."""
    mission = climb_then_level(LevelLeg(distance_m=1000.0, **LEVEL_AIRSPEEDS))
    assert mission.objective == "min_energy"
    solve_and_certify(mission)
    return mission


@pytest.mark.slow
def test_a_climb_then_level_mission_climbs_as_the_single_leg_minimum_energy_climb(min_energy_climb_then_km):
    """Climb to 100 m, then 1 km level between 13 and 20 m/s, minimum energy of the whole
    mission (8 climb elements, 4 level ones). The level leg starts and ends at its 13 m/s lower
    bound (between, it accelerates to its least energy per metre, 14.7 m/s, and bleeds that
    kinetic energy back into distance before the end), so the mission's climb is the single-leg
    TP minimum-energy climb, which arrives at the launch's 13 m/s: the same optimum, to the
    solver's tolerance."""
    mission = min_energy_climb_then_km
    climb, level = mission.phases.values()
    assert pyo.value(level.final("distance") - level.initial("distance")) == pytest.approx(1000.0, rel=1e-9)
    assert np.ptp(level.values("altitude")) < 1e-6
    assert np.all(level.values("airspeed") >= 13.0 - 1e-6)
    config = load_config(overrides={"mission.problem": "TP", "mission.objective": "min_energy"})
    single = prepare(config, "TP", "min_energy",
                     ScenarioOptions(nfe=8, airframe=AirframeOptions(wing_mesh=MESH), start="polar"))
    assert check_optimal_termination(single.solve())
    climb_energy = pyo.value(climb.final("battery_energy_used"))
    assert climb_energy == pytest.approx(single.objective_value(), rel=1e-5)
    assert mission.objective_value() > climb_energy


@pytest.mark.slow
def test_a_level_leg_of_fixed_duration_flies_it_level_and_steady(solve_and_certify):
    """Climb to 100 m, then 60 s level between 13 and 20 m/s, the mission's energy minimised,
    posed with the objective as a final quantity at the level leg's end (the mission's energy,
    by the leg's name): certified; the leg lasts its 60 s, its distance free. For the least
    energy over a fixed time the leg flies at the least power: the baseline's minimum-power
    airspeed is below 13 m/s, so at the 13 m/s bound, steady: lift balances weight at every
    node and the distance is that airspeed times 60 s."""
    spec = ObjectiveSpec(kind="final", quantity="battery_energy_used", leg="leg2_level")
    mission = climb_then_level(LevelLeg(duration_s=60.0, **LEVEL_AIRSPEEDS), spec)
    solve_and_certify(mission)
    climb, level = mission.phases.values()
    assert mission.objective_value() == pytest.approx(pyo.value(level.final("battery_energy_used")), rel=1e-12)
    assert level.block.duration.fixed and level.duration_value() == 60.0
    assert np.ptp(level.values("altitude")) < 1e-6 and np.all(level.values("flight_path_angle") == 0.0)
    speeds = level.values("airspeed")
    assert speeds == pytest.approx(13.0, abs=1e-5)
    distance = pyo.value(level.final("distance") - level.initial("distance"))
    assert distance == pytest.approx(13.0 * 60.0, rel=1e-6)
    assert abs(level.endpoint_rates()[("final", "airspeed")]) < 1e-8
    weight = pyo.value(mission.airframe.block.flight_weight)
    b = level.block
    for n in b.aircraft_points:
        normal = pyo.value(b.aircraft.lift[n] + b.aircraft.thrust[n] * pyo.sin(b.angle_of_attack[n]))
        assert normal == pytest.approx(weight, rel=1e-6), n
    found = {f.name: f for f in mission.requirement_findings["mission requirements"]}
    assert "its least shaft energy over 60 s" in found["mission energy"].message


@pytest.mark.slow
def test_a_single_level_leg_of_fixed_duration_flies_slower_than_a_leg_of_fixed_distance(min_energy_climb_then_km,
                                                                                     solve_and_certify):
    """``min_energy_level`` over 60 s (TP, 4 elements, the mission's 10-30 m/s envelope):
    certified, lasting its 60 s. The least energy over a time is flown at the least power, over
    a distance at the least power per metre: slower than the kilometre of the climb-then-level
    mission cruises at (for a parabolic polar at constant propulsive efficiency 3^(-1/4) = 0.76
    of it; measured 11.6 against 14.7 m/s)."""
    config = load_config(overrides={"mission.problem": "TP", "mission.objective": "min_energy_level"})
    scenario = prepare(config, "TP", "min_energy_level", ScenarioOptions(
        nfe=4, airframe=AirframeOptions(wing_mesh=MESH), level_leg=LevelLeg(duration_s=60.0)))
    solve_and_certify(scenario)
    assert scenario.phase.block.duration.fixed and scenario.phase.duration_value() == 60.0
    for_distance = np.median(min_energy_climb_then_km.phases["leg2_level"].values("airspeed"))
    assert np.median(scenario.phase.values("airspeed")) < for_distance


@pytest.mark.slow
def test_the_minimum_time_mission_is_no_longer_than_the_minimum_energy_one(min_energy_climb_then_km,
                                                                           solve_and_certify):
    """The same climb then 1 km level, minimising the weighted sum with time 1 and energy 0:
    the mission's total time (both legs' durations). Independent comparison: the minimum-energy
    mission is feasible for it, so its total time is no shorter; and a kilometre is flown
    fastest at the leg's 20 m/s upper bound, which it holds along the level leg."""
    spec = ObjectiveSpec(kind="weighted", energy_weight=0.0, time_weight=1.0)
    mission = climb_then_level(LevelLeg(distance_m=1000.0, **LEVEL_AIRSPEEDS), spec)
    solve_and_certify(mission)
    fastest = mission.summary()["duration_s"]
    assert mission.objective_value() == pytest.approx(fastest / spec.time_ref_s, rel=1e-12)
    assert fastest <= min_energy_climb_then_km.summary()["duration_s"] * (1.0 + 1e-8)
    level = mission.phases["leg2_level"]
    assert np.median(level.values("airspeed")) == pytest.approx(20.0, abs=1e-4)
    assert mission.summary()["battery_energy_used_Wh"] > min_energy_climb_then_km.summary()["battery_energy_used_Wh"]


@pytest.mark.slow
def test_a_climb_then_descent_mission_descends_steadily_near_idle(solve_and_certify):
    """Climb to 100 m, then descend to 50 m between 13 and 20 m/s at the default steepest angle
    (the baseline's best glide, -2.5 deg), the mission's energy minimised (8 climb elements, 16
    descent ones: on 6, 14 s each, longer than the 6 s phugoid at 13 m/s, the collocated glide
    is smoother than the dynamics its controls fly, re-simulated 0.5 m/s and 2.4 deg off even
    element by element). Certified; the descent ends level and steady at 50 m, at the airspeed
    it started at. Read as an aircraft: it rides its steepest angle (the idle glide at 13-14
    m/s, -2.7 to -2.85 deg, is a little steeper), so it flies near idle: the weight's component
    along the path, W sin(2.5 deg), carries most of the drag, and the thrust is at most a fifth
    of level flight's at its end; the altitude never rises (no zoom, no porpoise); the thrust
    stays at or above 0 (no braking). Re-simulated with scipy: distance, altitude and energy
    within 1 % of their ranges (the climb test's tolerance), the airspeed within 5 % of the
    median (the cruise's: its range here is only 0.7 m/s), the flight-path angle within a tenth
    of the leg's steepest angle."""
    legs = (ClimbLeg(100.0), DescentLeg(50.0, **LEVEL_AIRSPEEDS))
    mission = MissionScenario(load_config(), "TP", MissionOptions(legs=legs, nfe=(8, 16),
                                                                  airframe=AirframeOptions(wing_mesh=MESH)))
    mission.initialize()
    solve_and_certify(mission)
    descent = mission.phases["leg2_descent"]
    assert all(f.met for f in mission.requirement_findings["leg2_descent requirements"])
    assert pyo.value(descent.final("altitude")) == pytest.approx(50.0, abs=1e-9)
    assert pyo.value(descent.final("flight_path_angle")) == 0.0
    rates = descent.endpoint_rates()
    assert abs(rates[("final", "airspeed")]) < 1e-8 and abs(rates[("final", "flight_path_angle")]) < 1e-8
    speeds = descent.values("airspeed")
    assert speeds[-1] == pytest.approx(speeds[0], rel=1e-8)
    gamma = np.degrees(descent.values("flight_path_angle"))
    assert gamma.min() >= DESCENT_ANGLE_DEG - 1e-6 and np.median(gamma) == pytest.approx(DESCENT_ANGLE_DEG, abs=1e-4)
    assert np.all(np.diff(descent.values("altitude")) <= 1e-6)
    b = descent.block
    thrust = np.array([pyo.value(b.aircraft.thrust[n]) for n in b.aircraft_points])
    assert thrust.min() >= -1e-6 and np.median(thrust) <= 0.2 * thrust[-1]
    descent.aircraft.reset_twin()
    summary = resimulate(descent, rtol=1e-8).summary
    assert (summary.loc[["distance", "altitude", "battery_energy_used"], "relative_difference"] < 1e-2).all(), summary
    assert summary.loc["airspeed", "max_abs_difference"] < 0.05 * np.median(speeds), summary
    assert summary.loc["flight_path_angle", "max_abs_difference"] < 0.1 * math.radians(-DESCENT_ANGLE_DEG), summary


# ---------------------------------------------------------------------------- requirements
#: The drive chain held to 150 W of motor power (888 W in the data): about 130 W at the shaft, enough
#: for the hand launch and the climb (37 W level at 13 m/s) but not for level flight at 25-28 m/s
#: (the polar's 160-240 W). At 200 W (172 W at the shaft) the check passes and the NLP flies the
#: leg at 25 m/s (measured: optimal).
WEAK_MOTOR = {"motor.max_power_W": 150.0}
FAST_LEG = {"kind": "level", "distance_m": 1000.0, "airspeed_min_m_s": 25.0, "airspeed_max_m_s": 28.0}


def mission_study(legs, overrides):
    return Study.from_dict({"problem": "TP", "objective": "min_energy", "legs": legs, "overrides": overrides,
                            "resolution": {"nfe": 4, "wing_mesh": list(MESH)}})


def assert_fails_before_any_nlp(record, stage: str, pattern: str) -> None:
    """The run failed in ``stage``, its message matching ``pattern``, before any polar
    trajectory (so before any NLP); the climb's findings met and not in the message."""
    assert record.outcome == "failed"
    status = record.summary["status"]
    assert status["stage"] == stage
    assert re.search(pattern, status["message"]), status["message"]
    assert "leg1_climb" not in status["message"]
    mission = record.problem
    assert all(f.met for f in mission.requirement_findings["leg1_climb requirements"])
    assert not any("polar trajectory" in name for name in mission.timings)


def test_a_level_leg_faster_than_the_drive_chain_holds_fails_in_its_requirements_stage():
    """The run stops before any NLP (no polar trajectory, no conversion), its failure record
    naming the leg's stage and the requirement with its numbers."""
    record = mission_study([{"kind": "climb", "target_altitude_m": 100.0}, FAST_LEG], WEAK_MOTOR).run()
    assert_fails_before_any_nlp(
        record, "leg2_level requirements",
        r"the drive chain's maximum shaft power 1\d\d W \(the motor's power limit of 150 W\) is below the 1\d\d W "
        r"needed for level flight at 25(\.\d+)? m/s \(along leg2_level, 100 m\)")


def test_a_descent_steeper_than_the_aircraft_glides_fails_in_its_requirements_stage():
    """-10 deg is beyond the steepest idle glide between 13 and 20 m/s (4.1 deg, at 20 m/s, on
    the baseline's polar): with thrust >= 0 and no airbrakes the aircraft could only dive. The
    run stops before any NLP, naming the leg, the glide and the requested angle."""
    legs = [{"kind": "climb", "target_altitude_m": 100.0},
            {"kind": "descent", "target_altitude_m": 50.0, "flight_path_angle_min_deg": -10.0, **LEVEL_AIRSPEEDS}]
    assert_fails_before_any_nlp(
        mission_study(legs, {}).run(), "leg2_descent requirements",
        r"the idle glide \(thrust 0\) at 20 m/s, is 4\.\d\d deg \(along leg2_descent, 75 m, between 13 and 20 m/s\): "
        r"the leg's steepest angle -10 deg is steeper: the aircraft could only dive")


def test_a_mission_beyond_its_energy_budget_fails_in_the_mission_requirements_stage():
    """1000 km level at 13-20 m/s takes at least 777 Wh of shaft energy (the polar's least power
    per metre), beyond the 100 Wh budget: each leg is flyable, the mission is not."""
    legs = [{"kind": "climb", "target_altitude_m": 100.0}, {**FAST_LEG, "distance_m": 1e6,
                                                            "airspeed_min_m_s": 13.0, "airspeed_max_m_s": 20.0}]
    record = mission_study(legs, {}).run()
    assert record.outcome == "failed"
    status = record.summary["status"]
    assert status["stage"] == "mission requirements"
    assert re.search(r"the legs' least energies, \d{3}\.?\d* Wh \(leg1_climb 1\.\d+ Wh \(the potential energy of its "
                     r"100 m climb\), leg2_level \d{3}\.?\d* Wh \(its least shaft energy over 1e\+06 m\)\), are above "
                     r"the mission's energy budget, 100 Wh", status["message"]), status["message"]


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize("legs, field, allowed", [
    ([], "legs", "non-empty"),
    ([RangeLeg(), ClimbLeg()], "legs[0].kind", "only as the last leg"),
    ([ClimbLeg(target_altitude_m=0.0), RangeLeg()], "legs[0].target_altitude_m",
     "above the altitude the leg starts at, 0 m"),
    ([ClimbLeg(), ClimbLeg(target_altitude_m=80.0)], "legs[1].target_altitude_m", "starts at, 100 m"),
    ([ClimbLeg(), LevelLeg(altitude_m=50.0)], "legs[1].altitude_m", "the altitude it starts at, 100 m"),
    ([ClimbLeg(), RangeLeg(airspeed_min_m_s=20.0, airspeed_max_m_s=15.0)], "legs[1].airspeed_min_m_s",
     "below the upper bound 15 m/s"),
    ([ClimbLeg(), DescentLeg(target_altitude_m=120.0)], "legs[1].target_altitude_m",
     "below the altitude the leg starts at, 100 m"),
    ([DescentLeg()], "legs[0].target_altitude_m", "below the altitude the leg starts at, 0 m"),
])
def test_a_bad_leg_list_is_refused_naming_the_leg(legs, field, allowed):
    with pytest.raises(ConfigError) as caught:
        resolve_legs(legs, load_config())
    assert caught.value.field == field and allowed in caught.value.allowed


@pytest.mark.parametrize("make, field", [
    (lambda: ClimbLeg(target_altitude_m=2e4), "climb_leg.target_altitude_m"),
    (lambda: ClimbLeg(final_airspeed_m_s=-1.0), "climb_leg.final_airspeed_m_s"),
    (lambda: RangeLeg(airspeed_max_m_s=400.0), "range_leg.airspeed_max_m_s"),
    (lambda: DescentLeg(flight_path_angle_min_deg=0.0), "descent_leg.flight_path_angle_min_deg"),
    (lambda: DescentLeg(flight_path_angle_min_deg=-60.0), "descent_leg.flight_path_angle_min_deg"),
    (lambda: MissionOptions(legs=(ClimbLeg(), "range")), "legs[1]"),
])
def test_a_leg_out_of_its_domain_is_named(make, field):
    with pytest.raises(ConfigError) as caught:
        make()
    assert caught.value.field == field


def test_a_mission_takes_one_number_of_elements_per_leg_or_one_for_all():
    legs = (ClimbLeg(), RangeLeg())
    assert MissionOptions(legs=legs, nfe=(8, 20)).leg_nfe(1) == 20
    assert MissionOptions(legs=legs, nfe=6).leg_nfe(0) == 6
    assert MissionOptions(legs=legs).leg_nfe(0) is None  # each kind's default grid
    with pytest.raises(ConfigError, match="one number of elements per leg"):
        MissionOptions(legs=legs, nfe=(8,))
    with pytest.raises(ConfigError) as caught:
        MissionOptions(legs=legs, nfe=(8, 0))
    assert caught.value.field == "nfe[1]"


def test_dp_is_not_posed_as_a_mission():
    with pytest.raises(ConfigError, match="TP or DTP"):
        MissionScenario(load_config(), "DP", MissionOptions(airframe=AirframeOptions(wing_mesh=MESH)))


@pytest.mark.parametrize("data, key, allowed", [
    ({"legs": [{"kind": "climb"}, {"kind": "level", "distance_m": 0.0}], "objective": "min_energy"},
     "legs[1].distance_m", "(0, 1e+06] m"),
    ({"legs": [{"kind": "climb"}, {"kind": "glide"}]}, "legs[1].kind", "allowed: climb, range, level"),
    ({"legs": [{"kind": "climb", "height_m": 3.0}, {"kind": "range"}]}, "legs[0].height_m",
     "allowed: target_altitude_m, final_airspeed_m_s"),
    ({"legs": [{"kind": "climb"}, {"kind": "range"}], "objective": "min_energy"}, "objective", "'max_range'"),
    ({"legs": [{"kind": "climb"}, {"kind": "level"}]}, "objective", "'min_energy'"),
    ({"legs": []}, "legs", "non-empty array"),
    ({"legs": [{"kind": "range"}, {"kind": "range"}]}, "legs[0].kind", "only as the last leg"),
    ({"legs": [{"kind": "climb"}, {"kind": "range"}], "problem": "DP"}, "problem", "TP or DTP"),
    ({"legs": [{"kind": "climb"}, {"kind": "range"}], "resolution": {"start": "coarse"}}, "resolution.start",
     "polar trajectories"),
    ({"legs": [{"kind": "climb", "target_altitude_m": 150.0}, {"kind": "range"}],
      "overrides": {"mission.initial_state.altitude_m": 200.0}}, "legs[0].target_altitude_m", "starts at, 200 m"),
])
def test_a_bad_mission_description_names_the_key_path(data, key, allowed):
    with pytest.raises(ConfigError) as caught:
        Study.from_dict({**BASE, **data})
    assert caught.value.field == key and allowed in caught.value.allowed


@pytest.mark.parametrize("make, field, allowed", [
    (lambda: LevelLeg(distance_m=500.0, duration_s=60.0), "level_leg.duration_s", "not both"),
    (lambda: LevelLeg(duration_s=0.0), "level_leg.duration_s", "(0, 7200] s"),
    (lambda: LevelLeg(duration_s=1e4), "level_leg.duration_s", "(0, 7200] s"),
    (lambda: ObjectiveSpec(kind="weighted", energy_weight=1.0, time_weight=0.0, leg="leg1_climb"),
     "objective.leg", "only with kind 'final'"),
    (lambda: ObjectiveSpec(kind="final", quantity="airspeed", leg=-1), "objective.leg", "index >= 0"),
    (lambda: ScenarioOptions(objective_spec=ObjectiveSpec(kind="final", quantity="airspeed", leg=0)),
     "objective.leg", "only for a mission of legs"),
])
def test_a_level_leg_takes_a_distance_or_a_duration_and_an_objective_names_a_leg(make, field, allowed):
    with pytest.raises(ConfigError) as caught:
        make()
    assert caught.value.field == field and allowed in caught.value.allowed


def test_a_level_leg_without_distance_or_duration_flies_a_kilometre():
    assert LevelLeg().distance_m == 1000.0 and LevelLeg(duration_s=60.0).distance_m is None


@pytest.mark.parametrize("leg", ["leg3_range", 2, "climb"])
def test_an_objective_at_a_leg_that_is_not_flown_is_refused_listing_the_legs(leg):
    data = {**BASE, "objective": {"kind": "final", "quantity": "airspeed", "leg": leg},
            "legs": [{"kind": "climb"}, {"kind": "range"}]}
    with pytest.raises(ConfigError) as caught:
        Study.from_dict(data)
    assert caught.value.field == "objective.leg"
    assert caught.value.allowed == "allowed: leg1_climb, leg2_range (or their index 0 to 1)"


def test_a_final_quantity_at_a_leg_is_that_leg_s_final_state():
    """By name or by index, the objective is the state at the end of the leg it names (not
    the mission's end); its units are the quantity's; a weighted sum is over every leg."""
    legs = resolve_legs((ClimbLeg(100.0), LevelLeg(duration_s=60.0)), load_config())
    by_index = ObjectiveSpec(kind="final", quantity="airspeed", sense="maximize", leg=0)
    assert objective_leg(by_index, legs) == objective_leg(dataclasses.replace(by_index, leg="leg1_climb"), legs) \
        == "leg1_climb"
    assert objective_leg(dataclasses.replace(by_index, leg=None), legs) == "leg2_level"
    mission = MissionScenario(load_config(), "TP", MissionOptions(
        legs=(ClimbLeg(100.0), LevelLeg(duration_s=60.0)), nfe=2, airframe=AirframeOptions(wing_mesh=MESH),
        objective_spec=by_index))
    climb, level = mission.phases.values()
    assert mission.model.objective_physical.expr is climb.final("airspeed")
    assert mission.model.objective.sense == pyo.maximize and mission.objective_units == "m/s"
    weighted = ObjectiveSpec(kind="weighted", energy_weight=1.0, time_weight=1.0)
    energy_and_time, _ = weighted.mission_expression(mission.phases, "leg2_level")
    climb.block.duration.set_value(20.0)
    level.final("battery_energy_used").set_value(1.0e4)
    assert pyo.value(energy_and_time) == pytest.approx(1.0e4 / weighted.energy_ref_J + 80.0 / weighted.time_ref_s)


def test_a_mission_description_round_trips_and_maps_onto_the_mission():
    data = {"problem": "DTP", "objective": "min_energy", "resolution": {"nfe": 5, "wing_mesh": [3, 9]},
            "legs": [{"kind": "climb", "target_altitude_m": 80.0, "final_airspeed_m_s": 15.0},
                     {"kind": "level", "distance_m": 2000.0, "airspeed_min_m_s": 12.0}]}
    study = Study.from_dict(data)
    assert study.legs == (ClimbLeg(80.0, 15.0), LevelLeg(distance_m=2000.0, airspeed_min_m_s=12.0))
    assert Study.from_dict(study.to_dict()) == study
    assert study.to_dict()["legs"] == data["legs"]
    options = study.scenario_options()
    assert isinstance(options, MissionOptions) and (options.nfe, options.airframe.wing_mesh) == (5, (3, 9))
    timed = Study.from_dict({**data, "objective": {"kind": "final", "leg": "leg1_climb", "quantity": "airspeed",
                                                   "sense": "maximize"},
                             "legs": [data["legs"][0], {"kind": "level", "duration_s": 90.0}]})
    assert timed.objective == "min_energy" and timed.legs[1] == LevelLeg(duration_s=90.0)
    assert Study.from_dict(timed.to_dict()) == timed
    assert timed.scenario_options().objective_spec == ObjectiveSpec(kind="final", quantity="airspeed",
                                                                    sense="maximize", leg="leg1_climb")
    shipped = load_study("tp_climb_then_range")
    assert [leg.kind for leg in shipped.legs] == ["climb", "range"] and shipped.objective == "max_range"
    legs = resolve_legs(study.legs, study.config())
    assert [(leg.name, leg.start_altitude_m, leg.end_altitude_m) for leg in legs] == [
        ("leg1_climb", 0.0, 80.0), ("leg2_level", 80.0, 80.0)]
    assert math.isclose(legs[1].airspeed_min_m_s, 12.0) and legs[1].distance_m == 2000.0
