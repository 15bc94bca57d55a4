"""The trajectory layer's user interface: visible and switchable path limits, boundary
requirements on any state or aircraft output, problems of one's own, IPOPT's acceptable
termination and the warning on controls that leave their bounds between nodes.

Aircraft: the polar aircraft (PolarAircraft defaults, the 4 kg baseline UAV); every solve is a
~0.5 s climb, checked for its termination and the independent KKT certificate.
"""

import math
import re
import warnings

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.dae import (ControlBoundWarning, PathLimits, PhaseConfig, PolarAircraft,
                           Trajectory, TrajectoryProblem, build_climb_problem,
                           build_range_problem, refine_grid, resimulate, set_objective)
from uav_pyomo.dae.transcription import TranscriptionConfig
from uav_pyomo.results.files import run_summary
from uav_pyomo.solver import kkt_certificate

AIRCRAFT = PolarAircraft()
COARSE = TranscriptionConfig(nfe=4)
#: Every limit PathLimits adds beyond the state and control bounds, switched off.
NO_EXTRA_LIMITS = PathLimits(load_factor_min=None, load_factor_max=None, stall_speed_margin=None,
                             enforce_max_lift_coefficient=False, min_state_of_charge=None,
                             max_battery_current_A=None)
EXTRA_LIMIT_COMPONENTS = ("load_factor_max_limit", "load_factor_min_limit", "lift_coefficient_limit",
                          "stall_speed_margin", "state_of_charge_limit", "battery_current_limit")


@pytest.fixture(scope="module")
def min_time(solve_and_certify):
    problem = build_climb_problem(AIRCRAFT, objective="min_time")
    return problem, solve_and_certify(problem).report


# ---------------------------------------------------------------------- path limits
def test_summary_lists_every_default_limit_with_value_and_unit():
    problem = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE))
    summary = problem.summary()
    for line in ("0 <= altitude <= 11000 m", "5 <= airspeed <= 35 m/s",
                 "-45 <= flight-path angle <= 45 deg", "-10 <= angle of attack <= 15 deg",
                 "load factor L / (m g) <= 3", "load factor L / (m g) >= -1",
                 "lift coefficient CL <= 1.2", "airspeed / stall speed V / V_stall(1 g) >= 1.2",
                 "state of charge >= 0.2", "battery current <= 50 A",
                 "final altitude = 100 m (fixed)", "minimize min_time (s)"):
        assert line in summary, summary
    table = problem.trajectory.phases["climb"].path_limits()
    assert set(EXTRA_LIMIT_COMPONENTS) <= set(table["component"])
    assert table.set_index("component").loc["battery_current_limit", "upper"] == 50.0


def test_summary_of_two_phases_lists_the_energy_budget_and_the_link():
    problem = build_range_problem(AIRCRAFT, cruise_config=PhaseConfig(transcription=COARSE),
                                  descent_config=PhaseConfig(transcription=COARSE,
                                                             throttle_fixed=0.0))
    summary = problem.summary()
    for line in ("maximize max_range (m)", "every point flight_path_angle = 0 rad (held)",
                 "final battery_energy_used in [0, 20000] J (bounds)",
                 "link: states continuous from the end of cruise to the start of descent"):
        assert line in summary, summary
    descent = problem.trajectory.phases["descent"].path_limits()
    assert "throttle" not in set(descent["limit"])  # fixed at 0: no limit to list


def test_every_added_limit_switches_off():
    problem = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE,
                                                               limits=NO_EXTRA_LIMITS))
    climb = problem.trajectory.phases["climb"]
    assert all(climb.block.component(name) is None for name in EXTRA_LIMIT_COMPONENTS)
    # only the state and control bounds are left, and the summary says so
    assert list(climb.path_limits()["component"]) == [
        "altitude", "airspeed", "flight_path_angle", "angle_of_attack", "throttle",
        "battery_energy_used"]
    assert "load factor" not in problem.summary() and "battery current" not in problem.summary()


def test_a_deactivated_limit_leaves_the_summary():
    problem = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE))
    problem.trajectory.phases["climb"].block.state_of_charge_limit.deactivate()
    assert "state of charge" not in problem.summary()


def test_the_default_stall_margin_binds_and_switches_off(min_time, solve_and_certify):
    """Measured: the default 1.2 stall margin holds the polar minimum-time climb at 24.73 s; off,
    23.68 s (4.3 % faster); every added limit off, 23.20 s (CL_max binds next)."""
    problem, default = min_time
    climb = problem.trajectory.phases["climb"].block
    craft = climb.aircraft
    weight = pyo.value(craft.mass) * pyo.value(climb.gravity)
    margin_squared = [pyo.value(0.5 * climb.atmosphere.density[n] * climb.airspeed[n] ** 2
                                * craft.reference_area * craft.lift_coefficient_max) / weight
                      for n in climb.aircraft_points]
    assert min(margin_squared) == pytest.approx(1.2**2, rel=1e-7)  # active
    no_stall = solve_and_certify(build_climb_problem(AIRCRAFT, config=PhaseConfig(
        limits=PathLimits(stall_speed_margin=None)))).report
    assert no_stall.objective_value < 0.97 * default.objective_value
    none = solve_and_certify(build_climb_problem(AIRCRAFT, config=PhaseConfig(
        limits=NO_EXTRA_LIMITS))).report
    assert none.objective_value < no_stall.objective_value


@pytest.mark.parametrize("kwargs, field", [
    ({"load_factor_min": 2.0, "load_factor_max": 1.5}, "load_factor_min"),
    ({"load_factor_max": 25.0}, "load_factor_max"),
    ({"min_state_of_charge": 1.0}, "min_state_of_charge"),
])
def test_bad_limits_name_their_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PathLimits(**kwargs)


def test_one_sided_load_factor_is_accepted_and_bounded():
    with pytest.raises(DomainError, match="load_factor_min"):
        PathLimits(load_factor_min=-30.0, load_factor_max=None)
    climb = build_climb_problem(AIRCRAFT, config=PhaseConfig(
        transcription=COARSE, limits=PathLimits(load_factor_min=None))).trajectory.phases["climb"]
    assert climb.block.component("load_factor_min_limit") is None
    assert climb.block.component("load_factor_max_limit") is not None


# ---------------------------------------------------------------------- your own problem
def _own_climb(mach: float):
    """Minimum time from 0 to 50 m, arriving at Mach ``mach`` with CL <= 0.9, posed by hand."""
    model = pyo.ConcreteModel(name="climb_to_mach")
    trajectory = Trajectory(model, AIRCRAFT)
    climb = trajectory.add_phase("climb", PhaseConfig(transcription=TranscriptionConfig(nfe=10)))
    for name, value in (("distance", 0.0), ("altitude", 0.0), ("airspeed", 15.0),
                        ("flight_path_angle", 0.0), ("battery_energy_used", 0.0)):
        climb.fix_initial(name, value)
    climb.fix_final("altitude", 50.0)
    climb.require_final(lambda b, t: b.airspeed[t] / b.atmosphere.speed_of_sound[t], equal=mach,
                        label="mach")
    climb.require_final("lift_coefficient", upper=0.9)
    climb.require_final("flight_path_angle", lower=0.0, upper=math.radians(5.0))
    climb.guess_linear({"altitude": 0.0, "airspeed": 15.0}, {"altitude": 50.0, "distance": 300.0},
                       20.0, {"angle_of_attack": 0.05, "throttle": 0.9})
    climb.initialize_aircraft()
    return TrajectoryProblem.assemble(trajectory, climb.block.duration, "minimize",
                                      name="min_time_to_mach"), climb


def test_own_problem_with_a_final_mach_number(solve_and_certify):
    problem, climb = _own_climb(mach=0.06)
    assert_units_consistent(problem.model)
    report = solve_and_certify(problem).report
    final = climb.block.tau.last()
    sound = float(isa_troposphere(50.0).speed_of_sound_m_s)
    assert climb.final("airspeed").value / sound == pytest.approx(0.06, rel=1e-8)
    assert pyo.value(climb.block.aircraft.lift_coefficient[final]) <= 0.9 + 1e-8
    assert report.objective_value == pytest.approx(climb.duration_value(), rel=1e-12)
    summary = problem.summary()
    assert "minimize min_time_to_mach (s)" in summary
    assert "final mach = 0.06" in summary
    assert "final lift_coefficient in [-inf, 0.9]" in summary
    with pytest.raises(ValueError, match="no rebuild"):
        refine_grid(problem)


def test_boundary_requirements_reject_what_cannot_be_posed():
    problem, climb = _own_climb(mach=0.06)
    with pytest.raises(ValueError, match="steady_initial"):
        climb.require_initial("lift_coefficient", upper=1.0)  # not evaluated at tau = 0
    with pytest.raises(ValueError, match="not both"):
        climb.require_final("airspeed", equal=20.0, upper=25.0)
    with pytest.raises(ValueError, match="already has a constraint 'final_mach'"):
        climb.require_final(lambda b, t: b.airspeed[t], lower=1.0, label="mach")
    with pytest.raises(ValueError, match="neither a state"):
        climb.require_final("wing_loading", upper=1.0)
    with pytest.raises(ValueError, match="set_objective"):
        TrajectoryProblem(Trajectory(pyo.ConcreteModel(), AIRCRAFT), "custom")
    with pytest.raises(ValueError, match="sense"):
        set_objective(problem.model, climb.block.duration, "fastest")


def _dynamic_pressure(b, t):
    return 0.5 * b.atmosphere.density[t] * b.airspeed[t] ** 2


def test_user_path_limits_hold_at_every_point_and_are_listed(min_time, solve_and_certify):
    """CL <= 0.8 (an aircraft output by name) and q <= 140 Pa (an expression) at every aircraft
    point: optimal and certified, each active somewhere (the unconstrained climb's CL reaches
    the stall margin's 1.2 / 1.2^2 = 0.83, its q exceeds 140 Pa), satisfied everywhere, slower
    than the climb without them, and listed in the summary with their unit."""
    _, free = min_time
    problem = build_climb_problem(AIRCRAFT, objective="min_time")
    climb = problem.trajectory.phases["climb"]
    lift = climb.require_path("lift_coefficient", upper=0.8)
    pressure = climb.require_path(_dynamic_pressure, upper=140.0, label="dynamic_pressure")
    assert_units_consistent(problem.model)
    assert list(lift) == list(climb.block.aircraft_points) == list(pressure)
    report = solve_and_certify(problem).report
    assert report.objective_value > free.objective_value
    points = climb.block.aircraft_points
    cl = np.array([pyo.value(climb.block.aircraft.lift_coefficient[n]) for n in points])
    q = np.array([pyo.value(_dynamic_pressure(climb.block, n)) for n in points])
    for values, bound in ((cl, 0.8), (q, 140.0)):
        assert values.max() <= bound * (1.0 + 1e-8)
        assert values.max() == pytest.approx(bound, rel=1e-8)
    summary = problem.summary()
    assert "lift_coefficient <= 0.8  (require_path)" in summary
    assert "dynamic_pressure <= 140 kg/m/s**2  (require_path)" in summary
    limits = climb.path_limits().set_index("component")
    assert limits.loc["path_dynamic_pressure", "upper"] == 140.0
    assert "every aircraft point" in pressure.doc


def test_user_path_limit_on_a_state_at_every_tau_point():
    problem = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE))
    climb = problem.trajectory.phases["climb"]
    band = climb.require_path("airspeed", lower=12.0, upper=30.0, points="tau", label="speed_band")
    held = climb.require_path("throttle", equal=0.9)
    assert list(band) == list(climb.block.tau)
    assert list(held) == list(climb.block.aircraft_points)
    rows = climb.path_limits().set_index("component")
    assert tuple(rows.loc["path_speed_band", ["lower", "upper", "unit"]]) == (12.0, 30.0, "m/s")
    assert tuple(rows.loc["path_throttle", ["lower", "upper", "unit"]]) == (0.9, 0.9, "-")
    assert "0.9 <= throttle <= 0.9  (require_path)" in problem.summary()


def test_user_path_limits_reject_what_cannot_be_posed():
    climb = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE)).trajectory.phases["climb"]
    with pytest.raises(ValueError, match="not both"):
        climb.require_path("airspeed", equal=20.0, upper=25.0)
    with pytest.raises(ValueError, match="give equal, lower or upper"):
        climb.require_path("airspeed")
    with pytest.raises(ValueError, match="lower = 30.0 must be smaller than upper"):
        climb.require_path("airspeed", lower=30.0, upper=20.0)
    with pytest.raises(ValueError, match="needs a label"):
        climb.require_path(_dynamic_pressure, upper=100.0)
    with pytest.raises(ValueError, match="neither a state"):
        climb.require_path("wing_loading", upper=1.0)
    with pytest.raises(ValueError, match="points='tau' takes a state or control"):
        climb.require_path("lift_coefficient", upper=1.0, points="tau")
    with pytest.raises(ValueError, match=r"points='nodes'; choose from \['aircraft', 'tau'\]"):
        climb.require_path("airspeed", upper=30.0, points="nodes")
    with pytest.raises(TypeError, match="a name or rule"):
        climb.require_path(3.0, upper=1.0)
    climb.require_path("lift_coefficient", upper=1.0)
    with pytest.raises(ValueError, match="already has a constraint 'path_lift_coefficient'"):
        climb.require_path("lift_coefficient", upper=0.9)


def test_set_objective_replaces_the_objective():
    problem = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE))
    climb = problem.trajectory.phases["climb"]
    set_objective(problem.model, climb.final("battery_energy_used"), "minimize")
    objectives = list(problem.model.component_data_objects(pyo.Objective, active=True))
    assert len(objectives) == 1
    assert str(pyo.units.get_units(problem.model.objective_physical)) == "J"


# ---------------------------------------------------------------------- acceptable termination
def test_acceptable_termination_is_reported_with_its_residuals(min_time):
    _, optimum = min_time
    assert optimum.results.final_residuals["dual_infeasibility"] < 1e-8
    problem = build_climb_problem(AIRCRAFT, objective="min_time")
    report = problem.solve({"tol": 1e-14, "acceptable_tol": 1e-4, "acceptable_iter": 2})
    assert report.acceptable and not report.optimal
    assert report.results.acceptable and report.results.solution_loaded
    assert report.message.startswith("solved to acceptable level")
    assert "infeasible" not in report.message.replace("primal infeasibility", "").replace(
        "dual infeasibility", "")
    residuals = report.results.final_residuals
    for name, value in residuals.items():
        assert f"{name.replace('_', ' ')} {value:.3e}" in report.message
    # above the optimum's tolerance, below the acceptable one, and the same as measured
    # independently at the loaded point
    assert 1e-9 < max(residuals.values()) < 1e-4
    kkt = kkt_certificate(problem.model, report.results)
    assert residuals["primal_infeasibility"] == pytest.approx(kkt.primal_infeasibility, rel=1e-3)
    assert residuals["dual_infeasibility"] == pytest.approx(kkt.stationarity, rel=1e-3)
    assert report.objective_value == pytest.approx(optimum.objective_value, rel=1e-5)
    status = run_summary(problem.model, report.results)["status"]
    assert status["acceptable"] and not status["optimal"]
    assert status["description"] == report.message
    assert status["final_residuals"] == residuals


# ---------------------------------------------------------------------- control bounds
def test_optimal_bang_bang_throttle_gives_no_control_warning(min_time):
    problem, _ = min_time
    with warnings.catch_warnings():
        warnings.simplefilter("error", ControlBoundWarning)
        result = resimulate(problem.trajectory.phases["climb"])
    assert result.control_bound_excursion["throttle"] < 1e-6


def test_control_leaving_its_bounds_between_nodes_warns():
    """Throttle node values (1, 0.6, 1) in the first element: its Radau polynomial (nodes
    t1, t2, 1) is 1 + 0.4 t1 / ((t2 - t1)(1 - t2)) at the element start, 0.357 above 1."""
    problem = build_climb_problem(AIRCRAFT, config=PhaseConfig(transcription=COARSE))
    climb = problem.trajectory.phases["climb"]
    throttle = np.full((COARSE.nfe, COARSE.ncp), 0.9)
    throttle[0] = (1.0, 0.6, 1.0)
    climb.set_node_values("throttle", throttle)
    t1, t2 = (4 - math.sqrt(6)) / 10, (4 + math.sqrt(6)) / 10
    expected = 0.4 * t1 / ((t2 - t1) * (1 - t2))
    with pytest.warns(ControlBoundWarning) as caught:
        result = resimulate(climb, per_element=True)
    assert result.control_bound_excursion["throttle"] == pytest.approx(expected, rel=1e-9)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1
    assert re.search(rf"climb: .*control 'throttle' leaves its upper bound 1 by {expected:.3g} "
                     r"dimensionless between nodes, worst at t = 0 s \(tau = 0\.0000, element 0\)",
                     messages[0]), messages[0]
    # below 1 % of the throttle's range: measured, not warned about
    throttle[0] = (1.0, 0.99, 1.0)
    climb.set_node_values("throttle", throttle)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ControlBoundWarning)
        small = resimulate(climb, per_element=True).control_bound_excursion["throttle"]
    assert small == pytest.approx(expected / 40, rel=1e-9)
    with pytest.raises(DomainError, match="warn_fraction"):
        resimulate(climb, warn_fraction=0.0)
