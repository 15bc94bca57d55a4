"""Phases linked into a trajectory, boundary conditions, objectives and ready-made problems.

:class:`Trajectory` adds named phases to a model and links them by state continuity.
:func:`set_objective` states a problem's objective and :meth:`TrajectoryProblem.assemble` makes
a problem of any trajectory (README, "Your own trajectory problem").
:func:`build_climb_problem` (minimum time or minimum battery energy to climb to a target altitude,
with target airspeed and flight-path angle if given) and :func:`build_range_problem` (maximum range
of a level cruise, optionally followed by a glide descent, on a battery energy budget) pose the
trajectory problems of the project with any aircraft model that satisfies the performance interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from pyomo.opt import check_optimal_termination

from uav_pyomo.blocks.block_tools import require_in_range, require_ordered
from uav_pyomo.dae.dynamics import MASS_STATE, STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.performance import has_numpy_forces
from uav_pyomo.dae.phase import Phase, PhaseConfig
from uav_pyomo.dae.transcription import TranscriptionConfig

OBJECTIVES = ("min_time", "min_energy", "max_range")
#: Names of the model components :func:`set_objective` declares: the objective in its physical
#: units (a named Expression) and the Objective IPOPT sees.
OBJECTIVE_EXPRESSION, OBJECTIVE_COMPONENT = "objective_physical", "objective"
_SENSES = {"minimize": pyo.minimize, "maximize": pyo.maximize}
# Adaptive barrier updates halve the iteration count on these problems (measured: 19-23 vs 30-69).
DEFAULT_IPOPT_OPTIONS = {"tol": 1e-9, "mu_strategy": "adaptive", "bound_relax_factor": 0.0}


class Trajectory:
    """Named phases on one model, linked in order by state continuity."""

    def __init__(self, model: pyo.Block, aircraft):
        self.model = model
        self.aircraft = aircraft
        self.phases: dict[str, Phase] = {}

    def add_phase(self, name: str, config: PhaseConfig | None = None) -> Phase:
        """Add a phase on a new block ``model.<name>`` (the phase is discretised at once)."""
        if self.model.component(name) is not None:
            raise ValueError(f"phase name {name!r} is already used in the model")
        self.model.add_component(name, pyo.Block())
        phase = Phase(self.model.component(name), self.aircraft, config)
        self.phases[name] = phase
        return phase

    def link(self, first: str, second: str, states=None) -> None:
        """Continuity of ``states`` (default: every state of the phases) from the end of phase
        ``first`` to the start of ``second``."""
        a, b = self.phases[first], self.phases[second]
        states = a.state_names if states is None else states
        self.model.add_component(f"{first}_to_{second}_continuity", pyo.Constraint(
            list(states), rule=lambda _, s: b.initial(s) == a.final(s),
            doc=f"states continuous from the end of {first} to the start of {second}"))

    def total_duration(self):
        return sum(phase.block.duration for phase in self.phases.values())

    @property
    def last(self) -> Phase:
        return list(self.phases.values())[-1]

    @property
    def first(self) -> Phase:
        return list(self.phases.values())[0]


def set_objective(model: pyo.Block, expr, sense: str = "minimize", doc: str | None = None) -> None:
    """State the objective of a trajectory problem on ``model`` (replacing any set before).

    Declares ``model.objective_physical`` (:data:`OBJECTIVE_EXPRESSION`), a named Expression of
    ``expr`` in its physical units, which :meth:`TrajectoryProblem.objective_value` and the
    results report, and ``model.objective`` (:data:`OBJECTIVE_COMPONENT`), the Objective on it.

    Parameters
    ----------
    model : pyomo Block
        The trajectory's model, with no other active Objective.
    expr : pyomo expression
        The objective, e.g. ``phase.block.duration``, ``phase.final("battery_energy_used")`` or
        any expression of the model's Vars, in SI units.
    sense : {"minimize", "maximize"}
    doc : str, optional
        Description of the objective (default: its units).
    """
    if sense not in _SENSES:
        raise ValueError(f"sense = {sense!r} is not one of {tuple(_SENSES)}")
    for name in (OBJECTIVE_COMPONENT, OBJECTIVE_EXPRESSION):
        if model.component(name) is not None:
            model.del_component(name)
    others = [obj.name for obj in model.component_data_objects(pyo.Objective, active=True)]
    if others:
        raise ValueError(f"model {model.name!r} already has the active objective(s) {others}: "
                         "deactivate them (IPOPT takes one objective)")
    model.add_component(OBJECTIVE_EXPRESSION, pyo.Expression(
        expr=expr, doc=doc or f"objective in {pyo.units.get_units(expr)}"))
    model.add_component(OBJECTIVE_COMPONENT, pyo.Objective(
        expr=model.component(OBJECTIVE_EXPRESSION), sense=_SENSES[sense]))


@dataclass
class SolveReport:
    """Outcome of :meth:`TrajectoryProblem.solve`.

    ``optimal`` is True on IPOPT's optimal termination. ``acceptable`` is True when IPOPT stopped
    at its acceptable level instead (its point is loaded and ``objective_value`` is its
    objective; ``message`` says "solved to acceptable level" with IPOPT's final primal, dual
    and complementarity residuals, ``results.final_residuals``). Otherwise the model holds
    IPOPT's last iterate and ``message`` names the most violated constraints and bounds.
    """

    results: object
    optimal: bool
    objective_value: float
    message: str
    acceptable: bool = False


@dataclass
class TrajectoryProblem:
    """A trajectory problem on its own model.

    The ready-made problems (:func:`build_climb_problem`, :func:`build_range_problem`) return
    one; :meth:`assemble` makes one of any :class:`Trajectory` and objective expression.

    Attributes
    ----------
    trajectory : Trajectory
        Its model must hold the objective :func:`set_objective` declares (``objective_physical``).
    objective : str
        Name of the objective: one of ``OBJECTIVES`` for the ready-made problems, any name for
        one of your own.
    rebuild : callable or None
        ``rebuild(nfe_factor)`` poses the same problem with every phase's nfe multiplied (used
        by :func:`~uav_pyomo.dae.simulate.refine_grid` only); None: no refinement.
    """

    trajectory: Trajectory
    objective: str
    rebuild: Callable[[int], "TrajectoryProblem"] | None = None

    def __post_init__(self):
        if not isinstance(self.model.component(OBJECTIVE_EXPRESSION), pyo.Expression):
            raise ValueError(f"model {self.model.name!r} has no {OBJECTIVE_EXPRESSION!r} "
                             "Expression: state the objective with set_objective(model, expr, "
                             "sense) or use TrajectoryProblem.assemble")

    @classmethod
    def assemble(cls, trajectory: Trajectory, objective_expr, sense: str = "minimize",
                 name: str = "custom",
                 rebuild: Callable[[int], "TrajectoryProblem"] | None = None) -> "TrajectoryProblem":
        """A problem of your own: ``trajectory`` (phases added, linked, bounded and initialised)
        with the objective ``objective_expr`` (SI units) minimised or maximised (``sense``);
        see :func:`set_objective` and the class attributes for ``name`` and ``rebuild``."""
        set_objective(trajectory.model, objective_expr, sense)
        return cls(trajectory, name, rebuild)

    @property
    def model(self) -> pyo.ConcreteModel:
        return self.trajectory.model

    def objective_value(self) -> float:
        """Objective in its SI units (s, J or m for the ready-made problems)."""
        return float(pyo.value(self.model.component(OBJECTIVE_EXPRESSION)))

    def summary(self) -> str:
        """What the problem is, as built: the objective and, per phase, its grid and duration
        bounds, every boundary condition (:meth:`Phase.boundary_requirements`) and every path
        limit with its value and unit (:meth:`Phase.path_limits`, the defaults of
        :class:`PathLimits` included)."""
        objective = self.model.component(OBJECTIVE_COMPONENT)
        sense = "minimize" if objective.sense == pyo.minimize else "maximize"
        units = pyo.units.get_units(self.model.component(OBJECTIVE_EXPRESSION))
        lines = [f"trajectory problem {self.model.name!r}: {sense} {self.objective} ({units})"]
        for name, phase in self.trajectory.phases.items():
            grid, duration = phase.grid, phase.block.duration
            lines.append(f"phase {name!r}: {grid.nfe} elements x {grid.ncp} collocation points, "
                         f"duration in [{duration.lb:g}, {duration.ub:g}] s")
            requirements = phase.boundary_requirements()
            lines.append("  boundary conditions:")
            lines += [f"    {row.end} {row.quantity} {row.requirement}"
                      for row in requirements.itertuples()] or ["    none"]
            lines.append("  path limits (at every point):")
            lines += [f"    {_limit_text(row)}" for row in phase.path_limits().itertuples()]
        links = [c.doc for c in self.model.component_objects(pyo.Constraint, descend_into=False)
                 if c.local_name.endswith("_continuity") and c.active]
        lines += [f"link: {doc}" for doc in links]
        return "\n".join(lines)

    def solve(self, options: dict | None = None, tee: bool = False) -> SolveReport:
        """Solve with IPOPT; a failed solve returns a report naming the violated constraints, an
        acceptable one the residuals IPOPT stopped at."""
        from uav_pyomo.solver import solve, termination_text

        results = solve(self.model, tee=tee, options={**DEFAULT_IPOPT_OPTIONS, **(options or {})})
        if check_optimal_termination(results):
            return SolveReport(results, True, self.objective_value(), "optimal")
        if results.acceptable:
            return SolveReport(results, False, self.objective_value(), termination_text(results),
                               acceptable=True)
        for var, value in results.final_point.items():
            var.set_value(value, skip_validation=True)
        message = infeasibility_report(self.model, results)
        limiting = [f"  {var.name} = {var.value:.6g} at its {side} bound"
                    for phase in self.trajectory.phases.values()
                    for var in [phase.block.duration] + [phase.final(n) for n in phase.state_names]
                    for side, bound in (("lower", var.lb), ("upper", var.ub))
                    if not var.fixed and bound is not None and var.value is not None
                    and abs(var.value - bound) <= 1e-6 * max(1.0, abs(bound))]
        if limiting:
            message += "\nRequirements or limits held at their bound there:\n" + "\n".join(limiting)
        return SolveReport(results, False, math.nan, message)


def infeasibility_report(model: pyo.Block, results, count: int = 5, tol: float = 1e-6) -> str:
    """How IPOPT ended (:func:`~uav_pyomo.solver.termination_text`, with its final residuals)
    and the ``count`` most violated constraints and bounds at the current point (beyond
    ``tol``). "Probably infeasible" only when IPOPT says so (it converged to a point of least
    infeasibility); any other failure names whether its last point is feasible."""
    from uav_pyomo.solver import constraint_violations, termination_text

    table = constraint_violations(model, top=count, tol=tol)
    if results.solver.termination_condition == pyo.TerminationCondition.infeasible:
        verdict = "the problem is probably infeasible."
    elif len(table):
        verdict = ("its last point is infeasible: the problem may be infeasible, or IPOPT needs "
                   "more iterations or a better start.")
    else:
        verdict = (f"its last point is feasible (no violation above {tol:g}) but not optimal: "
                   "IPOPT needs more iterations or other options.")
    lines = [f"{termination_text(results)}; {verdict}"]
    if len(table):
        lines.append("Most violated constraints and bounds at IPOPT's last point:")
        lines += [
            f"  {row.component} ({row.doc}): value {row.value:.6g} outside "
            f"[{_bound_text(row.lower, -math.inf)}, {_bound_text(row.upper, math.inf)}]"
            for row in table.itertuples()
        ]
    return "\n".join(lines)


def _bound_text(bound, missing: float) -> str:
    return f"{missing if bound is None or pd.isna(bound) else bound:.6g}"


def _limit_text(row) -> str:
    """``lower <= limit <= upper unit (source)`` of a row of :meth:`Phase.path_limits`."""
    if pd.isna(row.lower):
        bounds = f"{row.limit} <= {row.upper:g}"
    elif pd.isna(row.upper):
        bounds = f"{row.limit} >= {row.lower:g}"
    else:
        bounds = f"{row.lower:g} <= {row.limit} <= {row.upper:g}"
    unit = "" if row.unit == "-" else f" {row.unit}"
    return f"{bounds}{unit}  ({row.source})"


# ---------------------------------------------------------------------- requirements
@dataclass(frozen=True)
class ClimbRequirement:
    """Boundary conditions of a climb.

    Angles are in degrees here, at the user interface (the ``_deg`` fields, as in
    :class:`~uav_pyomo.dae.phase.PathLimits`); the model's Vars, :meth:`Phase.fix_final` and
    :meth:`Phase.require_final` take radians.

    Attributes
    ----------
    initial_altitude_m, final_altitude_m : float
        Start and target altitude (m), final > initial.
    initial_airspeed_m_s : float
        Start airspeed (m/s), > 0.
    final_airspeed_m_s : float or None
        Target airspeed (m/s) or None (free).
    initial_flight_path_angle_deg : float
        Start flight-path angle in degrees, within [-89, 89].
    final_flight_path_angle_deg : float or None
        Target flight-path angle in degrees, within [-89, 89], or None (free).
    energy_budget_kJ : float or None
        Battery energy available for the climb (kJ), > 0, or None (no limit).
    """

    initial_altitude_m: float = 0.0
    final_altitude_m: float = 100.0
    initial_airspeed_m_s: float = 15.0
    final_airspeed_m_s: float | None = 15.0
    initial_flight_path_angle_deg: float = 0.0
    final_flight_path_angle_deg: float | None = 0.0
    energy_budget_kJ: float | None = None

    def __post_init__(self):
        require_ordered("initial_altitude_m", self.initial_altitude_m,
                        "final_altitude_m", self.final_altitude_m)
        require_in_range("initial_airspeed_m_s", self.initial_airspeed_m_s, 0.0, low_open=True)
        if self.final_airspeed_m_s is not None:
            require_in_range("final_airspeed_m_s", self.final_airspeed_m_s, 0.0, low_open=True)
        require_in_range("initial_flight_path_angle_deg", self.initial_flight_path_angle_deg,
                         -89.0, 89.0)
        if self.final_flight_path_angle_deg is not None:
            require_in_range("final_flight_path_angle_deg", self.final_flight_path_angle_deg,
                             -89.0, 89.0)
        if self.energy_budget_kJ is not None:
            require_in_range("energy_budget_kJ", self.energy_budget_kJ, 0.0, low_open=True)


@dataclass(frozen=True)
class RangeRequirement:
    """A level cruise at the initial altitude, then optionally a glide to a final altitude.

    Attributes
    ----------
    initial_altitude_m : float
        Cruise altitude (m).
    energy_budget_kJ : float
        Battery energy available (kJ), > 0.
    initial_airspeed_m_s : float
        Airspeed at the start of the cruise (m/s); fixed, as a free one would hand the optimizer
        kinetic energy for nothing.
    descent_final_altitude_m : float or None
        End altitude of a glide descent (m), below the cruise altitude, or None (no descent).
    """

    initial_altitude_m: float = 100.0
    energy_budget_kJ: float = 20.0
    initial_airspeed_m_s: float = 15.0
    descent_final_altitude_m: float | None = 0.0

    def __post_init__(self):
        require_in_range("energy_budget_kJ", self.energy_budget_kJ, 0.0, low_open=True)
        require_in_range("initial_airspeed_m_s", self.initial_airspeed_m_s, 0.0, low_open=True)
        if self.descent_final_altitude_m is not None:
            require_ordered("descent_final_altitude_m", self.descent_final_altitude_m,
                            "initial_altitude_m", self.initial_altitude_m)


# ---------------------------------------------------------------------- guesses
def trim_level_flight(aircraft, altitude_m: float, airspeed_m_s: float,
                      start: tuple[float, float] = (0.05, 0.3), flight_path_angle_rad: float = 0.0
                      ) -> tuple[float, float]:
    """(alpha, throttle) of steady level flight (or, with ``flight_path_angle_rad``, of a steady
    climb or descent at that angle) from the aircraft's ``numpy_forces`` (numpy), Newton-type
    from ``start`` (alpha rad, throttle); an electric chain's equations extended beyond full
    throttle have other roots, which a start far from the solution can reach."""
    from scipy.optimize import fsolve

    def residual(z):
        alpha, throttle = z
        f = aircraft.numpy_forces(altitude_m, airspeed_m_s, alpha, throttle)
        weight = f.mass_kg * STANDARD_GRAVITY_M_PER_S2
        return [(f.lift_N + f.thrust_N * math.sin(alpha)) / weight - math.cos(flight_path_angle_rad),
                (f.thrust_N * math.cos(alpha) - f.drag_N) / weight - math.sin(flight_path_angle_rad)]

    alpha, throttle = fsolve(residual, list(start), xtol=1e-12)
    return float(alpha), float(throttle)


def _check_altitudes(requirement_field: str, value: float, config: PhaseConfig) -> None:
    limits = config.limits
    if not limits.altitude_min_m <= value <= limits.altitude_max_m:
        raise ValueError(f"{requirement_field} = {value} m is unreachable: outside the phase's altitude "
                         f"limits [{limits.altitude_min_m}, {limits.altitude_max_m}] m")


def _scaled(config: PhaseConfig, factor: int) -> PhaseConfig:
    return replace(config, transcription=config.transcription.refined(factor))


# ---------------------------------------------------------------------- problems
def build_climb_problem(aircraft, requirement: ClimbRequirement | None = None,
                        objective: str = "min_time", config: PhaseConfig | None = None
                        ) -> TrajectoryProblem:
    """One climb phase: minimum time ("min_time") or minimum battery energy ("min_energy")."""
    requirement = requirement or ClimbRequirement()
    config = config or PhaseConfig()
    if objective not in ("min_time", "min_energy"):
        raise ValueError(f"objective = {objective!r} is not one of ('min_time', 'min_energy') for a climb")
    _check_altitudes("initial_altitude_m", requirement.initial_altitude_m, config)
    _check_altitudes("final_altitude_m", requirement.final_altitude_m, config)
    model = pyo.ConcreteModel(name=f"climb_{objective}")
    trajectory = Trajectory(model, aircraft)
    climb = trajectory.add_phase("climb", config)
    r = requirement
    initial = {"distance": 0.0, "altitude": r.initial_altitude_m, "airspeed": r.initial_airspeed_m_s,
               "flight_path_angle": math.radians(r.initial_flight_path_angle_deg),
               "battery_energy_used": 0.0}
    if climb.burns_fuel:  # the take-off mass (module performance: the block's scalar mass)
        initial[MASS_STATE] = pyo.value(climb.block.aircraft.mass)
    for name, value in initial.items():
        climb.fix_initial(name, value)
    climb.fix_final("altitude", r.final_altitude_m)
    if r.final_airspeed_m_s is not None:
        climb.fix_final("airspeed", r.final_airspeed_m_s)
    if r.final_flight_path_angle_deg is not None:
        climb.fix_final("flight_path_angle", math.radians(r.final_flight_path_angle_deg))
    if r.energy_budget_kJ is not None:
        _check_climb_budget(aircraft, r, config)
        climb.final("battery_energy_used").setub(r.energy_budget_kJ * 1e3)

    climb_rate, alpha, power = _climb_guess(aircraft, r)
    duration = min(max((r.final_altitude_m - r.initial_altitude_m) / climb_rate, config.duration_min_s),
                   config.duration_max_s)
    final = {"distance": r.initial_airspeed_m_s * duration, "altitude": r.final_altitude_m,
             "airspeed": r.final_airspeed_m_s or r.initial_airspeed_m_s,
             "battery_energy_used": power * duration}
    climb.guess_linear(initial, final, duration, {"angle_of_attack": alpha, "throttle": 0.9})
    climb.set_profile("flight_path_angle", np.full(climb.tau_values().size,
                                                   math.asin(climb_rate / r.initial_airspeed_m_s)))
    climb.initialize_aircraft()
    final_expr = climb.block.duration if objective == "min_time" else climb.final("battery_energy_used")
    set_objective(model, final_expr, "minimize")
    return TrajectoryProblem(trajectory, objective, lambda factor: build_climb_problem(
        aircraft, requirement, objective, _scaled(config, factor)))


def _check_climb_budget(aircraft, r: ClimbRequirement, config: PhaseConfig) -> None:
    """Reject a budget below the mechanical energy gained divided by the best battery-to-thrust-power
    efficiency of the aircraft (sampled over the airspeed and throttle range)."""
    if not has_numpy_forces(aircraft):
        return
    airspeed = np.linspace(config.limits.airspeed_min_m_s, config.limits.airspeed_max_m_s, 50)
    best = 0.0
    for throttle in np.linspace(0.05, 1.0, 20):
        forces = aircraft.numpy_forces(r.initial_altitude_m, airspeed, 0.0, throttle)
        best = max(best, float(np.max(forces.thrust_N * airspeed / forces.battery_power_W)))
    final_airspeed = r.final_airspeed_m_s if r.final_airspeed_m_s is not None else config.limits.airspeed_min_m_s
    mass = aircraft.numpy_forces(r.initial_altitude_m, airspeed[:1], 0.0, 1.0).mass_kg
    gained = mass * (STANDARD_GRAVITY_M_PER_S2 * (r.final_altitude_m - r.initial_altitude_m)
                     + 0.5 * (final_airspeed**2 - r.initial_airspeed_m_s**2))
    needed_kJ = gained / best / 1e3
    if r.energy_budget_kJ < needed_kJ:
        raise ValueError(
            f"energy_budget_kJ = {r.energy_budget_kJ} is too small: the climb gains {gained / 1e3:.4g} kJ "
            f"of mechanical energy, which needs at least {needed_kJ:.4g} kJ of battery energy at the "
            f"aircraft's best propulsive efficiency {best:.3g} (before any drag)")


def _climb_guess(aircraft, r: ClimbRequirement) -> tuple[float, float, float]:
    """(climb rate guess m/s, alpha guess rad, battery power guess W) at 0.9 throttle."""
    if not has_numpy_forces(aircraft):
        return 2.0, math.radians(5.0), 200.0
    altitude = 0.5 * (r.initial_altitude_m + r.final_altitude_m)
    airspeed = r.initial_airspeed_m_s
    alpha, _ = trim_level_flight(aircraft, altitude, airspeed)
    forces = aircraft.numpy_forces(altitude, airspeed, alpha, 0.9)
    excess_power = (forces.thrust_N - forces.drag_N) * airspeed
    climb_rate = max(0.5 * excess_power / (forces.mass_kg * STANDARD_GRAVITY_M_PER_S2), 0.5)
    return climb_rate, alpha, float(forces.battery_power_W)


def build_range_problem(aircraft, requirement: RangeRequirement | None = None,
                        cruise_config: PhaseConfig | None = None,
                        descent_config: PhaseConfig | None = None) -> TrajectoryProblem:
    """Maximum range: a level cruise (gamma = 0 at every point) and an optional glide descent
    (throttle 0), total battery energy <= budget.

    The default grids are graded (30 elements growing by 25 % from both phase ends, the first
    0.46 % of the phase): the optimum decelerates to the best-range speed, pitches into the glide
    and floats at the stall margin at the end, each a few seconds long in phases of minutes, and
    the phugoid they excite (period about 6 s) needs short elements near them. Measured
    re-simulation differences: uniform 30 elements up to 26 % of the airspeed's range, graded 0.2 %.
    """
    r = requirement or RangeRequirement()
    graded = TranscriptionConfig.graded(30, growth=1.25)
    cruise_config = cruise_config or PhaseConfig(transcription=graded)
    descent_config = descent_config or PhaseConfig(transcription=graded, throttle_fixed=0.0)
    _check_altitudes("initial_altitude_m", r.initial_altitude_m, cruise_config)
    if r.descent_final_altitude_m is not None:
        _check_altitudes("descent_final_altitude_m", r.descent_final_altitude_m, descent_config)
    model = pyo.ConcreteModel(name="max_range")
    trajectory = Trajectory(model, aircraft)
    cruise = trajectory.add_phase("cruise", cruise_config)
    cruise.hold("flight_path_angle", 0.0)
    cruise.fix_initial("distance", 0.0)
    cruise.fix_initial("altitude", r.initial_altitude_m)
    cruise.fix_initial("battery_energy_used", 0.0)
    cruise.fix_initial("airspeed", r.initial_airspeed_m_s)

    airspeed, alpha, throttle, power = _cruise_guess(aircraft, r.initial_altitude_m)
    budget = r.energy_budget_kJ * 1e3
    duration = budget / power
    initial = {"altitude": r.initial_altitude_m, "airspeed": r.initial_airspeed_m_s}
    cruise.guess_linear(initial, {"distance": airspeed * duration, "battery_energy_used": budget,
                                  "airspeed": airspeed}, duration,
                        {"angle_of_attack": alpha, "throttle": throttle})
    cruise.initialize_aircraft()
    last = cruise
    if r.descent_final_altitude_m is not None:
        descent = trajectory.add_phase("descent", descent_config)
        trajectory.link("cruise", "descent")
        descent.fix_final("altitude", r.descent_final_altitude_m)
        glide_angle = -math.atan(1.0 / _max_lift_to_drag(aircraft))
        drop = r.initial_altitude_m - r.descent_final_altitude_m
        glide_time = drop / (airspeed * math.sin(-glide_angle))
        start = {"distance": airspeed * duration, "altitude": r.initial_altitude_m,
                 "airspeed": airspeed, "flight_path_angle": glide_angle, "battery_energy_used": budget}
        descent.guess_linear(start, {**start, "distance": start["distance"] + drop / math.tan(-glide_angle),
                                     "altitude": r.descent_final_altitude_m}, glide_time,
                             {"angle_of_attack": alpha})
        descent.initialize_aircraft()
        last = descent
    last.final("battery_energy_used").setub(budget)
    set_objective(model, last.final("distance"), "maximize")
    return TrajectoryProblem(trajectory, "max_range", lambda factor: build_range_problem(
        aircraft, requirement, _scaled(cruise_config, factor), _scaled(descent_config, factor)))


def _max_lift_to_drag(aircraft) -> float:
    polar = getattr(aircraft, "polar", None)
    return polar.max_lift_to_drag() if polar is not None else 10.0


def _cruise_guess(aircraft, altitude_m: float) -> tuple[float, float, float, float]:
    """(airspeed, alpha, throttle, battery power) of level flight at the best-L/D speed."""
    polar = getattr(aircraft, "polar", None)
    if polar is None or not has_numpy_forces(aircraft):
        return 15.0, math.radians(3.0), 0.3, 100.0
    from uav_pyomo.blocks.atmosphere import isa_troposphere

    best_cl = math.sqrt(polar.zero_lift_drag_coefficient / polar.induced_drag_factor)
    density = float(isa_troposphere(altitude_m).density_kg_m3)
    weight = aircraft.mass_kg * STANDARD_GRAVITY_M_PER_S2
    airspeed = math.sqrt(2 * weight / (density * polar.reference_area_m2 * best_cl))
    alpha, throttle = trim_level_flight(aircraft, altitude_m, airspeed)
    power = float(aircraft.numpy_forces(altitude_m, airspeed, alpha, throttle).battery_power_W)
    return airspeed, alpha, throttle, power
