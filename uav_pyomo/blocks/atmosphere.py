"""Standard atmospheres as algebraic Pyomo expressions, with numpy twins.

Two models (:class:`AtmosphereConfig` ``model``): the ISA troposphere (default, below) and the
1976 US Standard Atmosphere to 32 km (:func:`us_standard_atmosphere`, section at the end).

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

from uav_pyomo.blocks.block_tools import Choice, Domain, OutOfDomainError, check_domains, declare_input, ranged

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


def _declare_density_and_speed_of_sound(block, conditions) -> None:
    """Density (ideal gas) and speed of sound from the block's ``pressure`` and ``temperature``
    Expressions, the same for every atmosphere model."""
    block.density = pyo.Expression(
        conditions, rule=lambda b, c: b.pressure[c] / (b.gas_constant * b.temperature[c]),
        doc="Air density (kg/m^3)")
    block.speed_of_sound = pyo.Expression(
        conditions, rule=lambda b, c: (b.heat_capacity_ratio * b.gas_constant * b.temperature[c]) ** 0.5,
        doc="Speed of sound (m/s)")


def build_atmosphere(block: pyo.Block, conditions: pyo.Set, altitude=None, config=None) -> None:
    """Populate ``block`` with the ISA troposphere (or ``config``'s model) at each flight condition.

    Parameters
    ----------
    block : pyo.Block
        Empty block to populate.
    conditions : pyo.Set
        Flight conditions.
    altitude : indexed component (m) or None
        Altitude source; None declares the input Var ``block.altitude``.
    config : AtmosphereConfig or None
        None or ``model='troposphere'``: the ISA troposphere below; ``model='us1976'``: the 1976
        US Standard Atmosphere to 32 km (:func:`build_us_standard_atmosphere`, same outputs).

    Inputs
    ------
    altitude[c] (m)

    Outputs (named Expressions)
    ---------------------------
    temperature[c] (K), pressure[c] (Pa), density[c] (kg/m^3), speed_of_sound[c] (m/s),
    dynamic_viscosity[c] (Pa s)
    """
    if config is not None and config.model == "us1976":
        build_us_standard_atmosphere(block, conditions, altitude, config.layer_blend_m)
        return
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
    _declare_density_and_speed_of_sound(block, conditions)
    block.dynamic_viscosity = pyo.Expression(
        conditions,
        rule=lambda b, c: b.reference_viscosity
        * (b.temperature[c] / b.reference_temperature) ** 1.5
        * (b.reference_temperature + b.sutherland_constant)
        / (b.temperature[c] + b.sutherland_constant),
        doc="Dynamic viscosity, Sutherland's law (Pa s)")


# ----------------------------------------------------------------------------------------------
# 1976 US Standard Atmosphere, 0-32 km
# ----------------------------------------------------------------------------------------------
#
# Geometric altitude h becomes geopotential altitude H = r0 h / (r0 + h) (r0 = 6356766 m); in each
# layer b (base H_b, T_b, p_b, lapse L_b): T = T_b + L_b (H - H_b); p = p_b (T / T_b)^(-g0 / (R L_b))
# (L_b != 0) or p = p_b exp(-g0 (H - H_b) / (R T_b)) (isothermal); rho = p / (R T); a = sqrt(gamma R
# T); mu = beta T^1.5 / (T + S) with beta = 1.458e-6 kg/(m s K^0.5), S = 110.4 K (the standard's
# Sutherland form). Layers: 0-11 km (L = -6.5 K/km), 11-20 km (isothermal, 216.65 K), 20-32 km
# (L = +1 K/km). The numpy twin is exact; the Pyomo block joins the layers smoothly (below).

EARTH_RADIUS_M = 6356766.0
US1976_VISCOSITY_BETA = 1.458e-6  # kg / (m s K^0.5)
#: (base geopotential altitude m, base temperature K, lapse rate K/m) of each layer
US1976_LAYERS = ((0.0, 288.15, -0.0065), (11000.0, 216.65, 0.0), (20000.0, 216.65, 0.001))
US1976_ALTITUDE_DOMAIN = Domain(-500.0, 32000.0, unit="m")
ATMOSPHERE_MODELS = ("troposphere", "us1976")


def _layer_base_pressures() -> tuple:
    """Base pressure (Pa) of each 1976 layer, from the sea-level pressure through the layers."""
    pressures = [SEA_LEVEL_PRESSURE_PA]
    for (h0, t0, lapse), (h1, _, _) in zip(US1976_LAYERS[:-1], US1976_LAYERS[1:]):
        pressures.append(float(_layer_pressure(h1, h0, t0, lapse, pressures[-1], np.exp)))
    return tuple(pressures)


def _layer_pressure(h, h0, t0, lapse, p0, exp):
    """Pressure of one layer's law at geopotential altitude ``h`` (numbers or Pyomo expressions)."""
    if lapse == 0.0:
        return p0 * exp(-STANDARD_GRAVITY_M_PER_S2 * (h - h0) / (GAS_CONSTANT_J_PER_KG_K * t0))
    return p0 * ((t0 + lapse * (h - h0)) / t0) ** (-STANDARD_GRAVITY_M_PER_S2 / (GAS_CONSTANT_J_PER_KG_K * lapse))


def _state_from_temperature_pressure(temperature, pressure) -> AtmosphereState:
    """Density, speed of sound and 1976 Sutherland viscosity from T (K) and p (Pa)."""
    return AtmosphereState(
        temperature, pressure, pressure / (GAS_CONSTANT_J_PER_KG_K * temperature),
        (HEAT_CAPACITY_RATIO * GAS_CONSTANT_J_PER_KG_K * temperature) ** 0.5,
        US1976_VISCOSITY_BETA * temperature**1.5 / (temperature + SUTHERLAND_CONSTANT_K))


def _layer_weights(h, blend_m, tanh):
    """Smooth weights of the layers at geopotential altitude ``h`` (they sum to 1).

    ``w_b = s_b - s_{b+1}`` with ``s_b = (1 + tanh((h - H_b) / blend_m)) / 2`` (``s_0 = 1``): C-infinity,
    each weight 1 inside its layer to ``exp(-2 d / blend_m)`` at a distance d from its boundaries.
    """
    steps = [1.0] + [0.5 * (1.0 + tanh((h - base) / blend_m)) for base, _, _ in US1976_LAYERS[1:]] + [0.0]
    return [steps[b] - steps[b + 1] for b in range(len(US1976_LAYERS))]


def us_standard_atmosphere(altitude_m, layer_blend_m: float = 0.0) -> AtmosphereState:
    """1976 US Standard Atmosphere (numpy) at geometric altitudes in [-500, 32000] m.

    ``layer_blend_m``: 0 (default) the exact piecewise standard; > 0 the smooth layer blend of
    :func:`build_us_standard_atmosphere` (the Pyomo block's numbers). Raises
    :class:`~uav_pyomo.blocks.block_tools.OutOfDomainError` outside the range.
    """
    h = np.asarray(altitude_m, dtype=float)
    if np.any(h < US1976_ALTITUDE_DOMAIN.low) or np.any(h > US1976_ALTITUDE_DOMAIN.high):
        raise OutOfDomainError(f"altitude_m = {altitude_m!r} is outside the 1976 standard atmosphere range "
                               f"[{US1976_ALTITUDE_DOMAIN.low:g}, {US1976_ALTITUDE_DOMAIN.high:g}] m")
    geopotential = EARTH_RADIUS_M * h / (EARTH_RADIUS_M + h)
    bases = _layer_base_pressures()
    temperatures = [t0 + lapse * (geopotential - h0) for h0, t0, lapse in US1976_LAYERS]
    pressures = [_layer_pressure(geopotential, h0, t0, lapse, p0, np.exp)
                 for (h0, t0, lapse), p0 in zip(US1976_LAYERS, bases)]
    if layer_blend_m > 0.0:
        weights = _layer_weights(geopotential, layer_blend_m, np.tanh)
    else:
        layer = np.searchsorted([base for base, _, _ in US1976_LAYERS[1:]], geopotential, side="right")
        weights = [layer == b for b in range(len(US1976_LAYERS))]
    temperature = sum(w * t for w, t in zip(weights, temperatures))
    pressure = sum(w * p for w, p in zip(weights, pressures))
    return _state_from_temperature_pressure(temperature, pressure)


@dataclass(frozen=True)
class AtmosphereConfig:
    """Options of the atmosphere block.

    Attributes
    ----------
    model : str
        'troposphere' (default: the ISA troposphere to 11 km, geometric altitude taken as
        geopotential) or 'us1976' (1976 US Standard Atmosphere to 32 km, geopotential conversion).
    layer_blend_m : float
        'us1976' only: half-width (m, geopotential) over which the Pyomo block joins adjacent layers
        with tanh weights (see :func:`build_us_standard_atmosphere`), in [1, 1000].
    """

    model: str = ranged("troposphere", domain=Choice(ATMOSPHERE_MODELS))
    layer_blend_m: float = ranged(50.0, domain=Domain(1.0, 1000.0, unit="m"))

    def __post_init__(self):
        check_domains(self)

    @property
    def altitude_domain(self) -> Domain:
        """Altitudes (m) where the chosen model holds."""
        return ALTITUDE_DOMAIN if self.model == "troposphere" else US1976_ALTITUDE_DOMAIN


def build_us_standard_atmosphere(block: pyo.Block, conditions: pyo.Set, altitude=None,
                                 layer_blend_m: float = 50.0) -> None:
    """Populate ``block`` with the 1976 US Standard Atmosphere (0-32 km) at each flight condition.

    Same inputs and outputs as :func:`build_atmosphere`, plus ``geopotential_altitude[c]`` (m).
    Smoothness: the standard's temperature has slope jumps at 11 and 20 km; each layer's law is
    evaluated on the whole range (all stay positive and finite on [-500, 32000] m) and the laws are
    weighted by :func:`_layer_weights`, C-infinity, with no ``Expr_if``. At a layer boundary the
    blend is exact (the laws agree there); the largest deviation, about ``0.14 L blend`` in
    temperature near the 11 km boundary (0.05 K, 0.02 % for a 50 m blend), is far below the
    aircraft models' accuracy. The numpy twin with the same ``layer_blend_m`` gives the block's numbers.
    """
    declare_input(block, "altitude", conditions, altitude, u.m,
                  "Geometric altitude above mean sea level", initialize=0.0,
                  bounds=(US1976_ALTITUDE_DOMAIN.low, US1976_ALTITUDE_DOMAIN.high))
    block.earth_radius = pyo.Param(initialize=EARTH_RADIUS_M, units=u.m)
    block.gas_constant = pyo.Param(initialize=GAS_CONSTANT_J_PER_KG_K, units=u.J / u.kg / u.K)
    block.heat_capacity_ratio = pyo.Param(initialize=HEAT_CAPACITY_RATIO, units=u.dimensionless)
    block.viscosity_beta = pyo.Param(initialize=US1976_VISCOSITY_BETA, units=u.kg / u.m / u.s / u.K**0.5)
    block.sutherland_constant = pyo.Param(initialize=SUTHERLAND_CONSTANT_K, units=u.K)
    bases = _layer_base_pressures()
    block.geopotential_altitude = pyo.Expression(
        conditions, rule=lambda b, c: b.earth_radius * b.altitude[c] / (b.earth_radius + b.altitude[c]),
        doc="Geopotential altitude (m)")

    def blended(b, c, law):
        # the layer laws take the geopotential altitude in metres as a plain number
        h = b.geopotential_altitude[c] / u.m
        weights = _layer_weights(h, layer_blend_m, pyo.tanh)
        return sum(w * law(h, layer, p0) for w, layer, p0 in zip(weights, US1976_LAYERS, bases))

    block.temperature = pyo.Expression(
        conditions, rule=lambda b, c: u.K * blended(b, c, lambda h, layer, _: layer[1] + layer[2] * (h - layer[0])),
        doc="Static temperature (K)")
    block.pressure = pyo.Expression(
        conditions,
        rule=lambda b, c: u.Pa * blended(b, c, lambda h, layer, p0: _layer_pressure(h, *layer, p0, pyo.exp)),
        doc="Static pressure (Pa)")
    _declare_density_and_speed_of_sound(block, conditions)
    block.dynamic_viscosity = pyo.Expression(
        conditions,
        rule=lambda b, c: b.viscosity_beta * b.temperature[c] ** 1.5 / (b.temperature[c] + b.sutherland_constant),
        doc="Dynamic viscosity, the 1976 standard's Sutherland law (Pa s)")
