"""Power-limited propulsion: shaft power proportional to throttle, constant efficiencies.

Equations::

    P_shaft = throttle P_max
    T V     = eta_prop P_shaft          (thrust along the body axis)
    P_batt  = P_shaft / eta_chain       (battery power; eta_chain = ESC x motor x wiring)
    I_batt  = P_batt / U_nominal

Inputs: throttle[c] in [0, 1], airspeed V[c] (m/s, > 0). Outputs (named Expressions): shaft_power,
thrust, battery_power, battery_current; Param battery_energy_capacity (J). Assumptions: constant propeller and chain efficiencies,
constant pack voltage (for the current only); not valid near V = 0 (static thrust is infinite).

Defaults for the 4 kg baseline UAV: P_max = 300 W shaft (a 400 W-class outrunner run at 75 %),
eta_prop = 0.65 (small fixed-pitch propeller at cruise advance ratio), eta_chain = 0.85 (ESC 0.95 x
motor 0.9), U_nominal = 14.8 V and 74 Wh (4S 5 Ah lithium-polymer pack, about 0.5 kg).
"""

from __future__ import annotations

from dataclasses import dataclass

import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import check_domains, declare_input, number

u = pyo.units


@dataclass(frozen=True)
class SimplePropulsionConfig:
    """Options of the power-limited propulsion.

    Attributes
    ----------
    max_shaft_power_W : float
        P_max (W), in (0, 1e5).
    propeller_efficiency : float
        eta_prop, in (0, 1].
    chain_efficiency : float
        eta_chain from battery to shaft, in (0, 1].
    nominal_voltage_V : float
        Pack voltage used to express battery current (V), in (0, 1000).
    battery_capacity_Wh : float
        Energy stored in the full pack (Wh), in (0, 1e5); default 4S 5 Ah = 74 Wh.
    """

    max_shaft_power_W: float = number("W", "P_max", default=300.0, gt=0.0, lt=1e5)
    propeller_efficiency: float = number("-", "eta_prop", default=0.65, gt=0.0, le=1.0)
    chain_efficiency: float = number("-", "eta_chain from battery to shaft", default=0.85, gt=0.0, le=1.0)
    nominal_voltage_V: float = number("V", "pack voltage for the battery current", default=14.8, gt=0.0, lt=1000.0)
    battery_capacity_Wh: float = number("Wh", "energy of the full pack", default=74.0, gt=0.0, lt=1e5)

    def __post_init__(self):
        check_domains(self)

    def thrust(self, throttle, airspeed_m_s):
        """Thrust (N), numpy twin."""
        return self.propeller_efficiency * throttle * self.max_shaft_power_W / airspeed_m_s

    def battery_power(self, throttle):
        """Battery power (W), numpy twin."""
        return throttle * self.max_shaft_power_W / self.chain_efficiency


def build_simple_propulsion(block: pyo.Block, conditions: pyo.Set, config: SimplePropulsionConfig,
                            *, throttle=None, airspeed=None) -> None:
    """Populate ``block`` with power-limited thrust and battery power at each flight condition.

    Inputs given as None are declared as Vars of the block; see the module docstring.
    """
    declare_input(block, "throttle", conditions, throttle, u.dimensionless, "Throttle setting in [0, 1]",
                  initialize=0.5, bounds=(0.0, 1.0))
    declare_input(block, "airspeed", conditions, airspeed, u.m / u.s, "True airspeed (m/s)",
                  initialize=15.0, bounds=(0.0, None))
    block.max_shaft_power = pyo.Param(initialize=config.max_shaft_power_W, mutable=True, units=u.W)
    block.propeller_efficiency = pyo.Param(initialize=config.propeller_efficiency, mutable=True,
                                           units=u.dimensionless)
    block.chain_efficiency = pyo.Param(initialize=config.chain_efficiency, mutable=True,
                                       units=u.dimensionless)
    block.nominal_voltage = pyo.Param(initialize=config.nominal_voltage_V, mutable=True, units=u.V)
    block.battery_energy_capacity = pyo.Param(initialize=config.battery_capacity_Wh * 3600.0,
                                              mutable=True, units=u.J)

    block.shaft_power = pyo.Expression(
        conditions, rule=lambda b, c: b.throttle[c] * b.max_shaft_power, doc="Shaft power (W)")
    block.thrust = pyo.Expression(
        conditions, rule=lambda b, c: b.propeller_efficiency * b.shaft_power[c] / b.airspeed[c],
        doc="Thrust along the body axis (N)")
    block.battery_power = pyo.Expression(
        conditions, rule=lambda b, c: b.shaft_power[c] / b.chain_efficiency,
        doc="Power drawn from the battery (W)")
    block.battery_current = pyo.Expression(
        conditions, rule=lambda b, c: b.battery_power[c] / b.nominal_voltage,
        doc="Battery current at the nominal pack voltage (A)")
