"""A trajectory phase: normalised time, states, controls, collocation, aircraft and path constraints.

Each phase has its own ContinuousSet ``tau`` in [0, 1] and a ``duration`` Var (s); every ODE is
written as ``d(state)/dtau = duration * f(state, control)``, which keeps pyomo.dae's unit-unaware
sets harmless and allows a free final time. The phase is discretised in its constructor, *before*
anything is fixed or initialised (pyomo.dae leaves points it adds free and without values), and the
aircraft model, the atmosphere and the ODE are then built on the collocation nodes only (with Radau
there is no ODE at tau = 0).

Steady ends (issue 18): with ``PhaseConfig.steady_initial`` the aircraft is also evaluated at
tau = 0 (its own alpha and throttle there: the control Vars at tau = 0, which Radau's ODE does not
use) and the point-mass rates of airspeed and flight-path angle vanish there
(``initial_steady_flight``): the phase starts in steady, trimmed flight. :meth:`Phase.require_steady_final`
sets the tau-derivatives of airspeed and flight-path angle at tau = 1 (the last collocation
node, where the ODE holds) to zero (``final_steady_flight``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyomo.dae as dae
import pyomo.environ as pyo

from uav_pyomo.blocks.atmosphere import (ALTITUDE_DOMAIN, US1976_ALTITUDE_DOMAIN, AtmosphereConfig,
                                         build_atmosphere)
from uav_pyomo.blocks.block_tools import require_in_range, require_ordered
from uav_pyomo.dae.dynamics import (CONTROL_NAMES, MASS_STATE, STANDARD_GRAVITY_M_PER_S2, STATE_NAMES,
                                    point_mass_rates, state_names)
from uav_pyomo.dae.performance import (FlightConditions, burns_fuel, check_performance_block,
                                       extra_controls)
from uav_pyomo.dae.transcription import (ElementGrid, TranscriptionConfig, add_control_structure,
                                         discretize, normalised_time_set)

u = pyo.units

STATE_UNITS = {"distance": u.m, "altitude": u.m, "airspeed": u.m / u.s,
               "flight_path_angle": u.rad, "battery_energy_used": u.J, MASS_STATE: u.kg}
CONTROL_UNITS = {"angle_of_attack": u.rad, "throttle": u.dimensionless}
#: States whose rates vanish at a steady phase end.
STEADY_STATES = ("airspeed", "flight_path_angle")
_ODE_NAMES = {"distance": "distance_kinematics", "altitude": "altitude_kinematics",
              "airspeed": "tangential_equation_of_motion",
              "flight_path_angle": "normal_equation_of_motion",
              "battery_energy_used": "battery_energy_balance", MASS_STATE: "fuel_mass_balance"}
_ODE_DOCS = {"distance": "dx/dt = V cos(gamma)", "altitude": "dh/dt = V sin(gamma)",
             "airspeed": "m dV/dt = T cos(alpha) - D - m g sin(gamma)",
             "flight_path_angle": "m V dgamma/dt = L + T sin(alpha) - m g cos(gamma)",
             "battery_energy_used": "dE/dt = P_batt", MASS_STATE: "dm/dt = -fuel flow"}


@dataclass(frozen=True)
class PathLimits:
    """Path constraints of a phase (bounds hold at every point of the phase).

    Angles are in degrees here, at the user interface (the ``_deg`` fields); the model's Vars
    are in radians. The defaults are limits of a small electric UAV, not of the problem: each
    limit beyond the state and control bounds is switched off by ``None`` (or ``False``), and
    :meth:`Phase.path_limits` (printed by :meth:`TrajectoryProblem.summary`) lists every limit a
    built phase enforces, with its value and unit.

    Attributes
    ----------
    altitude_min_m, altitude_max_m : float
        Altitude range (m, bounds of the ``altitude`` state), within [-500, 32000] m (the widest
        atmosphere model, the 1976 US standard; :class:`PhaseConfig` checks them against its own
        model); the ceiling defaults to the top of the ISA troposphere, 11000 m, so any altitude
        the configuration accepts is within the limits.
    airspeed_min_m_s, airspeed_max_m_s : float
        Airspeed range (m/s, bounds of the ``airspeed`` state), minimum in (0, 1000] (thrust =
        eta P / V): up to 1000 m/s, Mach 3 at sea level, so that supersonic aircraft fit (the F-4
        example reaches 516 m/s, Mach 1.7; its tables end at Mach 1.8).
    flight_path_angle_min_deg, flight_path_angle_max_deg : float
        Flight-path angle range in degrees (bounds of the ``flight_path_angle`` state, in
        radians), within [-89, 89] deg.
    angle_of_attack_min_deg, angle_of_attack_max_deg : float
        Angle-of-attack range in degrees (bounds of the ``angle_of_attack`` control, in
        radians), within [-30, 30] deg.
    load_factor_min, load_factor_max : float or None
        L / (m g) range (default [-1, 3]), each within [-20, 20]; None drops that side.
    stall_speed_margin : float or None
        V >= margin * V_stall(1 g) = margin sqrt(2 m g / (rho S CL_max)), margin in [1, 3]
        (default 1.2); needs the aircraft's ``reference_area`` and ``lift_coefficient_max``;
        None disables.
    enforce_max_lift_coefficient : bool
        CL <= CL_max at every node (when the aircraft provides them); default True.
    min_state_of_charge : float or None
        s0 - E_used / capacity >= this, in [0, 1) (default 0.2; when the aircraft provides the
        capacity; s0 is the aircraft's ``initial_state_of_charge``, 1 when it gives none); None
        disables.
    max_battery_current_A : float or None
        Battery current limit (A, > 0, default 50; when the aircraft provides the current);
        None disables.
    """

    altitude_min_m: float = 0.0
    altitude_max_m: float = ALTITUDE_DOMAIN.high
    airspeed_min_m_s: float = 5.0
    airspeed_max_m_s: float = 35.0
    flight_path_angle_min_deg: float = -45.0
    flight_path_angle_max_deg: float = 45.0
    angle_of_attack_min_deg: float = -10.0
    angle_of_attack_max_deg: float = 15.0
    load_factor_min: float | None = -1.0
    load_factor_max: float | None = 3.0
    stall_speed_margin: float | None = 1.2
    enforce_max_lift_coefficient: bool = True
    min_state_of_charge: float | None = 0.2
    max_battery_current_A: float | None = 50.0

    def __post_init__(self):
        for name in ("altitude_min_m", "altitude_max_m"):
            require_in_range(name, getattr(self, name), US1976_ALTITUDE_DOMAIN.low,
                             US1976_ALTITUDE_DOMAIN.high)
        require_ordered("altitude_min_m", self.altitude_min_m, "altitude_max_m", self.altitude_max_m)
        require_in_range("airspeed_min_m_s", self.airspeed_min_m_s, 0.0, 1000.0, low_open=True)
        require_ordered("airspeed_min_m_s", self.airspeed_min_m_s,
                        "airspeed_max_m_s", self.airspeed_max_m_s)
        require_in_range("flight_path_angle_min_deg", self.flight_path_angle_min_deg, -89.0, 89.0)
        require_in_range("flight_path_angle_max_deg", self.flight_path_angle_max_deg, -89.0, 89.0)
        require_ordered("flight_path_angle_min_deg", self.flight_path_angle_min_deg,
                        "flight_path_angle_max_deg", self.flight_path_angle_max_deg)
        require_in_range("angle_of_attack_min_deg", self.angle_of_attack_min_deg, -30.0, 30.0)
        require_in_range("angle_of_attack_max_deg", self.angle_of_attack_max_deg, -30.0, 30.0)
        require_ordered("angle_of_attack_min_deg", self.angle_of_attack_min_deg,
                        "angle_of_attack_max_deg", self.angle_of_attack_max_deg)
        for name in ("load_factor_min", "load_factor_max"):
            if getattr(self, name) is not None:
                require_in_range(name, getattr(self, name), -20.0, 20.0)
        if self.load_factor_min is not None and self.load_factor_max is not None:
            require_ordered("load_factor_min", self.load_factor_min,
                            "load_factor_max", self.load_factor_max)
        if self.stall_speed_margin is not None:
            require_in_range("stall_speed_margin", self.stall_speed_margin, 1.0, 3.0)
        if self.min_state_of_charge is not None:
            require_in_range("min_state_of_charge", self.min_state_of_charge, 0.0, 1.0,
                             high_open=True)
        if self.max_battery_current_A is not None:
            require_in_range("max_battery_current_A", self.max_battery_current_A, 0.0, low_open=True)


@dataclass(frozen=True)
class PhaseConfig:
    """Options of one phase.

    Attributes
    ----------
    transcription : TranscriptionConfig
    limits : PathLimits
    duration_min_s, duration_max_s : float
        Bounds of the phase duration (s), 0 < min < max.
    throttle_fixed : float or None
        Fix the throttle at every point (0.0 for a glide); None leaves it free.
    steady_initial : bool
        Evaluate the aircraft at tau = 0 too and require dV/dt = 0 and dgamma/dt = 0 there
        (steady, trimmed flight at the phase start); default False.
    atmosphere : AtmosphereConfig
        The atmosphere model at the phase's points (default the ISA troposphere; 'us1976' to
        32 km); the altitude limits must lie within its range.
    """

    transcription: TranscriptionConfig = field(default_factory=TranscriptionConfig)
    limits: PathLimits = field(default_factory=PathLimits)
    duration_min_s: float = 0.1
    duration_max_s: float = 7200.0
    throttle_fixed: float | None = None
    steady_initial: bool = False
    atmosphere: AtmosphereConfig = field(default_factory=AtmosphereConfig)

    def __post_init__(self):
        require_in_range("duration_min_s", self.duration_min_s, 0.0, low_open=True)
        domain = self.atmosphere.altitude_domain
        for name in ("altitude_min_m", "altitude_max_m"):
            require_in_range(f"limits.{name}", getattr(self.limits, name), domain.low, domain.high)
        require_ordered("duration_min_s", self.duration_min_s, "duration_max_s", self.duration_max_s)
        if self.throttle_fixed is not None:
            require_in_range("throttle_fixed", self.throttle_fixed, 0.0, 1.0)


class Phase:
    """One flight phase built on ``block`` (an empty Block) for ``aircraft``.

    After construction the block holds: ``tau``, ``duration`` (s), the state Vars of
    :attr:`state_names` (``STATE_NAMES``, and ``mass`` for an aircraft that burns fuel) indexed
    by tau with DerivativeVars ``d_<state>`` (derivative w.r.t. tau, so in the state's units),
    the control Vars ``angle_of_attack`` and ``throttle``, the node set ``nodes`` (collocation
    nodes), sub-blocks ``atmosphere`` and ``aircraft`` built on ``nodes``, the ODE constraints and
    the path constraints. The aircraft model may add extra per-node controls
    (:meth:`control_names`; protocol in :mod:`uav_pyomo.dae.performance`).

    Units: every Var is in SI units with angles in radians, and so are the values the methods
    take (:meth:`fix_final`, :meth:`require_final`, :meth:`guess_linear`); only
    :class:`PathLimits` (``_deg`` fields) and the tables (``_deg`` columns) use degrees.
    """

    def __init__(self, block: pyo.Block, aircraft, config: PhaseConfig | None = None):
        self.block = block
        self.aircraft = aircraft
        self.config = config or PhaseConfig()
        #: Whether the aircraft burns fuel (then the mass is a state; see uav_pyomo.dae.performance).
        self.burns_fuel = burns_fuel(aircraft)
        self.state_names = state_names(self.burns_fuel)
        #: Constraint name -> (label, lower, upper, unit) of each :meth:`require_path` limit.
        self._user_path_limits: dict[str, tuple] = {}
        limits = self.config.limits
        b = block
        b.tau = normalised_time_set(self.config.transcription)
        b.duration = pyo.Var(bounds=(self.config.duration_min_s, self.config.duration_max_s),
                             initialize=max(self.config.duration_min_s, 10.0), units=u.s,
                             doc="Phase duration (s)")
        state_bounds = {
            "distance": (None, None),
            "altitude": (limits.altitude_min_m, limits.altitude_max_m),
            "airspeed": (limits.airspeed_min_m_s, limits.airspeed_max_m_s),
            "flight_path_angle": (math.radians(limits.flight_path_angle_min_deg),
                                  math.radians(limits.flight_path_angle_max_deg)),
            "battery_energy_used": (0.0, None),
            MASS_STATE: (0.0, None),
        }
        for name in self.state_names:
            low, high = state_bounds[name]
            start = 0.0 if low is None else (low if high is None else 0.5 * (low + high))
            b.add_component(name, pyo.Var(b.tau, units=STATE_UNITS[name], bounds=state_bounds[name],
                                          initialize=start, doc=f"State {name}"))
            b.add_component(f"d_{name}", dae.DerivativeVar(
                b.component(name), wrt=b.tau, units=STATE_UNITS[name], initialize=0.0,
                doc=f"d {name} / d tau"))
        b.angle_of_attack = pyo.Var(
            b.tau, units=u.rad, initialize=math.radians(2.0),
            bounds=(math.radians(limits.angle_of_attack_min_deg),
                    math.radians(limits.angle_of_attack_max_deg)), doc="Control: angle of attack")
        b.throttle = pyo.Var(b.tau, units=u.dimensionless, bounds=(0.0, 1.0), initialize=0.5,
                             doc="Control: throttle")
        self.grid: ElementGrid = discretize(b, self.config.transcription)
        b.nodes = pyo.Set(initialize=self.grid.collocation_keys(), ordered=True,
                          doc="Collocation nodes (where the ODE holds)")
        first = [b.tau.first()] if self.config.steady_initial else []
        b.aircraft_points = pyo.Set(
            initialize=first + list(self.grid.collocation_keys()), ordered=True,
            doc="Where the aircraft is evaluated and the path constraints hold: the collocation "
                "nodes (and tau = 0 with a steady start)")
        for control in CONTROL_NAMES:
            add_control_structure(b, b.component(control), self.grid, self.config.transcription)
        if self.config.throttle_fixed is not None:
            for t in b.tau:
                b.throttle[t].fix(self.config.throttle_fixed)
            for name in ("throttle_degree_reduction", "throttle_continuity"):
                if b.component(name) is not None:
                    b.component(name).deactivate()
        b.gravity = pyo.Param(initialize=STANDARD_GRAVITY_M_PER_S2, units=u.m / u.s**2)
        b.atmosphere = pyo.Block()
        build_atmosphere(b.atmosphere, b.aircraft_points, altitude=b.altitude,
                         config=self.config.atmosphere)
        b.aircraft = pyo.Block()
        atmosphere = b.atmosphere
        aircraft.build(b.aircraft, FlightConditions(
            nodes=b.aircraft_points, altitude=b.altitude, airspeed=b.airspeed,
            angle_of_attack=b.angle_of_attack, throttle=b.throttle,
            battery_energy_used=b.battery_energy_used, density=atmosphere.density,
            temperature=atmosphere.temperature, speed_of_sound=atmosphere.speed_of_sound,
            dynamic_viscosity=atmosphere.dynamic_viscosity))
        check_performance_block(b.aircraft, b.aircraft_points, fuel=self.burns_fuel)
        if self.burns_fuel:  # a start away from zero, where the dynamics divide by the mass
            for t in b.tau:
                b.mass[t].set_value(pyo.value(b.aircraft.mass))
        self._build_equations_of_motion()
        self._build_path_constraints()

    # ------------------------------------------------------------------ model
    def mass(self, n):
        """The aircraft's mass at aircraft point ``n`` (kg): the mass state of a fuel-burning
        aircraft, else the aircraft block's scalar ``mass``."""
        return self.block.mass[n] if self.burns_fuel else self.block.aircraft.mass

    def weight(self, n):
        """m g at aircraft point ``n`` (N)."""
        return self.mass(n) * self.block.gravity

    def rates(self, n):
        """Point-mass time derivatives (Pyomo expressions, order of :attr:`state_names`) at
        aircraft point ``n``."""
        b = self.block
        craft = b.aircraft
        return point_mass_rates(b.airspeed[n], b.flight_path_angle[n], b.angle_of_attack[n],
                                craft.lift[n], craft.drag[n], craft.thrust[n],
                                craft.battery_power[n], self.mass(n), b.gravity, pyo.cos, pyo.sin,
                                fuel_flow=craft.fuel_flow[n] if self.burns_fuel else None)

    def _build_equations_of_motion(self) -> None:
        b = self.block
        rates = self.rates
        for index, name in enumerate(self.state_names):
            derivative = b.component(f"d_{name}")
            b.add_component(_ODE_NAMES[name], pyo.Constraint(
                b.nodes, rule=lambda _, n, i=index, d=derivative: d[n] == b.duration * rates(n)[i],
                doc=f"{_ODE_DOCS[name]}, in normalised time (d/dtau = duration d/dt)"))
        if self.config.steady_initial:
            first = b.tau.first()
            index = {name: STATE_NAMES.index(name) for name in STEADY_STATES}
            b.initial_steady_flight = pyo.Constraint(
                STEADY_STATES, rule=lambda _, name: rates(first)[index[name]] == 0.0,
                doc="steady start: dV/dt = 0 and dgamma/dt = 0 at tau = 0 (the aircraft flown "
                    "there by its own alpha and throttle)")

    def require_steady_final(self, states=STEADY_STATES) -> None:
        """Require d(state)/dtau = 0 at tau = 1 (the last collocation node) for each of
        ``states`` (a subset of :data:`STEADY_STATES`): the phase ends in steady flight. A state
        fixed at every point (a prescribed path) needs none: leave it out."""
        states = tuple(states)
        unknown = set(states) - set(STEADY_STATES)
        if unknown:
            raise ValueError(f"steady final states: {sorted(unknown)} not in {STEADY_STATES}")
        b = self.block
        last = b.tau.last()
        if b.component("final_steady_flight") is not None:
            b.del_component(b.final_steady_flight)
        if states:
            b.final_steady_flight = pyo.Constraint(
                states, rule=lambda _, name: b.component(f"d_{name}")[last] == 0.0,
                doc="steady end: dV/dtau = 0 and dgamma/dtau = 0 at tau = 1")

    def endpoint_rates(self) -> dict:
        """Time derivatives (dV/dt in m/s^2, dgamma/dt in 1/s) at both phase ends: at tau = 1 the
        collocated derivatives, at tau = 0 the point-mass rates where the aircraft is evaluated
        there (steady start; else NaN)."""
        b = self.block
        duration = pyo.value(b.duration)
        out = {}
        first, last = b.tau.first(), b.tau.last()
        for name in STEADY_STATES:
            out[("final", name)] = pyo.value(b.component(f"d_{name}")[last]) / duration
            out[("initial", name)] = (pyo.value(self.rates(first)[STATE_NAMES.index(name)])
                                      if first in b.aircraft_points else math.nan)
        return out

    def _build_path_constraints(self) -> None:
        b = self.block
        craft = b.aircraft
        limits = self.config.limits
        weight = self.weight
        has = craft.component
        if limits.enforce_max_lift_coefficient and has("lift_coefficient") is not None \
                and has("lift_coefficient_max") is not None:
            b.lift_coefficient_limit = pyo.Constraint(
                b.aircraft_points, rule=lambda _, n: craft.lift_coefficient[n] <= craft.lift_coefficient_max,
                doc="CL <= CL_max")
        if limits.stall_speed_margin is not None and has("reference_area") is not None \
                and has("lift_coefficient_max") is not None:
            margin_squared = limits.stall_speed_margin**2
            b.stall_speed_margin = pyo.Constraint(
                b.aircraft_points, rule=lambda _, n: 0.5 * b.atmosphere.density[n] * b.airspeed[n] ** 2
                * craft.reference_area * craft.lift_coefficient_max >= margin_squared * weight(n),
                doc="V >= margin V_stall(1 g): q S CL_max >= margin^2 m g")
        points = b.aircraft_points
        if limits.load_factor_max is not None:
            b.load_factor_max_limit = pyo.Constraint(
                points, rule=lambda _, n: craft.lift[n] <= limits.load_factor_max * weight(n),
                doc="L <= n_max m g")
        if limits.load_factor_min is not None:
            b.load_factor_min_limit = pyo.Constraint(
                points, rule=lambda _, n: craft.lift[n] >= limits.load_factor_min * weight(n),
                doc="L >= n_min m g")
        if limits.max_battery_current_A is not None and has("battery_current") is not None:
            b.battery_current_limit = pyo.Constraint(
                points, rule=lambda _, n: craft.battery_current[n] <= limits.max_battery_current_A * u.A,
                doc="I_batt <= I_max")
        if limits.min_state_of_charge is not None and has("battery_energy_capacity") is not None:
            # s0 is mission data, fixed when the phase is built
            start = pyo.value(craft.initial_state_of_charge) if has("initial_state_of_charge") is not None else 1.0
            # as a fraction of the capacity: an O(1) row, whose slack (up to the usable fraction)
            # times its multiplier is the complementarity IPOPT and the certificate see; in joules
            # an inactive limit's slack of 1e5-1e6 J turned a multiplier of 1e-11 into 1e-6
            b.state_of_charge_limit = pyo.Constraint(
                points, rule=lambda _, n: b.battery_energy_used[n] / craft.battery_energy_capacity
                <= start - limits.min_state_of_charge,
                doc="state of charge s0 - E_used / capacity >= minimum (s0 = 1 unless the aircraft gives it)")

    def path_limits(self) -> pd.DataFrame:
        """Every limit the phase enforces at its points, as built (deactivated ones left out).

        Returns
        -------
        pandas.DataFrame
            One row per limit: ``limit`` (what is bounded), ``lower`` and ``upper`` (NaN: none),
            ``unit`` (angles in degrees, the unit of :class:`PathLimits`), ``component`` (the
            bounded Var or the constraint), ``source`` (the :class:`PathLimits` field or where
            the bound comes from). The state and control bounds come first, then the limits
            :class:`PathLimits` adds as constraints when the aircraft provides what they need,
            then the user's :meth:`require_path` limits (in SI units; an equality has
            ``lower == upper``).
        """
        b = self.block
        craft = b.aircraft
        limits = self.config.limits
        rows = []

        def add(limit, lower, upper, unit, component, source):
            if component is not None and component.active:
                rows.append((limit, math.nan if lower is None else float(lower),
                             math.nan if upper is None else float(upper), unit,
                             component.local_name, source))

        add("altitude", limits.altitude_min_m, limits.altitude_max_m, "m", b.altitude,
            "altitude_min_m, altitude_max_m")
        add("airspeed", limits.airspeed_min_m_s, limits.airspeed_max_m_s, "m/s", b.airspeed,
            "airspeed_min_m_s, airspeed_max_m_s")
        add("flight-path angle", limits.flight_path_angle_min_deg, limits.flight_path_angle_max_deg,
            "deg", b.flight_path_angle, "flight_path_angle_min_deg, flight_path_angle_max_deg")
        add("angle of attack", limits.angle_of_attack_min_deg, limits.angle_of_attack_max_deg,
            "deg", b.angle_of_attack, "angle_of_attack_min_deg, angle_of_attack_max_deg")
        if self.config.throttle_fixed is None:
            add("throttle", b.throttle[b.tau.first()].lb, b.throttle[b.tau.first()].ub, "-",
                b.throttle, "the throttle's range")
        inside = list(b.tau)[1]  # a point with the path bounds only
        if b.battery_energy_used[inside].lb is not None:
            add("battery energy used", b.battery_energy_used[inside].lb, None, "J",
                b.battery_energy_used, "energy is not recharged")
        if self.burns_fuel and b.mass[inside].lb is not None:
            add("mass", b.mass[inside].lb, None, "kg", b.mass, "mass is positive")
        add("load factor L / (m g)", None, limits.load_factor_max, "-",
            b.component("load_factor_max_limit"), "load_factor_max")
        add("load factor L / (m g)", limits.load_factor_min, None, "-",
            b.component("load_factor_min_limit"), "load_factor_min")
        if b.component("lift_coefficient_limit") is not None:
            add("lift coefficient CL", None, pyo.value(craft.lift_coefficient_max), "-",
                b.lift_coefficient_limit, "enforce_max_lift_coefficient; CL_max of the aircraft")
        add("airspeed / stall speed V / V_stall(1 g)", limits.stall_speed_margin, None, "-",
            b.component("stall_speed_margin"), "stall_speed_margin")
        add("state of charge", limits.min_state_of_charge, None, "-",
            b.component("state_of_charge_limit"), "min_state_of_charge")
        add("battery current", None, limits.max_battery_current_A, "A",
            b.component("battery_current_limit"), "max_battery_current_A")
        for name, (label, lower, upper, unit) in self._user_path_limits.items():
            add(label, lower, upper, unit, b.component(name), "require_path")
        return pd.DataFrame(rows, columns=["limit", "lower", "upper", "unit", "component", "source"])

    # ------------------------------------------------------------------ access
    def state(self, name: str):
        """State or control Var (indexed by tau)."""
        if name not in self.state_names + CONTROL_NAMES:
            raise ValueError(f"{name!r} is not a state or control; choose from "
                             f"{self.state_names + CONTROL_NAMES}")
        return self.block.component(name)

    def control_names(self) -> tuple[str, ...]:
        """``CONTROL_NAMES`` followed by the aircraft's extra per-node controls."""
        return CONTROL_NAMES + tuple(extra_controls(self.aircraft, self.block.aircraft))

    def control(self, name: str):
        """A control by name: the phase's Var (indexed by tau) for alpha and throttle, the aircraft's
        node mapping for an extra control."""
        if name in CONTROL_NAMES:
            return self.block.component(name)
        extra = extra_controls(self.aircraft, self.block.aircraft)
        if name not in extra:
            raise ValueError(f"{name!r} is not a control of {self.block.name}; choose from "
                             f"{CONTROL_NAMES + tuple(extra)}")
        return extra[name]

    def initial(self, name: str):
        """VarData of ``name`` at tau = 0."""
        return self.state(name)[self.block.tau.first()]

    def final(self, name: str):
        """VarData of ``name`` at tau = 1."""
        return self.state(name)[self.block.tau.last()]

    def fix_initial(self, name: str, value: float) -> None:
        """Fix state or control ``name`` at tau = 0 to ``value`` in its SI units (angles in
        radians, the model's convention; degrees are for :class:`PathLimits` and tables)."""
        self.initial(name).fix(value)

    def fix_final(self, name: str, value: float) -> None:
        """Fix state or control ``name`` at tau = 1 to ``value`` in its SI units (angles in
        radians)."""
        self.final(name).fix(value)

    def require_initial(self, quantity, *, equal: float | None = None, lower: float | None = None,
                        upper: float | None = None, label: str | None = None) -> pyo.Constraint:
        """Constrain ``quantity`` at tau = 0; see :meth:`require_final`. An aircraft output there
        needs the aircraft evaluated at tau = 0 (``PhaseConfig.steady_initial``)."""
        return self._require_at(self.block.tau.first(), "initial", quantity, equal, lower, upper,
                                label)

    def require_final(self, quantity, *, equal: float | None = None, lower: float | None = None,
                      upper: float | None = None, label: str | None = None) -> pyo.Constraint:
        """Constrain ``quantity`` at tau = 1: ``== equal``, or ``lower <= . <= upper``.

        Parameters
        ----------
        quantity : str or callable
            A state or control name (:meth:`state`), the name of an output of the aircraft block
            or the atmosphere block indexed by the aircraft points (``lift_coefficient``,
            ``battery_current``, ``speed_of_sound``...), or ``rule(block, t)`` returning a
            Pyomo expression of the phase block at point ``t`` (the final Mach number:
            ``lambda b, t: b.airspeed[t] / b.atmosphere.speed_of_sound[t]``).
        equal, lower, upper : float, optional
            Values in the quantity's SI units (angles in radians, as in the model); give
            ``equal`` or at least one of ``lower`` and ``upper``.
        label : str, optional
            Name of the constraint, ``final_<label>`` on the phase block; default the quantity's
            name (required for a callable).

        Returns
        -------
        pyomo Constraint
            The new constraint (listed by :meth:`boundary_requirements`). Fixing a state
            (:meth:`fix_final`) is the cheaper way to prescribe its value.
        """
        return self._require_at(self.block.tau.last(), "final", quantity, equal, lower, upper, label)

    def require_path(self, quantity, *, lower: float | None = None, upper: float | None = None,
                     equal: float | None = None, label: str | None = None,
                     points: str = "aircraft") -> pyo.Constraint:
        """Constrain ``quantity`` at every point of the phase: ``== equal``, or
        ``lower <= . <= upper``.

        Parameters
        ----------
        quantity : str or callable
            As in :meth:`require_final`: a state or control name, an output of the aircraft or
            atmosphere block by name (``lift_coefficient``, ``battery_current``), or
            ``rule(block, t)`` returning a Pyomo expression at point ``t`` (a dynamic pressure:
            ``lambda b, t: 0.5 * b.atmosphere.density[t] * b.airspeed[t] ** 2``).
        lower, upper, equal : float, optional
            Values in the quantity's SI units (angles in radians); give ``equal`` or at least one
            of ``lower`` and ``upper``.
        label : str, optional
            Name of the constraint, ``path_<label>`` on the phase block; default the quantity's
            name (required for a callable).
        points : {"aircraft", "tau"}
            Where it holds: ``"aircraft"``, the aircraft points (``block.aircraft_points``: the
            collocation nodes, and tau = 0 with a steady start), where the path limits hold;
            ``"tau"``, every tau point (a state or control only, which exist there).

        Returns
        -------
        pyomo Constraint
            The new constraint, indexed by the points (listed by :meth:`path_limits` and so by
            the problem's summary).
        """
        b = self.block
        if points not in _PATH_POINTS:
            raise ValueError(f"require_path: points={points!r}; choose from {sorted(_PATH_POINTS)}")
        index = b.aircraft_points if points == "aircraft" else b.tau
        if points == "tau" and (callable(quantity) or quantity not in self.state_names + CONTROL_NAMES):
            raise ValueError(f"require_path: points='tau' takes a state or control "
                             f"{self.state_names + CONTROL_NAMES}, not {quantity!r}; the aircraft "
                             f"and atmosphere outputs exist at points='aircraft' only")
        label, quantity_at, constraint = self._add_requirement(
            "require_path", "path", quantity, label, (equal, lower, upper), index=index, where=points)
        self._user_path_limits[constraint.local_name] = (
            label, lower if equal is None else equal, upper if equal is None else equal,
            _si_text(quantity_at(index.first())))
        return constraint

    def _require_at(self, t, end: str, quantity, equal, lower, upper, label) -> pyo.Constraint:
        return self._add_requirement(f"require_{end}", end, quantity, label, (equal, lower, upper),
                                     point=t, where=end)[2]

    def _add_requirement(self, caller: str, prefix: str, quantity, label, bounds, *, where: str,
                         point=None, index=None):
        """Add ``<prefix>_<label>``: ``quantity`` within ``bounds`` = (equal, lower, upper), at
        ``point`` (a scalar constraint, ``where`` naming the end) or at every point of ``index``
        (``where`` naming the points). Returns (label, ``t -> expression``, the constraint)."""
        equal, lower, upper = bounds
        _check_requirement(caller, equal, lower, upper)
        if callable(quantity) and label is None:
            raise ValueError(f"{caller}: a callable quantity needs a label")
        label = label or quantity
        quantity_at = self._quantity_getter(caller, quantity, where)
        name = f"{prefix}_{label}"
        text = _bounds_text(label, equal, lower, upper)
        if index is None:
            expr = quantity_at(point)  # before the name check: a quantity missing there fails first
            constraint = pyo.Constraint(expr=_bounded(expr, equal, lower, upper),
                                        doc=f"{text} at the {where} point (SI units)")
        else:
            constraint = pyo.Constraint(
                index, rule=lambda _, t: _bounded(quantity_at(t), equal, lower, upper),
                doc=f"{text} at every {where} point (SI units)")
        if self.block.component(name) is not None:
            raise ValueError(f"{self.block.name} already has a constraint {name!r}; give another label")
        self.block.add_component(name, constraint)
        return label, quantity_at, constraint

    def _quantity_getter(self, caller: str, quantity, where: str):
        """``t -> expression`` of ``quantity`` (a name or ``rule(block, t)``); a name is checked
        now, so a bad one fails before any constraint is built."""
        if callable(quantity):
            return lambda t: quantity(self.block, t)
        if not isinstance(quantity, str):
            raise TypeError(f"{caller}: quantity must be a name or rule(block, t), not "
                            f"{type(quantity).__name__}")
        self._quantity_component(quantity)
        return lambda t: self._quantity_at(quantity, t, where)

    def _quantity_component(self, name: str):
        """The indexed component of a state, control or aircraft/atmosphere output ``name``."""
        b = self.block
        if name in self.state_names + CONTROL_NAMES:
            return self.state(name)
        for owner in (b.aircraft, b.atmosphere):
            component = owner.component(name)
            if component is not None and component.is_indexed() and \
                    set(component.index_set()) >= set(b.aircraft_points):
                return component
        raise ValueError(f"{name!r} is neither a state or control {self.state_names + CONTROL_NAMES} "
                         f"nor an output of {b.name}'s aircraft or atmosphere at its points")

    def _quantity_at(self, name: str, t, where: str):
        component = self._quantity_component(name)
        if name not in self.state_names + CONTROL_NAMES and t not in self.block.aircraft_points:
            raise ValueError(f"{name!r} is evaluated at the aircraft points only; at the "
                             f"{where} point it needs PhaseConfig(steady_initial=True)")
        return component[t]

    def boundary_requirements(self) -> pd.DataFrame:
        """The states fixed or bounded at either end beyond their path bounds (an energy budget)
        and the constraints :meth:`require_initial` and :meth:`require_final` added: columns
        ``end``, ``quantity``, ``requirement`` (text, SI units)."""
        b = self.block
        inside = list(b.tau)[1]  # a point with the path bounds only
        rows = []
        for name in self.state_names:
            units = STATE_UNITS[name]
            if all(self.state(name)[t].fixed for t in b.tau):
                rows.append(("every point", name, f"= {self.values(name)[0]:g} {units} (held)"))
                continue
            path_bounds = self.state(name)[inside].bounds
            for end, var in (("initial", self.initial(name)), ("final", self.final(name))):
                if var.fixed:
                    rows.append((end, name, f"= {var.value:g} {units} (fixed)"))
                elif var.bounds != path_bounds:
                    rows.append((end, name, f"in [{_text(var.lb, '-inf')}, "
                                            f"{_text(var.ub, 'inf')}] {units} (bounds)"))
        for con in b.component_objects(pyo.Constraint, descend_into=False):
            if con.active and con.local_name.startswith(("initial_", "final_")):
                end, quantity = con.local_name.split("_", 1)
                if con.is_indexed():
                    requirement = con.doc
                elif con.equality:
                    requirement = f"= {con.ub:g}"
                else:
                    requirement = f"in [{_text(con.lb, '-inf')}, {_text(con.ub, 'inf')}]"
                rows.append((end, quantity, requirement))
        return pd.DataFrame(rows, columns=["end", "quantity", "requirement"])

    def hold(self, name: str, value: float) -> None:
        """Fix ``name`` to ``value`` (SI units, angles in radians) at every point (for example a
        level cruise: gamma = 0)."""
        for t in self.block.tau:
            self.state(name)[t].fix(value)

    def tau_values(self) -> np.ndarray:
        return np.array(list(self.block.tau), dtype=float)

    def values(self, name: str) -> np.ndarray:
        """Values of a state or control at every tau point (None -> nan)."""
        var = self.state(name)
        return np.array([np.nan if var[t].value is None else var[t].value for t in self.block.tau])

    def node_values(self, name: str) -> np.ndarray:
        """Values of a state or control (extra controls included) at the collocation nodes, shape
        (nfe, ncp) (a control polynomial's data); None -> nan."""
        var = self.state(name) if name in self.state_names else self.control(name)
        return np.array([[var[key].value for key in element] for element in self.grid.node_keys],
                        dtype=float)

    def set_node_values(self, name: str, values: np.ndarray) -> None:
        """Set a control at the collocation nodes from ``values`` (broadcast to (nfe, ncp)); fixed
        values are kept."""
        var = self.control(name)
        values = np.broadcast_to(np.asarray(values, dtype=float), (self.grid.nfe, self.grid.ncp))
        for element, row in zip(self.grid.node_keys, values):
            for key, value in zip(element, row):
                if not var[key].fixed:
                    var[key].set_value(float(value), skip_validation=True)

    def timeseries(self) -> pd.DataFrame:
        """States and controls at every point in time order (angles also in degrees, ``_deg``).

        Controls are their collocation polynomials evaluated at each point (at the nodes these are
        the values; at tau = 0 with Radau, where no ODE uses the control Var, the extrapolation,
        but with a steady start, where the aircraft flies the control Vars' values at tau = 0).
        """
        tau = self.grid.exact_points()
        table = {"time_s": tau * self.duration_value()}
        for name in self.state_names:
            table[name] = self.values(name)
        for name in CONTROL_NAMES:
            table[name] = self.grid.evaluate(self.node_values(name), tau)
            if self.config.steady_initial:  # the aircraft flies the control Var's value there
                value = self.state(name)[self.block.tau.first()].value
                table[name][0] = np.nan if value is None else value
        for name in ("flight_path_angle", "angle_of_attack"):
            table[f"{name}_deg"] = np.degrees(table[name])
        return pd.DataFrame(table)

    def duration_value(self) -> float:
        return float(pyo.value(self.block.duration))

    # ------------------------------------------------------------------ initial guess
    def initialize_aircraft(self) -> None:
        """Let the aircraft model initialise its block from the current guess (if it can)."""
        if hasattr(self.aircraft, "initialize"):
            self.aircraft.initialize(self.block.aircraft)

    def guess_linear(self, initial: dict, final: dict, duration_s: float,
                     controls: dict | None = None) -> None:
        """Initial guess: states linear in tau from ``initial`` to ``final`` (missing final = initial),
        derivatives equal to the guess's slope, controls constant; fixed values are kept."""
        b = self.block
        if not b.duration.fixed:
            b.duration.set_value(duration_s)
        tau = self.tau_values()
        for name in self.state_names:
            start = initial.get(name, 0.0)
            end = final.get(name, start)
            self._set_profile(name, start + (end - start) * tau)
        for name, value in (controls or {}).items():
            self._set_profile(name, np.full(tau.size, value))

    def set_profile(self, name: str, values: np.ndarray) -> None:
        """Set a state or control at every tau point (fixed points are left unchanged) and, for a
        state, its tau-derivative to the slope of the profile."""
        self._set_profile(name, np.asarray(values, dtype=float))

    def _set_profile(self, name: str, values: np.ndarray) -> None:
        var = self.state(name)
        for t, value in zip(self.block.tau, values):
            if not var[t].fixed:
                var[t].set_value(float(value), skip_validation=True)
        if name in self.state_names:
            actual = self.values(name)
            slope = np.gradient(actual, self.tau_values())
            derivative = self.block.component(f"d_{name}")
            for t, value in zip(self.block.tau, slope):
                derivative[t].set_value(float(value))

    def set_scaling(self, equations: bool = False) -> None:
        """``scaling_factor`` Suffix of the phase's Vars from the current profile (1 / magnitude);
        with ``equations``, each state's ODE and collocation equations get its state's factor.

        Not applied by default: the solver switches IPOPT to user scaling whenever such a Suffix
        exists, and on these problems IPOPT's gradient-based scaling converges in fewer iterations
        (measured on the polar climb at nfe = 20: 23 against 27-50). A model whose other blocks
        bring scaling factors (so IPOPT uses user scaling anyway) needs the phase's too.
        """
        b = self.block
        if b.component("scaling_factor") is None:
            b.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
        typical = {"distance": 100.0, "altitude": 10.0, "airspeed": 10.0, "flight_path_angle": 0.1,
                   "battery_energy_used": 1000.0, "angle_of_attack": 0.05, "throttle": 0.5}
        if self.burns_fuel:
            typical[MASS_STATE] = 1.0
        for name, floor in typical.items():
            magnitude = max(float(np.nanmax(np.abs(self.values(name)))), floor)
            b.scaling_factor[self.state(name)] = 1.0 / magnitude
            if name in self.state_names:
                b.scaling_factor[b.component(f"d_{name}")] = 1.0 / magnitude
        b.scaling_factor[b.duration] = 1.0 / max(pyo.value(b.duration), 1.0)
        if equations:
            for name in self.state_names:
                scale = b.scaling_factor[self.state(name)]
                for component in (b.component(_ODE_NAMES[name]), b.component(f"d_{name}_disc_eq")):
                    if component is not None:
                        for con in component.values():
                            b.scaling_factor[con] = scale


def _text(value, missing: str) -> str:
    return missing if value is None else f"{value:g}"


#: Where :meth:`Phase.require_path` may hold its constraint.
_PATH_POINTS = frozenset({"aircraft", "tau"})


def _check_requirement(caller: str, equal, lower, upper) -> None:
    """``equal`` alone, or ``lower`` and/or ``upper`` in order."""
    if equal is not None and (lower is not None or upper is not None):
        raise ValueError(f"{caller}: give equal or lower/upper, not both")
    if equal is None and lower is None and upper is None:
        raise ValueError(f"{caller}: give equal, lower or upper")
    if lower is not None and upper is not None:
        require_ordered("lower", lower, "upper", upper)


def _bounded(expr, equal, lower, upper):
    """The relation ``expr == equal`` or ``lower <= expr <= upper``, the values (SI floats) in
    the units of ``expr``."""
    units = u.get_units(expr)

    def scaled(value):
        return None if value is None else value * units

    if equal is not None:
        return expr == scaled(equal)
    return pyo.inequality(scaled(lower), expr, scaled(upper))


def _si_text(expr) -> str:
    """The SI base units of ``expr`` as text (``kg/m/s**2`` for a dynamic pressure built from a
    density and an airspeed), ``"-"`` when dimensionless."""
    unit = u.get_units(expr)
    if unit is None:
        return "-"
    text = f"{(1.0 * unit._get_pint_unit()).to_base_units().units:~}".replace(" ", "")
    return text or "-"


def _bounds_text(label: str, equal, lower, upper) -> str:
    if equal is not None:
        return f"{label} = {equal:g}"
    return f"{label} in [{_text(lower, '-inf')}, {_text(upper, 'inf')}]"
