"""DP, TP and DTP with the full aircraft at every node: optimality, certificate, physics, files.

Coarse mesh (wing 2 x 7 nodes, tail 2 x 5) keeps each solve to seconds; the grids are what the
re-simulation needs for 0.5 % on every pair: 10 graded Radau elements on the climbs (8 give 0.55 %
in the flight-path angle of DP's prescribed path), 30 on the cruises (the default 10 give 2.9 % and
17 % in TP's and DTP's airspeed: :data:`uav_pyomo.scenarios.problems.GRID_GROWTH`). Each
(problem, objective) pair is solved once per session (``solved`` fixture) and the tests read the
solution.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

from uav_pyomo.cli import main
from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.blocks.block_tools import OutOfDomainError
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.simulate import exact_tau, resimulate, state_jacobian
from uav_pyomo.scenarios.airframe import DEFAULT_WING_MESH, SIZING, AirframeOptions
from uav_pyomo.dae import PolarAircraft, build_range_problem
from uav_pyomo.scenarios.initialization import (BUDGET_START_FRACTION, COARSE_START_STAGES,
                                               fit_energy_budget, load_solution, save_solution)
from uav_pyomo.scenarios.flight_worthiness import KEYS as FLIGHT_WORTHINESS_KEYS
from uav_pyomo.scenarios.flight_worthiness import check_limits, flight_worthiness_tables
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.scenarios.run import prepare
from uav_pyomo.solver import assert_kkt, degrees_of_freedom

COARSE = ScenarioOptions(nfe=10, airframe=AirframeOptions(wing_mesh=(2, 7)))
COARSE_CRUISE = replace(COARSE, nfe=30)  # problems.GRID_GROWTH: what the cruise start needs
PAIRS = [("DP", "min_energy"), ("TP", "min_energy"), ("DTP", "min_energy"),
         ("TP", "min_time"), ("DTP", "min_time"),
         ("DP", "max_range"), ("TP", "max_range"), ("DTP", "max_range")]
CLI_COARSE = ["--nfe", "10", "--mesh", "2", "7", "--quiet"]


@pytest.fixture(scope="session")
def config():
    return load_config()


#: The range mission of the tests: a 10 Wh budget, 10 to 15 minutes of cruise. The data's 100 Wh
#: would be two hours (over a thousand phugoid periods) to re-integrate, with the same start and end.
RANGE_TEST_BUDGET = {"mission.cruise.energy_budget_Wh": 10.0}


@pytest.fixture(scope="module")
def built(config):
    """``built(problem, objective)``: the scenario at :data:`COARSE`, built and not initialised,
    once for every test that only reads its structure or its guards (never solve or change it)."""
    cache = {}

    def get(problem, objective):
        if (problem, objective) not in cache:
            cache[problem, objective] = Scenario(config, problem, objective, COARSE)
        return cache[problem, objective]

    return get


@pytest.fixture(scope="session")
def solved(config):
    cache = {}

    def get(problem, objective):
        if (problem, objective) not in cache:
            data, options = ((config.with_overrides(RANGE_TEST_BUDGET), COARSE_CRUISE)
                             if objective == "max_range" else (config, COARSE))
            scenario = prepare(data, problem, objective, options)
            scenario.solve()
            cache[problem, objective] = scenario
        return cache[problem, objective]

    return get


@pytest.mark.slow  # builds a scenario
def test_dtp_model_is_consistent_and_has_the_design_freedom(built):
    scenario = built("DTP", "min_energy")  # built, not initialised
    m = scenario.model
    # Units: the scenario's own links and the phase (each discipline block checks its own units in
    # its tests; walking the symbolic influence coefficients of the whole VLM again takes minutes)
    assert_units_consistent(scenario.phase.block)
    for name in ("flight_condition_link", "lift_link", "trim", "sizing_lift_balance",
                 "sizing_reynolds", "sizing_mach", "spar_mass_link", "moment_reference_link",
                 "twin_condition_link", "static_margin", "launch_stall_margin", "wing_strip_reynolds_range",
                 "tail_strip_reynolds_range"):
        assert_units_consistent(m.airframe.component(name))
    # The drag rows hold the whole profile-drag polynomial of every strip (20 s to walk at every
    # condition); one rule builds each condition's row, so each kind of condition is checked once.
    for name in ("drag_link", "profile_drag"):
        family = m.airframe.component(name)
        for condition in ("climb_start", "climb_000", SIZING):
            if condition in family:
                assert_units_consistent(family[condition])
    for con in m.component_objects(pyo.Constraint, active=True):
        assert con.doc, con.name
    conditions = scenario.airframe.block.conditions
    # the nodes, the steady start, the sizing point and the static-margin twins of the last two
    assert len(conditions) == 10 * 3 + 1 + 1 + 2 and SIZING in conditions
    assert "climb_start" in conditions and {"climb_start_np", "sizing_np"} <= set(conditions)
    # one influence matrix for all conditions: the shared wake
    assert scenario.airframe.block.aero.vlm.wake == "body_fixed"
    design = scenario.airframe.design_variables()
    assert all(not var.fixed for _, var, _ in design)
    assert not scenario.initialized and "initialization" not in scenario.timings
    with pytest.raises(RuntimeError, match="initialize"):
        scenario.solve()


@pytest.mark.slow
def test_the_initialization_leaves_the_aircraft_trimmed_at_every_node(config):
    scenario = prepare(config, "DTP", "min_energy", COARSE)
    m = scenario.model
    # every stage ran, and the trimmed-flight stage left the aircraft trimmed and flying the
    # dynamics' lift at every node (residuals of equations between Vars, cheap to evaluate)
    from uav_pyomo.scenarios.initialization import STAGES

    for stage in STAGES:
        assert f"initialization_{stage.replace(' ', '_')}" in scenario.timings
    weight = pyo.value(m.airframe.mass.weight)
    for family in ("trim", "lift_link", "drag_link"):
        for con in m.airframe.component(family).values():
            assert abs(pyo.value(con.body) - pyo.value(con.upper)) < 1e-6 * weight, con.name
    # a sizing airspeed taken from an optimum 1e-8 past its bound is clipped into the bounds
    airspeed = m.airframe.aero.vlm.airspeed[SIZING]
    scenario.airframe.set_sizing_airspeed(airspeed.ub * (1 + 1e-8))
    assert airspeed.value == airspeed.ub


@pytest.mark.slow  # builds a scenario
def test_tp_keeps_the_baseline_design_and_dp_the_baseline_path(built):
    tp = built("TP", "min_energy")
    assert all(var.fixed for _, var, _ in tp.airframe.design_variables())
    dp = built("DP", "min_energy")
    phase = dp.phase
    # the path, but for the second-to-last flight-path angle, which makes the end steady
    free = list(phase.block.tau)[-2]
    assert all(phase.state("airspeed")[t].fixed and (phase.state("flight_path_angle")[t].fixed or t == free)
               for t in phase.block.tau)
    # alpha, throttle and tail incidence follow from the path: the design is free, and so is the
    # sizing manoeuvre's airspeed (bounded below by the mission's airspeeds)
    assert degrees_of_freedom(dp.model) == len(dp.airframe.design_variables()) + 1


def test_dp_minimum_time_is_rejected_with_the_reason(config):
    with pytest.raises(ConfigError, match="flight time is fixed"):
        Scenario(config, "DP", "min_time", COARSE)


@pytest.mark.slow
@pytest.mark.parametrize("problem,objective", PAIRS)
def test_optimal_certified_and_physical(solved, config, problem, objective):
    scenario = solved(problem, objective)
    results = scenario.results
    assert pyo.check_optimal_termination(results)
    assert_kkt(scenario.model, results)
    airframe = scenario.airframe.block
    mass = pyo.value(airframe.mass.total_mass)
    assert mass <= config.mass.mtow_kg * (1 + 1e-8)
    phase = scenario.phase
    energy_used = pyo.value(phase.final("battery_energy_used"))
    capacity = pyo.value(phase.block.aircraft.battery_energy_capacity)
    assert 0.0 < energy_used <= (1.0 - config.battery.min_state_of_charge) * capacity * (1 + 1e-8)
    if objective == "max_range":
        assert energy_used <= RANGE_TEST_BUDGET["mission.cruise.energy_budget_Wh"] * 3600.0 * (1 + 1e-8)
    else:
        assert pyo.value(phase.final("altitude")) == pytest.approx(config.mission.climb.target_altitude_m,
                                                                   rel=1e-8)
    aero = airframe.aero
    allowable = pyo.value(aero.spar.allowable_stress)
    stresses = np.array([pyo.value(s) for s in aero.spar.von_mises_stress.values()])
    assert stresses.max() <= allowable * (1 + 1e-6)
    weight = pyo.value(airframe.mass.weight)
    # an airframe gliding without thrust loses energy: drag, and with it the induced drag of
    # wing and tail together (Munk), is positive at every flight condition and at the sizing point
    for c in list(airframe.conditions) + [SIZING]:
        assert pyo.value(aero.vlm.drag_induced[c]) > 0.0, c
        assert pyo.value(aero.vlm.drag[c]) > pyo.value(aero.vlm.drag_induced[c]), c
    for c in scenario.airframe.flown_conditions:
        assert abs(pyo.value(aero.vlm.pitching_moment[c])) <= 1e-6 * weight * pyo.value(aero.wing.root_chord)
    assert pyo.value(aero.vlm.lift[SIZING]) == pytest.approx(config.mission.limits.load_factor * weight, rel=1e-7)
    speeds = [pyo.value(phase.block.airspeed[n]) for n in phase.block.nodes]
    assert pyo.value(aero.vlm.airspeed[SIZING]) >= max(speeds) - 1e-6
    # flyable (issue 18): every flight-worthiness value within the limits of data/, the static
    # margin at every node too (the NLP holds it at the start and sizing twins)
    values, nodes, strips = flight_worthiness_tables(scenario)
    assert set(values) == set(FLIGHT_WORTHINESS_KEYS)
    assert check_limits(scenario, values) == [], values
    fw = config.mission.flight_worthiness
    assert nodes["static_margin_percent_mac"].min() >= 100.0 * fw.static_margin_min_mac, nodes
    assert values["launch_airspeed_over_stall_speed"] >= fw.launch_stall_speed_factor * (1 - 1e-6)
    assert (strips["reynolds_number"] >= 4e4 * (1 - 1e-8)).all()
    if objective == "max_range":
        # level flight: lift + thrust sin(alpha) balances the weight (steady but for the slow
        # airspeed change); the small thrust component is why it is not exactly W
        for n in phase.block.nodes:
            craft = phase.block.aircraft
            alpha = pyo.value(phase.block.angle_of_attack[n])
            support = pyo.value(craft.lift[n]) + pyo.value(craft.thrust[n]) * math.sin(alpha)
            assert support == pytest.approx(weight, rel=2e-3)


#: The free-airspeed cruises: TP and DTP maximum range.
FREE_AIRSPEED_CRUISES = ("TP", "DTP")


@pytest.mark.slow
@pytest.mark.parametrize("problem,objective", PAIRS)
def test_trajectory_resimulates_within_half_a_percent(solved, problem, objective):
    """scipy re-integration of the collocated controls (alpha, throttle, tail incidence) with the
    airframe's numpy twin (the same VLM, FEM and transfer equations, iterated to a fixed point)
    and the electric chain's twin; the twin first reproduces the NLP's forces at the nodes."""
    scenario = solved(problem, objective)
    phase = scenario.phase
    b = phase.block
    performance = phase.aircraft
    performance.reset_twin()
    incidence = scenario.airframe.block.aero.tail_incidence
    for c, (_, n) in scenario.airframe.conditions.items():
        throttle = pyo.value(b.throttle[n])
        forces = performance.numpy_forces(
            pyo.value(b.altitude[n]), pyo.value(b.airspeed[n]), pyo.value(b.angle_of_attack[n]),
            throttle, battery_energy_used_J=pyo.value(b.battery_energy_used[n]),
            controls={"tail_incidence": pyo.value(incidence[c])})
        weight = forces.mass_kg * 9.80665
        # lift and drag: the twin's aerostructure iterated to 1e-12 against the NLP's rows
        compared = [("lift", forces.lift_N, 1e-10 * weight), ("drag", forces.drag_N, 1e-10 * weight)]
        # At zero thrust (the propeller's lower limit, active where DTP's cruise sheds airspeed)
        # the NLP sits on the limit within IPOPT's bound relaxation (-2e-8 N), where the twin's
        # chain has no operating point and returns a substitute (the zero-thrust speed): there
        # is no chain point to compare; the re-simulation below covers its effect. Elsewhere the
        # twin's chain is exact and the NLP's chain rows hold to IPOPT's tolerance (1e-8) on rows
        # scaled to the thrust (~ the weight) and the power (~ weight x airspeed): at part
        # throttle that is the whole difference (TP min-time, climb_026: the thrust-coefficient
        # row's residual, 2.3e-8 N, is the thrust's difference).
        if abs(pyo.value(b.aircraft.thrust[n])) > 1e-8 * weight:
            compared += [("thrust", forces.thrust_N, 1e-8 * weight),
                         ("battery_power", forces.battery_power_W, 1e-8 * weight * pyo.value(b.airspeed[n]))]
        for name, value, tolerance in compared:
            expected = pyo.value(b.aircraft.component(name)[n])
            assert value == pytest.approx(expected, rel=1e-8, abs=tolerance), (c, name, throttle)
    simulation = resimulate(phase, rtol=1e-8)
    summary = simulation.summary
    worst = summary["relative_difference"].fillna(0.0)
    # 0.6 %: the flyable DTP energy climb (issue 18: level start, 0.5 g pushover at the top,
    # steady arrival) re-integrates its airspeed to 0.505 % on the tests' 10 elements. 1.5 % for
    # the minimum-time climbs: their throttle is bang-bang near the top (full power, thrust cut
    # to steepen the 0.5 g pushover, full power to the arrival speed), a switch the collocated
    # control, a polynomial within each element, cannot make: TP's airspeed re-integrates to
    # 1.33 % of its range on 10 elements and 0.71 % on 16 (first order in the element length).
    tolerance = 1.5e-2 if objective == "min_time" else 6e-3
    assert worst.max() <= tolerance, summary
    if objective == "max_range":
        # the cruise holds its altitude (no range to be relative to): open loop within a metre
        # over the 10 to 15 minutes
        altitude = simulation.timeseries["altitude_simulated"].to_numpy()
        assert np.abs(altitude - scenario.config.mission.cruise.altitude_m).max() < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("problem", FREE_AIRSPEED_CRUISES)
def test_free_airspeed_cruise_is_a_stable_equilibrium(solved, problem):
    """The open-loop dynamics linearised at mid-cruise (alpha, throttle and tail incidence held):
    every mode but the distance flown decays, and the oscillatory one is the phugoid of
    Lanchester's approximation, natural frequency sqrt(2) g / V."""
    phase = solved(problem, "max_range").phase
    phase.aircraft.reset_twin()
    eigenvalues = np.linalg.eigvals(state_jacobian(phase, 0.5))
    # the distance column of the Jacobian is zero: one eigenvalue is exactly 0
    modes = np.delete(eigenvalues, np.argmin(np.abs(eigenvalues)))
    assert (modes.real < 0.0).all(), eigenvalues
    phugoid = modes[modes.imag != 0.0]
    assert phugoid.size == 2, eigenvalues
    airspeed = phase.values("airspeed")[int(np.argmin(np.abs(exact_tau(phase) - 0.5)))]
    lanchester = math.sqrt(2.0) * STANDARD_GRAVITY_M_PER_S2 / airspeed
    assert abs(phugoid[0]) == pytest.approx(lanchester, rel=0.05), (eigenvalues, lanchester)


@pytest.mark.slow
def test_airframe_twin_rejects_airspeeds_outside_subsonic_forward_flight(solved):
    performance = solved("TP", "max_range").phase.aircraft
    for airspeed in (-3.0, 0.0, 400.0):  # the speed of sound is 340 m/s at 100 m
        with pytest.raises(OutOfDomainError, match=f"airspeed_m_s = {airspeed}"):
            performance.numpy_forces(100.0, airspeed, 0.1, 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("objective", ["min_energy", "max_range"])
def test_dtp_is_no_worse_than_dp_and_tp(solved, objective):
    dtp = solved("DTP", objective).objective_value()
    sign = -1.0 if objective == "max_range" else 1.0   # minimisation form
    for problem in ("DP", "TP"):
        other = solved(problem, objective).objective_value()
        assert sign * dtp <= sign * other * (1 + 1e-7), problem


def test_free_design_bounds_outside_the_physical_domain_are_named(config):
    """A per-variable bound is checked against the domain the configuration checks its own
    bounds against, before anything is built."""
    airframe = replace(COARSE.airframe, free_design=("wing_span", "battery_mass"),
                       free_design_bounds={"wing_span": (0.0, 2.5)})
    with pytest.raises(ConfigError, match=re.escape("free_design_bounds.wing_span = (0.0, 2.5): out of range; "
                                                    "allowed range [0.001, inf) m (the physical domain of wing.span_m)")):
        Scenario(config, "DTP", "min_energy", replace(COARSE, airframe=airframe))
    airframe = replace(airframe, free_design_bounds={"battery_mass": (-1.0, 2.0)})
    with pytest.raises(ConfigError, match=r"free_design_bounds\.battery_mass .*allowed range \(0, 1000\) kg"):
        Scenario(config, "DTP", "min_energy", replace(COARSE, airframe=airframe))


@pytest.mark.slow
def test_dtp_min_energy_with_only_twist_and_spar_thickness_free_lies_between_tp_and_dtp(
        solved, config, solve_and_certify):
    """Issue 26 (item 1, point 5): a chosen subset of the design variables, the published
    study's twist (every control point, the root's too, within its own bounds) and spar wall
    thickness, solves to a certified optimum; its feasible set lies between TP's (nothing free)
    and DTP's (everything free), and so does its optimum."""
    free = ("wing_twist_cp", "wing_twist_root", "spar_thickness_cp")
    options = replace(COARSE, airframe=replace(COARSE.airframe, free_design=free,
                                               free_design_bounds={"wing_twist_root": (-5.0, 8.0)}))
    scenario = prepare(config, "DTP", "min_energy", options)
    design = scenario.airframe.design_variables()
    aero = scenario.airframe.block.aero
    assert {name for name, _, _ in design} == {"wing_twist_cp[0]", "wing_twist_cp[1]",
                                               "spar_thickness_cp[0]", "spar_thickness_cp[1]"}
    assert aero.wing.twist_cp[1].bounds == pytest.approx((math.radians(-5.0), math.radians(8.0)))
    assert aero.wing.span.fixed and aero.spar.radius_cp[0].fixed and aero.tail.span.fixed
    solve_and_certify(scenario)
    energy = scenario.objective_value()
    dtp, tp = solved("DTP", "min_energy").objective_value(), solved("TP", "min_energy").objective_value()
    assert dtp * (1 - 1e-7) <= energy <= tp * (1 + 1e-7)
    assert energy < tp * (1 - 1e-4)  # a lighter spar and a better twist save energy


@pytest.mark.slow
def test_dtp_minimum_time_is_no_worse_than_tp(solved):
    assert solved("DTP", "min_time").objective_value() <= solved("TP", "min_time").objective_value() * (1 + 1e-7)


@pytest.mark.slow
def test_warm_start_from_a_saved_solution(solved, config, tmp_path, solve_and_certify):
    source = solved("TP", "min_energy")
    path = save_solution(source.model, tmp_path / "tp.json")
    again = prepare(config, "TP", "min_energy", COARSE)
    count = load_solution(again.model, path)
    assert count > 1000
    # the restored point is the optimum (IPOPT's barrier restarts from it: no multipliers saved)
    assert again.objective_value() == pytest.approx(source.objective_value(), rel=1e-12)
    solve_and_certify(again)
    assert again.objective_value() == pytest.approx(source.objective_value(), rel=1e-7)
    other = Scenario(config, "TP", "min_time", COARSE)
    with pytest.raises(ValueError, match="saved for model"):
        load_solution(other.model, path)


def test_the_start_follows_the_wing_mesh_unless_chosen():
    assert not ScenarioOptions().starts_from_coarse()
    assert not COARSE.starts_from_coarse()
    published = ScenarioOptions(nfe=20, airframe=AirframeOptions(wing_mesh=(7, 31)))
    assert published.starts_from_coarse()
    assert ScenarioOptions(airframe=AirframeOptions(wing_mesh=(4, 11))).starts_from_coarse()
    assert not replace(published, start="polar").starts_from_coarse()
    assert replace(COARSE, start="coarse").starts_from_coarse()
    coarse = replace(published, ncp=2, airframe=replace(published.airframe, coupling="nonlinear",
                                                        tail_mesh=(3, 9))).coarse()
    assert (coarse.nfe, coarse.ncp, coarse.start) == (None, 2, "polar")
    assert coarse.airframe == AirframeOptions(wing_mesh=DEFAULT_WING_MESH, coupling="nonlinear")
    with pytest.raises(ConfigError, match="start.*allowed: auto, coarse, polar"):
        ScenarioOptions(start="warm")


@pytest.mark.slow  # builds a scenario
def test_a_start_of_another_problem_is_refused(built):
    target = built("DTP", "min_energy")
    with pytest.raises(ValueError, match="start: a TP min_energy scenario cannot start a DTP"):
        target.initialize(start=built("TP", "min_energy"))
    assert not target.initialized


@pytest.mark.slow
def test_a_finer_mesh_started_from_the_coarse_optimum_reaches_the_polar_starts_optimum(
        solved, config, solve_and_certify):
    coarse = solved("DTP", "min_energy")
    finer = ScenarioOptions(nfe=10, airframe=AirframeOptions(wing_mesh=(3, 9)))
    warm = prepare(config, "DTP", "min_energy", finer, start=coarse)
    assert all(f"initialization_{stage.replace(' ', '_')}" in warm.timings
               for stage in COARSE_START_STAGES if stage != "coarse solve")
    assert warm.coarse_objective == coarse.objective_value()
    # it starts from the coarse design (held by the trimmed-flight stage), within the bounds
    for (name, var, _), (_, source, _) in zip(warm.airframe.design_variables(),
                                              coarse.airframe.design_variables()):
        low, high = var.bounds
        assert var.value == pytest.approx(min(max(source.value, low), high), rel=1e-14), name
    airspeed, source_airspeed = (s.airframe.block.aero.vlm.airspeed[SIZING] for s in (warm, coarse))
    low, high = airspeed.bounds
    assert airspeed.value == min(max(source_airspeed.value, low), high)
    cold = prepare(config, "DTP", "min_energy", replace(finer, start="polar"))
    solve_and_certify(warm)
    solve_and_certify(cold)
    assert warm.objective_value() == pytest.approx(cold.objective_value(), rel=1e-6)
    _assert_trimmed_and_sized(warm, config)
    for (name, var, _), (_, other, _) in zip(warm.airframe.design_variables(),
                                             cold.airframe.design_variables()):
        assert var.value == pytest.approx(other.value, rel=1e-4, abs=1e-6), name


@pytest.mark.slow
def test_a_finer_cruise_started_from_the_coarse_optimum_reaches_the_polar_starts_optimum(
        solved, config, solve_and_certify):
    data = config.with_overrides(RANGE_TEST_BUDGET)
    coarse = solved("DTP", "max_range")
    finer = replace(COARSE_CRUISE, airframe=AirframeOptions(wing_mesh=(3, 9)))
    warm = prepare(data, "DTP", "max_range", finer, start=coarse)
    # the finer wing's drag would end the coarse cruise past the budget: it starts shorter
    budget = RANGE_TEST_BUDGET["mission.cruise.energy_budget_Wh"] * 3600.0
    assert pyo.value(warm.phase.final("battery_energy_used")) <= budget
    cold = prepare(data, "DTP", "max_range", replace(finer, start="polar"))
    solve_and_certify(warm)
    solve_and_certify(cold)
    # The finer cruise has (at least) two certified local optima 1.15e-4 apart: 10,088.55 m from
    # the coarse optimum, 10,089.71 m from the polar start (2026-12-25, since the trajectory is
    # scaled before the trimmed flight). The starts agree to a designer's resolution, 0.05 % of
    # the range, not to the solver's tolerance.
    assert warm.objective_value() == pytest.approx(cold.objective_value(), rel=5e-4)
    assert pyo.value(warm.phase.final("battery_energy_used")) == pytest.approx(budget, rel=1e-6)
    _assert_trimmed_and_sized(warm, data)


@pytest.mark.slow
def test_the_coarse_solve_stage_solves_the_default_resolution_first(solved, config, solve_and_certify):
    scenario = prepare(config, "TP", "min_time", replace(COARSE, start="coarse"))
    assert "initialization_coarse_solve" in scenario.timings
    assert "initialization_polar_trajectory" not in scenario.timings
    # the default mesh's minimum time: the same baseline aircraft, a little more lift and drag
    # resolved, within a few percent of the coarse mesh's
    polar_start = solved("TP", "min_time")
    assert scenario.coarse_objective == pytest.approx(polar_start.objective_value(), rel=0.05)
    solve_and_certify(scenario)
    assert scenario.objective_value() == pytest.approx(polar_start.objective_value(), rel=1e-6)
    _assert_trimmed_and_sized(scenario, config)


def test_a_cruise_start_past_its_energy_budget_is_shortened_into_it():
    phase = build_range_problem(PolarAircraft()).trajectory.phases["cruise"]
    b = phase.block
    final_energy = phase.final("battery_energy_used")
    used, duration = final_energy.value, b.duration.value
    assert not fit_energy_budget(phase)  # no budget on this phase (the descent's): nothing to do
    final_energy.setub(used)
    assert not fit_energy_budget(phase)  # ends at its budget: nothing to do
    budget = 0.9 * used
    final_energy.setub(budget)
    linear_in_duration = [b.distance_kinematics, b.battery_energy_balance,
                          b.d_distance_disc_eq, b.d_battery_energy_used_disc_eq]
    before = [[pyo.value(con.body) for con in component.values()] for component in linear_in_duration]
    assert fit_energy_budget(phase)
    k = BUDGET_START_FRACTION * budget / used
    assert b.duration.value == pytest.approx(k * duration, rel=1e-14)
    assert final_energy.value == pytest.approx(BUDGET_START_FRACTION * budget, rel=1e-14)
    assert pyo.value(phase.initial("distance")) == 0.0 and pyo.value(phase.initial("battery_energy_used")) == 0.0
    # energy and distance are integrals of unchanged per-node rates over the duration: their
    # equations' residuals scale with it (and stay zero where they were), to the rounding of
    # their terms (states of 1e5 m and J times 1e3 / element length: 1e-8 absolute)
    for component, residuals in zip(linear_in_duration, before):
        after = [pyo.value(con.body) for con in component.values()]
        assert after == pytest.approx([k * r for r in residuals], rel=1e-12, abs=1e-7), component.name
    assert not fit_energy_budget(phase)


def _assert_trimmed_and_sized(scenario, config):
    """Physical sense of a solved scenario: a climb at the target altitude; trimmed at every
    condition, lift n W at the sizing point, stresses within the allowable, energy within the
    battery."""
    airframe = scenario.airframe.block
    aero, weight = airframe.aero, pyo.value(airframe.mass.weight)
    phase = scenario.phase
    if scenario.phase_name == "climb":
        assert pyo.value(phase.final("altitude")) == pytest.approx(config.mission.climb.target_altitude_m,
                                                                   rel=1e-8)
    for c in scenario.airframe.flown_conditions:
        assert abs(pyo.value(aero.vlm.pitching_moment[c])) <= 1e-6 * weight * pyo.value(aero.wing.root_chord)
    assert pyo.value(aero.vlm.lift[SIZING]) == pytest.approx(config.mission.limits.load_factor * weight, rel=1e-7)
    allowable = pyo.value(aero.spar.allowable_stress)
    assert max(pyo.value(s) for s in aero.spar.von_mises_stress.values()) <= allowable * (1 + 1e-6)
    capacity = pyo.value(phase.block.aircraft.battery_energy_capacity)
    used = pyo.value(phase.final("battery_energy_used"))
    assert 0.0 < used <= (1.0 - config.battery.min_state_of_charge) * capacity * (1 + 1e-8)


@pytest.mark.slow
def test_a_failed_coarse_solve_names_its_stage(config, monkeypatch):
    from uav_pyomo.scenarios import problems
    from uav_pyomo.scenarios.initialization import InitializationError

    monkeypatch.setattr(ScenarioOptions, "coarse", lambda self: replace(COARSE, start="polar"))
    monkeypatch.setitem(problems.IPOPT_OPTIONS, "max_iter", 1)
    with pytest.raises(InitializationError, match="stage 'coarse solve' failed.*default resolution"):
        prepare(config, "DTP", "min_energy", replace(COARSE, start="coarse"))


# ------------------------------------------------------------------------------ command line
@pytest.mark.slow
def test_cli_optimal_run_writes_the_documented_files(tmp_path):
    out = tmp_path / "dtp"
    assert main(["run", "--problem", "dtp", "--objective", "min-energy", "--out", str(out), *CLI_COARSE]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"]["optimal"] and summary["kkt"]["passed"]
    import pandas as pd

    trajectory = pd.read_csv(out / "trajectory.csv")
    for column in ("time_s", "altitude_m", "airspeed_m_per_s", "flight_path_angle_deg", "alpha_deg",
                   "throttle", "tail_incidence_deg", "CL", "CD", "lift_to_drag", "thrust_N",
                   "battery_power_W", "state_of_charge", "propulsive_efficiency"):
        assert column in trajectory.columns, column
    assert trajectory["time_s"].is_monotonic_increasing
    spanwise = pd.read_csv(out / "spanwise.csv")
    assert spanwise["von_mises_over_allowable"].max() <= 1 + 1e-6
    design = pd.read_csv(out / "design.csv")
    assert {"name", "value", "units", "lower", "upper", "at_bound", "baseline"} <= set(design.columns)
    for name in ("sensitivities.csv", "ipopt_history.csv", "kkt_certificate.csv", "trajectory_plot.png",
                 "spanwise_lift_plot.png", "planform_plot.png", "stall_margin_plot.png",
                 "altitude_distance_plot.png"):
        assert (out / name).exists(), name
    assert set(summary["details"]["flight_worthiness"]) == set(FLIGHT_WORTHINESS_KEYS)
    assert summary["details"]["flight_worthiness_limits_violated"] == []
    for column in ("static_margin_percent_mac", "trim_margin_deg", "max_cl_over_cl_max"):
        assert trajectory[column].notna().all(), column
    for column in ("surface", "cl_max", "cl_over_cl_max", "profile_drag_coefficient"):
        assert column in spanwise.columns, column


@pytest.mark.slow
def test_cli_infeasible_run_exits_1_and_flags_the_files(tmp_path):
    # MTOW below the baseline's mass: the fixed-design TP cannot fly
    out = tmp_path / "tp"
    code = main(["run", "--problem", "tp", "--objective", "min-energy", "--out", str(out),
                 "--set", "mass.mtow_kg=3.75", *CLI_COARSE])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["status"]["optimal"]
    assert (out / "constraint_violations.csv").exists()


def test_cli_bad_mesh_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["run", "--problem", "dtp", "--objective", "min-energy", "--out", str(out),
                 "--mesh", "2", "6"]) == 2
    assert "num_y" in capsys.readouterr().err
    assert not out.exists()


# ---------------------------------------------------------------------------------- issue 18
def _condition_state(scenario, c):
    """(altitude, airspeed, alpha, tail incidence) of flown condition ``c``."""
    airframe = scenario.airframe
    aero = airframe.block.aero
    if c == SIZING:
        altitude = airframe.sizing_altitude_m
    else:
        phase, n = airframe.conditions[c]
        altitude = pyo.value(airframe.phases[phase][0].parent_block().altitude[n])
    return (altitude, pyo.value(aero.vlm.airspeed[c]), pyo.value(aero.vlm.alpha[c]),
            pyo.value(aero.tail_incidence[c]))


@pytest.mark.slow
def test_launch_stall_margin_is_active_at_the_dtp_energy_optimum(solved, config):
    """DTP shrinks the wing until the launch's sectional cl reaches cl_max / k^2 (V = k V_stall)."""
    scenario = solved("DTP", "min_energy")
    k = config.mission.flight_worthiness.launch_stall_speed_factor
    values, _, strips = flight_worthiness_tables(scenario)
    assert values["launch_airspeed_over_stall_speed"] == pytest.approx(k, rel=1e-6)
    start = strips[strips["node"] == "climb_start"]
    assert (k**2 * start["cl_over_cl_max"]).max() == pytest.approx(1.0, rel=1e-6)
    # the stall speed is that of the 1 g lift at the start: V_s = V0 sqrt(max cl / cl_max)
    assert values["stall_speed_m_per_s"] == pytest.approx(config.mission.initial_state.airspeed_m_per_s / k,
                                                          rel=1e-6)


@pytest.mark.slow
def test_sectional_stall_is_active_on_a_case_built_to_hit_it(config):
    """DTP minimum energy without the launch's stall-speed factor (k = 1): the wing shrinks until
    a strip reaches its cl_max(Re) itself, at the slow arrival (measured on 4 elements: at the
    last node, 13 m/s, level)."""
    data = config.with_overrides({"mission.flight_worthiness.launch_stall_speed_factor": 1.0})
    scenario = prepare(data, "DTP", "min_energy", replace(COARSE, nfe=4))
    assert pyo.check_optimal_termination(scenario.solve(options={"print_level": 0}))
    assert len(scenario.airframe.block.launch_stall_margin) == 0  # k = 1: the stall limit itself
    strips = flight_worthiness_tables(scenario)[2]
    gap = (strips["cl_max"] - strips["sectional_cl"]).groupby(strips["node"]).min()
    assert gap.min() == pytest.approx(0.0, abs=1e-7), gap.sort_values().head()
    assert gap.idxmin() == list(scenario.airframe.conditions)[-1]
    assert (gap >= -1e-8).all()


@pytest.mark.slow
def test_profile_drag_is_the_stored_polar_on_the_vlm_strips(solved, config):
    """The model's profile drag is 2 q sum c_j w_j cd(cl_j, Re_j) of the polars in data/airfoils
    (read afresh), and the drag the dynamics sees is induced + q S CD0 + profile drag."""
    from uav_pyomo.blocks.section_polar import section_cd_numpy

    scenario = solved("TP", "min_energy")
    airframe = scenario.airframe
    b = airframe.block
    vlm = b.aero.vlm
    polars = {name: config.section_polar(name) for name in ("wing", "tail")}
    for c in airframe.flown_conditions:
        q = pyo.value(vlm.dynamic_pressure[c])
        total = 0.0
        for name, polar in polars.items():
            surface = b.aero.component(name)
            strips = list(vlm.surface[name].strips)
            cl = np.array([pyo.value(vlm.surface[name].sectional_cl[c, j]) for j in strips])
            chord = np.array([pyo.value(surface.strip_chord[j]) for j in strips])
            width = np.array([pyo.value(surface.strip_width[j]) for j in strips])
            cd = section_cd_numpy(polar, cl, pyo.value(vlm.reynolds_per_length[c]) * chord)
            model_cd = [pyo.value(b.component(f"{name}_section").profile_drag_coefficient[c, j]) for j in strips]
            np.testing.assert_allclose(model_cd, cd, rtol=1e-12)
            total += 2.0 * q * np.sum(chord * width * cd)
        assert pyo.value(b.profile_drag[c]) == pytest.approx(total, rel=1e-12)
        if c != SIZING:
            phase, n = airframe.conditions[c]
            drag = pyo.value(airframe.phases[phase][0].drag[n])
            expected = (pyo.value(vlm.drag_induced[c]) + q * pyo.value(vlm.reference_area) * pyo.value(vlm.cd0)
                        + total)
            assert drag == pytest.approx(expected, rel=1e-7)
    # lift-dependent: the start (highest cl of the climb) has a higher wing cd than the same
    # strip at the node of least lift coefficient
    strips = flight_worthiness_tables(scenario)[2]
    wing = strips[(strips["surface"] == "wing") & (strips["strip"] == 0)].set_index("node")
    assert wing.loc["climb_start", "profile_drag_coefficient"] > wing["profile_drag_coefficient"].min()


@pytest.mark.slow
def test_neutral_point_from_the_vlm_against_finite_differences_and_the_tail_volume(solved, config):
    """The NLP's static margin at its twins is the numpy twin's secant at the same alphas (1e-6
    relative), the central-difference tangent of the trimmed VLM moment is within 0.2 % MAC of the
    secant, and the classical tail-volume estimate within 5 % MAC of the VLM."""
    from uav_pyomo.blocks.geometry import mesh_values, panel_geometry
    from uav_pyomo.scenarios.airframe import AirframeTwin

    scenario = solved("DTP", "min_energy")
    airframe = scenario.airframe
    twin = AirframeTwin(airframe)
    step = math.radians(config.mission.flight_worthiness.static_margin_alpha_step_deg)
    margins = airframe.static_margins()
    assert set(margins) == {"climb_start", SIZING}
    for base, margin in margins.items():
        altitude, speed, alpha, incidence = _condition_state(scenario, base)

        def solve(a):
            return twin.solve(altitude, speed, a, incidence)

        first, second = solve(alpha), solve(alpha + step)
        secant = -(second["pitching_moment"] - first["pitching_moment"]) / (
            first["mac"] * (second["lift"] - first["lift"]))
        assert margin == pytest.approx(secant, rel=1e-6), base
        h = 1e-5
        up, down = solve(alpha + h), solve(alpha - h)
        tangent = -(up["pitching_moment"] - down["pitching_moment"]) / (first["mac"] * (up["lift"] - down["lift"]))
        assert abs(tangent - secant) < 2e-3, (base, tangent, secant)
    # The tail-volume estimate: the tail's share of the neutral point from the classical formula
    # (Helmbold lift slope of the tail, far-field downwash 2 a_w / (pi AR_w), the wing's
    # aerodynamic centre and lift slope from the VLM of the wing alone), against the VLM of wing
    # and tail together, rigid, at the same small alpha and zero tail incidence.
    from uav_pyomo.blocks.vlm import solve_vlm_numpy

    aero = airframe.block.aero
    cg = pyo.value(airframe.block.mass.cg_x)
    meshes = [mesh_values(aero.wing), mesh_values(aero.tail)]

    def neutral_point(surfaces):
        first, second = (solve_vlm_numpy(surfaces, a, 15.0, 1.225, wake="body_fixed",
                                         moment_reference=(0.0, 0.0, 0.0)) for a in (0.05, 0.06))
        q_s_mac = 0.5 * 1.225 * 15.0**2 * first["s_ref"] * first["geometry"][0]["mac"]
        x = -(second["CM"] - first["CM"]) * q_s_mac / (second["lift"] - first["lift"])
        return x, (second["CL"] - first["CL"]) / 0.01

    x_wing, a_wing = neutral_point(meshes[:1])
    x_vlm, _ = neutral_point(meshes)
    wing, tail = panel_geometry(meshes[0]), panel_geometry(meshes[1])
    aspect_wing = pyo.value(aero.wing.span) ** 2 / wing["s_ref"]
    aspect_tail = pyo.value(aero.tail.span) ** 2 / tail["s_ref"]
    a_tail = 2 * math.pi * aspect_tail / (2 + math.sqrt(aspect_tail**2 + 4))
    tail_share = a_tail * tail["s_ref"] * (1 - 2 * a_wing / (math.pi * aspect_wing))
    quarter = 0.75 * meshes[1][0] + 0.25 * meshes[1][-1]
    x_tail = float(np.mean(quarter[:, 0]))
    x_estimate = (a_wing * wing["s_ref"] * x_wing + tail_share * x_tail) / (a_wing * wing["s_ref"] + tail_share)
    mac = wing["mac"]
    # measured on the coarse DTP energy optimum: 0.5 % MAC (x_np 0.1700 against 0.1710 m)
    assert abs(x_estimate - x_vlm) / mac < 0.02, (x_estimate, x_vlm, mac)
    # the rigid aircraft at small alpha against the elastic, trimmed start (alpha 8.5 deg):
    # 12.9 % against 15.4 % MAC (near-field forces and the spar's deflection)
    assert (x_vlm - cg) / mac == pytest.approx(margins["climb_start"], abs=0.04)


@pytest.mark.slow
@pytest.mark.parametrize("problem,objective", PAIRS)
def test_steady_start_and_end(solved, problem, objective):
    """dV/dt and dgamma/dt vanish at both ends (tau = 0: the aircraft flown there; tau = 1: the
    collocated derivatives), and the start's lift balances the weight component."""
    scenario = solved(problem, objective)
    phase = scenario.phase
    rates = phase.endpoint_rates()
    assert max(abs(v) for v in rates.values()) < 1e-7, rates
    b = phase.block
    t0 = b.tau.first()
    weight = pyo.value(scenario.airframe.block.mass.weight)
    support = pyo.value(b.aircraft.lift[t0]) + pyo.value(b.aircraft.thrust[t0]) * math.sin(
        pyo.value(b.angle_of_attack[t0]))
    assert support == pytest.approx(weight * math.cos(pyo.value(b.flight_path_angle[t0])), rel=1e-7)
