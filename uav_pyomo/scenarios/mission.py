"""A mission of several legs as one all-at-once NLP: one phase per leg, one airframe.

The legs (:mod:`uav_pyomo.scenarios.legs`: :class:`ClimbLeg`, :class:`RangeLeg`,
:class:`LevelLeg`) are flown in order; leg ``i`` is the phase ``leg<i+1>_<kind>``:

- the first leg starts from ``mission.initial_state`` in steady, trimmed flight (the aircraft is
  evaluated at tau = 0 too, as the single-leg scenarios start); every later leg starts where the
  one before ends: its states (distance, altitude, airspeed, flight-path angle, battery energy
  used) are continuous across the link (:meth:`Trajectory.link`; a state fixed on both sides,
  e.g. gamma = 0 at the top of a climb and along a level leg, is equal by its values);
- climb: to its target altitude, ending level and steady (gamma = 0, dV/dt = dgamma/dt = 0),
  the airspeed at the top free unless the leg fixes it;
- range: level (gamma = 0 at every point), ending at a steady airspeed, until the energy limit;
- level: level over its distance (the duration free) or for its duration (the distance free),
  ending at a steady airspeed;
- descent: to its target altitude below, the flight-path angle no steeper than the leg's
  steepest, ending level and steady.

One airframe carries the aerostructure at every collocation node of every leg and the sizing
pull-up (at the initial altitude, at an airspeed no lower than any of the mission's): the same
design flies the whole mission. The energy limit (``mission.cruise.energy_budget_Wh``, or the
usable battery with ``energy_limit = "usable_battery"``) bounds the energy of the whole mission,
the battery energy used at the end of the last leg. Objective: with an
:class:`~uav_pyomo.scenarios.objectives.ObjectiveSpec` (``MissionOptions.objective_spec``), the
weighted sum of the mission's energy and total time, or a quantity at the end of a named leg
(:meth:`ObjectiveSpec.mission_expression`); else the ground distance the last leg
flies, maximised, when it is a range leg (``max_range``: the legs before it are flown for the
least energy they can leave it, not for their own distance; maximising the mission's total
distance instead turns the climb of a climb-then-range mission into a slow cruise-climb over
almost the whole range); else the battery energy of the whole mission, minimised
(``min_energy``).

TP (baseline aircraft) and DTP (design free, :meth:`Airframe.free_design`); DP's prescribed
baseline path is one phase and is not posed here.

:meth:`MissionScenario.initialize` follows the legs. First, before any NLP, for each leg its
polar (``<leg> polar``, at the leg's altitude and airspeed) and its physical requirements
(``<leg> requirements``: stall, level-flight power, climb capability, a descent no steeper
than the idle glide, each naming the leg;
:func:`~uav_pyomo.scenarios.requirements_check.check_leg_requirements`), then the mission's
energy (``mission requirements``: the legs' least energies against the energy limit, the budget
against the usable battery; :func:`~uav_pyomo.scenarios.requirements_check.check_mission_energy`);
a requirement not met fails its stage, naming it. Then for each leg its polar-trajectory optimum
from where the previous leg's guess ended (``<leg> polar trajectory``: :func:`~uav_pyomo.dae.trajectory.build_climb_problem`
(minimum energy) or :func:`~uav_pyomo.dae.trajectory.build_range_problem` (on the budget left),
or a level leg's trimmed steady point, or a descent's steady descent), transferred into its phase; then the combined
airframe's stages, each named as in :mod:`uav_pyomo.scenarios.initialization`: ``propulsion``,
``aerostructure``, ``nlp``, ``scaling``. There is no trimmed-flight square solve: the full NLP
starts from the aerostructure stage's point (as the single-leg scenarios do where that solve
fails). A failing stage raises :class:`InitializationError` naming the leg and the stage.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np
import pandas as pd
import pyomo.environ as pyo

from uav_pyomo.config import ConfigError, UavConfig
from uav_pyomo.dae.performance import PolarAircraft, ThrustControlPropulsion
from uav_pyomo.dae.phase import PathLimits, Phase
from uav_pyomo.dae.simulate import transfer_solution
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.trajectory import (ClimbRequirement, RangeRequirement, Trajectory, build_climb_problem,
                                      build_range_problem, set_objective, trim_level_flight)
from uav_pyomo.results.plots import controls_figure, power_energy_figure, trajectory_figure
from uav_pyomo.scenarios.airframe import Airframe, AirframeOptions
from uav_pyomo.scenarios.flight_worthiness import (FlightWorthinessReport, flight_worthiness, node_table,
                                                   strip_table)
from uav_pyomo.scenarios.initialization import (SCENARIO_MIN_TEMPLATE_SIZE, InitializationError, StageLog,
                                                level_leg_guess, run_stage,
                                                usable_polar_solution, fit_polar, raise_unmet_requirements)
from uav_pyomo.scenarios.legs import LEG_KINDS, ClimbLeg, LegPoint, MissionLeg, RangeLeg, resolve_legs
from uav_pyomo.scenarios.objectives import ObjectiveSpec
from uav_pyomo.scenarios.problems import (DEFAULT_NFE, IPOPT_OPTIONS, mission_energy_budget_J,
                                          scenario_phase_config)
from uav_pyomo.scenarios.reporting import JOULE_PER_WH, scenario_tables, spanwise_table, trajectory_table
from uav_pyomo.scenarios.requirements_check import (LegFindings, check_leg_requirements, check_mission_energy,
                                                    idle_glide_angle_rad)
from uav_pyomo.scenarios.resolution import ResourceEstimate, check_nfe, estimate_resources

u = pyo.units

#: The default grid (``problems.DEFAULT_NFE``, ``GRID_GROWTH``) each leg kind takes.
GRID_OF_KIND = {"climb": "climb", "range": "cruise", "level": "cruise", "descent": "climb"}
#: Steady end of each leg kind (rates zero at tau = 1): a level leg's gamma is held everywhere.
STEADY_FINAL_STATES = {"climb": ("airspeed", "flight_path_angle"), "range": ("airspeed",),
                       "level": ("airspeed",), "descent": ("airspeed", "flight_path_angle")}
#: How much shallower than the idle glide a descent's guess flies: a little thrust keeps the
#: propeller's induced velocity off its bound of zero at the start of the solve.
GLIDE_GUESS_FRACTION = 0.9
OBJECTIVE_UNITS = {"max_range": "m", "min_energy": "J"}


def mission_objective(legs) -> str:
    """``max_range`` when the last leg is a :class:`RangeLeg`, else ``min_energy``."""
    return "max_range" if isinstance(legs[-1], RangeLeg) else "min_energy"


@dataclass(frozen=True)
class MissionOptions:
    """What a mission flies and at which resolution.

    Attributes
    ----------
    legs : tuple of ClimbLeg, RangeLeg, LevelLeg, DescentLeg
        In flight order (checked as a whole against the configuration by
        :func:`~uav_pyomo.scenarios.legs.resolve_legs` when the mission is built); default:
        climb to ``mission.climb.target_altitude_m``, then cruise for range.
    nfe : int, tuple of int or None
        Finite elements of every leg, or one number per leg (None: the default graded grid of
        each leg's kind, 8 for a climb, 10 for a cruise).
    ncp : int
        Radau collocation points per element, in [1, 5].
    airframe : AirframeOptions
    objective_spec : ObjectiveSpec or None
        What the mission optimises (its ``leg`` checked against the legs when the mission is
        built, :func:`objective_leg`); None: :func:`mission_objective`'s figure of merit.
    """

    legs: tuple = (ClimbLeg(), RangeLeg())
    nfe: int | tuple[int, ...] | None = None
    ncp: int = 3
    airframe: AirframeOptions = field(default_factory=AirframeOptions)
    objective_spec: ObjectiveSpec | None = None

    def __post_init__(self):
        object.__setattr__(self, "legs", tuple(self.legs))
        for i, leg in enumerate(self.legs):
            if not isinstance(leg, tuple(LEG_KINDS.values())):
                raise ConfigError(f"legs[{i}]", leg, "a leg: ClimbLeg, RangeLeg, LevelLeg or DescentLeg")
        if not self.legs:
            raise ConfigError("legs", self.legs, "a non-empty list of legs")
        if isinstance(self.nfe, (tuple, list)):
            if len(self.nfe) != len(self.legs):
                raise ConfigError("nfe", self.nfe, f"one number of elements per leg ({len(self.legs)})")
            object.__setattr__(self, "nfe", tuple(check_nfe(n, f"nfe[{i}]") for i, n in enumerate(self.nfe)))
        elif self.nfe is not None:
            check_nfe(self.nfe)
        if isinstance(self.ncp, bool) or not isinstance(self.ncp, int) or not 1 <= self.ncp <= 5:
            raise ConfigError("ncp", self.ncp, "must be an integer in [1, 5]")
        if not isinstance(self.airframe, AirframeOptions):
            raise ConfigError("airframe", self.airframe, "must be an AirframeOptions")
        if self.objective_spec is not None and not isinstance(self.objective_spec, ObjectiveSpec):
            raise ConfigError("objective_spec", self.objective_spec, "must be an ObjectiveSpec or None")

    def leg_nfe(self, index: int) -> int | None:
        """Finite elements of leg ``index`` (None: its kind's default grid)."""
        return self.nfe[index] if isinstance(self.nfe, tuple) else self.nfe

    def estimate(self, objective: str | None = None) -> ResourceEstimate:
        """Memory and time estimate of the mission at this resolution (``objective``: unused,
        the legs state the mission): the nodes of every leg, the first leg's steady start and
        the sizing point."""
        nfe = [self.leg_nfe(i) or DEFAULT_NFE[GRID_OF_KIND[leg.kind]] for i, leg in enumerate(self.legs)]
        return estimate_resources(self.airframe.wing_mesh, self.airframe.resolved_tail_mesh,
                                  sum(nfe) * self.ncp + 2)


def objective_leg(spec: ObjectiveSpec, legs) -> str:
    """The phase of the leg at whose end ``spec`` takes its final quantity.

    Parameters
    ----------
    spec : ObjectiveSpec
    legs : sequence of MissionLeg
        The resolved legs (:func:`~uav_pyomo.scenarios.legs.resolve_legs`).

    Returns
    -------
    str
        The phase ``spec.leg`` names (by name or index from 0), or the last leg's when None.

    Raises
    ------
    ConfigError
        Naming ``objective.leg`` with the allowed names and indices when it names no leg.
    """
    names = [leg.name for leg in legs]
    if spec.leg is None:
        return names[-1]
    if isinstance(spec.leg, str) and spec.leg in names:
        return spec.leg
    if isinstance(spec.leg, int) and spec.leg < len(names):
        return names[spec.leg]
    raise ConfigError("objective.leg", spec.leg, f"allowed: {', '.join(names)} (or their index 0 to {len(names) - 1})")


class LegStart(NamedTuple):
    """Where a leg's guess starts (SI units, gamma in rad): the previous leg's guessed end."""

    distance_m: float
    altitude_m: float
    airspeed_m_s: float
    flight_path_angle_rad: float
    battery_energy_used_J: float


class LegView(NamedTuple):
    """One leg seen as the single-phase reporting and initialization functions see a scenario
    (they read ``config``, ``airframe``, ``phase`` and, for a level leg's guess, ``leg``)."""

    config: UavConfig
    airframe: Airframe
    phase: Phase
    leg: LegPoint | None = None


class MissionScenario:
    """A mission of several legs, TP or DTP: built by the constructor (components only), then
    :meth:`initialize`, then :meth:`solve` (the interface :func:`uav_pyomo.scenarios.run.run_problem`
    takes).

    Attributes
    ----------
    model : pyomo ConcreteModel
        ``model.airframe``, one phase block per leg (``leg1_climb``, ...), the links
        ``<leg>_to_<next leg>_continuity``, ``objective`` and ``objective_physical`` (SI).
    legs : tuple of MissionLeg
        The resolved legs (phase name, kind, altitudes, airspeed bounds).
    phases : dict of str to Phase
        The legs' phases by name, in flight order.
    objective : str
        ``max_range`` or ``min_energy`` (:func:`mission_objective`).
    timings : dict
        Seconds of ``build`` and, once initialised, of each stage (``initialization_<stage>``),
        ``initialization`` (their sum) and the ``nlp`` stage's split (``nlp_conversion``,
        ``nlp_derivatives``), as a single-leg scenario's.
    initialization_notes : list of str
    requirement_findings : dict of str to list of Finding
        The findings of each requirements stage that ran (``<leg> requirements``, ``mission
        requirements``; :mod:`uav_pyomo.scenarios.requirements_check`), by stage.

    Parameters
    ----------
    config : UavConfig
    problem : str
        ``TP`` or ``DTP``.
    options : MissionOptions, optional

    Raises
    ------
    ConfigError
        For DP, or a leg list :func:`~uav_pyomo.scenarios.legs.resolve_legs` refuses.
    """

    def __init__(self, config: UavConfig, problem: str, options: MissionOptions | None = None):
        if problem not in ("TP", "DTP"):
            raise ConfigError("problem", problem, "a mission of legs is posed as TP or DTP (DP flies one "
                              "prescribed phase)")
        began = time.perf_counter()
        self.config, self.problem = config, problem
        self.options = options or MissionOptions()
        self.legs = resolve_legs(self.options.legs, config)
        self.objective = mission_objective(self.options.legs)
        self.results = None
        self.nlp = None
        self.initialized = False
        self.initialization_notes: list[str] = []
        self.requirement_findings: dict[str, list] = {}
        self._flight_worthiness = None
        self.model = pyo.ConcreteModel(name=f"{problem}_mission")
        self.airframe = Airframe(self.model, config, self.options.airframe)
        self.trajectory = Trajectory(self.model, self.airframe.performance())
        self.phases = {leg.name: self.trajectory.add_phase(leg.name, self._phase_config(i, leg))
                       for i, leg in enumerate(self.legs)}
        self.airframe.finalize(config.mission.initial_state.altitude_m)
        for leg in self.legs:
            self._leg_conditions(leg)
        self._initial_state()
        self._link_legs()
        self._energy_limit()
        if problem == "DTP":
            self.airframe.free_design()
        self._objective()
        self.timings = {"build": time.perf_counter() - began}

    # ------------------------------------------------------------------ set-up
    def _phase_config(self, index: int, leg: MissionLeg):
        """The leg's phase: the mission's envelope between the leg's airspeed bounds, the floor
        the lowest altitude it starts or ends at (less the configured margin), a descent's
        steepest flight-path angle, a steady start for the first."""
        lowest = min(leg.start_altitude_m, leg.end_altitude_m)
        floor = lowest - self.config.mission.flight_worthiness.altitude_margin_below_start_m
        config = scenario_phase_config(self.config, GRID_OF_KIND[leg.kind], (floor, PathLimits.altitude_max_m),
                                       (leg.airspeed_min_m_s, leg.airspeed_max_m_s), self.options.leg_nfe(index),
                                       self.options.ncp, steady_initial=index == 0)
        if leg.flight_path_angle_min_deg is None:
            return config
        return replace(config, limits=replace(config.limits, flight_path_angle_min_deg=leg.flight_path_angle_min_deg))

    def _leg_conditions(self, leg: MissionLeg) -> None:
        """Boundary conditions of each leg kind (module docstring)."""
        phase = self.phases[leg.name]
        if leg.kind in ("climb", "descent"):
            phase.fix_final("altitude", leg.end_altitude_m)
            phase.fix_final("flight_path_angle", 0.0)
            if leg.final_airspeed_m_s is not None:
                phase.fix_final("airspeed", leg.final_airspeed_m_s)
        else:
            phase.hold("flight_path_angle", 0.0)  # level: the altitude ODE keeps h constant
        if leg.kind == "level" and leg.distance_m is not None:
            phase.block.leg_distance = pyo.Constraint(
                expr=phase.final("distance") - phase.initial("distance") == leg.distance_m * u.m,
                doc="the level leg flies its distance")
        elif leg.kind == "level":
            phase.block.duration.fix(leg.duration_s)
        if leg.kind == "descent":
            phase.block.descent_same_airspeed = pyo.Constraint(
                expr=phase.final("airspeed") == phase.initial("airspeed"),
                doc="the descent ends at the airspeed it started at (no height traded for speed at its end)")
        phase.require_steady_final(STEADY_FINAL_STATES[leg.kind])

    def _initial_state(self) -> None:
        """The first leg starts from ``mission.initial_state``; a level first leg starts level."""
        start = self.config.mission.initial_state
        first = self.phases[self.legs[0].name]
        gamma = math.radians(start.flight_path_angle_deg)
        held = first.initial("flight_path_angle")
        if held.fixed and held.value != gamma:
            raise ConfigError("mission.initial_state.flight_path_angle_deg", start.flight_path_angle_deg,
                              f"the mission's first leg ({self.legs[0].kind}) is level: 0")
        for name, value in (("distance", start.x_m), ("battery_energy_used", 0.0), ("altitude", start.altitude_m),
                            ("airspeed", start.airspeed_m_per_s), ("flight_path_angle", gamma)):
            first.fix_initial(name, value)

    def _link_legs(self) -> None:
        """Every state continuous from one leg's end to the next one's start, but those fixed on
        both sides (equal by their values: a row without variables is no equation)."""
        names = list(self.phases)
        for before, after in zip(names, names[1:]):
            a, b = self.phases[before], self.phases[after]
            linked = [s for s in a.state_names if not (a.final(s).fixed and b.initial(s).fixed)]
            self.trajectory.link(before, after, linked)

    def _energy_limit(self) -> None:
        """The whole mission on the energy budget (the last leg's final energy), or on the usable
        battery: the battery blocks' own state-of-charge minimum at every node (the phases'
        limit is the same row: not posed twice)."""
        if self.config.mission.cruise.on_usable_battery:
            for phase in self.phases.values():
                phase.block.state_of_charge_limit.deactivate()
        else:
            self.last_phase.final("battery_energy_used").setub(self.energy_budget_J())

    def _objective(self) -> None:
        last = self.last_phase
        spec = self.options.objective_spec
        if spec is not None:
            expr, sense = spec.mission_expression(self.phases, objective_leg(spec, self.legs))
        elif self.objective == "max_range":
            expr, sense = last.final("distance") - last.initial("distance"), "maximize"
        else:
            expr, sense = last.final("battery_energy_used"), "minimize"
        set_objective(self.model, expr, sense, doc=f"objective of the mission ({self.objective_units})")

    @property
    def last_phase(self) -> Phase:
        return self.phases[self.legs[-1].name]

    @property
    def objective_units(self) -> str:
        spec = self.options.objective_spec
        return OBJECTIVE_UNITS[self.objective] if spec is None else spec.units

    def energy_budget_J(self) -> float:
        """Energy the whole mission may use (J): :func:`~uav_pyomo.scenarios.problems.mission_energy_budget_J`."""
        return mission_energy_budget_J(self.config, self.phases[self.legs[0].name])

    # ------------------------------------------------------------------ initialization
    def initialize(self, log: StageLog | None = None) -> dict:
        """Run the staged initialization of the module docstring; returns (and adds to
        :attr:`timings`) the seconds per stage and their sum (``initialization``)."""
        from uav_pyomo.solver import CasadiNLP

        timings: dict[str, float] = {}
        airframe = self.airframe
        run_stage("design", timings, airframe.initialize_design, log)
        state = self.config.mission.initial_state
        polars, found, speed = [], [], state.airspeed_m_per_s
        for i, leg in enumerate(self.legs):
            altitude, speed = 0.5 * (leg.start_altitude_m + leg.end_altitude_m), self._polar_airspeed(leg, speed)
            polars.append(run_stage(f"{leg.name} polar", timings,
                                 lambda a=altitude, v=speed: fit_polar(airframe, a, v), log))
            found.append(run_stage(f"{leg.name} requirements", timings,
                                lambda leg=leg, first=i == 0: self._leg_requirements(leg, polars[-1], first), log))
            if leg.kind == "climb" and leg.final_airspeed_m_s is not None:
                speed = leg.final_airspeed_m_s
        if not self.thrust_control:
            run_stage("mission requirements", timings, lambda: self._mission_requirements(found), log)
        start = LegStart(state.x_m, state.altitude_m, state.airspeed_m_per_s,
                         math.radians(state.flight_path_angle_deg), 0.0)
        for leg, polar in zip(self.legs, polars):
            start = run_stage(f"{leg.name} polar trajectory", timings,
                           lambda leg=leg, polar=polar, start=start: self._polar_leg(leg, polar, start), log)

        def propulsion():
            for phase in self.phases.values():
                phase.initialize_aircraft()

        def aerostructure():
            airframe.copy_flight_conditions()
            airframe.initialize_aerostructure()

        def scaling():
            for phase in self.phases.values():
                phase.set_scaling(equations=True)

        run_stage("propulsion", timings, propulsion, log)
        run_stage("aerostructure", timings, aerostructure, log)
        nlp_log = None if log is None else (lambda step, seconds: log(f"nlp {step}", seconds))
        self.nlp = run_stage("nlp", timings, lambda: CasadiNLP(
            self.model, min_template_size=SCENARIO_MIN_TEMPLATE_SIZE, log=nlp_log), log)
        run_stage("scaling", timings, scaling, log)
        timings["initialization"] = sum(timings.values())
        # the split of the nlp stage, as a single-leg scenario's (the solve reuses that NLP)
        timings["nlp_conversion"] = self.nlp.times.conversion
        timings["nlp_derivatives"] = self.nlp.times.derivatives
        self.timings.update(timings)
        self.initialized = True
        return timings

    def _polar_airspeed(self, leg: MissionLeg, start_airspeed_m_s: float) -> float:
        """Airspeed of a leg's polar, within the leg's bounds: a climb's or a descent's at its start (the launch,
        or the airspeed the leg before was fitted at or, a climb, its stated top airspeed), a range
        leg's the baseline cruise airspeed, a level leg's mid-bounds."""
        if leg.kind in ("climb", "descent"):
            speed = start_airspeed_m_s
        elif leg.kind == "range":
            speed = self.config.mission.baseline_trajectory.cruise_airspeed_m_per_s
        else:
            speed = 0.5 * (leg.airspeed_min_m_s + leg.airspeed_max_m_s)
        return min(max(speed, leg.airspeed_min_m_s), leg.airspeed_max_m_s)

    @property
    def thrust_control(self) -> bool:
        """Whether the airframe flies the thrust-control model (no battery: no energy findings)."""
        return isinstance(self.airframe.performance().propulsion, ThrustControlPropulsion)

    def _leg_requirements(self, leg: MissionLeg, polar, first: bool) -> LegFindings:
        """Stage ``<leg> requirements``: the leg's findings
        (:func:`~uav_pyomo.scenarios.requirements_check.check_leg_requirements`); raises
        :class:`InitializationError` naming every one not met."""
        found = check_leg_requirements(self.config, polar, float(pyo.value(self.airframe.block.flight_mass)),
                                       self.problem, leg, first, self.airframe.performance().propulsion)
        self._found(f"{leg.name} requirements", found.findings)
        return found

    def _mission_requirements(self, leg_findings: list[LegFindings]) -> None:
        """Stage ``mission requirements``: the legs' least energies against the mission's energy
        limit, and the budget against the usable battery
        (:func:`~uav_pyomo.scenarios.requirements_check.check_mission_energy`)."""
        self._found("mission requirements", check_mission_energy(
            self.config, self.legs, leg_findings, self.energy_budget_J() / JOULE_PER_WH))

    def _found(self, stage: str, findings: list) -> None:
        """Keep a requirements stage's findings; raise naming the unmet ones."""
        self.requirement_findings[stage] = findings
        raise_unmet_requirements(stage, findings)

    def _polar_leg(self, leg: MissionLeg, polar, start: LegStart) -> LegStart:
        """The leg's guess with the polar aircraft from ``start``, set on its phase; returns
        where it ends. Climb: the polar minimum-energy climb to the leg's target (to the start
        airspeed unless the leg fixes one); range: the polar maximum-range cruise on the energy
        left; level: its trimmed steady point (:func:`~uav_pyomo.scenarios.initialization.level_leg_guess`);
        descent: one steady descent (:meth:`_glide_guess`)."""
        phase = self.phases[leg.name]
        stage = f"{leg.name} polar trajectory"
        if leg.kind == "level":
            point = LegPoint(leg.distance_m, leg.start_altitude_m, leg.airspeed_min_m_s, leg.airspeed_max_m_s,
                             leg.duration_s)
            level_leg_guess(LegView(self.config, self.airframe, phase, point), polar)
        elif leg.kind == "descent":
            self._glide_guess(leg, polar, start)
        else:
            craft = PolarAircraft(polar=polar, propulsion=self.airframe.performance().propulsion,
                                  mass_kg=float(pyo.value(self.airframe.block.flight_mass)))
            # one degree of margin on alpha: the elastic wing washes out a little lift the rigid polar has
            limits = phase.config.limits
            config = replace(phase.config, limits=replace(
                limits, angle_of_attack_max_deg=limits.angle_of_attack_max_deg - 1.0))
            if leg.kind == "climb":
                requirement = ClimbRequirement(
                    initial_altitude_m=start.altitude_m, final_altitude_m=leg.end_altitude_m,
                    initial_airspeed_m_s=start.airspeed_m_s,
                    final_airspeed_m_s=leg.final_airspeed_m_s or start.airspeed_m_s,
                    initial_flight_path_angle_deg=math.degrees(start.flight_path_angle_rad),
                    final_flight_path_angle_deg=0.0)
                problem = build_climb_problem(craft, requirement, "min_energy", config)
                polar_phase = problem.trajectory.phases["climb"]
            else:
                left = self.energy_budget_J() - start.battery_energy_used_J
                if left <= 0.0:
                    raise InitializationError(stage, f"the legs before it use {start.battery_energy_used_J / 3600:.1f}"
                                              f" Wh of the {self.energy_budget_J() / 3600:.1f} Wh energy limit")
                problem = build_range_problem(craft, RangeRequirement(
                    initial_altitude_m=start.altitude_m, energy_budget_kJ=left / 1e3,
                    initial_airspeed_m_s=start.airspeed_m_s, descent_final_altitude_m=None), cruise_config=config)
                polar_phase = problem.trajectory.phases["cruise"]
            polar_phase.require_steady_final(STEADY_FINAL_STATES[leg.kind])
            report = problem.solve()
            if not usable_polar_solution(report):  # as the single-leg polar stage: the monotone update
                first = report.results.solver.termination_condition
                report = problem.solve(options={"mu_strategy": "monotone"})
                self.initialization_notes.append(f"{stage}: IPOPT's adaptive barrier update ended with {first}; "
                                                 "retried with the monotone update")
            if not usable_polar_solution(report):
                raise InitializationError(stage, report.message)
            transfer_solution(polar_phase, phase)
        # the single-leg guesses start at zero distance and energy: shifted to where this leg starts
        for name, value in (("distance", start.distance_m), ("battery_energy_used", start.battery_energy_used_J)):
            values = phase.values(name)
            phase.set_profile(name, values + (value - values[0]))
        return LegStart(*(float(phase.values(name)[-1]) for name in
                          ("distance", "altitude", "airspeed", "flight_path_angle", "battery_energy_used")))

    def _glide_guess(self, leg: MissionLeg, polar, start: LegStart) -> None:
        """A descent's guess: one steady descent of the polar aircraft at the airspeed it starts
        at (within the leg's bounds), at the leg's steepest angle or, where that is steeper than
        the idle glide there (thrust 0), :data:`GLIDE_GUESS_FRACTION` of the glide's angle;
        alpha and throttle trimmed for it (numpy), altitude, distance and energy linear in tau."""
        phase = self.phases[leg.name]
        craft = PolarAircraft(polar=polar, propulsion=self.airframe.performance().propulsion,
                              mass_kg=float(pyo.value(self.airframe.block.flight_mass)))
        altitude = 0.5 * (leg.start_altitude_m + leg.end_altitude_m)
        airspeed = min(max(start.airspeed_m_s, leg.airspeed_min_m_s), leg.airspeed_max_m_s)
        glide = idle_glide_angle_rad(polar, craft.mass_kg * STANDARD_GRAVITY_M_PER_S2, airspeed, altitude)
        gamma = max(math.radians(leg.flight_path_angle_min_deg), GLIDE_GUESS_FRACTION * glide)
        alpha, throttle = trim_level_flight(craft, altitude, airspeed, flight_path_angle_rad=gamma)
        if not 0.0 <= throttle <= 1.0:
            raise InitializationError(f"{leg.name} polar trajectory", f"the polar aircraft has no steady descent at "
                                      f"{math.degrees(gamma):.2f} deg and {airspeed:g} m/s (throttle {throttle:.2f})")
        power = float(craft.numpy_forces(altitude, airspeed, alpha, throttle).battery_power_W)
        drop = leg.start_altitude_m - leg.end_altitude_m
        duration = drop / (airspeed * math.sin(-gamma))
        tau = phase.tau_values()
        phase.block.duration.set_value(duration)
        ones = np.ones_like(tau)
        for name, values in (("airspeed", airspeed * ones), ("flight_path_angle", gamma * ones),
                             ("altitude", leg.start_altitude_m - drop * tau),
                             ("distance", airspeed * math.cos(gamma) * duration * tau),
                             ("battery_energy_used", power * duration * tau), ("angle_of_attack", alpha * ones),
                             ("throttle", throttle * ones)):
            phase.set_profile(name, values)

    # ------------------------------------------------------------------ solve
    def solve(self, progress=None, options: dict | None = None):
        """Solve with IPOPT (:data:`~uav_pyomo.scenarios.problems.IPOPT_OPTIONS` updated by
        ``options``) on the NLP the initialization converted; returns the solver's results."""
        from uav_pyomo.solver import solve

        if not self.initialized:
            raise RuntimeError(f"{self.problem} mission: initialize() it before solving it")
        nlp = self.nlp if self.nlp is not None and self.nlp.stale_reason() is None else None
        self.nlp = None
        self.results = solve(self.model, options={**IPOPT_OPTIONS, **(options or {})}, progress=progress, nlp=nlp)
        return self.results

    def objective_value(self) -> float:
        return float(pyo.value(self.model.objective_physical))

    # ------------------------------------------------------------------ results
    def leg_views(self) -> list[LegView]:
        """Each leg as the single-phase reporting functions see a scenario."""
        return [LegView(self.config, self.airframe, phase) for phase in self.phases.values()]

    def flight_worthiness(self) -> FlightWorthinessReport:
        """The flight-worthiness report of the whole mission at the current point: per-node and
        per-strip tables of every condition, values over all legs (the smallest of each ``min_``
        value, the largest of each ``max_`` one and of the endpoint-rate residual; the stall
        speed and launch margin at the first leg's steady start)."""
        point = hash(tuple(var.value for var in self.model.component_data_objects(pyo.Var)))
        if self._flight_worthiness is None or self._flight_worthiness[0] != point:
            strips = strip_table(self)
            nodes = node_table(self, strips)
            per_leg = [flight_worthiness(view, strips, nodes) for view in self.leg_views()]
            values = {}
            for key, first in per_leg[0].items():
                column = [leg[key] for leg in per_leg]
                values[key] = (min(column) if key.startswith("min_") else
                               max(column) if key.startswith("max_") or key == "endpoint_rate_residual" else first)
            self._flight_worthiness = (point, FlightWorthinessReport(values, nodes, strips))
        return self._flight_worthiness[1]

    def trajectory_table(self) -> pd.DataFrame:
        """:func:`~uav_pyomo.scenarios.reporting.trajectory_table` of each leg, in flight order,
        with a first column ``leg`` (its phase) and ``time_s`` from the mission's start; a leg
        after the first begins with its ``initial state`` row (the previous leg's end)."""
        frames, elapsed = [], 0.0
        for view in self.leg_views():
            table = trajectory_table(self, phase=view.phase)
            table["time_s"] += elapsed
            table.insert(0, "leg", view.phase.block.local_name)
            frames.append(table)
            elapsed += view.phase.duration_value()
        return pd.concat(frames, ignore_index=True)

    def figures(self) -> dict:
        """Flight path, controls, and battery power and energy against the mission's time, one
        line per leg (file stem -> Figure)."""
        table = self.trajectory_table()
        legs = {name: rows.drop(columns="leg") for name, rows in table.groupby("leg", sort=False)}
        spec = self.options.objective_spec
        what = self.objective.replace('_', ' ') if spec is None else spec.describe()
        title = f"{self.problem}, mission of {len(self.legs)} legs ({what})"
        return {"trajectory_plot": trajectory_figure(legs, f"{title}: flight path"),
                "controls_plot": controls_figure(legs, f"{title}: controls"),
                "power_energy_plot": power_energy_figure(legs, f"{title}: battery power and energy")}

    def requirements(self) -> list:
        """The requirements sensitivities are reported for, as the configuration states them: the
        energy budget (the bound on the mission's energy; not on the whole battery, whose minimum
        state of charge is a number in the battery's equations) and the launch airspeed (the
        first leg's start).

        Returns
        -------
        list of uav_pyomo.results.sensitivity.Requirement
        """
        from uav_pyomo.results.sensitivity import Requirement

        first = self.phases[self.legs[0].name]
        requirements = [Requirement((first.initial("airspeed"),), "mission.initial_state.airspeed_m_per_s",
                                    "airspeed at launch", u.m / u.s)]
        if not self.config.mission.cruise.on_usable_battery:
            requirements.insert(0, Requirement((self.last_phase.final("battery_energy_used"),),
                                               "mission.cruise.energy_budget_Wh", "energy budget", u.W * u.hour,
                                               bound="upper"))
        return requirements

    def tables(self) -> dict:
        """``design``, ``trajectory`` (:meth:`trajectory_table`), ``spanwise``, ``planform``
        (:func:`~uav_pyomo.scenarios.reporting.scenario_tables`)."""
        return scenario_tables(self, trajectory=self.trajectory_table())

    def summary(self) -> dict:
        """Mission entries of the run summary: per leg its kind, duration, distance flown,
        altitudes, airspeeds at its ends and energy; the totals; masses; flight worthiness."""
        legs, energy_before = [], 0.0
        for leg in self.legs:
            phase = self.phases[leg.name]
            energy = pyo.value(phase.final("battery_energy_used"))
            legs.append({
                "leg": leg.name, "kind": leg.kind, "duration_s": phase.duration_value(),
                "distance_m": pyo.value(phase.final("distance") - phase.initial("distance")),
                "initial_altitude_m": pyo.value(phase.initial("altitude")),
                "final_altitude_m": pyo.value(phase.final("altitude")),
                "initial_airspeed_m_per_s": pyo.value(phase.initial("airspeed")),
                "final_airspeed_m_per_s": pyo.value(phase.final("airspeed")),
                "battery_energy_used_Wh": (energy - energy_before) / JOULE_PER_WH,
            })
            energy_before = energy
        mass = self.airframe.block.mass
        fw = self.flight_worthiness()
        spec = self.options.objective_spec
        return {
            "problem": self.problem, "objective_name": self.objective, "legs": legs,
            **({} if spec is None else {"objective_spec": spec.to_dict()}),
            "duration_s": sum(leg["duration_s"] for leg in legs),
            "battery_energy_used_Wh": energy_before / JOULE_PER_WH,
            "energy_limit_Wh": self.energy_budget_J() / JOULE_PER_WH,
            "final_distance_m": pyo.value(self.last_phase.final("distance")),
            "total_mass_kg": pyo.value(mass.total_mass), "spar_mass_kg": pyo.value(mass.spar_mass),
            "battery_mass_kg": pyo.value(mass.battery_mass),
            "wing_span_m": pyo.value(self.airframe.block.aero.wing.span),
            "max_von_mises_over_allowable": float(spanwise_table(self)["von_mises_over_allowable"].max()),
            "flight_conditions": len(self.airframe.block.conditions),
            "flight_worthiness": dict(fw.values),
            "requirements": {stage: [{"name": f.name, "required": f.required, "available": f.available,
                                      "units": f.units, "met": f.met} for f in findings]
                             for stage, findings in self.requirement_findings.items()},
            "initialization_notes": list(self.initialization_notes),
        }
