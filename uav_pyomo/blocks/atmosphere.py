"""ISA troposphere as algebraic Pyomo expressions, with a numpy twin.

Equations (ISA, ICAO Doc 7488, troposphere h <= 11 km; Sutherland's law for viscosity)::

    T   = T0 - L h
    p   = p0 (T / T0)^(g0 / (R L))
    rho = p / (R T)
    a   = sqrt(gamma_air R T)
    mu  = mu_ref (T / T_ref)^(3/2) (T_ref + S) / (T + S)

Constants: T0 = 288.15 K, p0 = 101325 Pa, L = 0.0065 K/m, R = 287.05287 J/(kg K),
g0 = 9.80665 m/s^2, gamma_air = 1.4; Sutherland mu_ref = 1.716e-5 Pa s at T_ref = 273.15 K,
S = 110.4 K. Input: geometric altitude treated as geopotential altitude (the difference is
below 0.05 % at 3 km, far below the accuracy of the aircraft models). Outputs are named
Expressions, so the atmosphere adds no variables to a model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import Domain, OutOfDomainError, declare_input

u = pyo.units

SEA_LEVEL_TEMPERATURE_K = 288.15
SEA_LEVEL_PRESSURE_PA = 101325.0
LAPSE_RATE_K_PER_M = 0.0065
GAS_CONSTANT_J_PER_KG_K = 287.05287
STANDARD_GRAVITY_M_PER_S2 = 9.80665
HEAT_CAPACITY_RATIO = 1.4
SUTHERLAND_REFERENCE_VISCOSITY_PA_S = 1.716e-5
SUTHERLAND_REFERENCE_TEMPERATURE_K = 273.15
SUTHERLAND_CONSTANT_K = 110.4
TROPOPAUSE_ALTITUDE_M = 11000.0
# where the model holds: the configuration's altitudes and the trajectory's altitude limits share it
ALTITUDE_DOMAIN = Domain(-500.0, TROPOPAUSE_ALTITUDE_M, unit="m")


@dataclass(frozen=True)
class AtmosphereState:
    """ISA properties (numpy arrays or floats) at given altitudes."""

    temperature_K: np.ndarray
    pressure_Pa: np.ndarray
    density_kg_m3: np.ndarray
    speed_of_sound_m_s: np.ndarray
    dynamic_viscosity_Pa_s: np.ndarray


def isa_troposphere(altitude_m) -> AtmosphereState:
    """Numpy twin of :func:`build_atmosphere` (same equations and constants).

    Raises :class:`~uav_pyomo.blocks.block_tools.OutOfDomainError` (a ``ValueError``) for altitudes
    outside :data:`ALTITUDE_DOMAIN`, [-500, 11000] m (the troposphere model's range).
    """
    h = np.asarray(altitude_m, dtype=float)
    if np.any(h < ALTITUDE_DOMAIN.low) or np.any(h > ALTITUDE_DOMAIN.high):
        raise OutOfDomainError(f"altitude_m = {altitude_m!r} is outside the ISA troposphere range "
                               f"[{ALTITUDE_DOMAIN.low:g}, {ALTITUDE_DOMAIN.high:g}] m")
    temperature = SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_PER_M * h
    exponent = STANDARD_GRAVITY_M_PER_S2 / (GAS_CONSTANT_J_PER_KG_K * LAPSE_RATE_K_PER_M)
    pressure = SEA_LEVEL_PRESSURE_PA * (temperature / SEA_LEVEL_TEMPERATURE_K) ** exponent
    density = pressure / (GAS_CONSTANT_J_PER_KG_K * temperature)
    speed_of_sound = np.sqrt(HEAT_CAPACITY_RATIO * GAS_CONSTANT_J_PER_KG_K * temperature)
    viscosity = (SUTHERLAND_REFERENCE_VISCOSITY_PA_S
                 * (temperature / SUTHERLAND_REFERENCE_TEMPERATURE_K) ** 1.5
                 * (SUTHERLAND_REFERENCE_TEMPERATURE_K + SUTHERLAND_CONSTANT_K)
                 / (temperature + SUTHERLAND_CONSTANT_K))
    return AtmosphereState(temperature, pressure, density, speed_of_sound, viscosity)


def build_atmosphere(block: pyo.Block, conditions: pyo.Set, altitude=None) -> None:
    """Populate ``block`` with the ISA troposphere at each flight condition.

    Parameters
    ----------
    block : pyo.Block
        Empty block to populate.
    conditions : pyo.Set
        Flight conditions.
    altitude : indexed component (m) or None
        Altitude source; None declares the input Var ``block.altitude``.

    Inputs
    ------
    altitude[c] (m)

    Outputs (named Expressions)
    ---------------------------
    temperature[c] (K), pressure[c] (Pa), density[c] (kg/m^3), speed_of_sound[c] (m/s),
    dynamic_viscosity[c] (Pa s)
    """
    declare_input(block, "altitude", conditions, altitude, u.m,
                  "Geometric altitude above mean sea level", initialize=0.0,
                  bounds=(ALTITUDE_DOMAIN.low, ALTITUDE_DOMAIN.high))
    block.sea_level_temperature = pyo.Param(initialize=SEA_LEVEL_TEMPERATURE_K, units=u.K)
    block.sea_level_pressure = pyo.Param(initialize=SEA_LEVEL_PRESSURE_PA, units=u.Pa)
    block.lapse_rate = pyo.Param(initialize=LAPSE_RATE_K_PER_M, units=u.K / u.m)
    block.gas_constant = pyo.Param(initialize=GAS_CONSTANT_J_PER_KG_K, units=u.J / u.kg / u.K)
    block.gravity = pyo.Param(initialize=STANDARD_GRAVITY_M_PER_S2, units=u.m / u.s**2)
    block.heat_capacity_ratio = pyo.Param(initialize=HEAT_CAPACITY_RATIO, units=u.dimensionless)
    block.reference_viscosity = pyo.Param(initialize=SUTHERLAND_REFERENCE_VISCOSITY_PA_S,
                                          units=u.Pa * u.s)
    block.reference_temperature = pyo.Param(initialize=SUTHERLAND_REFERENCE_TEMPERATURE_K, units=u.K)
    block.sutherland_constant = pyo.Param(initialize=SUTHERLAND_CONSTANT_K, units=u.K)
    pressure_exponent = block.gravity / (block.gas_constant * block.lapse_rate)

    block.temperature = pyo.Expression(
        conditions, rule=lambda b, c: b.sea_level_temperature - b.lapse_rate * b.altitude[c],
        doc="Static temperature (K)")
    block.pressure = pyo.Expression(
        conditions,
        rule=lambda b, c: b.sea_level_pressure
        * (b.temperature[c] / b.sea_level_temperature) ** pressure_exponent,
        doc="Static pressure (Pa)")
    block.density = pyo.Expression(
        conditions, rule=lambda b, c: b.pressure[c] / (b.gas_constant * b.temperature[c]),
        doc="Air density (kg/m^3)")
    block.speed_of_sound = pyo.Expression(
        conditions, rule=lambda b, c: (b.heat_capacity_ratio * b.gas_constant * b.temperature[c]) ** 0.5,
        doc="Speed of sound (m/s)")
    block.dynamic_viscosity = pyo.Expression(
        conditions,
        rule=lambda b, c: b.reference_viscosity
        * (b.temperature[c] / b.reference_temperature) ** 1.5
        * (b.reference_temperature + b.sutherland_constant)
        / (b.temperature[c] + b.sutherland_constant),
        doc="Dynamic viscosity, Sutherland's law (Pa s)")
