"""Staged initialization of a scenario: each stage checks its result and names itself on failure.

1. ``design``: geometry, spar mass and CG, mass balance from the design guess (the baseline).
2. ``polar``: a drag polar of the baseline from numpy VLM solutions of wing and tail (lift slope,
   zero-alpha lift, induced-drag factor) and the viscous strip drag plus the fuselage CD0.
   ``requirements``: the mission's physical requirements against that aircraft (numpy:
   :mod:`uav_pyomo.scenarios.requirements_check`); one not met fails here, naming it.
3. ``polar trajectory``: the same phase and requirements with the polar aircraft and the electric
   chain, solved by IPOPT; its states and controls become the guess. DP: the prescribed path
   trimmed point by point with the polar aircraft (numpy), no optimization. A level leg
   (``min_energy_level``): its trimmed steady point (numpy, no optimization), at the airspeed
   of the leg's bounds with the least polar energy per distance (DP: its held airspeed).
4. ``propulsion``: the electric chain's operating point at every node (numpy).
5. ``aerostructure``: the aerostructure at every node and at the sizing point (numpy, the
   block's own initialization), trimmed to the lift the dynamics needs there.
6. ``nlp``: the full NLP converted to CasADi with its exact derivatives, once: the next stage
   and the final solve share it (:class:`uav_pyomo.solver.FeasibilityProblem`).
7. ``scaling``: scaling factors of the trajectory's variables and equations. The blocks' own
   factors switch IPOPT to user scaling, so the trajectory's must be there before the next stage's
   solve (unscaled, its energies of 1e4-1e5 J made that solve fail on the tests' cruise).
8. ``trimmed flight``: a square solve of all equality constraints with the design, the airspeed
   and flight-path-angle histories and (unless the final altitude fixes it) the duration held:
   alpha, throttle and tail incidence at every node and the sizing point follow (inequalities
   are inactive in this stage only).

Started from a solved scenario (``start``: the same problem and objective at another mesh and
grid; :data:`COARSE_START_STAGES`), stage 1 starts from that optimum's design, stage 3
(``coarse trajectory``) takes its trajectory interpolated to this grid instead of a polar
optimum, and stage 5 its sizing airspeed. The other stages are the same. The start is composed
outside the stages: :func:`uav_pyomo.scenarios.run.initialize` solves the default resolution
first (stage ``coarse solve``) when the options ask for a coarse start.

The full NLP then starts from a point that satisfies every equation, but for a cruise whose
trimmed flight needed more than its energy budget: it is shortened into the budget after the
trimmed-flight solve (:func:`fit_energy_budget`). :func:`save_solution`
and :func:`load_solution` store and restore every variable value (a warm start).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
from pyomo.opt import check_optimal_termination

from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.geometry import mesh_values, panel_geometry
from uav_pyomo.blocks.polar import PolarConfig
from uav_pyomo.blocks.vlm import influence_matrices, solve_vlm_numpy, wake_leg_direction
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.performance import PolarAircraft
from uav_pyomo.dae.simulate import transfer_solution
from uav_pyomo.scenarios.airframe import SIZING

#: Largest constraint violation (unscaled) at which the trimmed flight's solve is accepted when
#: IPOPT stops on a tiny step or at its acceptable level before its 1e-8 tolerance: the stage's
#: point is a start, not an answer. Unscaled, the collocation equations of short elements carry
#: the rounding of their states times the 1 / element-length factor (3e-8 J/s in the energy equations of the last
#: element of the range tests' 30-element cruise: 3.6e4 J, an element of 0.13 % of the phase).
TRIMMED_FLIGHT_TOLERANCE = 1e-6
#: IPOPT iterations the trimmed flight's square solve may take. Where a square solution exists near
#: the held path, the solve is Newton's method and takes 4 to 8 iterations (the scenario tests'
#: climbs and cruises); where it fails, IPOPT enters its restoration phase within 2 iterations and
#: wanders: 200 iterations took 80-130 s (the tests' 10 Wh cruise, wing 2 x 7, when the trajectory
#: was scaled only after this stage) before the stage gave up and kept its start anyway
#: (benchmarks/TUNING.md).
TRIMMED_FLIGHT_MAX_ITERATIONS = 30
#: Smallest group of same-shaped named-Expression entries the scenario's NLP makes a template
#: kernel of (:class:`~uav_pyomo.solver.CasadiNLP`'s ``min_template_size``): every group. An
#: entry left flat is a sub-graph of the design variables inside the rows that read it, and the
#: rows of one flight condition are differentiated as a row template evaluated once per
#: condition: at the default mesh a third of the wing's influence coefficients and all the
#: tail's sat in groups of fewer than the solver's default 32 and were so computed, with their
#: Hessians, once per condition (28 times). As kernels they are computed once and the rows read
#: them as placeholders: the main job's NLP stage 10.4 -> 6.5 CPU s, its Hessian evaluations
#: 4.0 -> 1.0 s, the same optimum to 1e-14 in the same 23 iterations (benchmarks/TUNING.md).
SCENARIO_MIN_TEMPLATE_SIZE = 1
STAGES = ("design", "polar", "requirements", "polar trajectory", "propulsion", "aerostructure", "nlp",
          "scaling", "trimmed flight")
COARSE_START_STAGES = ("coarse solve", "design", "polar", "requirements", "coarse trajectory", "propulsion",
                       "aerostructure", "nlp", "scaling", "trimmed flight")


class InitializationError(RuntimeError):
    """A stage of the initialization failed; ``stage`` names it."""

    def __init__(self, stage: str, message: str):
        super().__init__(f"initialization stage '{stage}' failed: {message}")
        self.stage = stage
        self.message = message


def fit_polar(airframe, altitude_m: float, airspeed_m_s: float) -> PolarConfig:
    """Trimmed drag polar of the airframe's current (rigid) geometry at one flight condition.

    At alpha = 0 and 6 deg the tail incidence that zeroes the pitching moment about the CG is
    found by the secant rule (the moment is nearly linear in it); CL0 and CL_alpha come from the
    trimmed lifts; the drag, induced plus the section polars' profile drag of wing and tail plus
    the fuselage's CD0 (the airframe's drag), is fitted as CD0 + K CL^2 through both points
    (the profile drag grows with lift, so K holds more than the induced drag). A wing-only
    airframe is not trimmed (no pitch model): the wing alone at both alphas.
    """
    from uav_pyomo.scenarios.airframe import profile_drag_numpy, strip_sectional_cl
    from uav_pyomo.blocks.geometry import panel_geometry as geometry_of
    from uav_pyomo.blocks.vlm import rotate_panel_vectors

    aero = airframe.block.aero
    meshes = [mesh_values(aero.component(name)) for name in airframe.surfaces]
    tail = geometry_of(meshes[1]) if airframe.options.tail else None
    state = isa_troposphere(altitude_m)
    rho = float(state.density_kg_m3)
    cg = (pyo.value(airframe.block.mass.cg_x), 0.0, 0.0)
    influence = influence_matrices(meshes, wake_leg_direction("body_fixed", 0.0))

    def solve(alpha, incidence):
        turned = {} if tail is None else {
            key: [None, rotate_panel_vectors(tail[key], incidence=incidence)] for key in ("normals", "bound_vectors")}
        return solve_vlm_numpy(meshes, alpha, airspeed_m_s, rho, wake="body_fixed", moment_reference=cg,
                               influence=influence, **turned)

    def trimmed(alpha):
        if tail is None:
            return solve(alpha, 0.0)
        low, high = 0.0, math.radians(-5.0)
        m_low, m_high = solve(alpha, low)["CM"], solve(alpha, high)["CM"]
        incidence = low - m_low * (high - low) / (m_high - m_low)
        return solve(alpha, incidence)

    alphas = np.radians([0.0, 6.0])
    solutions = [trimmed(a) for a in alphas]
    area = solutions[0]["s_ref"]
    q = 0.5 * rho * airspeed_m_s**2
    q_s = q * area
    cl = np.array([s["lift"] for s in solutions]) / q_s
    reynolds = rho * airspeed_m_s / float(state.dynamic_viscosity_Pa_s)
    config = airframe.config
    geometries = [panel_geometry(mesh) for mesh in meshes]
    polars = [airframe.section_polars[name] for name in airframe.surfaces]
    cd = np.array([(s["drag"] + profile_drag_numpy(polars, geometries, strip_sectional_cl(s, geometries, a, q),
                                                   reynolds, q)) / q_s + config.drag.fuselage_cd0
                   for s, a in zip(solutions, alphas)])
    factor = max((cd[1] - cd[0]) / (cl[1] ** 2 - cl[0] ** 2), 1e-3)
    slope = (cl[1] - cl[0]) / (alphas[1] - alphas[0])
    return PolarConfig(zero_alpha_lift_coefficient=float(np.clip(cl[0], -0.9, 0.9)),
                       lift_curve_slope_per_rad=float(min(slope, 2 * math.pi)),
                       zero_lift_drag_coefficient=float(max(cd[0] - factor * cl[0] ** 2, 1e-3)),
                       induced_drag_factor=float(factor),
                       reference_area_m2=float(area), max_lift_coefficient=2.5)


def _polar_phase(scenario, polar: PolarConfig):
    """The scenario's phase and requirements with the polar aircraft (a TrajectoryProblem)."""
    from uav_pyomo.dae.trajectory import (ClimbRequirement, RangeRequirement, build_climb_problem,
                                          build_range_problem)

    cfg = scenario.config
    mission = cfg.mission
    craft = PolarAircraft(polar=polar, propulsion=scenario.airframe.performance().propulsion,
                          mass_kg=float(pyo.value(scenario.airframe.block.flight_mass)))
    # One degree of margin on alpha: the elastic wing washes out a little lift the rigid polar has.
    limits = scenario.phase.config.limits
    phase_config = replace(scenario.phase.config, limits=replace(
        limits, angle_of_attack_max_deg=limits.angle_of_attack_max_deg - 1.0))
    if scenario.phase_name == "climb":
        start = mission.initial_state
        requirement = ClimbRequirement(
            initial_altitude_m=start.altitude_m, final_altitude_m=mission.climb.target_altitude_m,
            initial_airspeed_m_s=start.airspeed_m_per_s, final_airspeed_m_s=start.airspeed_m_per_s,
            initial_flight_path_angle_deg=start.flight_path_angle_deg, final_flight_path_angle_deg=0.0)
        objective = "min_time" if scenario.objective == "min_time" else "min_energy"
        problem = build_climb_problem(craft, requirement, objective, phase_config)
        phase = problem.trajectory.phases["climb"]
    else:
        requirement = RangeRequirement(
            initial_altitude_m=mission.cruise.altitude_m,
            energy_budget_kJ=scenario.energy_budget_J() / 1e3,
            initial_airspeed_m_s=mission.baseline_trajectory.cruise_airspeed_m_per_s,
            descent_final_altitude_m=None)
        problem = build_range_problem(craft, requirement, cruise_config=phase_config)
        phase = problem.trajectory.phases["cruise"]
        if scenario.free_altitude:
            _free_altitude(phase)
    # the same steady end as the scenario (its steady start comes with the phase configuration)
    phase.require_steady_final(scenario.steady_final_states())
    if scenario.problem == "DP":
        _hold_path(phase, scenario.phase)
        _trim_path(phase, craft)
        budget = phase.final("battery_energy_used").ub
        if scenario.phase_name == "cruise" and budget is not None:
            # the cruise lasts until the budget is used: scale the duration, trim again
            used = phase.values("battery_energy_used")[-1]
            phase.block.duration.set_value(pyo.value(phase.block.duration) * budget / used)
            _hold_path(phase, scenario.phase)
            _trim_path(phase, craft)
    return problem, phase


def _free_altitude(phase) -> None:
    """Release the level cruise of :func:`~uav_pyomo.dae.trajectory.build_range_problem`: the
    flight-path angle free but at the start (level there, as the scenario's cruise)."""
    gamma = phase.state("flight_path_angle")
    for t in phase.block.tau:
        if t != phase.block.tau.first():
            gamma[t].unfix()


def _hold_path(phase, target) -> None:
    """Fix the polar phase's airspeed and flight-path angle to the target's prescribed path and
    guess duration, distance and altitude by integrating that path (trapezoidal rule in tau)."""
    from scipy.integrate import cumulative_trapezoid

    tau = phase.tau_values()
    speed, gamma = target.values("airspeed"), target.values("flight_path_angle")
    for name, values in (("airspeed", speed), ("flight_path_angle", gamma)):
        phase.set_profile(name, values)
        for t in phase.block.tau:
            phase.state(name)[t].fix()
    climb = cumulative_trapezoid(speed * np.sin(gamma), tau, initial=0.0)
    run = cumulative_trapezoid(speed * np.cos(gamma), tau, initial=0.0)
    b = phase.block
    if phase.final("altitude").fixed and climb[-1] > 0.0:
        start = phase.values("altitude")[0]
        b.duration.set_value((pyo.value(phase.final("altitude")) - start) / climb[-1])
        phase.set_profile("altitude", start + climb * pyo.value(b.duration))
    phase.set_profile("distance", phase.values("distance")[0] + run * pyo.value(b.duration))


def _trim_path(phase, craft) -> None:
    """Alpha and throttle that fly the phase's current path point by point (numpy, the polar
    aircraft's twin), and the battery energy they use: the equations of motion with the path's
    rates, ``L + T sin a = m (g cos gamma + V dgamma/dt)``, ``T cos a - D = m (g sin gamma +
    dV/dt)``."""
    from scipy.integrate import cumulative_trapezoid
    from scipy.optimize import fsolve

    g = STANDARD_GRAVITY_M_PER_S2
    tau = phase.tau_values()
    duration = pyo.value(phase.block.duration)
    altitude, speed, gamma = (phase.values(n) for n in ("altitude", "airspeed", "flight_path_angle"))
    speed_rate = np.gradient(speed, tau) / duration
    gamma_rate = np.gradient(gamma, tau) / duration
    alpha, throttle, power = np.empty_like(tau), np.empty_like(tau), np.empty_like(tau)
    guess = np.array([0.05, 0.4])
    for k in range(tau.size):
        def residual(z, k=k):
            f = craft.numpy_forces(altitude[k], speed[k], z[0], z[1])
            weight = f.mass_kg * g
            return [(f.lift_N + f.thrust_N * np.sin(z[0])) / weight - np.cos(gamma[k])
                    - speed[k] * gamma_rate[k] / g,
                    (f.thrust_N * np.cos(z[0]) - f.drag_N) / weight - np.sin(gamma[k]) - speed_rate[k] / g]

        guess = fsolve(residual, guess, xtol=1e-10)
        alpha[k], throttle[k] = guess
        power[k] = craft.numpy_forces(altitude[k], speed[k], guess[0], guess[1]).battery_power_W
    phase.set_profile("angle_of_attack", alpha)
    phase.set_profile("throttle", np.clip(throttle, 0.0, 1.0))
    phase.set_profile("battery_energy_used", cumulative_trapezoid(power, tau, initial=0.0) * duration)
    phase.initialize_aircraft()


#: Called when a stage ends, with its name and its seconds (e.g. to print a progress line).
StageLog = Callable[[str, float], None]


def run_stage(name: str, timings: dict, function, log: StageLog | None = None):
    start = time.perf_counter()
    try:
        result = function()
    except InitializationError:
        raise
    except Exception as err:  # a stage's own numerical failure: name the stage
        raise InitializationError(name, f"{type(err).__name__}: {err}") from err
    seconds = time.perf_counter() - start
    timings[stage_timing_key(name)] = seconds
    if log is not None:
        log(name, seconds)
    return result


def stage_timing_key(name: str) -> str:
    """The key of stage ``name``'s seconds in a scenario's timings (``initialization_<name>``)."""
    return f"initialization_{name.replace(' ', '_')}"


def _check_requirements(scenario, polar: PolarConfig) -> None:
    """Stage ``requirements``: raise :class:`InitializationError` naming every physical
    requirement of the mission the aircraft cannot meet
    (:func:`~uav_pyomo.scenarios.requirements_check.check_requirements`)."""
    from uav_pyomo.scenarios.requirements_check import check_requirements

    airframe = scenario.airframe
    findings = check_requirements(scenario.config, polar, float(pyo.value(airframe.block.flight_mass)),
                                  scenario.problem, scenario.objective, airframe.performance().propulsion,
                                  level_leg=scenario.leg)
    raise_unmet_requirements("requirements", findings)


def raise_unmet_requirements(stage: str, findings) -> None:
    """Raise :class:`InitializationError` for ``stage`` with the message of every finding
    (:class:`~uav_pyomo.scenarios.requirements_check.Finding`) that is not met, if any."""
    unmet = [finding.message for finding in findings if not finding.met]
    if unmet:
        raise InitializationError(stage, "; ".join(unmet))


#: Airspeeds sampled within a level leg's bounds for its guess (:func:`level_leg_guess`).
LEG_AIRSPEED_SAMPLES = 21
#: Starts (alpha rad, throttle) of the level leg's trim, tried in turn until one gives a trim
#: within the throttle's range (the electric chain's equations have roots beyond full throttle).
LEG_TRIM_STARTS = ((0.05, 0.3), (0.05, 0.1), (0.1, 0.6), (0.0, 0.05))


def level_leg_guess(scenario, polar: PolarConfig) -> None:
    """The level leg flown at one trimmed steady point of the polar aircraft: the airspeed of
    the leg's bounds with the least battery energy per distance ``P / V`` (DP: its held airspeed),
    alpha and throttle of steady level flight there, the duration ``D / V`` (or the leg's fixed
    duration ``T``, the distance ``V T``), distance and energy growing linearly."""
    from uav_pyomo.dae.trajectory import trim_level_flight

    leg, phase = scenario.leg, scenario.phase
    craft = PolarAircraft(polar=polar, propulsion=scenario.airframe.performance().propulsion,
                          mass_kg=float(pyo.value(scenario.airframe.block.flight_mass)))
    held = phase.initial("airspeed")
    speeds = [pyo.value(held)] if held.fixed else \
        np.linspace(leg.airspeed_min_m_s, leg.airspeed_max_m_s, LEG_AIRSPEED_SAMPLES)
    points = []
    for speed in speeds:
        for start in LEG_TRIM_STARTS:
            with warnings.catch_warnings():  # a start that finds no trim is told apart below
                warnings.simplefilter("ignore", RuntimeWarning)
                alpha, throttle = trim_level_flight(craft, leg.altitude_m, float(speed), start)
            f = craft.numpy_forces(leg.altitude_m, float(speed), alpha, throttle)
            weight = f.mass_kg * STANDARD_GRAVITY_M_PER_S2
            balance = max(abs(f.lift_N + f.thrust_N * math.sin(alpha) - weight),
                          abs(f.thrust_N * math.cos(alpha) - f.drag_N)) / weight
            if balance <= 1e-6 and 0.0 <= throttle <= 1.0:
                power = float(f.battery_power_W)
                points.append((power / speed, float(speed), alpha, throttle, power))
                break
    if not points:
        raise InitializationError("polar trajectory", f"the polar aircraft has no steady level flight at "
                                  f"{leg.altitude_m:g} m between {speeds[0]:g} and {speeds[-1]:g} m/s")
    _, speed, alpha, throttle, power = min(points)
    tau = phase.tau_values()
    duration = leg.distance_m / speed if leg.duration_s is None else leg.duration_s
    phase.block.duration.set_value(duration)
    ones = np.ones_like(tau)
    for name, values in (("airspeed", speed * ones), ("flight_path_angle", 0.0 * ones),
                         ("altitude", leg.altitude_m * ones),
                         ("distance", pyo.value(phase.initial("distance")) + speed * duration * tau),
                         ("battery_energy_used", power * duration * tau), ("angle_of_attack", alpha * ones),
                         ("throttle", throttle * ones)):
        phase.set_profile(name, values)


def _solve_polar_trajectory(scenario, polar):
    if scenario.leg is not None:
        level_leg_guess(scenario, polar)
        return None
    problem, phase = _polar_phase(scenario, polar)
    if scenario.problem == "DP":
        # The path is prescribed: the trimmed polar path is the guess, nothing to optimise.
        transfer_solution(phase, scenario.phase)
        return None
    guess = [(var, var.value) for var in problem.model.component_data_objects(pyo.Var)]
    report = problem.solve()
    if not usable_polar_solution(report):
        # IPOPT's adaptive barrier update has diverged from a start a step from the optimum (the
        # DTP range on a 3 x 9 wing, 30 elements: within 5e-2 of feasibility at iteration 9, then
        # dual infeasibility 1e21); the monotone update reaches it (133 iterations)
        for var, value in guess:
            var.set_value(value, skip_validation=True)
        first = report.results.solver.termination_condition
        report = problem.solve(options={"mu_strategy": "monotone"})
        if usable_polar_solution(report):
            scenario.initialization_notes.append(
                f"polar trajectory: IPOPT's adaptive barrier update ended with {first}; solved with the "
                "monotone update")
    if not usable_polar_solution(report):
        raise InitializationError("polar trajectory", report.message)
    transfer_solution(phase, scenario.phase)
    return report


def usable_polar_solution(report) -> bool:
    """Optimal, or IPOPT's "solved to acceptable level" (TerminationCondition.feasible): a good
    enough guess (the report has loaded its final point)."""
    return report.optimal or report.results.solver.termination_condition == pyo.TerminationCondition.feasible


def _trimmed_flight(scenario) -> None:
    """Square solve of the equalities with design, V(t), gamma(t) and the duration held.

    With V(t) and gamma(t) held, the kinematics fix the altitude history: a fixed final altitude
    (the climb) or distance (the level leg) then determines the duration, which stays free;
    otherwise (the range cruise) the duration is held too. The solve works on the shared full NLP (``scenario.nlp``) with those
    variables held and every inequality relaxed; the model itself is not changed.
    """
    from uav_pyomo.solver import FeasibilityProblem

    phase = scenario.phase
    hold = [var for _, var, _ in scenario.airframe.design_variables()]
    # A steady end (d state / dtau = 0 at tau = 1) is one more equation of the last element's
    # polynomial: its second-to-last point is left free for it (square again).
    points = list(phase.block.tau)
    released = {name: {points[-2]} for name in scenario.steady_final_states()}
    if scenario.model.component("level_leg_same_airspeed") is not None:
        # its final airspeed equals the initial one by one more equation: free for it
        released["airspeed"] = released.get("airspeed", set()) | {points[-1]}
    for name in ("airspeed", "flight_path_angle"):
        hold.extend(phase.state(name)[t] for t in phase.block.tau if t not in released.get(name, ()))
    aero = scenario.airframe.block.aero
    if scenario.airframe.options.sizing:
        hold.append(aero.vlm.airspeed[SIZING])
    # a fixed final altitude (the climb) or distance (the level leg) sets the duration
    duration_held = not (phase.final("altitude").fixed or phase.final("distance").fixed)
    if duration_held:
        hold.append(phase.block.duration)
    # The controls follow the held path whatever it takes; the full NLP brings them back within
    # their bounds (the polar path may need more throttle or alpha than the full aircraft has).
    controls = [phase.block.throttle, phase.block.angle_of_attack, aero.vlm.alpha]
    if scenario.airframe.options.tail:
        controls.append(aero.tail_incidence)
    relax = [var for control in controls for var in control.values()]
    relax.append(phase.final("battery_energy_used"))
    square = FeasibilityProblem(scenario.nlp, hold=hold, relax=relax)
    _solve_trimmed_flight(scenario, square)
    if duration_held:
        fit_energy_budget(phase, scenario.energy_budget_J())


def _trimmed_flight_or_keep(scenario) -> None:
    """The trimmed-flight stage; when its square solve fails, the point of the stages before it
    is kept and the reason is noted (``scenario.initialization_notes``, reported in the summary).

    The stage only makes a held guess path consistent with the full aircraft. A path that the
    full aircraft cannot follow exactly (the polar model's minimum-time climb rides the power
    limit; the full aircraft's profile drag is higher near stall) has no square solution, yet the
    full NLP, which may change the path, converges from the aerostructure stage's point: it, and
    its certificate, decide.
    """
    nlp = scenario.nlp
    before = nlp.initial_point()
    try:
        _trimmed_flight(scenario)
    except InitializationError as err:
        for var, value in zip(nlp.variables, before):
            var.set_value(float(value), skip_validation=True)
        scenario.initialization_notes.append(
            f"trimmed flight skipped (the solve started from the aerostructure stage's point): {err.message}")


def _solve_trimmed_flight(scenario, square) -> None:
    from uav_pyomo.solver import constraint_violations, solve

    results = solve(scenario.model, nlp=square,
                    options={"tol": 1e-8, "max_iter": TRIMMED_FLIGHT_MAX_ITERATIONS, "bound_push": 1e-8})
    if check_optimal_termination(results):
        return
    for var, value in results.final_point.items():
        var.set_value(value, skip_validation=True)
    # Converged to rounding: the tiny steps cannot reduce the residual further (minStepLength),
    # or IPOPT stopped at its acceptable level (feasible; seen on the published mesh's cruise
    # started from the coarse optimum) with the equations within the stage's tolerance.
    if (results.solver.termination_condition in (pyo.TerminationCondition.minStepLength,
                                                  pyo.TerminationCondition.feasible)
            and results.constraint_violation <= TRIMMED_FLIGHT_TOLERANCE):
        return
    # the square system's rows: the equalities (its inequalities are relaxed)
    worst = constraint_violations(scenario.model, top=10**9, tol=1e-6)
    worst = worst[(worst["kind"] == "constraint") & (worst["lower"] == worst["upper"])].head(5)
    raise InitializationError("trimmed flight", f"IPOPT ended with {results.solver.termination_condition}; "
                              f"largest equality violations:\n{worst[['component', 'violation']].to_string()}")


#: Share of the energy budget a held-duration start is shortened to when it needs more (below).
BUDGET_START_FRACTION = 0.995


def fit_energy_budget(phase, budget: float | None = None) -> bool:
    """Shorten a held-duration phase whose trimmed flight needs more than its energy budget
    (``budget``, J; None: the upper bound of the phase's final energy, if any).

    The finer aircraft of a coarse start (or the full aircraft after the polar one) has more
    drag than the guess it flies, so the guessed cruise can end past the budget (1 % at the
    published mesh); IPOPT would start by pushing the final energy into its bound and spreading
    that defect over the trajectory. With V(tau) and gamma(tau) held, energy and distance are
    integrals of the same per-node rates over the duration: scaled by ``k`` with it, they end
    at :data:`BUDGET_START_FRACTION` of the budget (the altitude's change, an integral too, with
    them). The airspeed and flight-path-angle
    equations are then off by (1 - k) times their rates, small in a cruise (its transients at
    the ends), which the full NLP absorbs. They are not re-solved with V(tau) and gamma(tau)
    held: the range tests' shortened cruise (wing 3 x 9 started from 2 x 7) has no trimmed
    flight along its held path (IPOPT: locally infeasible). Returns whether the phase changed.
    """
    b = phase.block
    final_energy = phase.final("battery_energy_used")
    budget = final_energy.ub if budget is None else budget
    used = final_energy.value
    if budget is None or used is None or used <= budget:
        return False
    k = BUDGET_START_FRACTION * budget / used
    b.duration.set_value(k * b.duration.value)
    for name in ("distance", "altitude", "battery_energy_used"):
        state, rate = phase.state(name), b.component(f"d_{name}")
        start = pyo.value(phase.initial(name))
        for t in b.tau:
            if not state[t].fixed:
                state[t].set_value(start + k * (state[t].value - start), skip_validation=True)
            if t in rate and rate[t].value is not None:
                rate[t].set_value(k * rate[t].value)
    return True


def _scale_trajectory(scenario) -> None:
    """Scaling factors of the phase's states, controls, ODEs and collocation equations (from the
    trajectory stage's point, before the trimmed flight's solve): the blocks bring their own scaling factors, which switches IPOPT to user
    scaling, so the trajectory's (a 5e4 m range, a 3.6e5 J energy) must be given too. The
    objective keeps its physical size, so that IPOPT's tolerance on the scaled stationarity is
    also tight in physical terms (the independent KKT certificate checks it unscaled)."""
    scenario.phase.set_scaling(equations=True)


def _copy_design(source, target) -> None:
    """The values of ``source``'s design variables (an Airframe) set on ``target``'s, by name,
    within the target's bounds (IPOPT's optimum may sit up to its bound relaxation outside)."""
    values = {name: var.value for name, var, _ in source.design_variables()}
    for name, var, _ in target.design_variables():
        low, high = var.bounds
        var.set_value(min(max(values[name], -math.inf if low is None else low),
                          math.inf if high is None else high))


def initialize_scenario(scenario, start=None, log: StageLog | None = None,
                        adjust_guess: Callable[[object], None] | None = None) -> dict:
    """Run the stages on a built scenario; returns the seconds per stage, their sum
    (``initialization``) and the ``nlp`` stage's split (``nlp_conversion``, ``nlp_derivatives``).
    Leaves the converted NLP in ``scenario.nlp``.

    ``start``: a solved scenario of the same problem and objective (any mesh and grid) whose
    design, trajectory and sizing airspeed are the guess (composed outside, e.g. by
    :func:`uav_pyomo.scenarios.run.initialize`); None: the polar aircraft's trajectory.
    ``log(stage, seconds)`` is called as each stage ends. ``adjust_guess(scenario)``, if given,
    may change the design and trajectory guess after the trajectory stage (``polar trajectory``
    or ``coarse trajectory``); the later stages make the point consistent again (e.g.
    ``benchmarks/bench_robustness.py`` perturbs it).
    """
    from uav_pyomo.solver import CasadiNLP

    timings: dict[str, float] = {}
    airframe = scenario.airframe
    mission = scenario.config.mission
    if start is not None:
        _copy_design(start.airframe, airframe)
        scenario.coarse_objective = start.objective_value()
    run_stage("design", timings, airframe.initialize_design, log)
    if scenario.phase_name == "climb":
        altitude = 0.5 * (mission.initial_state.altitude_m + mission.climb.target_altitude_m)
        speed = mission.initial_state.airspeed_m_per_s
    elif scenario.leg is not None:
        leg = scenario.leg
        altitude, speed = leg.altitude_m, 0.5 * (leg.airspeed_min_m_s + leg.airspeed_max_m_s)
    else:
        altitude, speed = mission.cruise.altitude_m, mission.baseline_trajectory.cruise_airspeed_m_per_s
    polar = run_stage("polar", timings, lambda: fit_polar(airframe, altitude, speed), log)
    scenario.polar = polar
    run_stage("requirements", timings, lambda: _check_requirements(scenario, polar), log)
    if start is None:
        run_stage("polar trajectory", timings, lambda: _solve_polar_trajectory(scenario, polar), log)
    else:
        run_stage("coarse trajectory", timings,
               lambda: transfer_solution(start.phase, scenario.phase), log)
    if adjust_guess is not None:
        run_stage("adjusted guess", timings, lambda: adjust_guess(scenario), log)
    run_stage("propulsion", timings, scenario.phase.initialize_aircraft, log)

    def aerostructure():
        airframe.copy_flight_conditions()
        if start is not None and airframe.options.sizing:
            airframe.set_sizing_airspeed(pyo.value(start.airframe.block.aero.vlm.airspeed[SIZING]))
        airframe.initialize_aerostructure()

    run_stage("aerostructure", timings, aerostructure, log)
    nlp_log = None if log is None else (lambda step, seconds: log(f"nlp {step}", seconds))
    scenario.nlp = run_stage("nlp", timings, lambda: CasadiNLP(
        scenario.model, min_template_size=SCENARIO_MIN_TEMPLATE_SIZE, log=nlp_log), log)
    run_stage("scaling", timings, lambda: _scale_trajectory(scenario), log)
    run_stage("trimmed flight", timings, lambda: _trimmed_flight_or_keep(scenario), log)
    timings["initialization"] = sum(timings.values())
    # the split of the nlp stage (the final solve reuses that NLP: it reports no conversion)
    timings["nlp_conversion"] = scenario.nlp.times.conversion
    timings["nlp_derivatives"] = scenario.nlp.times.derivatives
    return timings


def solution_values(model: pyo.Block) -> dict:
    """Every variable value of ``model`` by name, in the form :func:`save_solution` writes
    (``{"model": name, "values": {variable name: value}}``)."""
    values = {var.name: var.value for var in model.component_data_objects(pyo.Var, descend_into=True)}
    return {"model": model.name, "values": values}


def save_solution(model: pyo.Block, path: str | Path) -> Path:
    """Write every variable value of ``model`` to a JSON file (a warm start for the same model)."""
    path = Path(path)
    path.write_text(json.dumps(solution_values(model)))
    return path


def load_solution(model: pyo.Block, path: str | Path) -> int:
    """Set the values saved by :func:`save_solution`; returns how many were set.

    Raises ``ValueError`` when the file belongs to a differently named model or names a variable
    the model does not have (a different problem, mesh or grid).
    """
    data = json.loads(Path(path).read_text())
    if data.get("model") != model.name:
        raise ValueError(f"{path}: saved for model {data.get('model')!r}, not {model.name!r}")
    count = 0
    for name, value in data["values"].items():
        var = model.find_component(name)
        if var is None:
            raise ValueError(f"{path}: variable {name} is not in model {model.name!r} "
                             "(another mesh, grid or problem)")
        if value is not None:
            var.set_value(value, skip_validation=True)
            count += 1
    return count
