"""The aircraft performance interface: what the dynamics needs at every collocation node.

A phase hands an aircraft model a :class:`FlightConditions` (the node set and, indexed by it, the
altitude, airspeed, angle of attack, throttle and battery energy used, plus the atmosphere's
density, temperature, speed of sound and viscosity) and an empty block. The model populates the block so that afterwards it has

=======================  =========  ==================================================
component                units      meaning
=======================  =========  ==================================================
``lift[n]``              N          normal to the airspeed, in the flight-path frame
``drag[n]``              N          opposite to the airspeed
``thrust[n]``            N          along the body axis (at alpha to the airspeed)
``battery_power[n]``     W          power drawn from the battery
``mass``                 kg         scalar (Param, Var or Expression); for an
                                    aircraft that burns fuel, the mass at the start
                                    of the mission (the problems fix the initial mass
                                    state to it)
=======================  =========  ==================================================

and optionally ``battery_current[n]`` (A; enables the current limit), ``battery_energy_capacity``
(J, scalar; enables the state-of-charge limit, from a full battery unless the block also has a
scalar ``initial_state_of_charge``, -), ``lift_coefficient[n]`` and
``lift_coefficient_max`` (enable CL <= CL_max) and ``reference_area`` (m^2; with CL_max enables the
stall-speed margin). Each may be a Var or a named Expression.

*Fuel-burning aircraft.* A model whose attribute ``burns_fuel`` is True (absent means False)
must also supply ``fuel_flow[n]`` (kg/s, the fuel mass burnt per second). The phase then has a
sixth state ``mass`` (kg, :data:`~uav_pyomo.dae.dynamics.MASS_STATE`) with
``dm/dt = -fuel_flow``, and the point-mass dynamics and the path limits use that state instead of
the block's scalar ``mass``. The model's forces must not depend on the mass (they are evaluated
from the flight conditions alone). A model without the attribute (the electric aircraft) keeps
the five states, and a block with a ``fuel_flow`` but no ``burns_fuel`` is an error (the fuel
would silently not be burnt).

The block may declare further per-node Vars and Constraints of its own (circulations,
displacements, a horizontal-tail incidence with a pitching-moment trim constraint); they join
the NLP as they are. An optional
``initialize(block)`` method is called once the phase holds its initial guess. This is the hook
through which the scenario layer plugs in the aerostructural aircraft (any object with
``build(block, flight)``), and
through which :class:`PolarAircraft` accepts any propulsion model with the
:class:`PropulsionModel` shape (the simple power-limited one here, or the electric chain).

Re-simulation protocol (numpy twin)
-----------------------------------
A model that also implements ``numpy_forces`` can be re-simulated with scipy
(:func:`uav_pyomo.dae.simulate.resimulate`) and gives the ready-made problems their initial guesses::

    numpy_forces(altitude_m, airspeed_m_s, alpha_rad, throttle, *,
                 battery_energy_used_J=0.0, controls=None) -> Forces

=========================  =========  ==================================================
argument                   units      meaning
=========================  =========  ==================================================
``altitude_m``             m          altitude (the model computes the ISA density)
``airspeed_m_s``           m/s        airspeed
``alpha_rad``              rad        angle of attack
``throttle``               --         throttle; a control polynomial may leave [0, 1]
                                      slightly between nodes: evaluate, do not clip
``battery_energy_used_J``  J          the dynamics' ``battery_energy_used`` state at
                                      that time (0 at the start of the mission); a model
                                      whose outputs depend on the state of charge needs
                                      it (the electric chain: s = s0 - E / E_pack)
``controls``               as Var     dict name -> float, the value of every extra
                                      per-node control (below) at that time, in the
                                      units of its Pyomo Var (radians for angles); None
                                      when the caller has none (the guess helpers): the
                                      model then uses nominal values of its own choice
=========================  =========  ==================================================

It returns a :class:`Forces` (``lift_N``, ``drag_N``, ``thrust_N`` along the body axis,
``battery_power_W`` = dE/dt, ``mass_kg``, and for a fuel-burning model ``fuel_flow_kg_s``)
equal to the Pyomo block's ``lift``, ``drag``, ``thrust``, ``battery_power``, ``mass`` (and
``fuel_flow``) at the same inputs, to the accuracy of the block's own equations (solve implicit
parts such as an operating point or a circulation system, do not fit).

Who calls it, and with what:

- :func:`~uav_pyomo.dae.simulate.integrate_phase` (behind ``resimulate`` and
  ``initialize_from_simulation``): at every right-hand-side evaluation of the integrator, thousands
  of times per phase, with floats for every argument, ``battery_energy_used_J`` always and
  ``controls`` always (a dict with every declared extra control; empty if there are none). A
  call should take a millisecond at most (measured: polar aircraft 11 us, polar + electric chain
  0.39 ms, whose re-simulated climb then takes 0.4 s).
- the guess helpers of :mod:`uav_pyomo.dae.trajectory` (``trim_level_flight``, the climb and
  cruise guesses, the climb-budget check), while a problem is built: positional arguments only,
  floats or arrays that broadcast together (an array of airspeeds with alpha = 0.0, say).

A model may leave out either keyword (the original four-argument form): ``integrate_phase`` then
calls it without, treating it as independent of the battery state and without extra controls.

*Extra per-node controls* are per-node Vars of the aircraft block beyond alpha and throttle that
the dynamics sees through the forces (a horizontal-tail incidence that trims the full aircraft, a
drag-brake setting). A model declares them with a method::

    extra_controls(block) -> dict[str, Mapping]

called with the performance block it built (the phase's ``block.aircraft``) whenever a caller
needs the phase's controls (re-simulation, ``initialize_from_simulation``, ``transfer_solution``,
:meth:`Phase.control_names <uav_pyomo.dae.phase.Phase.control_names>`), never while the phase is
built, so it may return components the scenario creates later. Each value maps every collocation
node of the phase (every element of ``flight.nodes``, the phase's tau values) to a Pyomo VarData
(read: ``value``, ``lb``, ``ub``; written by the guess helpers: ``fixed``, ``set_value``): an
indexed Var over ``flight.nodes`` or over tau, a ``pyo.Reference``, or a plain dict
``{node: VarData}``. Names must differ from the states and from ``angle_of_attack`` and
``throttle``. The re-simulation treats each like alpha and throttle: in finite element k it
evaluates the polynomial of degree ncp - 1 through the control's values at element k's
collocation nodes (the values the collocated ODE saw) at the integrator's time, and passes the
results in ``controls``. :func:`~uav_pyomo.dae.simulate.transfer_solution` carries them to a
refined grid (the source's polynomials at the target's nodes) and
:func:`~uav_pyomo.dae.simulate.initialize_from_simulation` sets them (a given constant, or their
current node values when none is given).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np
import pyomo.environ as pyo
from pyomo.util.check_units import assert_units_equivalent

from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.block_tools import Domain, DomainError
from uav_pyomo.blocks.mass_balance import FLIGHT_MASS_DOMAIN
from uav_pyomo.blocks.polar import PolarConfig, build_polar
from uav_pyomo.blocks.propulsion import (INITIAL_STATE_OF_CHARGE_DOMAIN, ChainConstants, build_electric_propulsion,
                                         initialize_electric_propulsion, operating_point)
from uav_pyomo.blocks.simple_propulsion import SimplePropulsionConfig, build_simple_propulsion
from uav_pyomo.dae.dynamics import CONTROL_NAMES, MASS_STATE, STATE_NAMES

u = pyo.units

REQUIRED_OUTPUTS = {"lift": u.N, "drag": u.N, "thrust": u.N, "battery_power": u.W}
NUMPY_FORCES_KEYWORDS = ("battery_energy_used_J", "controls")
#: Thrust bounds of :class:`ThrustControlPropulsion` (N).
THRUST_DOMAIN = Domain(-1e4, 1e4, unit="N")
#: Overall efficiency of :class:`ThrustControlPropulsion` (-).
EFFICIENCY_DOMAIN = Domain(0.0, 1.0, low_open=True, unit="-")


@dataclass(frozen=True)
class FlightConditions:
    """Inputs an aircraft model receives, each indexed by ``nodes`` (see the module docstring)."""

    nodes: Any
    altitude: Any
    airspeed: Any
    angle_of_attack: Any
    throttle: Any
    battery_energy_used: Any
    density: Any
    temperature: Any
    speed_of_sound: Any
    dynamic_viscosity: Any


@dataclass(frozen=True)
class Forces:
    """Numpy performance at arbitrary states (arrays of equal shape)."""

    lift_N: np.ndarray
    drag_N: np.ndarray
    thrust_N: np.ndarray
    battery_power_W: np.ndarray
    mass_kg: float
    fuel_flow_kg_s: np.ndarray | None = None


@runtime_checkable
class AircraftPerformance(Protocol):
    """An aircraft model usable by a trajectory phase."""

    def build(self, block: pyo.Block, flight: FlightConditions) -> None:
        """Populate ``block`` with the outputs listed in the module docstring."""


@runtime_checkable
class PropulsionModel(Protocol):
    """A propulsion model for :class:`PolarAircraft`.

    ``build`` populates ``block`` with ``thrust[n]`` (N), ``battery_power[n]`` (W) and optionally
    ``battery_current[n]`` (A) from the flight conditions (throttle, airspeed, density, ...).
    Its optional numpy twin, which makes :meth:`PolarAircraft.numpy_forces` available, is
    ``numpy_thrust_and_power(throttle, airspeed_m_s, altitude_m, battery_energy_used_J=0.0)
    -> (thrust_N, battery_power_W)``, broadcasting like ``numpy_forces``.
    """

    def build(self, block: pyo.Block, flight: FlightConditions) -> None: ...


@dataclass(frozen=True)
class SimplePropulsion:
    """Power-limited propulsion (:mod:`uav_pyomo.blocks.simple_propulsion`) as a PropulsionModel."""

    config: SimplePropulsionConfig = field(default_factory=SimplePropulsionConfig)

    def build(self, block: pyo.Block, flight: FlightConditions) -> None:
        build_simple_propulsion(block, flight.nodes, self.config, throttle=flight.throttle,
                                airspeed=flight.airspeed)

    def numpy_thrust_and_power(self, throttle, airspeed_m_s, altitude_m, battery_energy_used_J=0.0):
        """Thrust (N) and battery power (W); independent of altitude and battery state."""
        return (self.config.thrust(throttle, airspeed_m_s), self.config.battery_power(throttle))


#: Smoothing thrust (N) of :class:`ThrustControlPropulsion`'s braking branch (below).
BRAKING_SMOOTHING_N = 0.01


@dataclass(frozen=True)
class ThrustControlPropulsion:
    """Thrust as a control: an ideal propulsor of constant overall efficiency, as a PropulsionModel.

    The phase's throttle control ``s`` in [0, 1] is the thrust setting between the bounds,
    ``T = T_min + s (T_max - T_min)`` (N, along the body axis), and the battery power is the
    propulsive power over the overall efficiency (battery to thrust power: ESC, motor and
    propeller together, a constant; no momentum-theory or actuator-disk loss model):
    ``P = T V / eta`` (W). There is no battery model: no pack voltage, current or state-of-charge
    limit, the energy is the integral of ``P``.

    With a negative lower bound (braking), ``P = V (T + sqrt(T^2 + e^2)) / (2 eta)`` with
    ``e`` = :data:`BRAKING_SMOOTHING_N`, a smooth ``max(T, 0) V / eta``: braking (a drag device
    or a windmilling propeller) costs no energy and recovers none (no regeneration), and the
    smoothing adds at most ``e V / (2 eta)`` (about 0.3 W at 30 m/s) near T = 0. With
    ``T_min >= 0`` the power is exactly ``T V / eta``.

    Attributes
    ----------
    thrust_min_N, thrust_max_N : float
        Thrust bounds (N), ``T_min < T_max``, ``T_max > 0``, both in [-1e4, 1e4].
    efficiency : float
        Overall efficiency eta (-), in (0, 1].
    """

    thrust_min_N: float = 0.0
    thrust_max_N: float = 50.0
    efficiency: float = 0.6

    def __post_init__(self):
        THRUST_DOMAIN.check("thrust_min_N", self.thrust_min_N)
        THRUST_DOMAIN.check("thrust_max_N", self.thrust_max_N)
        if not (self.thrust_max_N > 0.0 and self.thrust_min_N < self.thrust_max_N):
            raise DomainError("thrust_max_N", self.thrust_max_N,
                              f"must be positive and above thrust_min_N = {self.thrust_min_N:g} N")
        EFFICIENCY_DOMAIN.check("efficiency", self.efficiency)

    @property
    def braking(self) -> bool:
        """Whether the thrust may be negative (the smoothed power of the class docstring)."""
        return self.thrust_min_N < 0.0

    def thrust(self, setting, newton=1.0):
        """Thrust at the setting in [0, 1]: N as a float (numpy), or times ``newton`` (Pyomo's
        ``u.N`` for an expression with units)."""
        return (self.thrust_min_N + setting * (self.thrust_max_N - self.thrust_min_N)) * newton

    def power(self, thrust, airspeed, sqrt=np.sqrt, newton=1.0):
        """Battery power (W) at thrust (N) and airspeed (m/s); ``sqrt`` and ``newton``: numpy's
        and 1.0, or ``pyo.sqrt`` and ``u.N`` for a Pyomo expression."""
        if not self.braking:
            return thrust * airspeed / self.efficiency
        smoothing = BRAKING_SMOOTHING_N * newton
        return airspeed * (thrust + sqrt(thrust**2 + smoothing**2)) / (2.0 * self.efficiency)

    def build(self, block: pyo.Block, flight: FlightConditions) -> None:
        """``thrust[n]`` (N) and ``battery_power[n]`` (W), Expressions of the throttle (the
        thrust setting) and the airspeed."""
        block.thrust = pyo.Expression(flight.nodes, rule=lambda b, n: self.thrust(flight.throttle[n], u.N),
                                      doc="thrust along the body axis (N): the setting between the bounds")
        block.battery_power = pyo.Expression(
            flight.nodes, rule=lambda b, n: self.power(b.thrust[n], flight.airspeed[n], pyo.sqrt, u.N),
            doc="battery power T V / eta (W; braking free)")

    def numpy_thrust_and_power(self, throttle, airspeed_m_s, altitude_m, battery_energy_used_J=0.0):
        """Thrust (N) and battery power (W); independent of altitude and battery state."""
        thrust = self.thrust(np.asarray(throttle, dtype=float))
        return thrust, self.power(thrust, np.asarray(airspeed_m_s, dtype=float))


@dataclass(frozen=True)
class ElectricPropulsion:
    """The electric chain of :mod:`uav_pyomo.blocks.propulsion` (battery, ESC, motor, propeller)
    as a PropulsionModel.

    The chain's state-of-charge input is tied to the dynamics' battery energy state:
    ``s = s0 - E_used / E_pack`` with ``E_pack`` the chain's ``battery_energy_capacity``. The
    chain's ``battery_power`` is the power drawn from the cells (V_oc I), so ``dE_used/dt`` equals
    it. :meth:`initialize` fixes the pack mass at its configured value (a trajectory problem flies a
    given aircraft; a design scenario unfixes it) and computes the operating point with numpy.

    The numpy twin (:meth:`numpy_operating_point`, :meth:`numpy_thrust_and_power`) solves the same
    equations from the configurations: E_pack = m_batt e_spec with the configured pack mass (to
    re-simulate a design with another pack mass, ``dataclasses.replace`` the battery config), the
    ISA density at the altitude, V_oc = n_s V_oc,cell(s), then
    :func:`uav_pyomo.blocks.propulsion.operating_point` (safeguarded Newton on the shaft speed).

    Attributes
    ----------
    battery, esc, motor, propeller : uav_pyomo.config.BatteryConfig, EscConfig, MotorConfig,
        PropellerConfig
    initial_state_of_charge : float
        s0 in (0, 1].
    """

    battery: Any
    esc: Any
    motor: Any
    propeller: Any
    initial_state_of_charge: float = 1.0

    def __post_init__(self):
        INITIAL_STATE_OF_CHARGE_DOMAIN.check("initial_state_of_charge", self.initial_state_of_charge)

    def build(self, block: pyo.Block, flight: FlightConditions) -> None:
        block.initial_state_of_charge = pyo.Param(
            initialize=self.initial_state_of_charge, units=pyo.units.dimensionless,
            doc="state of charge s0 at the start of the flight")
        block.state_of_charge_from_energy = pyo.Expression(
            flight.nodes, doc="s = s0 - E_used / E_pack (set once the chain exists)")
        build_electric_propulsion(block, flight.nodes, self.battery, self.esc, self.motor,
                                  self.propeller, throttle=flight.throttle, airspeed=flight.airspeed,
                                  air_density=flight.density,
                                  state_of_charge=block.state_of_charge_from_energy)
        for n in flight.nodes:
            block.state_of_charge_from_energy[n].set_value(
                self.initial_state_of_charge
                - flight.battery_energy_used[n] / block.battery_energy_capacity)

    def initialize(self, block: pyo.Block) -> None:
        block.battery.battery_mass.fix(self.battery.mass_kg)
        initialize_electric_propulsion(block)

    @cached_property
    def chain_constants(self) -> ChainConstants:
        """Constants of the operating-point equations (SI), from the configurations."""
        return ChainConstants.of_configs(self.battery, self.esc, self.motor, self.propeller)

    @property
    def pack_energy_J(self) -> float:
        """E_pack = m_batt e_spec (J) with the configured pack mass."""
        return self.battery.mass_kg * self.battery.specific_energy_Wh_per_kg * 3600.0

    def numpy_operating_point(self, throttle, airspeed_m_s, altitude_m, battery_energy_used_J=0.0
                              ) -> dict[str, np.ndarray]:
        """Operating point of the chain at arbitrary inputs (numpy twin of :meth:`build`).

        Parameters
        ----------
        throttle : float or ndarray
            ESC throttle (-).
        airspeed_m_s, altitude_m : float or ndarray
            Propeller inflow (m/s) and ISA altitude (m).
        battery_energy_used_J : float or ndarray
            Energy drawn from the cells so far (J): s = s0 - E / E_pack.

        Returns
        -------
        dict of ndarray
            The keys of :func:`~uav_pyomo.blocks.propulsion.operating_point` (``thrust`` N,
            ``battery_power`` W = V_oc I, ``battery_current`` A, ...) plus ``state_of_charge``
            and ``open_circuit_voltage`` (V, of the pack).
        """
        state_of_charge = (self.initial_state_of_charge
                           - np.asarray(battery_energy_used_J, dtype=float) / self.pack_energy_J)
        ocv = self.battery.cells_in_series * self.battery.cell_ocv_V(state_of_charge)
        density = isa_troposphere(altitude_m).density_kg_m3
        point = operating_point(self.chain_constants, ocv, throttle, airspeed_m_s, density)
        return {**point, "state_of_charge": state_of_charge, "open_circuit_voltage": ocv}

    def numpy_thrust_and_power(self, throttle, airspeed_m_s, altitude_m, battery_energy_used_J=0.0):
        """Thrust (N) and battery power V_oc I (W) of :meth:`numpy_operating_point`."""
        point = self.numpy_operating_point(throttle, airspeed_m_s, altitude_m, battery_energy_used_J)
        return point["thrust"], point["battery_power"]


@dataclass(frozen=True)
class PolarAircraft:
    """Drag-polar aircraft of fixed mass with a pluggable propulsion model.

    Attributes
    ----------
    polar : PolarConfig
    propulsion : PropulsionModel
        Default: :class:`SimplePropulsion` with the baseline numbers.
    mass_kg : float
        Flight mass (kg), in (0, 1000); default 4.0 (the project's MTOW).
    """

    polar: PolarConfig = field(default_factory=PolarConfig)
    propulsion: Any = field(default_factory=SimplePropulsion)
    mass_kg: float = 4.0

    def __post_init__(self):
        FLIGHT_MASS_DOMAIN.check("mass_kg", self.mass_kg)
        if not isinstance(self.propulsion, PropulsionModel):
            raise ValueError(f"propulsion = {self.propulsion!r} has no build(block, flight) method")

    @property
    def supports_numpy(self) -> bool:
        """Whether :meth:`numpy_forces` works (the propulsion model has a numpy twin)."""
        return hasattr(self.propulsion, "numpy_thrust_and_power")

    def initialize(self, block: pyo.Block) -> None:
        """Initialise the propulsion sub-block from the current input values, if it can."""
        if hasattr(self.propulsion, "initialize"):
            self.propulsion.initialize(block.propulsion)

    def build(self, block: pyo.Block, flight: FlightConditions) -> None:
        """Populate ``block`` with ``aero`` (polar) and ``propulsion`` sub-blocks and the outputs."""
        block.aero = pyo.Block()
        build_polar(block.aero, flight.nodes, self.polar, angle_of_attack=flight.angle_of_attack,
                    airspeed=flight.airspeed, density=flight.density)
        block.propulsion = pyo.Block()
        self.propulsion.build(block.propulsion, flight)
        block.mass = pyo.Param(initialize=self.mass_kg, mutable=True, units=u.kg,
                               doc="Flight mass (kg)")
        block.lift = pyo.Reference(block.aero.lift)
        block.drag = pyo.Reference(block.aero.drag)
        block.lift_coefficient = pyo.Reference(block.aero.lift_coefficient)
        block.lift_coefficient_max = pyo.Expression(expr=block.aero.lift_coefficient_max)
        block.reference_area = pyo.Expression(expr=block.aero.reference_area)
        block.thrust = pyo.Reference(block.propulsion.thrust)
        block.battery_power = pyo.Reference(block.propulsion.battery_power)
        for optional in ("battery_current", "battery_energy_capacity", "initial_state_of_charge"):
            component = block.propulsion.component(optional)
            if component is not None and component.is_indexed():
                block.add_component(optional, pyo.Reference(component))
            elif component is not None:
                block.add_component(optional, pyo.Expression(expr=component))

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, *,
                     battery_energy_used_J=0.0, controls=None) -> Forces:
        """Forces and battery power at arbitrary states (numpy twin of :meth:`build`; the
        arguments are those of the module docstring's protocol). The polar aircraft has no extra
        per-node controls: ``controls`` must be None or empty."""
        if controls:
            raise ValueError(f"controls = {sorted(controls)}: PolarAircraft has no extra per-node "
                             "controls (allowed: None or {})")
        density = isa_troposphere(altitude_m).density_kg_m3
        dynamic_pressure = 0.5 * density * airspeed_m_s**2 * self.polar.reference_area_m2
        lift_coefficient = self.polar.lift_coefficient(alpha_rad)
        thrust, power = self.propulsion.numpy_thrust_and_power(
            throttle, airspeed_m_s, altitude_m, battery_energy_used_J=battery_energy_used_J)
        return Forces(dynamic_pressure * lift_coefficient,
                      dynamic_pressure * self.polar.drag_coefficient(lift_coefficient),
                      thrust, power, self.mass_kg)


def burns_fuel(aircraft) -> bool:
    """Whether ``aircraft`` declares a fuel flow (``burns_fuel``; module docstring), so its
    phases carry the mass state."""
    return bool(getattr(aircraft, "burns_fuel", False))


def has_numpy_forces(aircraft) -> bool:
    """Whether ``aircraft.numpy_forces`` can evaluate forces at arbitrary states."""
    return callable(getattr(aircraft, "numpy_forces", None)) and getattr(aircraft, "supports_numpy", True)


def extra_controls(aircraft, block: pyo.Block) -> dict[str, Mapping]:
    """The extra per-node controls ``aircraft`` declares for its performance ``block`` (module
    docstring), checked; empty when it declares none."""
    declare = getattr(aircraft, "extra_controls", None)
    if declare is None:
        return {}
    controls = dict(declare(block))
    reserved = set(STATE_NAMES) | {MASS_STATE} | set(CONTROL_NAMES)
    for name in controls:
        if not isinstance(name, str) or name in reserved:
            raise ValueError(f"extra control name {name!r} of {type(aircraft).__name__} must be a "
                             f"string other than the states and controls {sorted(reserved)}")
    return controls


def numpy_forces_function(aircraft, extra_control_names) -> Callable[..., Forces]:
    """``forces(altitude, airspeed, alpha, throttle, battery_energy_used_J, controls)`` calling
    ``aircraft.numpy_forces`` with those of the keywords ``NUMPY_FORCES_KEYWORDS`` it accepts (a
    four-argument model is called without them). Raises ``ValueError`` if the aircraft declares
    extra controls (``extra_control_names``) but its ``numpy_forces`` takes no ``controls``."""
    parameters = inspect.signature(aircraft.numpy_forces).parameters.values()
    any_keyword = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters)
    accepted = [k for k in NUMPY_FORCES_KEYWORDS if any_keyword or k in {p.name for p in parameters}]
    if extra_control_names and "controls" not in accepted:
        raise ValueError(f"{type(aircraft).__name__} declares extra controls "
                         f"{sorted(extra_control_names)} but its numpy_forces takes no 'controls'")

    def forces(altitude, airspeed, alpha, throttle, battery_energy_used_J, controls) -> Forces:
        values = {"battery_energy_used_J": battery_energy_used_J, "controls": controls}
        return aircraft.numpy_forces(altitude, airspeed, alpha, throttle,
                                     **{k: values[k] for k in accepted})

    return forces


def check_performance_block(block: pyo.Block, nodes, fuel: bool = False) -> None:
    """Raise ``ValueError`` naming what is missing or has wrong units in a performance block
    (with ``fuel``, of a fuel-burning aircraft: ``fuel_flow`` in kg/s too)."""
    if block.component("fuel_flow") is not None and not fuel:
        raise ValueError(f"aircraft performance block {block.name} has a 'fuel_flow' but its model "
                         "does not declare burns_fuel = True: the fuel would not be burnt")
    required = {**REQUIRED_OUTPUTS, "fuel_flow": u.kg / u.s} if fuel else REQUIRED_OUTPUTS
    for name, units in required.items():
        component = block.component(name)
        if component is None:
            raise ValueError(f"aircraft performance block {block.name} has no output '{name}' "
                             f"(required: {sorted(required)} indexed by the nodes, and 'mass')")
        first = next(iter(nodes))
        try:
            assert_units_equivalent(component[first], units)
        except Exception as err:
            raise ValueError(f"aircraft performance output {block.name}.{name} must have units "
                             f"{units}: {err}") from None
    if block.component("mass") is None:
        raise ValueError(f"aircraft performance block {block.name} has no output 'mass' (kg)")
    assert_units_equivalent(block.mass, u.kg)
