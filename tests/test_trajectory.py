"""Trajectory optimization with the polar aircraft: objectives, re-simulation, refinement, bad inputs.

Aircraft: the 4 kg baseline UAV defaults of PolarAircraft (sources in uav_pyomo/blocks/polar.py and
simple_propulsion.py), with the simple propulsion and with the baseline electric chain. Every optimum is checked for optimal termination, the independent KKT
certificate and physical sense.
"""

import math
from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.atmosphere import AtmosphereConfig
from uav_pyomo.blocks.propulsion import BatteryConfig, EscConfig, MotorConfig, PropellerConfig
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2 as G
from uav_pyomo.dae.dynamics import STATE_NAMES
from uav_pyomo.dae.performance import ElectricPropulsion, PolarAircraft, SimplePropulsion
from uav_pyomo.dae.phase import PathLimits, PhaseConfig
from uav_pyomo.dae.simulate import initialize_from_simulation, refine_grid, resimulate
from uav_pyomo.dae.trajectory import (ClimbRequirement, RangeRequirement, build_climb_problem,
                                      build_range_problem)
from uav_pyomo.dae.transcription import TranscriptionConfig
from uav_pyomo.solver import assert_kkt

AIRCRAFT = PolarAircraft()
PROPULSION = AIRCRAFT.propulsion.config
MAX_BATTERY_POWER_W = PROPULSION.max_shaft_power_W / PROPULSION.chain_efficiency


@pytest.fixture(scope="module")
def min_time(solve_and_certify):
    problem = build_climb_problem(AIRCRAFT, objective="min_time")
    return problem, solve_and_certify(problem).report


@pytest.fixture(scope="module")
def min_energy(solve_and_certify):
    problem = build_climb_problem(AIRCRAFT, objective="min_energy")
    return problem, solve_and_certify(problem).report


@pytest.fixture(scope="module")
def max_range(solve_and_certify):
    problem = build_range_problem(AIRCRAFT)
    return problem, solve_and_certify(problem).report


def test_min_time_climb_uses_full_throttle(min_time):
    problem, report = min_time
    climb = problem.trajectory.phases["climb"]
    requirement = ClimbRequirement()
    assert climb.final("altitude").value == pytest.approx(requirement.final_altitude_m)
    # No path constraint limits the throttle here (current 23.9 A < 50 A): bang at the upper bound.
    np.testing.assert_allclose(climb.node_values("throttle"), 1.0, atol=1e-6)
    # Full throttle throughout: energy = P_batt,max * time.
    assert climb.final("battery_energy_used").value == pytest.approx(
        MAX_BATTERY_POWER_W * report.objective_value, rel=1e-6)
    # Lower bound on the climb time from energy: eta P_max t >= m g dh + drag work > m g dh.
    assert report.objective_value > AIRCRAFT.mass_kg * G * requirement.final_altitude_m / (
        PROPULSION.propeller_efficiency * PROPULSION.max_shaft_power_W)


def test_min_energy_climb_uses_no_more_energy_than_min_time(min_time, min_energy):
    time_problem, _ = min_time
    _, energy_report = min_energy
    time_energy = time_problem.trajectory.phases["climb"].final("battery_energy_used").value
    assert energy_report.objective_value <= time_energy * (1 + 1e-8)
    # Potential energy gained is a lower bound on the battery energy (chain x propeller losses).
    potential = AIRCRAFT.mass_kg * G * ClimbRequirement().final_altitude_m
    assert energy_report.objective_value > potential / (
        PROPULSION.chain_efficiency * PROPULSION.propeller_efficiency)


@pytest.mark.parametrize("fixture", ["min_time", "min_energy"])
def test_climb_resimulation_within_half_percent(fixture, request):
    problem, _ = request.getfixturevalue(fixture)
    result = resimulate(problem.trajectory.phases["climb"])
    relative = result.summary["relative_difference"].dropna()
    assert len(relative) == 5
    assert (relative < 5e-3).all(), result.summary


def test_max_range_matches_best_lift_to_drag_estimate(max_range):
    problem, report = max_range
    requirement = RangeRequirement()
    polar = AIRCRAFT.polar
    weight = AIRCRAFT.mass_kg * G
    lift_to_drag = polar.max_lift_to_drag()
    descent = problem.trajectory.phases["descent"]
    # Steady flight at (L/D)_max: cruise range E eta_chain eta_prop (L/D) / W, glide dh (L/D), plus
    # the kinetic energy given up between the initial and the final airspeed, also at (L/D)_max.
    cruise_range = requirement.energy_budget_kJ * 1e3 * PROPULSION.chain_efficiency \
        * PROPULSION.propeller_efficiency * lift_to_drag / weight
    glide_range = (requirement.initial_altitude_m - requirement.descent_final_altitude_m) * lift_to_drag
    kinetic = 0.5 * AIRCRAFT.mass_kg * (requirement.initial_airspeed_m_s**2
                                        - descent.final("airspeed").value ** 2) / weight * lift_to_drag
    assert report.objective_value == pytest.approx(cruise_range + glide_range + kinetic, rel=5e-3)
    assert descent.final("battery_energy_used").value == pytest.approx(requirement.energy_budget_kJ * 1e3)
    np.testing.assert_allclose(descent.node_values("throttle"), 0.0)


def test_max_range_resimulation(max_range):
    problem, _ = max_range
    cruise = resimulate(problem.trajectory.phases["cruise"]).summary
    descent = resimulate(problem.trajectory.phases["descent"]).summary
    # Every varying state within 0.5 % of its range. The level cruise holds gamma = 0 at the nodes
    # only, so its altitude (constant in the collocation) drifts a little between them: compare
    # with the trajectory's altitude range.
    assert (cruise["relative_difference"].dropna() < 5e-3).all(), cruise
    assert (descent["relative_difference"].dropna() < 5e-3).all(), descent
    assert len(descent["relative_difference"].dropna()) == 4  # battery energy constant in the glide
    altitude_range = RangeRequirement().initial_altitude_m - RangeRequirement().descent_final_altitude_m
    assert cruise.loc["altitude", "max_abs_difference"] < 5e-3 * altitude_range


@pytest.mark.parametrize("fixture", ["min_time", pytest.param("min_energy", marks=pytest.mark.slow),
                                     pytest.param("max_range", marks=pytest.mark.slow)])
def test_objective_converged_under_grid_refinement(fixture, request):
    problem, _ = request.getfixturevalue(fixture)
    refinement = refine_grid(problem)
    assert refinement.fine_report.optimal
    assert_kkt(refinement.fine_problem.model, refinement.fine_report.results)
    assert refinement.relative_change < 1e-3


def test_legendre_with_smooth_low_order_controls(min_time, solve_and_certify):
    config = PhaseConfig(transcription=TranscriptionConfig(
        nfe=20, scheme="LAGRANGE-LEGENDRE", control_degree=1, control_continuity=True))
    problem = build_climb_problem(AIRCRAFT, objective="min_time", config=config)
    report = solve_and_certify(problem).report
    climb = problem.trajectory.phases["climb"]
    grid = climb.grid
    alpha = climb.node_values("angle_of_attack")
    inner = grid.boundaries[1:-1]
    # element k-1's polynomial at its right end equals element k's at its left end
    left = np.array([_element_value(grid, alpha, k - 1, 1.0) for k in range(1, grid.nfe)])
    right = np.array([_element_value(grid, alpha, k, 0.0) for k in range(1, grid.nfe)])
    np.testing.assert_allclose(left, right, atol=1e-9)
    assert inner.size == grid.nfe - 1
    assert report.objective_value == pytest.approx(min_time[1].objective_value, rel=5e-3)


def _element_value(grid, values, element, local):
    from uav_pyomo.dae.transcription import lagrange_weights
    return float(lagrange_weights(grid.local_nodes, np.array([local]))[0] @ values[element])


def test_initial_guess_from_simulation_starts_on_the_dynamics(solve_and_certify):
    problem = build_climb_problem(AIRCRAFT, objective="min_time")
    climb = problem.trajectory.phases["climb"]
    initialize_from_simulation(climb, {}, 25.0, {"angle_of_attack": math.radians(6.0), "throttle": 1.0})
    assert climb.final("altitude").value == pytest.approx(100.0)  # fixed values are kept
    altitude = climb.values("altitude")
    assert altitude[-2] > 30.0 and np.all(np.diff(altitude[:-1]) > -1e-9)
    solve_and_certify(problem)


# ---------------------------------------------------------------------- electric propulsion
# The baseline chain of data/propulsion.toml (sources there), restated to keep data/ out of the test.
CHAIN = ElectricPropulsion(
    BatteryConfig(mass_kg=1.5, specific_energy_Wh_per_kg=210.0, cells_in_series=4, cells_in_parallel=6,
                  cell_resistance_ohm=0.035, max_c_rate_per_h=2.5, min_state_of_charge=0.2,
                  ocv_exp_coefficient_V=-1.031, ocv_exp_rate=-35.0,
                  ocv_polynomial_V=(3.685, 0.2156, -0.1178, 0.3201)),
    EscConfig(efficiency=0.95),
    MotorConfig(name="Scorpion SII-3026-710KV", kv_rpm_per_V=710.0, resistance_ohm=0.022,
                no_load_current_A=1.56, max_current_A=60.0, max_power_W=888.0),
    PropellerConfig(name="APC 11x7E", diameter_m=0.2794, pitch_m=0.1778,
                    thrust_coefficients=(0.11, -0.02, -0.14), induced_power_factor=1.15,
                    profile_power_coefficient=0.0165))
ELECTRIC_AIRCRAFT = PolarAircraft(propulsion=CHAIN)


def _electric_climb(objective, solve_and_certify):
    problem = build_climb_problem(ELECTRIC_AIRCRAFT, objective=objective)
    assert_units_consistent(problem.model)
    return problem, solve_and_certify(problem).report


@pytest.fixture(scope="module")
def electric_min_time(solve_and_certify):
    return _electric_climb("min_time", solve_and_certify)


# The minimum-energy climb's tests are slow (a second solve of the chain); the minimum-time climb
# keeps each behaviour in the quick selection.
@pytest.fixture(scope="module")
def electric_min_energy(solve_and_certify):
    return _electric_climb("min_energy", solve_and_certify)


def test_min_time_climb_with_the_electric_chain(electric_min_time):
    problem, report = electric_min_time
    climb = problem.trajectory.phases["climb"]
    b = climb.block
    prop = b.aircraft.propulsion
    # Full throttle wherever the battery current limit (C-rate x capacity) is not active.
    for node in b.nodes:
        current_slack = pyo.value(prop.battery.discharge_current_limit[node].upper
                                  - prop.battery.discharge_current_limit[node].body)
        assert b.throttle[node].value > 1 - 1e-6 or current_slack < 1e-6
    # The chain's state of charge follows the dynamics' energy state.
    capacity = pyo.value(prop.battery_energy_capacity)
    assert capacity == pytest.approx(1.5 * 210.0 * 3600.0) == CHAIN.pack_energy_J
    last = b.tau.last()
    assert pyo.value(prop.battery.state_of_charge[last]) == pytest.approx(
        1.0 - b.battery_energy_used[last].value / capacity, rel=1e-12)
    # Energy balance: battery energy >= potential energy gained (losses in every component).
    assert b.battery_energy_used[last].value > AIRCRAFT.mass_kg * G * 100.0
    assert report.objective_value > 0.0


@pytest.mark.slow
def test_min_energy_electric_climb_uses_no_more_energy_than_min_time(electric_min_time,
                                                                    electric_min_energy):
    time_problem, time_report = electric_min_time
    energy_problem, energy_report = electric_min_energy
    time_energy = time_problem.trajectory.phases["climb"].final("battery_energy_used").value
    assert energy_report.objective_value <= time_energy * (1 + 1e-8)
    assert energy_problem.trajectory.phases["climb"].duration_value() >= time_report.objective_value
    # Part throttle somewhere: the minimum-energy climb is not the full-power one.
    assert energy_problem.trajectory.phases["climb"].node_values("throttle").min() < 0.95


@pytest.mark.parametrize("fixture", [
    "electric_min_time", pytest.param("electric_min_energy", marks=pytest.mark.slow)])
def test_electric_climb_resimulation_within_half_percent(fixture, request):
    problem, _ = request.getfixturevalue(fixture)
    result = resimulate(problem.trajectory.phases["climb"])
    relative = result.summary["relative_difference"].dropna()
    assert list(relative.index) == list(STATE_NAMES)  # battery energy included
    assert (relative < 5e-3).all(), result.summary


@pytest.mark.parametrize("fixture", [
    "electric_min_time", pytest.param("electric_min_energy", marks=pytest.mark.slow)])
def test_electric_numpy_twin_equals_the_pyomo_chain_at_the_nodes(fixture, request):
    problem, _ = request.getfixturevalue(fixture)
    b = problem.trajectory.phases["climb"].block
    prop = b.aircraft.propulsion
    nodes = list(b.nodes)

    def at_nodes(component):
        return np.array([pyo.value(component[n]) for n in nodes])

    altitude, airspeed, alpha, throttle, energy = (at_nodes(b.component(name)) for name in (
        "altitude", "airspeed", "angle_of_attack", "throttle", "battery_energy_used"))
    point = CHAIN.numpy_operating_point(throttle, airspeed, altitude, energy)
    np.testing.assert_allclose(point["state_of_charge"], at_nodes(prop.battery.state_of_charge),
                               rtol=1e-12)
    for key, component in (("thrust", prop.thrust), ("battery_power", prop.battery_power),
                           ("battery_current", prop.battery_current),
                           ("rotational_speed", prop.motor.rotational_speed)):
        np.testing.assert_allclose(point[key], at_nodes(component), rtol=1e-8, err_msg=key)
    forces = ELECTRIC_AIRCRAFT.numpy_forces(altitude, airspeed, alpha, throttle,
                                            battery_energy_used_J=energy)
    np.testing.assert_allclose(forces.thrust_N, at_nodes(b.aircraft.thrust), rtol=1e-8)
    np.testing.assert_allclose(forces.battery_power_W, at_nodes(b.aircraft.battery_power), rtol=1e-8)
    np.testing.assert_allclose(forces.drag_N, at_nodes(b.aircraft.drag), rtol=1e-10)


def test_electric_twin_depends_on_the_battery_state():
    # Open-circuit voltage falls with the state of charge: less thrust for the same throttle.
    full = CHAIN.numpy_operating_point(1.0, 15.0, 50.0, 0.0)
    drawn = CHAIN.numpy_operating_point(1.0, 15.0, 50.0, 0.5 * CHAIN.pack_energy_J)
    assert drawn["state_of_charge"] == pytest.approx(0.5)
    assert drawn["open_circuit_voltage"] < full["open_circuit_voltage"]
    assert drawn["thrust"] < full["thrust"]
    # Cells' power = terminal power + resistive loss.
    loss = CHAIN.chain_constants.pack_resistance * full["battery_current"] ** 2
    assert full["battery_power"] == pytest.approx(
        full["terminal_voltage"] * full["battery_current"] + loss, rel=1e-12)


def test_resimulation_needs_a_numpy_twin():
    @dataclass(frozen=True)
    class WithoutTwin:  # a PropulsionModel with build() only
        def build(self, block, flight):
            SimplePropulsion().build(block, flight)

    aircraft = PolarAircraft(propulsion=WithoutTwin())
    assert not aircraft.supports_numpy
    problem = build_climb_problem(aircraft, config=PhaseConfig(transcription=TranscriptionConfig(nfe=4)))
    with pytest.raises(ValueError, match="numpy_forces"):
        resimulate(problem.trajectory.phases["climb"])


# ---------------------------------------------------------------------- bad inputs
def test_unreachable_altitude_is_reported_before_solving():
    limits = PhaseConfig(limits=PathLimits(altitude_max_m=3000.0))
    with pytest.raises(ValueError, match="final_altitude_m = 5000.0 m is unreachable"):
        build_climb_problem(AIRCRAFT, ClimbRequirement(final_altitude_m=5000.0), config=limits)


def test_default_ceiling_is_the_atmosphere_models():
    """Any altitude the ISA troposphere holds (and the configuration accepts) is within the default
    path limits: a 5000 m climb builds (the ceiling was 3000 m, below the configuration's 11 km)."""
    assert PathLimits().altitude_max_m == 11000.0
    problem = build_climb_problem(AIRCRAFT, ClimbRequirement(final_altitude_m=5000.0),
                                  config=PhaseConfig(transcription=TranscriptionConfig(nfe=2)))
    assert problem.trajectory.phases["climb"] is not None


def test_altitude_limits_must_lie_in_the_phase_atmosphere():
    """A 20 km ceiling needs the 1976 standard atmosphere (to 32 km); the troposphere stops at 11 km."""
    limits = PathLimits(altitude_max_m=20000.0)
    with pytest.raises(ValueError, match=r"limits.altitude_max_m.*11000"):
        PhaseConfig(limits=limits)
    assert PhaseConfig(limits=limits, atmosphere=AtmosphereConfig(model="us1976")).limits is limits


def test_energy_budget_below_the_mechanical_energy_is_rejected():
    # m g dh / (eta_prop eta_chain) = 4 * 9.80665 * 100 / 0.5525 = 7.10 kJ
    with pytest.raises(ValueError, match=r"energy_budget_kJ = 5.0 is too small.*at least 7.1 kJ"):
        build_climb_problem(AIRCRAFT, ClimbRequirement(energy_budget_kJ=5.0))


def test_too_small_energy_budget_gives_an_infeasibility_report(min_energy):
    _, best = min_energy
    budget_kJ = 0.95 * best.objective_value / 1e3  # above the a-priori bound, below the optimum
    problem = build_climb_problem(AIRCRAFT, ClimbRequirement(energy_budget_kJ=budget_kJ))
    report = problem.solve(options={"max_iter": 60})
    assert not report.optimal
    assert "infeasible" in report.message
    assert "climb." in report.message  # names the violated constraints


def test_inverted_bounds_and_bad_requirements_are_rejected():
    with pytest.raises(ValueError, match="airspeed_min_m_s = 20.0 must be smaller than airspeed_max_m_s"):
        PathLimits(airspeed_min_m_s=20.0, airspeed_max_m_s=10.0)
    with pytest.raises(ValueError, match="initial_altitude_m"):
        ClimbRequirement(initial_altitude_m=200.0, final_altitude_m=100.0)
    with pytest.raises(ValueError, match="energy_budget_kJ"):
        RangeRequirement(energy_budget_kJ=0.0)
    with pytest.raises(ValueError, match="objective"):
        build_climb_problem(AIRCRAFT, objective="max_range")
