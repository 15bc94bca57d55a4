"""Electric propulsion chain: battery pack, ESC, DC motor, propeller, and their operating point.

Each builder populates an empty ``pyo.Block`` for an index set of flight conditions; its
``initialize_*`` companion computes a consistent point with numpy and sets a ``scaling_factor``
Suffix from physics. :func:`build_electric_propulsion` couples the four by explicit equalities
(shared shaft speed, motor torque = propeller torque, voltages and currents through the ESC).

The four per-condition inputs of the chain are the battery ``state_of_charge``, the ESC
``throttle``, the propeller ``airspeed`` and ``air_density``, plus the scalar ``battery_mass``.
Built alone, each is a Var the user fixes; inside a larger model the caller may pass an existing
indexed component for any of the four (a trajectory state, the atmosphere's density), which the
block then reads through a named Expression of the same name (``block_tools.declare_input``).
The battery charge or energy balance itself belongs to the dynamics layer.

Sign conventions: battery current > 0 discharging; all powers > 0 flowing to the propeller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import TEXT, Domain, DomainError, check_domains, declare_input, number, ranged

u = pyo.units
_NEWTON_MAX_STEPS = 60  # bisection safeguard: at least halves the bracket, 2^-60 < 1e-18
_NEWTON_RELATIVE_TOLERANCE = 1e-14


def _require(config, cls) -> None:
    """Blocks take validated config objects only (the dataclasses below)."""
    if not isinstance(config, cls):
        raise TypeError(f"expected a {cls.__name__}, got {type(config).__name__}")


def _condition_set(block: pyo.Block, conditions):
    """Use a Pyomo Set as given (e.g. a ContinuousSet the dae layer discretises later);
    otherwise declare ``block.conditions`` from the iterable."""
    if isinstance(conditions, pyo.Set):
        return conditions
    block.conditions = pyo.Set(initialize=list(conditions), ordered=True)
    return block.conditions


def _scaling_suffix(block: pyo.Block) -> pyo.Suffix:
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    return block.scaling_factor


def _values(indexed, conditions) -> np.ndarray:
    return np.array([pyo.value(indexed[c]) for c in conditions], dtype=float)


def _set_values(indexed, conditions, values) -> None:
    for c, v in zip(conditions, np.broadcast_to(values, (len(conditions),))):
        if not indexed[c].fixed:
            indexed[c].set_value(float(v), skip_validation=True)


def _scale(suffix, component, factor: float) -> None:
    suffix[component] = float(factor)


# ----------------------------------------------------------------------------------------------
# Configurations (also the configuration's battery, esc, motor and propeller sections)
# ----------------------------------------------------------------------------------------------

#: State of charge a flight starts from: the electric chain's ``initial_state_of_charge`` and the
#: configuration's ``mission.initial_state.state_of_charge``.
INITIAL_STATE_OF_CHARGE_DOMAIN = Domain(0.0, 1.0, low_open=True, unit="-")


@dataclass(frozen=True)
class BatteryConfig:
    """Battery pack: cells in series and parallel, OCV(state of charge) curve per cell."""

    mass_kg: float = number("kg", "pack mass", gt=0.0)
    specific_energy_Wh_per_kg: float = number("Wh/kg", "pack specific energy", gt=0.0, le=1000.0)
    cells_in_series: int = number("-", "cells in series", ge=1, le=100)
    cells_in_parallel: int = number("-", "cells in parallel", ge=1, le=1000)
    cell_resistance_ohm: float = number("ohm", "internal resistance of one cell", ge=0.0, lt=10.0)
    max_c_rate_per_h: float = number("1/h", "max discharge current / capacity", gt=0.0)
    min_state_of_charge: float = number("-", "lowest allowed state of charge", ge=0.0, lt=1.0)
    ocv_exp_coefficient_V: float = number("V", "a in V_oc = a exp(b s) + poly(s)")
    ocv_exp_rate: float = number("-", "b in V_oc = a exp(b s) + poly(s)")
    ocv_polynomial_V: tuple[float, ...] = number("V", "c0..ck of poly(s) = sum c_k s^k")

    def cell_ocv_V(self, state_of_charge):
        """Open-circuit voltage of one cell (numpy-friendly)."""
        s = np.asarray(state_of_charge, dtype=float)
        poly = sum(c * s**k for k, c in enumerate(self.ocv_polynomial_V))
        return self.ocv_exp_coefficient_V * np.exp(self.ocv_exp_rate * s) + poly

    def mean_cell_ocv_V(self, s_low: float = 0.0, s_high: float = 1.0) -> float:
        """Mean of the cell OCV over [s_low, s_high], in closed form."""
        a, b = self.ocv_exp_coefficient_V, self.ocv_exp_rate
        exp_part = a / b * (math.exp(b * s_high) - math.exp(b * s_low))
        poly_part = sum(
            c / (k + 1) * (s_high ** (k + 1) - s_low ** (k + 1))
            for k, c in enumerate(self.ocv_polynomial_V))
        return (exp_part + poly_part) / (s_high - s_low)

    @property
    def energy_Wh(self) -> float:
        """Pack energy = mass x specific energy."""
        return self.mass_kg * self.specific_energy_Wh_per_kg

    @property
    def capacity_Ah(self) -> float:
        """Capacity such that a full open-circuit discharge (s 1 -> 0) delivers energy_Wh."""
        return self.energy_Wh / (self.cells_in_series * self.mean_cell_ocv_V())

    @property
    def pack_resistance_ohm(self) -> float:
        return self.cells_in_series * self.cell_resistance_ohm / self.cells_in_parallel

    def __post_init__(self):
        check_domains(self)
        ocv = self.cell_ocv_V([self.min_state_of_charge, 0.5 * (1 + self.min_state_of_charge), 1.0])
        if not all(v > 0 for v in ocv) or not (ocv[0] < ocv[1] < ocv[2]):
            raise DomainError(
                "ocv_polynomial_V", list(self.ocv_polynomial_V),
                f"the cell OCV curve (this polynomial, ocv_exp_coefficient_V = {self.ocv_exp_coefficient_V:g} "
                f"V and ocv_exp_rate = {self.ocv_exp_rate:g}) must be positive and increase with state of "
                f"charge on [min_state_of_charge, 1] = [{self.min_state_of_charge:g}, 1]; got "
                f"{[round(float(v), 4) for v in ocv]} V")


@dataclass(frozen=True)
class EscConfig:
    """Electronic speed controller."""

    efficiency: float = number("-", "motor power / battery power", gt=0.0, le=1.0)

    def __post_init__(self):
        check_domains(self)


@dataclass(frozen=True)
class MotorConfig:
    """Brushless DC motor (datasheet units; SI conversions as properties)."""

    name: str = ranged(domain=TEXT, doc="motor designation")
    kv_rpm_per_V: float = number("rpm/V", "speed constant Kv", gt=0.0)
    resistance_ohm: float = number("ohm", "winding resistance", gt=0.0)
    no_load_current_A: float = number("A", "no-load current I0", ge=0.0)
    max_current_A: float = number("A", "max continuous current", gt=0.0)
    max_power_W: float = number("W", "max electrical input power", gt=0.0)

    @property
    def kv_rad_per_s_per_V(self) -> float:
        return self.kv_rpm_per_V * 2.0 * math.pi / 60.0

    def __post_init__(self):
        check_domains(self)
        if self.no_load_current_A >= self.max_current_A:
            raise DomainError("no_load_current_A", self.no_load_current_A,
                              f"must be < max_current_A = {self.max_current_A} A")


@dataclass(frozen=True)
class PropellerConfig:
    """Fixed-pitch propeller: C_T(J) polynomial, momentum-theory induced power, profile power."""

    name: str = ranged(domain=TEXT, doc="propeller designation")
    diameter_m: float = number("m", "diameter D", gt=0.0)
    pitch_m: float = number("m", "geometric pitch", gt=0.0)
    thrust_coefficients: tuple[float, ...] = number("-", "c0, c1, c2 of C_T(J) = c0 + c1 J + c2 J^2")
    induced_power_factor: float = number("-", "k >= 1 on the ideal induced power", ge=1.0, le=3.0)
    profile_power_coefficient: float = number("-", "profile C_P0 >= 0", ge=0.0, lt=1.0)

    def __post_init__(self):
        check_domains(self)
        if len(self.thrust_coefficients) != 3:
            raise DomainError("thrust_coefficients", list(self.thrust_coefficients),
                              "needs exactly 3 values (c0, c1, c2)")
        if self.thrust_coefficients[0] <= 0.0:
            raise DomainError("thrust_coefficients[0]", self.thrust_coefficients[0],
                              "the static thrust coefficient must be > 0")


# ----------------------------------------------------------------------------------------------
# Battery
# ----------------------------------------------------------------------------------------------


def build_battery(block: pyo.Block, conditions, config: BatteryConfig, state_of_charge=None) -> None:
    """Battery pack of ``cells_in_series`` x ``cells_in_parallel`` cells.

    Equations, per condition c (s = state of charge)::

        E      = m_batt e_spec                                   (pack energy, J)
        Q      = E / (n_s Vbar_oc)                               (capacity, C; Vbar_oc = mean of
                                                                  V_oc over s in [0, 1], so a full
                                                                  open-circuit discharge gives E)
        V_oc   = n_s (a exp(b s) + sum_k c_k s^k)                (Chen & Rincon-Mora 2006 fit)
        V_t    = V_oc - R_pack I,  R_pack = n_s R_cell / n_p     terminal_voltage_balance
        I     <= C_max Q / 1 h                                   discharge_current_limit
        s     >= s_min                                           state_of_charge_minimum

    Inputs: ``battery_mass`` [kg] (scalar), ``state_of_charge[c]`` [-] in [0, 1] (a Var, or
    an Expression of the given ``state_of_charge`` component).
    Outputs: ``current[c]`` [A], ``terminal_voltage[c]`` [V]; Expressions ``power[c]`` = V_t I [W]
    (delivered), ``chemical_power[c]`` = V_oc I [W] (drawn from the cells), ``energy`` [J],
    ``capacity`` [C], ``state_of_charge_rate[c]`` = -I / Q [1/s] for the dynamics layer.
    Assumptions: no temperature or rate dependence of capacity; OCV curve shared by all cells.
    """
    _require(config, BatteryConfig)
    cond = _condition_set(block, conditions)
    block.cells_in_series = pyo.Param(initialize=config.cells_in_series, units=u.dimensionless)
    block.specific_energy = pyo.Param(
        initialize=config.specific_energy_Wh_per_kg * 3600.0, units=u.J / u.kg, mutable=True,
        doc="pack specific energy")
    block.pack_resistance = pyo.Param(initialize=config.pack_resistance_ohm, units=u.ohm, mutable=True)
    block.mean_cell_ocv = pyo.Param(initialize=config.mean_cell_ocv_V(), units=u.V,
                                    doc="mean cell open-circuit voltage over s in [0, 1]")
    block.max_c_rate = pyo.Param(initialize=config.max_c_rate_per_h, units=1 / u.hour, mutable=True)
    block.min_state_of_charge = pyo.Param(initialize=config.min_state_of_charge,
                                          units=u.dimensionless, mutable=True)
    block.ocv_exp_coefficient = pyo.Param(initialize=config.ocv_exp_coefficient_V, units=u.V)
    block.ocv_exp_rate = pyo.Param(initialize=config.ocv_exp_rate, units=u.dimensionless)
    block.ocv_terms = pyo.RangeSet(0, len(config.ocv_polynomial_V) - 1)
    block.ocv_polynomial = pyo.Param(
        block.ocv_terms, initialize=dict(enumerate(config.ocv_polynomial_V)), units=u.V)

    block.battery_mass = pyo.Var(within=pyo.PositiveReals, initialize=config.mass_kg, units=u.kg,
                                 doc="input: pack mass")
    declare_input(block, "state_of_charge", cond, state_of_charge, u.dimensionless,
                  "input: state of charge", initialize=1.0, bounds=(0.0, 1.0))
    block.current = pyo.Var(cond, initialize=0.0, units=u.A, doc="output: discharge current")
    block.terminal_voltage = pyo.Var(
        cond, within=pyo.PositiveReals, initialize=config.cells_in_series * config.mean_cell_ocv_V(),
        units=u.V, doc="output: terminal voltage")

    block.energy = pyo.Expression(expr=block.battery_mass * block.specific_energy)
    block.capacity = pyo.Expression(
        expr=u.convert(block.energy / (block.cells_in_series * block.mean_cell_ocv), to_units=u.C))

    @block.Expression(cond, doc="pack open-circuit voltage")
    def open_circuit_voltage(b, c):
        s = b.state_of_charge[c]
        cell = b.ocv_exp_coefficient * pyo.exp(b.ocv_exp_rate * s) + sum(
            b.ocv_polynomial[k] * s**k for k in b.ocv_terms)
        return b.cells_in_series * cell

    @block.Expression(cond, doc="electrical power delivered at the terminals")
    def power(b, c):
        return b.terminal_voltage[c] * b.current[c]

    @block.Expression(cond, doc="power drawn from the cells (delivered + resistive loss)")
    def chemical_power(b, c):
        return b.open_circuit_voltage[c] * b.current[c]

    @block.Expression(cond, doc="d(state of charge)/dt")
    def state_of_charge_rate(b, c):
        return -b.current[c] / b.capacity

    @block.Constraint(cond, doc="terminal voltage = open-circuit voltage - internal resistance drop")
    def terminal_voltage_balance(b, c):
        return b.terminal_voltage[c] == b.open_circuit_voltage[c] - b.pack_resistance * b.current[c]

    @block.Constraint(cond, doc="discharge current <= max C-rate x capacity")
    def discharge_current_limit(b, c):
        return b.current[c] <= u.convert(b.max_c_rate * b.capacity, to_units=u.A)

    @block.Constraint(cond, doc="state of charge >= its minimum")
    def state_of_charge_minimum(b, c):
        return b.state_of_charge[c] >= b.min_state_of_charge


def initialize_battery(block: pyo.Block) -> None:
    """Terminal voltage from the current and state-of-charge values; physics-based scaling."""
    cond = list(block.terminal_voltage.index_set())
    ocv = _values(block.open_circuit_voltage, cond)
    current = _values(block.current, cond)
    _set_values(block.terminal_voltage, cond, ocv - pyo.value(block.pack_resistance) * current)
    suffix = _scaling_suffix(block)
    nominal_voltage = pyo.value(block.cells_in_series * block.mean_cell_ocv)
    max_current = pyo.value(u.convert(block.max_c_rate * block.capacity, to_units=u.A))
    for c in cond:
        _scale(suffix, block.terminal_voltage[c], 1.0 / nominal_voltage)
        _scale(suffix, block.terminal_voltage_balance[c], 1.0 / nominal_voltage)
        _scale(suffix, block.current[c], 1.0 / max_current)
        _scale(suffix, block.discharge_current_limit[c], 1.0 / max_current)
    _scale(suffix, block.battery_mass, 1.0 / pyo.value(block.battery_mass))


# ----------------------------------------------------------------------------------------------
# ESC
# ----------------------------------------------------------------------------------------------


def build_esc(block: pyo.Block, conditions, config: EscConfig, throttle=None) -> None:
    """Electronic speed controller: the throttle scales the voltage, power passes with a loss.

    Equations: ``V_out = delta V_in`` (output_voltage_from_throttle) and
    ``eta V_in I_in = V_out I_out`` (power_balance), with throttle delta in [0, 1].

    Inputs: ``throttle[c]`` [-] (a Var, or an Expression of the given ``throttle`` component),
    ``input_voltage[c]`` [V], ``output_current[c]`` [A].
    Outputs: ``output_voltage[c]`` [V], ``input_current[c]`` [A].
    Assumptions: constant efficiency, motoring only (no regenerative braking).
    """
    _require(config, EscConfig)
    cond = _condition_set(block, conditions)
    block.efficiency = pyo.Param(initialize=config.efficiency, units=u.dimensionless, mutable=True)
    declare_input(block, "throttle", cond, throttle, u.dimensionless, "input: throttle setting",
                  initialize=0.5, bounds=(0.0, 1.0))
    block.input_voltage = pyo.Var(cond, initialize=15.0, units=u.V, doc="battery-side voltage")
    block.input_current = pyo.Var(cond, initialize=0.0, units=u.A, doc="battery-side current")
    block.output_voltage = pyo.Var(cond, initialize=7.5, units=u.V, doc="motor-side voltage")
    block.output_current = pyo.Var(cond, initialize=0.0, units=u.A, doc="motor-side current")

    @block.Constraint(cond, doc="motor-side voltage = throttle x battery-side voltage")
    def output_voltage_from_throttle(b, c):
        return b.output_voltage[c] == b.throttle[c] * b.input_voltage[c]

    @block.Constraint(cond, doc="efficiency x input power = output power")
    def power_balance(b, c):
        return b.efficiency * b.input_voltage[c] * b.input_current[c] == (
            b.output_voltage[c] * b.output_current[c])


def initialize_esc(block: pyo.Block) -> None:
    """Output voltage and input current from throttle, input voltage and output current."""
    cond = list(block.throttle.index_set())
    v_in = _values(block.input_voltage, cond)
    v_out = _values(block.throttle, cond) * v_in
    _set_values(block.output_voltage, cond, v_out)
    _set_values(block.input_current, cond,
                v_out * _values(block.output_current, cond) / (pyo.value(block.efficiency) * v_in))
    suffix = _scaling_suffix(block)
    v_ref = max(float(np.max(np.abs(v_in))), 1.0)
    i_ref = max(float(np.max(np.abs(_values(block.input_current, cond)))), 1.0)
    for c in cond:
        for var in (block.input_voltage, block.output_voltage):
            _scale(suffix, var[c], 1.0 / v_ref)
        for var in (block.input_current, block.output_current):
            _scale(suffix, var[c], 1.0 / i_ref)
        _scale(suffix, block.output_voltage_from_throttle[c], 1.0 / v_ref)
        _scale(suffix, block.power_balance[c], 1.0 / (v_ref * i_ref))


# ----------------------------------------------------------------------------------------------
# Motor
# ----------------------------------------------------------------------------------------------


def build_motor(block: pyo.Block, conditions, config: MotorConfig) -> None:
    """Brushless DC motor, first-order model in SI units (Kv in rad/s/V).

    Equations, per condition::

        V = Omega / Kv + R I                 winding_voltage_balance  (I = (V - Omega/Kv) / R)
        Q = (I - I0) / Kv                    shaft_torque_definition
        I <= I_max,  V I <= P_max            current_limit, power_limit

    Inputs: ``voltage[c]`` [V], ``rotational_speed[c]`` [rad/s] (shared with the propeller).
    Outputs: ``current[c]`` [A], ``shaft_torque[c]`` [N m]; Expressions ``electrical_power[c]``
    [W], ``shaft_power[c]`` [W], ``efficiency[c]`` [-].
    Assumptions: constant R and I0 (no temperature or speed dependence).
    """
    _require(config, MotorConfig)
    cond = _condition_set(block, conditions)
    block.speed_constant = pyo.Param(initialize=config.kv_rad_per_s_per_V, units=u.rad / u.s / u.V)
    block.resistance = pyo.Param(initialize=config.resistance_ohm, units=u.ohm, mutable=True)
    block.no_load_current = pyo.Param(initialize=config.no_load_current_A, units=u.A, mutable=True)
    block.max_current = pyo.Param(initialize=config.max_current_A, units=u.A, mutable=True)
    block.max_power = pyo.Param(initialize=config.max_power_W, units=u.W, mutable=True)

    block.voltage = pyo.Var(cond, initialize=7.5, units=u.V, doc="input: terminal voltage")
    block.rotational_speed = pyo.Var(cond, within=pyo.NonNegativeReals, initialize=500.0,
                                     units=u.rad / u.s, doc="input: shaft speed Omega")
    block.current = pyo.Var(cond, initialize=config.no_load_current_A, units=u.A,
                            doc="output: winding current")
    block.shaft_torque = pyo.Var(cond, initialize=0.0, units=u.N * u.m, doc="output: shaft torque")

    @block.Constraint(cond, doc="terminal voltage = back-EMF + resistive drop")
    def winding_voltage_balance(b, c):
        back_emf = u.convert(b.rotational_speed[c] / b.speed_constant, to_units=u.V)
        return b.voltage[c] == back_emf + b.resistance * b.current[c]

    @block.Constraint(cond, doc="shaft torque = (current - no-load current) / Kv")
    def shaft_torque_definition(b, c):
        return b.shaft_torque[c] == u.convert(
            (b.current[c] - b.no_load_current) / b.speed_constant * u.rad, to_units=u.N * u.m)

    @block.Constraint(cond, doc="current <= max continuous current")
    def current_limit(b, c):
        return b.current[c] <= b.max_current

    @block.Constraint(cond, doc="electrical input power <= max power")
    def power_limit(b, c):
        return b.voltage[c] * b.current[c] <= b.max_power

    @block.Expression(cond, doc="electrical input power")
    def electrical_power(b, c):
        return b.voltage[c] * b.current[c]

    @block.Expression(cond, doc="mechanical shaft power")
    def shaft_power(b, c):
        return u.convert(b.shaft_torque[c] * b.rotational_speed[c] / u.rad, to_units=u.W)

    @block.Expression(cond, doc="shaft power / electrical power (report only; divides)")
    def efficiency(b, c):
        return b.shaft_power[c] / b.electrical_power[c]


def motor_current_and_torque(block: pyo.Block, voltage, rotational_speed):
    """Closed-form motor current [A] and shaft torque [N m] (numpy) from a motor block's Params."""
    b = block
    kv = pyo.value(b.speed_constant)
    current = (np.asarray(voltage) - np.asarray(rotational_speed) / kv) / pyo.value(b.resistance)
    return current, (current - pyo.value(b.no_load_current)) / kv


def initialize_motor(block: pyo.Block) -> None:
    """Current and torque in closed form from voltage and speed; scaling from the limits."""
    cond = list(block.voltage.index_set())
    current, torque = motor_current_and_torque(
        block, _values(block.voltage, cond), _values(block.rotational_speed, cond))
    _set_values(block.current, cond, current)
    _set_values(block.shaft_torque, cond, torque)
    suffix = _scaling_suffix(block)
    i_max, p_max = pyo.value(block.max_current), pyo.value(block.max_power)
    v_ref = p_max / i_max
    omega_ref = pyo.value(block.speed_constant) * v_ref
    torque_ref = p_max / omega_ref
    for c in cond:
        _scale(suffix, block.voltage[c], 1.0 / v_ref)
        _scale(suffix, block.current[c], 1.0 / i_max)
        _scale(suffix, block.rotational_speed[c], 1.0 / omega_ref)
        _scale(suffix, block.shaft_torque[c], 1.0 / torque_ref)
        _scale(suffix, block.winding_voltage_balance[c], 1.0 / v_ref)
        _scale(suffix, block.shaft_torque_definition[c], 1.0 / torque_ref)
        _scale(suffix, block.current_limit[c], 1.0 / i_max)
        _scale(suffix, block.power_limit[c], 1.0 / p_max)


# ----------------------------------------------------------------------------------------------
# Propeller
# ----------------------------------------------------------------------------------------------


def build_propeller(block: pyo.Block, conditions, config: PropellerConfig, airspeed=None,
                    air_density=None) -> None:
    """Fixed-pitch propeller: thrust from a C_T(J) polynomial, power from momentum theory.

    With n = Omega / (2 pi) [rev/s], J = V / (n D), A = pi D^2 / 4::

        T = rho D^4 (c0 n^2 + c1 n V / D + c2 V^2 / D^2)   (= C_T(J) rho n^2 D^4)
                                                          thrust_coefficient_relation
        T = 2 rho A v_i (V + v_i),  v_i >= 0              momentum_theory_induced_velocity
        Q Omega = T V + k T v_i + C_P0 rho n^3 D^5        shaft_power_balance

    The efficiency eta = T V / (Q Omega) <= V / (V + v_i), the momentum-theory ideal efficiency
    for the same thrust, airspeed and disk area, for any k >= 1 and C_P0 >= 0: the bound holds by
    construction. Static thrust (V = 0) is c0 rho n^2 D^4.

    Inputs: ``airspeed[c]`` [m/s], ``air_density[c]`` [kg/m^3] (Vars, or Expressions of the given
    components), ``rotational_speed[c]`` [rad/s].
    Outputs: ``thrust[c]`` [N], ``shaft_torque[c]`` [N m] (required), ``induced_velocity[c]`` [m/s];
    Expressions ``advance_ratio``, ``shaft_power``, ``propulsive_power``, ``efficiency``,
    ``ideal_efficiency`` (the last three divide: for reporting).
    Validity: thrust >= 0 (v_i >= 0), i.e. J below the zero-thrust advance ratio of C_T(J).
    """
    _require(config, PropellerConfig)
    cond = _condition_set(block, conditions)
    c0, c1, c2 = config.thrust_coefficients
    block.diameter = pyo.Param(initialize=config.diameter_m, units=u.m, mutable=True)
    block.thrust_coefficients = pyo.Param([0, 1, 2], initialize={0: c0, 1: c1, 2: c2},
                                          units=u.dimensionless, mutable=True)
    block.induced_power_factor = pyo.Param(initialize=config.induced_power_factor,
                                           units=u.dimensionless, mutable=True)
    block.profile_power_coefficient = pyo.Param(initialize=config.profile_power_coefficient,
                                                units=u.dimensionless, mutable=True)
    block.disk_area = pyo.Expression(expr=math.pi / 4.0 * block.diameter**2)

    declare_input(block, "airspeed", cond, airspeed, u.m / u.s, "input: axial inflow (airspeed)",
                  initialize=15.0, bounds=(0.0, None))
    declare_input(block, "air_density", cond, air_density, u.kg / u.m**3, "input: air density",
                  initialize=1.225, bounds=(1e-3, None))
    block.rotational_speed = pyo.Var(cond, within=pyo.NonNegativeReals, initialize=500.0,
                                     units=u.rad / u.s, doc="input: shaft speed Omega")
    block.thrust = pyo.Var(cond, initialize=1.0, units=u.N, doc="output: thrust")
    block.shaft_torque = pyo.Var(cond, initialize=0.1, units=u.N * u.m,
                                 doc="output: shaft torque required")
    block.induced_velocity = pyo.Var(cond, within=pyo.NonNegativeReals, initialize=1.0,
                                     units=u.m / u.s, doc="momentum-theory induced velocity at the disk")

    @block.Expression(cond, doc="revolutions per second n")
    def rev_per_second(b, c):
        return b.rotational_speed[c] / (2.0 * math.pi * u.rad)

    @block.Constraint(cond, doc="thrust = C_T(J) rho n^2 D^4, written without dividing by n")
    def thrust_coefficient_relation(b, c):
        n, v, d, k = b.rev_per_second[c], b.airspeed[c], b.diameter, b.thrust_coefficients
        return b.thrust[c] == u.convert(
            b.air_density[c] * d**4 * (k[0] * n**2 + k[1] * n * v / d + k[2] * v**2 / d**2),
            to_units=u.N)

    @block.Constraint(cond, doc="actuator-disk momentum balance T = 2 rho A v_i (V + v_i)")
    def momentum_theory_induced_velocity(b, c):
        v_i = b.induced_velocity[c]
        return b.thrust[c] == 2.0 * b.air_density[c] * b.disk_area * v_i * (b.airspeed[c] + v_i)

    @block.Expression(cond, doc="shaft power Q Omega")
    def shaft_power(b, c):
        return u.convert(b.shaft_torque[c] * b.rotational_speed[c] / u.rad, to_units=u.W)

    @block.Constraint(cond, doc="shaft power = useful + induced + profile power")
    def shaft_power_balance(b, c):
        t, v, n = b.thrust[c], b.airspeed[c], b.rev_per_second[c]
        return b.shaft_power[c] == u.convert(
            t * v + b.induced_power_factor * t * b.induced_velocity[c]
            + b.profile_power_coefficient * b.air_density[c] * n**3 * b.diameter**5,
            to_units=u.W)

    _declare_propeller_report_expressions(block, cond)


def _declare_propeller_report_expressions(block, cond):
    """Reporting section of :func:`build_propeller`: advance ratio, powers and efficiencies."""
    @block.Expression(cond, doc="advance ratio J = V / (n D) (report only; divides)")
    def advance_ratio(b, c):
        return b.airspeed[c] / (b.rev_per_second[c] * b.diameter)

    @block.Expression(cond, doc="thrust power T V")
    def propulsive_power(b, c):
        return b.thrust[c] * b.airspeed[c]

    @block.Expression(cond, doc="T V / (Q Omega) (report only; divides)")
    def efficiency(b, c):
        return b.propulsive_power[c] / b.shaft_power[c]

    @block.Expression(cond, doc="momentum-theory ideal efficiency V / (V + v_i)")
    def ideal_efficiency(b, c):
        return b.airspeed[c] / (b.airspeed[c] + b.induced_velocity[c])


class PropellerCoefficients(NamedTuple):
    """The numbers the propeller equations use (a :class:`PropellerConfig` has the same fields)."""

    diameter_m: float
    thrust_coefficients: tuple[float, float, float]
    induced_power_factor: float
    profile_power_coefficient: float

    @classmethod
    def of_block(cls, block: pyo.Block) -> PropellerCoefficients:
        """Current values of a built propeller block's (mutable) Params."""
        k = block.thrust_coefficients
        return cls(pyo.value(block.diameter), (pyo.value(k[0]), pyo.value(k[1]), pyo.value(k[2])),
                   pyo.value(block.induced_power_factor), pyo.value(block.profile_power_coefficient))


def propeller_performance(prop, airspeed, air_density, rotational_speed):
    """Closed-form thrust [N], induced velocity [m/s] and shaft power [W] (numpy, SI).

    ``prop`` is a :class:`PropellerConfig` or :class:`PropellerCoefficients`.
    """
    c0, c1, c2 = prop.thrust_coefficients
    d = prop.diameter_m
    v, rho = np.asarray(airspeed, dtype=float), np.asarray(air_density, dtype=float)
    n = np.asarray(rotational_speed, dtype=float) / (2.0 * math.pi)
    thrust = rho * d**4 * (c0 * n**2 + c1 * n * v / d + c2 * v**2 / d**2)
    area = math.pi / 4.0 * d**2
    induced = 0.5 * (-v + np.sqrt(v**2 + 2.0 * np.maximum(thrust, 0.0) / (rho * area)))
    power = (thrust * v + prop.induced_power_factor * thrust * induced
             + prop.profile_power_coefficient * rho * n**3 * d**5)
    return thrust, induced, power


def zero_thrust_advance_ratio(prop) -> float:
    """Smallest positive root of C_T(J), or inf when C_T stays positive."""
    c0, c1, c2 = prop.thrust_coefficients
    discriminant = c1**2 - 4.0 * c2 * c0
    if c2 != 0.0 and discriminant >= 0.0:
        roots = [(-c1 + sign * math.sqrt(discriminant)) / (2.0 * c2) for sign in (-1.0, 1.0)]
    else:
        roots = [-c0 / c1] if c2 == 0.0 and c1 != 0.0 else []
    positive = [r for r in roots if r > 0.0]
    return min(positive) if positive else math.inf


def initialize_propeller(block: pyo.Block) -> None:
    """Thrust, induced velocity and torque in closed form from airspeed, density and speed."""
    cond = list(block.airspeed.index_set())
    v, rho, omega = (_values(x, cond) for x in (block.airspeed, block.air_density, block.rotational_speed))
    thrust, induced, power = propeller_performance(PropellerCoefficients.of_block(block), v, rho, omega)
    _set_values(block.thrust, cond, thrust)
    _set_values(block.induced_velocity, cond, induced)
    _set_values(block.shaft_torque, cond, power / np.maximum(omega, 1e-9))
    d = pyo.value(block.diameter)
    suffix = _scaling_suffix(block)
    for i, c in enumerate(cond):
        n_ref = max(omega[i] / (2 * math.pi), 1.0)
        t_ref = pyo.value(block.thrust_coefficients[0]) * rho[i] * n_ref**2 * d**4
        p_ref = max(power[i], t_ref * n_ref * d * 0.1)
        v_ref = max(v[i], n_ref * d * 0.1)
        _scale(suffix, block.thrust[c], 1.0 / t_ref)
        _scale(suffix, block.thrust_coefficient_relation[c], 1.0 / t_ref)
        _scale(suffix, block.momentum_theory_induced_velocity[c], 1.0 / t_ref)
        _scale(suffix, block.induced_velocity[c], 1.0 / v_ref)
        _scale(suffix, block.shaft_torque[c], max(omega[i], 1.0) / p_ref)
        _scale(suffix, block.shaft_power_balance[c], 1.0 / p_ref)


# ----------------------------------------------------------------------------------------------
# Coupled chain
# ----------------------------------------------------------------------------------------------


def build_electric_propulsion(
    block: pyo.Block,
    conditions,
    battery: BatteryConfig,
    esc: EscConfig,
    motor: MotorConfig,
    propeller: PropellerConfig,
    *,
    throttle=None,
    airspeed=None,
    air_density=None,
    state_of_charge=None,
) -> None:
    """Battery -> ESC -> motor -> propeller, coupled at each condition by explicit equalities.

    Sub-blocks ``battery``, ``esc``, ``motor``, ``propeller`` (see their builders) and the
    operating-point equations::

        V_esc,in = V_t,  I_esc,in = I_batt       (battery current from the ESC's power balance)
        V_motor = V_esc,out,  I_motor = I_esc,out
        Omega_motor = Omega_propeller            (shared shaft)
        Q_motor = Q_propeller                    (torque balance)

    Inputs: ``battery.battery_mass``, ``battery.state_of_charge[c]``, ``esc.throttle[c]``,
    ``propeller.airspeed[c]``, ``propeller.air_density[c]`` (Vars, or Expressions of the given
    ``state_of_charge``, ``throttle``, ``airspeed``, ``air_density`` components); with these fixed
    the operating point is a square system.

    Outputs (named Expressions on ``block``, the names the dynamics layer reads): ``thrust[c]``
    [N]; ``battery_power[c]`` [W] = V_oc I, the power drawn from the cells including their
    resistive loss, so that its time integral is the energy removed from the pack's open-circuit
    energy; ``battery_current[c]`` [A]; ``battery_energy_capacity`` [J] = m_batt e_spec.
    """
    cond = _condition_set(block, conditions)
    block.battery = pyo.Block()
    block.esc = pyo.Block()
    block.motor = pyo.Block()
    block.propeller = pyo.Block()
    build_battery(block.battery, cond, battery, state_of_charge=state_of_charge)
    build_esc(block.esc, cond, esc, throttle=throttle)
    build_motor(block.motor, cond, motor)
    build_propeller(block.propeller, cond, propeller, airspeed=airspeed, air_density=air_density)
    bat, e, mot, prop = block.battery, block.esc, block.motor, block.propeller
    block.thrust = pyo.Expression(cond, rule=lambda b, c: prop.thrust[c], doc="output: thrust")
    block.battery_power = pyo.Expression(cond, rule=lambda b, c: bat.chemical_power[c],
                                         doc="output: power drawn from the cells")
    block.battery_current = pyo.Expression(cond, rule=lambda b, c: bat.current[c],
                                           doc="output: battery discharge current")
    block.battery_energy_capacity = pyo.Expression(expr=bat.energy, doc="output: pack energy")

    @block.Constraint(cond, doc="ESC input voltage = battery terminal voltage")
    def esc_voltage_link(b, c):
        return e.input_voltage[c] == bat.terminal_voltage[c]

    @block.Constraint(cond, doc="battery current = ESC input current")
    def battery_current_link(b, c):
        return bat.current[c] == e.input_current[c]

    @block.Constraint(cond, doc="motor voltage = ESC output voltage")
    def motor_voltage_link(b, c):
        return mot.voltage[c] == e.output_voltage[c]

    @block.Constraint(cond, doc="motor current = ESC output current")
    def motor_current_link(b, c):
        return mot.current[c] == e.output_current[c]

    @block.Constraint(cond, doc="motor and propeller turn at the same speed")
    def shaft_speed_link(b, c):
        return prop.rotational_speed[c] == mot.rotational_speed[c]

    @block.Constraint(cond, doc="motor shaft torque = propeller torque")
    def shaft_torque_balance(b, c):
        return mot.shaft_torque[c] == prop.shaft_torque[c]


class ChainConstants(NamedTuple):
    """The constants of the operating-point equations, SI units."""

    pack_resistance: float
    esc_efficiency: float
    speed_constant: float  # rad/s/V
    motor_resistance: float
    no_load_current: float
    propeller: PropellerCoefficients

    @classmethod
    def of_configs(cls, battery: BatteryConfig, esc: EscConfig, motor: MotorConfig,
                   propeller: PropellerConfig) -> ChainConstants:
        return cls(battery.pack_resistance_ohm, esc.efficiency,
                   motor.kv_rad_per_s_per_V, motor.resistance_ohm, motor.no_load_current_A,
                   PropellerCoefficients(propeller.diameter_m, tuple(propeller.thrust_coefficients),
                                         propeller.induced_power_factor,
                                         propeller.profile_power_coefficient))

    @classmethod
    def of_block(cls, block: pyo.Block) -> ChainConstants:
        """Current Param values of a chain built by :func:`build_electric_propulsion`."""
        bat, e, mot = block.battery, block.esc, block.motor
        return cls(pyo.value(bat.pack_resistance),
                   pyo.value(e.efficiency), pyo.value(mot.speed_constant), pyo.value(mot.resistance),
                   pyo.value(mot.no_load_current), PropellerCoefficients.of_block(block.propeller))


def operating_point(constants: ChainConstants, open_circuit_voltage, throttle, airspeed,
                    air_density) -> dict[str, np.ndarray]:
    """Operating point of the chain (numpy, vectorised over conditions, SI units).

    ``open_circuit_voltage`` is the pack's V_oc (use :meth:`BatteryConfig.cell_ocv_V` x cells in
    series); the other inputs broadcast against it. For a trial speed Omega the electrical side is
    linear in the terminal voltage: V_t (1 + R_b delta^2 / (eta R_m)) = V_oc + R_b delta Omega /
    (eta R_m Kv); the torque residual r(Omega) = Q_motor - Q_propeller decreases strictly from the
    zero-thrust speed (C_T(J) = 0) to the no-load speed Kv delta V_oc, where it is negative. Its
    root is found by Newton's method on Omega with the analytic slope, safeguarded by bisection of
    the bracket (a Newton step leaving the bracket is replaced by its midpoint), to a relative step
    below 1e-14 (typically 4-6 iterations). Where the motor cannot turn the propeller past zero
    thrust (r <= 0 at the zero-thrust speed: throttle too low for the airspeed) no valid point
    exists and the zero-thrust speed is returned.

    Returns
    -------
    dict of ndarray
        ``rotational_speed`` [rad/s], ``terminal_voltage``, ``motor_voltage`` [V],
        ``motor_current``, ``battery_current`` [A], ``battery_power`` = V_oc I_batt [W],
        ``shaft_torque`` [N m], ``thrust`` [N], ``induced_velocity`` [m/s], ``shaft_power`` [W].
    """
    k = constants
    v_oc, delta, airspeed, rho = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (open_circuit_voltage, throttle, airspeed, air_density)))
    r_b, eta, kv, r_m, i0 = (k.pack_resistance, k.esc_efficiency, k.speed_constant,
                             k.motor_resistance, k.no_load_current)
    prop = k.propeller
    coupling = 1.0 + r_b * delta**2 / (eta * r_m)
    dvt_domega = r_b * delta / (eta * r_m * kv) / coupling

    def electrical(omega):
        v_t = (v_oc + r_b * delta * omega / (eta * r_m * kv)) / coupling
        v_m = delta * v_t
        return v_t, v_m, (v_m - omega / kv) / r_m

    def residual_and_slope(omega):
        """r = (I_m - I0) / Kv - P_shaft / Omega and dr/dOmega."""
        _, _, i_m = electrical(omega)
        thrust, induced, power = propeller_performance(prop, airspeed, rho, omega)
        c0, c1, _ = prop.thrust_coefficients
        d = prop.diameter_m
        n = omega / (2.0 * math.pi)
        dthrust_dn = rho * d**4 * (2.0 * c0 * n + c1 * airspeed / d)
        # T = 2 rho A v_i (V + v_i)  =>  dv_i/dT = 1 / (2 rho A (V + 2 v_i)), 0 where T <= 0
        dinduced_dthrust = np.where(
            thrust > 0.0, 1.0 / (0.5 * math.pi * d**2 * rho * (airspeed + 2.0 * induced)), 0.0)
        dpower_dn = (dthrust_dn * (airspeed + prop.induced_power_factor
                                   * (induced + thrust * dinduced_dthrust))
                     + 3.0 * prop.profile_power_coefficient * rho * n**2 * d**5)
        dpower_domega = dpower_dn / (2.0 * math.pi)
        slope = (delta * dvt_domega - 1.0 / kv) / (r_m * kv) - (dpower_domega - power / omega) / omega
        return (i_m - i0) / kv - power / omega, slope

    j_zero = zero_thrust_advance_ratio(prop)
    zero_thrust_speed = np.maximum(2.0 * math.pi * airspeed / (j_zero * prop.diameter_m), 1e-6)
    low = zero_thrust_speed
    high = np.maximum(kv * delta * v_oc, low * (1.0 + 1e-9))
    valid = residual_and_slope(low)[0] > 0.0
    omega = high.copy()
    for _ in range(_NEWTON_MAX_STEPS):
        value, slope = residual_and_slope(omega)
        positive = value > 0.0
        low, high = np.where(positive, omega, low), np.where(positive, high, omega)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = omega - value / slope
        step = np.where((newton > low) & (newton < high), newton, 0.5 * (low + high))
        converged = np.abs(step - omega) <= _NEWTON_RELATIVE_TOLERANCE * step
        omega = step
        if np.all(converged | ~valid):
            break
    omega = np.where(valid, omega, zero_thrust_speed)
    v_t, v_m, i_m = electrical(omega)
    thrust, induced, power = propeller_performance(prop, airspeed, rho, omega)
    battery_current = v_m * i_m / (eta * v_t)
    return {
        "rotational_speed": omega, "terminal_voltage": v_t, "motor_voltage": v_m,
        "motor_current": i_m, "battery_current": battery_current,
        "battery_power": v_oc * battery_current, "shaft_torque": (i_m - i0) / kv,
        "thrust": thrust, "induced_velocity": induced, "shaft_power": power,
    }


def solve_operating_point(block: pyo.Block) -> dict[str, np.ndarray]:
    """:func:`operating_point` at the input values of a built chain."""
    cond = list(block.esc.throttle.index_set())
    return operating_point(
        ChainConstants.of_block(block), _values(block.battery.open_circuit_voltage, cond),
        _values(block.esc.throttle, cond), _values(block.propeller.airspeed, cond),
        _values(block.propeller.air_density, cond))


def initialize_electric_propulsion(block: pyo.Block) -> dict[str, np.ndarray]:
    """Set every free Var of the chain to the numpy operating point; scale all sub-blocks."""
    point = solve_operating_point(block)
    bat, e, mot, prop = block.battery, block.esc, block.motor, block.propeller
    cond = list(e.throttle.index_set())
    for var, key in (
        (bat.terminal_voltage, "terminal_voltage"), (bat.current, "battery_current"),
        (e.input_voltage, "terminal_voltage"), (e.input_current, "battery_current"),
        (e.output_voltage, "motor_voltage"), (e.output_current, "motor_current"),
        (mot.voltage, "motor_voltage"), (mot.current, "motor_current"),
        (mot.rotational_speed, "rotational_speed"), (mot.shaft_torque, "shaft_torque"),
        (prop.rotational_speed, "rotational_speed"), (prop.shaft_torque, "shaft_torque"),
        (prop.thrust, "thrust"), (prop.induced_velocity, "induced_velocity"),
    ):
        _set_values(var, cond, point[key])
    initialize_battery(bat)
    initialize_esc(e)
    initialize_motor(mot)
    initialize_propeller(prop)
    suffix = _scaling_suffix(block)
    for name, sub, var in (
        ("esc_voltage_link", bat, bat.terminal_voltage), ("battery_current_link", bat, bat.current),
        ("motor_voltage_link", mot, mot.voltage), ("motor_current_link", mot, mot.current),
        ("shaft_speed_link", mot, mot.rotational_speed), ("shaft_torque_balance", mot, mot.shaft_torque),
    ):
        for c in cond:
            suffix[getattr(block, name)[c]] = sub.scaling_factor[var[c]]
    return point
