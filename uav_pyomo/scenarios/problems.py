"""DP, TP and DTP as one all-at-once NLP each: the full aircraft at every collocation node.

=========  ===============================================  ==========================================
problem    free                                             fixed
=========  ===============================================  ==========================================
DP         design variables (:meth:`Airframe.free_design`)  airspeed and flight-path-angle histories
TP         states, controls, duration                       baseline design
DTP        both                                             requirements only
=========  ===============================================  ==========================================

Objectives (``uav_pyomo.config.OBJECTIVES``):

- ``min_energy``: battery energy to climb from the initial state to the target altitude, level
  at both ends and at the initial airspeed at the top;
- ``min_time``: duration of the same climb (TP, DTP; DP's time is fixed by its flight path);
- ``max_range``: distance of a cruise from steady level flight at the cruise altitude and the
  baseline cruise airspeed, level throughout (``mission.cruise.altitude_mode = "level"``) or free
  in altitude and flight-path angle between the cruise's floor and ceiling (``"free"``; DP flies
  its baseline path, level, either way), on the energy budget or on the whole usable battery
  (``mission.cruise.energy_limit``);
- ``min_energy_level``: battery energy of a level leg (:class:`LevelLeg`, the phase ``cruise``)
  over a given distance at constant altitude, from steady flight at a free airspeed within the
  leg's bounds to steady flight at the same airspeed (no kinetic-energy credit), duration free.

``ScenarioOptions(objective_spec=...)`` (:class:`~uav_pyomo.scenarios.objectives.ObjectiveSpec`)
replaces the figure of merit of the objective's mission: a weighted sum of energy and time, or
any state (or the duration) at the phase's end; the objective name still states the mission.

In every problem, at every node: alpha, throttle and the horizontal-tail incidence are free (in
DP they follow from the prescribed path), the aircraft is trimmed (unless
``AirframeOptions.trim`` is False: the tail at a fixed incidence), stresses are within the
allowable, and the sizing manoeuvre (:mod:`uav_pyomo.scenarios.airframe`) holds. The battery state
of charge stays above its minimum and the current below the C-rate limit.

Building a :class:`Scenario` only declares its model; :meth:`Scenario.initialize` runs the staged
initialization (:mod:`uav_pyomo.scenarios.initialization`), :meth:`Scenario.solve` solves it.
:mod:`uav_pyomo.scenarios.run` composes build, initialization (with a coarse start where the
options ask for one), solve, certificate and report.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.config import ConfigError, UavConfig
from uav_pyomo.dae.phase import PathLimits, PhaseConfig
from uav_pyomo.dae.trajectory import Trajectory, set_objective
from uav_pyomo.dae.transcription import TranscriptionConfig
from uav_pyomo.scenarios.airframe import DEFAULT_WING_MESH, Airframe, AirframeOptions
from uav_pyomo.scenarios.initialization import StageLog, initialize_scenario
from uav_pyomo.scenarios.legs import LevelLeg
from uav_pyomo.scenarios.objectives import ObjectiveSpec
from uav_pyomo.scenarios.registry import (
    START_CHOICES,
    RunOptions,
    canonical_names,
    posable_problems,
    register_problem,
)
from uav_pyomo.scenarios.resolution import ResourceEstimate, check_nfe, estimate_resources

u = pyo.units

#: Finite elements per phase at the default resolution, graded geometrically from both phase
#: ends by :data:`GRID_GROWTH` (:meth:`TranscriptionConfig.graded`); the cruise's 10 do not
#: resolve its phugoid transients (measurements: benchmarks/TUNING.md, "Grids").
DEFAULT_NFE = {"climb": 8, "cruise": 10}
#: Growth of the elements from both phase ends towards the middle: the optima's transients sit at
#: both ends (benchmarks/TUNING.md, "Grids").
GRID_GROWTH = {"climb": 1.5, "cruise": 1.4}
#: IPOPT options of the scenarios: the monotone barrier update converged where the adaptive one
#: stalled on some problems (benchmarks/TUNING.md, "IPOPT options").
IPOPT_OPTIONS = {"tol": 1e-8, "mu_strategy": "monotone", "max_iter": 1000}
#: Added, per phase, for a scenario started from a coarse solution, which is close to its
#: optimum: a small initial barrier parameter keeps it there; the climb uses IPOPT's inertia-free
#: curvature test (MUMPS's delayed pivots at the published mesh asked for corrections at most
#: iterations); the cruise starts its bound multipliers at mu / slack, its optimum having both
#: trim controls at their limits (benchmarks/TUNING.md, "Coarse start").
COARSE_START_IPOPT_OPTIONS = {
    "climb": {"mu_init": 1e-4, "neg_curv_test_tol": 1e-11},
    "cruise": {"mu_init": 1e-2, "bound_push": 1e-3, "bound_frac": 1e-3,
               "bound_mult_init_method": "mu-based"},
}
OBJECTIVE_UNITS = {"min_energy": "J", "min_time": "s", "max_range": "m", "min_energy_level": "J"}
#: The objectives flown as the phase ``cruise`` (the others climb).
CRUISE_OBJECTIVES = ("max_range", "min_energy_level")


def scenario_phase_config(config: UavConfig, grid: str, altitude_range_m: tuple[float, float],
                          airspeed_range_m_s: tuple[float, float], nfe: int | None, ncp: int,
                          steady_initial: bool = True) -> PhaseConfig:
    """The phase configuration the scenarios fly: the mission's envelope and flight-worthiness
    limits on a graded grid.

    Parameters
    ----------
    config : UavConfig
        Its ``mission.limits`` (alpha, load factor), ``mission.flight_worthiness`` (load-factor
        range) and the battery's minimum state of charge.
    grid : {"climb", "cruise"}
        Which default grid (:data:`DEFAULT_NFE`, :data:`GRID_GROWTH`) the phase takes.
    altitude_range_m, airspeed_range_m_s : tuple of float
        (floor, ceiling) of the altitude (m) and (lower, upper) bounds of the airspeed (m/s).
    nfe : int or None
        Finite elements (None: the grid's default); ``ncp`` Radau points per element.
    steady_initial : bool
        Steady, trimmed flight at tau = 0 (the aircraft evaluated there too); a phase linked to
        a previous one starts where that one ends instead.
    """
    lim = config.mission.limits
    fw = config.mission.flight_worthiness
    limits = PathLimits(
        altitude_min_m=altitude_range_m[0], altitude_max_m=altitude_range_m[1],
        airspeed_min_m_s=airspeed_range_m_s[0], airspeed_max_m_s=airspeed_range_m_s[1],
        angle_of_attack_min_deg=lim.alpha_min_deg, angle_of_attack_max_deg=lim.alpha_max_deg,
        # no ballistic arcs, no pull-up past the data's limit (flight_worthiness)
        load_factor_min=fw.load_factor_min, load_factor_max=min(fw.load_factor_max, lim.load_factor),
        min_state_of_charge=config.battery.min_state_of_charge,
        max_battery_current_A=None,  # the battery block limits the C-rate itself
        stall_speed_margin=None)
    transcription = TranscriptionConfig.graded(nfe or DEFAULT_NFE[grid], growth=GRID_GROWTH[grid], ncp=ncp)
    return PhaseConfig(transcription=transcription, limits=limits, duration_max_s=20000.0,
                       steady_initial=steady_initial)


def mission_energy_budget_J(config: UavConfig, phase) -> float:
    """Energy the mission may use (J): ``mission.cruise.energy_budget_Wh``, or on the whole
    battery (``energy_limit = "usable_battery"``) the usable energy at the current design,
    (s0 - s_min) times the pack energy of ``phase``'s aircraft."""
    mission = config.mission
    if not mission.cruise.on_usable_battery:
        return mission.cruise.energy_budget_Wh * 3600.0
    capacity = pyo.value(phase.block.aircraft.battery_energy_capacity)
    return (mission.initial_state.state_of_charge - config.battery.min_state_of_charge) * capacity


@dataclass(frozen=True)
class ScenarioOptions:
    """Resolution of a scenario.

    Attributes
    ----------
    nfe : int or None
        Finite elements of the phase (None: :data:`DEFAULT_NFE`).
    ncp : int
        Radau collocation points per element, in [1, 5].
    airframe : AirframeOptions
    level_leg : LevelLeg
        The leg of the ``min_energy_level`` objective (unused by the others).
    start : str
        Where the initialization takes its trajectory guess (one of :data:`START_CHOICES`):
        ``polar``, the polar aircraft's trajectory optimum; ``coarse``, the same problem solved
        at the default mesh and grid (:meth:`coarse`), whose design, trajectory and sizing
        airspeed start this one; ``auto`` (default), ``coarse`` when the wing mesh is finer
        than the default in either direction, else ``polar`` (why: benchmarks/TUNING.md,
        "Coarse start").
    objective_spec : ObjectiveSpec or None
        What is minimised or maximised over the objective's mission (None: the built-in
        objective's own figure of merit).
    """

    nfe: int | None = None
    ncp: int = 3
    airframe: AirframeOptions = field(default_factory=AirframeOptions)
    start: str = "auto"
    level_leg: LevelLeg = field(default_factory=LevelLeg)
    objective_spec: ObjectiveSpec | None = None

    def __post_init__(self):
        if self.nfe is not None:
            check_nfe(self.nfe)
        if not isinstance(self.ncp, int) or not 1 <= self.ncp <= 5:
            raise ConfigError("ncp", self.ncp, "must be an integer in [1, 5]")
        if self.start not in START_CHOICES:
            raise ConfigError("start", self.start, f"allowed: {', '.join(START_CHOICES)}")
        if not isinstance(self.level_leg, LevelLeg):
            raise ConfigError("level_leg", self.level_leg, "must be a LevelLeg")
        if self.objective_spec is not None and not isinstance(self.objective_spec, ObjectiveSpec):
            raise ConfigError("objective_spec", self.objective_spec, "must be an ObjectiveSpec or None")
        if self.objective_spec is not None and self.objective_spec.leg is not None:
            raise ConfigError("objective.leg", self.objective_spec.leg,
                              "only for a mission of legs ([[legs]]): a single phase has no legs, omit it")

    @classmethod
    def from_run_options(cls, options: RunOptions) -> "ScenarioOptions":
        """The options a run's :class:`RunOptions` pose: its resolution and design list, its
        airframe components (``RunOptions.components``; None: the default airframe) and its
        objective spec."""
        design = dict(wing_mesh=options.mesh or DEFAULT_WING_MESH, free_design=options.free_design,
                      free_design_bounds=options.free_design_bounds)
        airframe = AirframeOptions(**design) if options.components is None \
            else options.components.airframe_options(**design)
        return cls(nfe=options.nfe, airframe=airframe, start=options.start,
                   objective_spec=options.objective_spec)

    def starts_from_coarse(self) -> bool:
        """Whether the initialization starts from the solved :meth:`coarse` scenario (``auto``:
        when the wing mesh is finer than the default, whatever the objective; see
        :data:`COARSE_START_IPOPT_OPTIONS`)."""
        if self.start == "auto":
            return any(n > d for n, d in zip(self.airframe.wing_mesh, DEFAULT_WING_MESH))
        return self.start == "coarse"

    def estimate(self, objective: str) -> ResourceEstimate:
        """Memory and time estimate of a scenario of ``objective`` at this resolution (its
        coarse start, smaller, runs first and is not counted)."""
        phase = "cruise" if objective in CRUISE_OBJECTIVES else "climb"
        conditions = (self.nfe or DEFAULT_NFE[phase]) * self.ncp + 1  # nodes and the sizing point
        return estimate_resources(self.airframe.wing_mesh, self.airframe.resolved_tail_mesh,
                                  conditions)

    def coarse(self) -> "ScenarioOptions":
        """These options at the default wing mesh (tail mesh derived from it) and grid, started
        from the polar trajectory."""
        return replace(self, nfe=None, start="polar",
                       airframe=replace(self.airframe, wing_mesh=DEFAULT_WING_MESH, tail_mesh=None))


class Scenario:
    """One of DP, TP, DTP for one objective: built by the constructor (components only), then
    :meth:`initialize`, then :meth:`solve`.

    Attributes
    ----------
    model : pyomo ConcreteModel
        ``model.airframe`` (design, masses, aerostructure), the phase block (``climb`` or
        ``cruise``), ``objective``; ``objective_physical`` (SI units).
    airframe : Airframe
    trajectory : Trajectory
    phase : uav_pyomo.dae.phase.Phase
    timings : dict
        Seconds spent in ``build`` and, once initialised, ``initialization`` (and per stage).
    initialized : bool
        Whether :meth:`initialize` has run.
    nlp : uav_pyomo.solver.CasadiNLP or None
        The full NLP converted by the initialization, shared by its trimmed-flight stage and
        :meth:`solve` (``nlp.times`` splits its conversion and derivative construction);
        released by :meth:`solve`.
    coarse_objective : float or None
        Objective (SI units) of the coarse solution the initialization started from, if any.
    initialization_notes : list of str
        What the initialization could not do and did instead (a skipped stage and its reason).

    Parameters
    ----------
    config : UavConfig
    problem, objective : str
        Configuration names (``DTP``, ``min_energy``).
    options : ScenarioOptions, optional
    """

    def __init__(self, config: UavConfig, problem: str, objective: str,
                 options: ScenarioOptions | None = None):
        canonical_names(problem, objective)  # unknown names and pairs that cannot be posed
        self.config, self.problem, self.objective = config, problem, objective
        self.options = options or ScenarioOptions()
        self.results = None
        self.nlp = None
        self.coarse_objective = None
        self.initialization_notes: list[str] = []
        self._at_point: dict[str, tuple] = {}  # name -> (point, value): :meth:`computed_at_point`
        began = time.perf_counter()
        self.model = pyo.ConcreteModel(name=f"{problem}_{objective}")
        self.airframe = Airframe(self.model, config, self.options.airframe)
        self.trajectory = Trajectory(self.model, self.airframe.performance())
        #: the resolved level leg of ``min_energy_level`` (None for the other objectives)
        self.leg = self.options.level_leg.resolved(config) if objective == "min_energy_level" else None
        self.phase_name = "cruise" if objective in CRUISE_OBJECTIVES else "climb"
        self.phase = self.trajectory.add_phase(self.phase_name, self._phase_config())
        mission = config.mission
        sizing_altitude = self.cruise_altitude_m if self.phase_name == "cruise" else mission.initial_state.altitude_m
        self.airframe.finalize(sizing_altitude)
        self._boundary_conditions()
        if problem in ("DP", "DTP"):
            self.airframe.free_design()
        if problem == "DP":
            self._fix_baseline_path()
        self._objective()
        self.timings = {"build": time.perf_counter() - began}
        self.initialized = False

    def initialize(self, start: "Scenario | None" = None, log: StageLog | None = None,
                   adjust_guess=None) -> dict:
        """Run the staged initialization; returns (and adds to :attr:`timings`) its seconds.

        Parameters
        ----------
        start : Scenario, optional
            A solved scenario of the same problem and objective (any mesh and grid) whose
            design, trajectory and sizing airspeed start this one; None: the polar aircraft's
            trajectory (:func:`uav_pyomo.scenarios.run.initialize` composes the coarse start
            that ``options.start`` may ask for).
        log : callable, optional
            ``log(stage, seconds)`` as each stage ends.
        adjust_guess : callable, optional
            ``adjust_guess(scenario)`` may change the design and trajectory guess after the
            trajectory stage (:func:`~uav_pyomo.scenarios.initialization.initialize_scenario`).
        """
        if start is not None and (start.problem, start.objective) != (self.problem, self.objective):
            raise ValueError(f"start: a {start.problem} {start.objective} scenario cannot start "
                             f"a {self.problem} {self.objective} one")
        timings = initialize_scenario(self, start, log, adjust_guess)
        self.timings.update(timings)
        self.initialized = True
        return timings

    # ------------------------------------------------------------------ set-up
    def _phase_config(self) -> PhaseConfig:
        cfg = self.config
        start = cfg.mission.initial_state
        cruise = cfg.mission.cruise
        if self.free_altitude:
            floor, ceiling = cruise.altitude_min_m, cruise.altitude_max_m
        else:
            # the altitude may go below the start by the configured margin only (default 0 m)
            floor = (start.altitude_m if self.phase_name == "climb" else self.cruise_altitude_m) \
                - cfg.mission.flight_worthiness.altitude_margin_below_start_m
            ceiling = PathLimits.altitude_max_m
        lim = cfg.mission.limits
        speeds = (lim.airspeed_min_m_per_s, lim.airspeed_max_m_per_s) if self.leg is None \
            else (self.leg.airspeed_min_m_s, self.leg.airspeed_max_m_s)
        return scenario_phase_config(cfg, self.phase_name, (floor, ceiling), speeds, self.options.nfe,
                                     self.options.ncp)

    def _boundary_conditions(self) -> None:
        mission = self.config.mission
        start = mission.initial_state
        phase = self.phase
        phase.fix_initial("distance", start.x_m)
        phase.fix_initial("battery_energy_used", 0.0)
        if self.phase_name == "climb":
            phase.fix_initial("altitude", start.altitude_m)
            phase.fix_initial("airspeed", start.airspeed_m_per_s)
            phase.fix_initial("flight_path_angle", math.radians(start.flight_path_angle_deg))
            phase.fix_final("altitude", mission.climb.target_altitude_m)
            phase.fix_final("airspeed", start.airspeed_m_per_s)
            phase.fix_final("flight_path_angle", 0.0)
            if not mission.climb.target_altitude_m > start.altitude_m:
                raise ConfigError("mission.climb.target_altitude_m", mission.climb.target_altitude_m,
                                  f"must be above the initial altitude {start.altitude_m} m")
        elif self.leg is not None:
            self._level_leg_conditions()
        else:
            if self.free_altitude:
                # level at the start; with the steady start (PhaseConfig.steady_initial) that is
                # steady level flight at the cruise altitude, free afterwards
                phase.fix_initial("flight_path_angle", 0.0)
            else:
                phase.hold("flight_path_angle", 0.0)  # level: the altitude ODE keeps h constant
            phase.fix_initial("altitude", mission.cruise.altitude_m)
            phase.fix_initial("airspeed", mission.baseline_trajectory.cruise_airspeed_m_per_s)
            if mission.cruise.on_usable_battery:
                # The battery block's state_of_charge_minimum (s0 - E / E_pack >= s_min at every
                # node) limits the energy; the phase's own limit is the same row: not posed twice.
                phase.block.state_of_charge_limit.deactivate()
            else:
                phase.final("battery_energy_used").setub(mission.cruise.energy_budget_Wh * 3600.0)
        phase.require_steady_final(self.steady_final_states())

    def _level_leg_conditions(self) -> None:
        """The level leg: level at its altitude, the distance flown (or the duration) fixed, the final airspeed
        the initial one (free within the leg's bounds, unless DP holds it) so that no kinetic
        energy is traded for distance."""
        phase = self.phase
        held = self.config.mission.baseline_trajectory.cruise_airspeed_m_per_s
        if self.problem == "DP" and not self.leg.airspeed_min_m_s <= held <= self.leg.airspeed_max_m_s:
            raise ConfigError("mission.baseline_trajectory.cruise_airspeed_m_per_s", held,
                              f"DP flies the level leg at it: must lie in the leg's airspeed bounds "
                              f"[{self.leg.airspeed_min_m_s:g}, {self.leg.airspeed_max_m_s:g}] m/s")
        phase.hold("flight_path_angle", 0.0)
        phase.fix_initial("altitude", self.leg.altitude_m)
        if self.leg.distance_m is not None:
            phase.fix_final("distance", self.config.mission.initial_state.x_m + self.leg.distance_m)
        else:
            phase.block.duration.fix(self.leg.duration_s)
        if self.problem != "DP":
            self.model.level_leg_same_airspeed = pyo.Constraint(
                expr=phase.final("airspeed") == phase.initial("airspeed"),
                doc="the level leg ends at the airspeed it started at (no kinetic-energy credit)")

    @property
    def cruise_altitude_m(self) -> float:
        """Altitude (m) a cruise phase starts at: the level leg's, else ``mission.cruise.altitude_m``."""
        return self.config.mission.cruise.altitude_m if self.leg is None else self.leg.altitude_m

    @property
    def free_altitude(self) -> bool:
        """Whether the phase is a cruise free in altitude and flight-path angle (TP and DTP with
        ``mission.cruise.altitude_mode = "free"``; DP flies its baseline path, level)."""
        return (self.objective == "max_range" and self.problem != "DP"
                and self.config.mission.cruise.free_altitude)

    def energy_budget_J(self) -> float:
        """Energy the cruise may use (J): :func:`mission_energy_budget_J` on the phase's battery."""
        return mission_energy_budget_J(self.config, self.phase)

    def steady_final_states(self) -> tuple:
        """States whose rate vanishes at tau = 1 by an explicit constraint: airspeed and
        flight-path angle, but not one the problem prescribes at every point (the cruise's level
        flight, DP's constant airspeeds: their rates are zero by the prescription; a cruise free
        in altitude ends steady in both). DP's climb
        prescribes gamma_max sin^2(pi tau), whose collocation polynomial is not exactly flat at
        tau = 1: its second-to-last point is left free for the steady end
        (:meth:`_fix_baseline_path`)."""
        if self.phase_name == "cruise":
            if self.problem == "DP":
                return ()
            return ("airspeed", "flight_path_angle") if self.free_altitude else ("airspeed",)
        return ("flight_path_angle",) if self.problem == "DP" else ("airspeed", "flight_path_angle")

    def _fix_baseline_path(self) -> None:
        """DP: airspeed and flight-path angle follow the configured baseline path."""
        path = self.config.mission.baseline_trajectory
        phase = self.phase
        if self.phase_name == "climb":
            phase.hold("airspeed", self.config.mission.initial_state.airspeed_m_per_s)
            gamma_max = math.radians(path.climb_max_flight_path_angle_deg)
            tau = phase.tau_values()
            phase.set_profile("flight_path_angle", gamma_max * np.sin(np.pi * tau) ** 2)
            # all but the second-to-last point: it makes the end steady (steady_final_states)
            free = list(phase.block.tau)[-2]
            for t in phase.block.tau:
                if t != free:
                    phase.state("flight_path_angle")[t].fix()
        else:
            phase.hold("airspeed", path.cruise_airspeed_m_per_s)

    @property
    def objective_units(self) -> str:
        """Units of :meth:`objective_value` (``''``: dimensionless)."""
        spec = self.options.objective_spec
        return OBJECTIVE_UNITS[self.objective] if spec is None else spec.units

    def _objective(self) -> None:
        phase = self.phase
        spec = self.options.objective_spec
        if spec is not None:
            expr, sense = spec.expression(phase)
            set_objective(self.model, expr, sense, doc=f"objective: {spec.describe()}")
            return
        if self.objective in ("min_energy", "min_energy_level"):
            expr, sense = phase.final("battery_energy_used"), "minimize"
        elif self.objective == "min_time":
            expr, sense = phase.block.duration, "minimize"
        else:
            expr, sense = phase.final("distance"), "maximize"
        set_objective(self.model, expr, sense, doc=f"objective ({self.objective_units})")

    # ------------------------------------------------------------------ solve
    def solve(self, progress=None, options: dict | None = None):
        """Solve with IPOPT (MUMPS) through the project's solver path; returns its results.

        IPOPT's options: :data:`IPOPT_OPTIONS`, with the phase's
        :data:`COARSE_START_IPOPT_OPTIONS` when the initialization started from a coarse
        solution, updated by ``options``.
        """
        from uav_pyomo.solver import solve

        if not self.initialized:
            raise RuntimeError(f"{self.problem} {self.objective}: initialize() the scenario "
                               "before solving it")
        # The NLP converted during the initialization, unless the model has changed since.
        nlp = self.nlp if self.nlp is not None and self.nlp.stale_reason() is None else None
        self.nlp = None  # released: the results hold what is needed
        started = (COARSE_START_IPOPT_OPTIONS[self.phase_name] if self.coarse_objective is not None
                   else {})
        self.results = solve(self.model, options={**IPOPT_OPTIONS, **started, **(options or {})},
                             progress=progress, nlp=nlp)
        return self.results

    def objective_value(self) -> float:
        return float(pyo.value(self.model.objective_physical))

    # ------------------------------------------------------------------ results
    def requirements(self) -> list:
        """The requirements sensitivities are reported for, as the configuration states them.

        Returns
        -------
        list of uav_pyomo.results.sensitivity.Requirement
            Climb: the target altitude and the airspeed at launch and arrival (one key sets
            both; DP holds it along the whole path). Cruise: the energy budget (the bound on the
            energy used; not on the whole battery, whose minimum state of charge is a number in
            the battery's equations) and the airspeed at the start of the cruise. Both: the battery mass,
            unless the problem designs it; the lower and upper limits of the angle of attack
            (every node and the sizing pull-up), of the tail incidence (every condition) and of
            every free design variable (one key bounds all control points of a distribution).
            Requirements a configuration key also sets elsewhere as a number baked into the
            model (the initial altitude: the altitude floor and the sizing air density) are left
            out: the sensitivity would miss those effects. The sizing pull-up's alpha and the tail
            incidence only where the airframe has them (``AirframeOptions.sizing``, ``tail``).
        """
        from uav_pyomo.results.sensitivity import Requirement
        from uav_pyomo.results.tables import display_units, units_of
        from uav_pyomo.scenarios.airframe import SIZING

        phase = self.phase
        airspeed = phase.state("airspeed")
        fixed_airspeeds = tuple(airspeed[t] for t in phase.block.tau if airspeed[t].fixed)
        if self.phase_name == "climb":
            requirements = [
                Requirement((phase.final("altitude"),), "mission.climb.target_altitude_m",
                            "target altitude", u.m),
                Requirement(fixed_airspeeds, "mission.initial_state.airspeed_m_per_s",
                            "airspeed at launch and arrival", u.m / u.s),
            ]
        else:
            requirements = [
                Requirement(fixed_airspeeds, "mission.baseline_trajectory.cruise_airspeed_m_per_s",
                            "airspeed at the start of the cruise", u.m / u.s),
            ] if fixed_airspeeds else []
            if self.leg is None and not self.config.mission.cruise.on_usable_battery:
                requirements.insert(0, Requirement(
                    (phase.final("battery_energy_used"),), "mission.cruise.energy_budget_Wh",
                    "energy budget", u.W * u.hour, bound="upper"))
        battery = self.airframe.block.mass.battery_mass
        if battery.fixed:
            requirements.append(Requirement((battery,), "battery.mass_kg", "battery mass", u.kg))
        aero = self.airframe.block.aero
        alpha = phase.state("angle_of_attack")
        design_bound = "design_bounds.{}.lower", "design_bounds.{}.upper"
        options = self.airframe.options
        limited = [
            (("mission.limits.alpha_min_deg", "mission.limits.alpha_max_deg"), "angle of attack",
             [alpha[t] for t in phase.block.tau] + ([aero.vlm.alpha[SIZING]] if options.sizing else [])),
            (tuple(k.format("tail_incidence_deg") for k in design_bound), "tail incidence",
             [aero.tail_incidence[c] for c in self.airframe.flown_conditions] if options.tail else []),
        ]
        design = {}
        for name, var, _ in self.airframe.design_variables():
            key = self.airframe.design_bound_key(name)
            if key is not None:
                design.setdefault(key, []).append(var)
        for key, variables in design.items():
            words = key.removesuffix("_m").removesuffix("_deg").replace("_cp", " control points")
            limited.append((tuple(k.format(key) for k in design_bound), words.replace("_", " "),
                            variables))
        for keys, words, variables in limited:
            free = tuple(var for var in variables if not var.fixed)
            if not free:
                continue
            units = display_units(units_of(free[0]))[1]
            for key, bound in zip(keys, ("lower", "upper")):
                requirements.append(Requirement(free, key, f"{bound} limit of the {words}", units,
                                                bound=bound))
        return requirements

    def tables(self) -> dict:
        from uav_pyomo.scenarios.reporting import scenario_tables

        return scenario_tables(self)

    def figures(self) -> dict:
        from uav_pyomo.scenarios.reporting import scenario_figures

        return scenario_figures(self)

    def computed_at_point(self, name: str, compute):
        """``compute()`` for the current point of the model's variables, computed once per point
        under ``name`` (a run's tables, figures and summary read the same reports)."""
        point = hash(tuple(var.value for var in self.model.component_data_objects(pyo.Var)))
        cached = self._at_point.get(name)
        if cached is None or cached[0] != point:
            cached = self._at_point[name] = (point, compute())
        return cached[1]

    def flight_worthiness(self):
        """:class:`~uav_pyomo.scenarios.flight_worthiness.FlightWorthinessReport` at the current
        point, computed once per point (tables, figures and summary of a run all read it; the
        static margin at every node costs two numpy aerostructure solves)."""
        from uav_pyomo.scenarios.flight_worthiness import FlightWorthinessReport, flight_worthiness_tables

        return self.computed_at_point(
            "flight worthiness", lambda: FlightWorthinessReport(*flight_worthiness_tables(self)))

    def summary(self) -> dict:
        from uav_pyomo.scenarios.reporting import scenario_summary

        return scenario_summary(self)


def _builder(problem: str, objective: str):
    def build(config: UavConfig, options: RunOptions) -> Scenario:
        return Scenario(config, problem, objective, ScenarioOptions.from_run_options(options))

    build.__name__ = build.__qualname__ = f"build_{problem.lower()}_{objective}"
    build.__doc__ = f"{problem} {objective} on the configuration (see :class:`Scenario`)."
    return build


def register_scenarios() -> None:
    """Register every meaningful (problem, objective) pair in the package's registry."""
    from uav_pyomo.config import OBJECTIVES
    from uav_pyomo.scenarios.registry import DEFAULT_REGISTRY

    for objective in OBJECTIVES:
        for problem in posable_problems(objective):
            if (problem, objective) not in DEFAULT_REGISTRY:
                register_problem(problem, objective)(_builder(problem, objective))


register_scenarios()
