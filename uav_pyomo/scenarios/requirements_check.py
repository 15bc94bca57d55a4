"""Physical requirements of the mission checked on the configured aircraft, before any NLP.

The staged initialization holds the configured design while it makes the trajectory guess
consistent (:mod:`uav_pyomo.scenarios.initialization`): an aircraft that cannot fly the
mission's fixed points makes its trimmed-flight stage fail with a large residual (a propeller
power balance off by a kilowatt) that does not say why. :func:`check_requirements` says why
first, in numpy and in a fraction of a second, from the baseline polar of the ``polar`` stage
(:func:`~uav_pyomo.scenarios.initialization.fit_polar`), the electric chain's numpy twin and
the configuration. Each finding compares what a requirement needs with what the aircraft has:

- ``launch stall``: the 1 g stall speed ``sqrt(2 W / (rho S CL_max))`` against the airspeed of
  the phase start (the launch of a climb, the start of a cruise), with ``CL_max`` the smaller
  of the polar's lift coefficient at the angle-of-attack limit and the wing section's
  ``cl_max`` at the start's Reynolds number (both upper bounds: the polar is the rigid
  aircraft's and linear, no aircraft lift coefficient exceeds its sections' maximum);
- ``level flight at <point>``: the shaft power the propeller needs for the thrust of steady level
  flight (drag of the polar at ``L = W``) at each fixed airspeed of the mission (a climb's launch
  and arrival, a cruise's start) against the drive chain's maximum shaft power there (the
  largest the motor, ESC and battery deliver to this propeller, at any throttle, within the
  motor's current and power limits and the battery's C-rate, at the initial state of charge);
- ``climb``: the climb objectives of TP and DTP need some airspeed within the envelope where the
  drive chain has more than the level-flight power; DP's baseline path needs the thrust of its
  steepest point at its airspeed (drag plus ``W sin(gamma_max)``);
- ``energy``: the battery's usable energy ``(s0 - s_min) E_pack`` against the cruise's energy
  budget, or against the potential energy ``m g dh`` of the climb.

A level leg (``min_energy_level``) is checked at its most favourable airspeeds: the stall at
its upper bound, level flight at the airspeed of its bounds with the most power to spare, and
the battery's usable energy against the least shaft energy ``P_shaft(V) D / V`` over its bounds.

A mission of several legs (:class:`~uav_pyomo.scenarios.mission.MissionScenario`) is checked
leg by leg (:func:`check_leg_requirements`, at each leg's fixed airspeeds, else at its most
favourable ones) and as a whole (:func:`check_mission_energy`: the sum of the legs' least
energies against the mission's energy limit, and the budget against the usable battery).

With the thrust-control model (:class:`~uav_pyomo.dae.performance.ThrustControlPropulsion`) in
place of the electric chain, the power findings compare thrust powers ``T V``: the largest is
``T_max V``; it has no battery model, so there is no ``energy`` finding.

Every model is optimistic (an ideal-or-better aircraft), so a finding that is not met
(:attr:`Finding.met`, within :data:`TOLERANCE`) is a physical requirement the problem cannot
meet from the configured aircraft; none of the default problems has one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.polar import PolarConfig
from uav_pyomo.blocks.propulsion import propeller_performance
from uav_pyomo.blocks.section_polar import section_cl_max_numpy
from uav_pyomo.config import UavConfig
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.performance import ElectricPropulsion, ThrustControlPropulsion
from uav_pyomo.scenarios.airframe import electric_propulsion
from uav_pyomo.scenarios.legs import LevelLeg, MissionLeg

#: A finding fails when its requirement exceeds what the aircraft has by more than this fraction:
#: the polar is a two-point fit of the VLM and the level-flight lift leaves out the thrust's
#: share (T sin alpha, about 1 % of the weight at 12 deg), so closer calls are left to the NLP.
TOLERANCE = 0.05
#: Throttle settings sampled for the drive chain's maximum shaft power at an airspeed.
THROTTLE_SAMPLES = 201
#: Airspeeds sampled within the envelope's limits for the climb's excess power.
AIRSPEED_SAMPLES = 21


@dataclass(frozen=True)
class Finding:
    """One physical requirement of the mission against the configured aircraft.

    Attributes
    ----------
    name : str
        What is checked (``launch stall``, ``level flight at launch``, ``climb``, ``energy``).
    required, available : float
        What the requirement needs and what the aircraft has, in ``units``.
    units : str
    message : str
        The comparison as a sentence (the reason of a failed initialization).
    """

    name: str
    required: float
    available: float
    units: str
    message: str

    @property
    def met(self) -> bool:
        """Whether the requirement is met within :data:`TOLERANCE`."""
        return self.required <= self.available * (1.0 + TOLERANCE)


def _power(watts: float) -> str:
    """``640 W`` or ``2.1 kW``."""
    return f"{watts / 1000.0:.2g} kW" if abs(watts) >= 1000.0 else f"{watts:.3g} W"


class _DriveChain:
    """The electric chain's numpy twin at full charge: maximum shaft power and the shaft power a
    thrust needs, at an airspeed and altitude."""

    #: The words of the findings for what this model delivers.
    what = "the drive chain's maximum shaft power"

    def __init__(self, propulsion: ElectricPropulsion):
        self.propulsion = propulsion
        battery, motor = propulsion.battery, propulsion.motor
        self.limits = {"the motor's current limit": ("motor_current", motor.max_current_A, "A"),
                       "the battery's C-rate limit": ("battery_current",
                                                      battery.max_c_rate_per_h * battery.capacity_Ah, "A"),
                       "the motor's power limit": ("motor_power", motor.max_power_W, "W")}

    def maximum(self, airspeed_m_s: float, altitude_m: float) -> tuple[float, float, str]:
        """(shaft power W, thrust N, what limits them) at the largest admissible throttle."""
        throttle = np.linspace(0.0, 1.0, THROTTLE_SAMPLES)
        point = self.propulsion.numpy_operating_point(throttle, airspeed_m_s, altitude_m)
        point["motor_power"] = point["motor_voltage"] * point["motor_current"]
        admissible = np.ones_like(throttle, dtype=bool)
        for key, limit, _ in self.limits.values():
            admissible &= point[key] <= limit
        power = np.where(admissible, point["shaft_power"], -np.inf)
        best = int(np.argmax(power))
        if not np.isfinite(power[best]):
            return 0.0, 0.0, "no admissible throttle"
        if best == THROTTLE_SAMPLES - 1:
            return float(point["shaft_power"][best]), float(point["thrust"][best]), "full throttle"
        beyond = best + 1
        binding = next(name for name, (key, limit, _) in self.limits.items() if point[key][beyond] > limit)
        key, limit, unit = self.limits[binding]
        return (float(point["shaft_power"][best]), float(point["thrust"][best]),
                f"{binding} of {limit:.3g} {unit}")

    def shaft_power_for(self, thrust_N: float, airspeed_m_s: float, altitude_m: float) -> float:
        """Shaft power (W) the propeller needs for ``thrust_N`` at the airspeed: its speed from
        ``T = rho D^4 (c0 n^2 + c1 n V / D + c2 V^2 / D^2)``, then its power model."""
        prop = self.propulsion.propeller
        rho = float(isa_troposphere(altitude_m).density_kg_m3)
        c0, c1, c2 = prop.thrust_coefficients
        d, v = prop.diameter_m, airspeed_m_s
        b, c = c1 * v / d, c2 * v**2 / d**2 - thrust_N / (rho * d**4)
        n = (-b + math.sqrt(max(b * b - 4.0 * c0 * c, 0.0))) / (2.0 * c0)
        return float(propeller_performance(prop, v, rho, 2.0 * math.pi * n)[2])


class _ThrustBound:
    """The thrust-control model's counterpart of :class:`_DriveChain`: thrust power ``T V``,
    at most ``T_max V``."""

    what = "the largest thrust power"

    def __init__(self, propulsion: ThrustControlPropulsion):
        self.thrust_max_N = propulsion.thrust_max_N

    def maximum(self, airspeed_m_s: float, altitude_m: float) -> tuple[float, float, str]:
        """(thrust power W, thrust N, what limits them): the thrust bound at the airspeed."""
        return (self.thrust_max_N * airspeed_m_s, self.thrust_max_N,
                f"the thrust bound of {self.thrust_max_N:.3g} N")

    def shaft_power_for(self, thrust_N: float, airspeed_m_s: float, altitude_m: float) -> float:
        """Thrust power ``T V`` (W)."""
        return thrust_N * airspeed_m_s


def _level_drag_N(polar: PolarConfig, weight_N: float, airspeed_m_s: float, altitude_m: float) -> float:
    """Drag (N) of the polar aircraft in steady level flight (L = W)."""
    q_s = 0.5 * float(isa_troposphere(altitude_m).density_kg_m3) * airspeed_m_s**2 * polar.reference_area_m2
    lift_coefficient = weight_N / q_s
    return q_s * (polar.zero_lift_drag_coefficient + polar.induced_drag_factor * lift_coefficient**2)


#: Fixed-point passes of :func:`idle_glide_angle_rad` (each multiplies the error by about
#: gamma^2: below 1e-6 rad after three at a 4 deg glide).
GLIDE_PASSES = 3


def idle_glide_angle_rad(polar: PolarConfig, weight_N: float, airspeed_m_s: float, altitude_m: float) -> float:
    """Flight-path angle (rad, negative) of the polar aircraft's steady glide at zero thrust:
    ``tan(gamma) = -D / L`` with ``L = W cos(gamma)``, by fixed-point passes from level flight.
    The electric chain's thrust cannot be negative, so no steady descent at that airspeed is
    steeper."""
    q_s = 0.5 * float(isa_troposphere(altitude_m).density_kg_m3) * airspeed_m_s**2 * polar.reference_area_m2
    gamma = 0.0
    for _ in range(GLIDE_PASSES):
        lift_coefficient = weight_N * math.cos(gamma) / q_s
        drag_coefficient = polar.zero_lift_drag_coefficient + polar.induced_drag_factor * lift_coefficient**2
        gamma = -math.atan(drag_coefficient / lift_coefficient)
    return gamma


def _descent(polar: PolarConfig, weight_N: float, leg: MissionLeg) -> Finding:
    """``steady descent``: the leg's steepest angle against the steepest steady glide (thrust 0)
    within its airspeed bounds, at its mid altitude."""
    altitude = 0.5 * (leg.start_altitude_m + leg.end_altitude_m)
    speeds = np.linspace(leg.airspeed_min_m_s, leg.airspeed_max_m_s, AIRSPEED_SAMPLES)
    glides = [idle_glide_angle_rad(polar, weight_N, float(v), altitude) for v in speeds]
    steepest = int(np.argmin(glides))
    glide_deg, requested = -math.degrees(glides[steepest]), -leg.flight_path_angle_min_deg
    return Finding(
        "steady descent", requested, glide_deg, "deg",
        f"the steepest steady descent without airbrakes, the idle glide (thrust 0) at {speeds[steepest]:.3g} m/s, "
        f"is {glide_deg:.2f} deg (along {leg.name}, {altitude:g} m, between {leg.airspeed_min_m_s:g} and "
        f"{leg.airspeed_max_m_s:g} m/s): the leg's steepest angle {leg.flight_path_angle_min_deg:g} deg is "
        f"{'steeper: the aircraft could only dive' if requested > glide_deg * (1.0 + TOLERANCE) else 'within it'}")


def check_requirements(config: UavConfig, polar: PolarConfig, mass_kg: float, problem: str,
                       objective: str, propulsion=None, level_leg=None) -> list[Finding]:
    """The findings of the module docstring for ``problem`` and ``objective``.

    Parameters
    ----------
    config : UavConfig
        The mission, the envelope's limits, the electric chain and the wing's airfoil.
    polar : PolarConfig
        The trimmed baseline polar of the aircraft (the ``polar`` stage).
    mass_kg : float
        Flight mass of the aircraft (its mass balance, spar included).
    problem, objective : str
        Configuration names (``DTP``, ``min_energy``).
    propulsion : ElectricPropulsion or ThrustControlPropulsion, optional
        The aircraft's propulsion model; None: the configuration's electric chain.
    level_leg : uav_pyomo.scenarios.legs.LegPoint, optional
        The resolved level leg of ``min_energy_level``; None: the default
        :class:`~uav_pyomo.scenarios.legs.LevelLeg` on the configuration.

    Returns
    -------
    list of Finding
        ``launch stall``, ``level flight at <point>`` per fixed airspeed, ``climb`` (climb
        objectives), ``energy`` (not with the thrust-control model).
    """
    mission = config.mission
    weight = mass_kg * STANDARD_GRAVITY_M_PER_S2
    chain, thrust_control = _chain_of(config, propulsion)
    start = mission.initial_state
    leg_energy_Wh = None
    if objective == "min_energy_level":
        level_leg = LevelLeg().resolved(config) if level_leg is None else level_leg
        h = level_leg.altitude_m
        best = _best_level_airspeed(chain, polar, weight, h, level_leg.airspeed_min_m_s, level_leg.airspeed_max_m_s)
        points = {"the level leg": (h, best.airspeed_m_s)}
        leg_energy_Wh = best.least_energy_J(level_leg) / 3600.0
        stall_point = (h, level_leg.airspeed_max_m_s)
    elif objective == "max_range":
        points = {"the cruise start": (mission.cruise.altitude_m, mission.baseline_trajectory.cruise_airspeed_m_per_s)}
    else:
        points = {"launch": (start.altitude_m, start.airspeed_m_per_s),
                  "arrival": (mission.climb.target_altitude_m, start.airspeed_m_per_s)}
    if objective != "min_energy_level":
        stall_point = next(iter(points.values()))
    findings = [_stall(config, polar, weight, *stall_point)]
    findings += [_level_flight(chain, polar, weight, where, h, v) for where, (h, v) in points.items()]
    if objective in ("min_energy", "min_time"):
        limits = mission.limits
        findings.append(_climb(config, polar, chain, weight, problem, start.altitude_m,
                               (limits.airspeed_min_m_per_s, limits.airspeed_max_m_per_s)))
    if not thrust_control:
        findings.append(_energy(config, mass_kg, objective, leg_energy_Wh))
    return findings


class LegFindings(NamedTuple):
    """The findings of one leg of a mission and the least energy it needs.

    Attributes
    ----------
    findings : list of Finding
    least_energy_Wh : float
        A lower bound of the battery energy the leg uses: a climb's potential energy
        ``m g dh``, a level leg's least shaft energy ``P_shaft(V) D / V`` over its airspeed
        bounds, 0 for a range leg (it flies on what the legs before it leave) and a descent
        (it may glide).
    energy_words : str
        What ``least_energy_Wh`` is, for the mission's energy finding.
    """

    findings: list
    least_energy_Wh: float
    energy_words: str


def check_leg_requirements(config: UavConfig, polar: PolarConfig, mass_kg: float, problem: str, leg: MissionLeg,
                           first: bool, propulsion=None) -> LegFindings:
    """The findings of one leg of a mission (:class:`~uav_pyomo.scenarios.legs.MissionLeg`),
    each naming the leg:

    - stall: the first leg's ``launch stall`` against the launch airspeed
      (``mission.initial_state``), a later leg's ``stall`` against its upper airspeed bound
      (the most favourable airspeed it may fly);
    - ``level flight at launch`` (the first leg), at the leg's fixed airspeeds, else at the
      airspeed of its bounds with the most power to spare: a climb's ``level flight at
      <leg> arrival`` (at its target altitude and ``final_airspeed_m_s`` when it states one),
      ``level flight along <leg>`` for a range or level leg;
    - ``climb`` for a climb leg, at the altitude it starts at, within its airspeed bounds;
    - a descent's ``level flight at <leg> arrival`` and ``steady descent`` (its steepest angle
      against the steepest idle glide within its bounds, :func:`idle_glide_angle_rad`).

    Parameters
    ----------
    config : UavConfig
    polar : PolarConfig
        The trimmed baseline polar at the leg (its ``<leg> polar`` stage).
    mass_kg : float
        Flight mass of the aircraft.
    problem : str
        ``TP`` or ``DTP``.
    leg : MissionLeg
    first : bool
        Whether the leg is the mission's first (it starts at the launch).
    propulsion : ElectricPropulsion or ThrustControlPropulsion, optional
        None: the configuration's electric chain.

    Returns
    -------
    LegFindings
    """
    weight = mass_kg * STANDARD_GRAVITY_M_PER_S2
    chain, _ = _chain_of(config, propulsion)
    launch = config.mission.initial_state.airspeed_m_per_s
    bounds = (leg.airspeed_min_m_s, leg.airspeed_max_m_s)
    if first:
        findings = [_stall(config, polar, weight, leg.start_altitude_m, launch),
                    _level_flight(chain, polar, weight, "launch", leg.start_altitude_m, launch)]
    else:
        findings = [_stall(config, polar, weight, leg.start_altitude_m, leg.airspeed_max_m_s, name="stall",
                           against=f"{leg.name}'s upper airspeed bound")]
    best = _best_level_airspeed(chain, polar, weight, leg.end_altitude_m, *bounds)
    if leg.kind == "descent":
        findings += [_level_flight(chain, polar, weight, f"{leg.name} arrival", leg.end_altitude_m, best.airspeed_m_s),
                     _descent(polar, weight, leg)]
        return LegFindings(findings, 0.0, "none: it may glide")
    if leg.kind == "climb":
        arrival = best.airspeed_m_s if leg.final_airspeed_m_s is None else leg.final_airspeed_m_s
        findings += [_level_flight(chain, polar, weight, f"{leg.name} arrival", leg.end_altitude_m, arrival),
                     _climb(config, polar, chain, weight, problem, leg.start_altitude_m, bounds)]
        rise = leg.end_altitude_m - leg.start_altitude_m
        return LegFindings(findings, mass_kg * STANDARD_GRAVITY_M_PER_S2 * rise / 3600.0,
                           f"the potential energy of its {rise:g} m climb")
    findings.append(_level_flight(chain, polar, weight, f"along {leg.name}", leg.end_altitude_m, best.airspeed_m_s))
    if leg.kind == "level":
        over = f"{leg.distance_m:g} m" if leg.distance_m is not None else f"{leg.duration_s:g} s"
        return LegFindings(findings, best.least_energy_J(leg) / 3600.0, f"its least shaft energy over {over}")
    return LegFindings(findings, 0.0, "none: it flies on what is left")


def check_mission_energy(config: UavConfig, legs, leg_findings, energy_limit_Wh: float) -> list[Finding]:
    """The energy findings of a mission of several legs (electric chain only): the mission's
    ``energy`` (the sum of the legs' least energies, :attr:`LegFindings.least_energy_Wh`,
    against the mission's energy limit) and, on an energy budget, the battery's ``energy`` (its
    usable energy against the budget, as the single-leg range cruise's).

    Parameters
    ----------
    config : UavConfig
    legs : sequence of MissionLeg
    leg_findings : sequence of LegFindings
        Each leg's (:func:`check_leg_requirements`), in the order of ``legs``.
    energy_limit_Wh : float
        The energy the mission may use: ``mission.cruise.energy_budget_Wh`` or the usable battery.

    Returns
    -------
    list of Finding
    """
    needed = sum(found.least_energy_Wh for found in leg_findings)
    parts = ", ".join(f"{leg.name} {found.least_energy_Wh:.3g} Wh ({found.energy_words})"
                      for leg, found in zip(legs, leg_findings))
    budget = not config.mission.cruise.on_usable_battery
    limit = "the mission's energy budget" if budget else "the battery's usable energy"
    findings = [Finding("mission energy", needed, energy_limit_Wh, "Wh",
                        f"the legs' least energies, {needed:.4g} Wh ({parts}), are "
                        f"{'above' if needed > energy_limit_Wh else 'within'} {limit}, {energy_limit_Wh:.4g} Wh")]
    if budget:
        findings.append(_battery_energy(config, config.mission.cruise.energy_budget_Wh,
                                        "the mission's energy budget"))
    return findings


def _chain_of(config: UavConfig, propulsion) -> tuple["_DriveChain | _ThrustBound", bool]:
    """The numpy model of ``propulsion`` (None: the configuration's electric chain) and whether
    it is the thrust-control model."""
    propulsion = electric_propulsion(config) if propulsion is None else propulsion
    thrust_control = isinstance(propulsion, ThrustControlPropulsion)
    return (_ThrustBound(propulsion) if thrust_control else _DriveChain(propulsion)), thrust_control


class LevelFlightBest(NamedTuple):
    """Level flight over a leg's airspeed bounds: ``airspeed_m_s`` the airspeed with the most
    power to spare, ``energy_per_metre_J_m`` the least shaft energy per metre ``P_shaft(V) / V``,
    ``power_W`` the least shaft power ``P_shaft(V)``."""

    airspeed_m_s: float
    energy_per_metre_J_m: float
    power_W: float

    def least_energy_J(self, leg) -> float:
        """The least shaft energy of a level leg (a ``LegPoint`` or a ``MissionLeg``): over its
        distance at the least energy per metre, or over its duration at the least power."""
        if leg.distance_m is not None:
            return self.energy_per_metre_J_m * leg.distance_m
        return self.power_W * leg.duration_s


def _best_level_airspeed(chain: "_DriveChain | _ThrustBound", polar: PolarConfig, weight_N: float,
                         altitude_m: float, low_m_s: float, high_m_s: float) -> LevelFlightBest:
    """Level flight within ``[low, high]`` (:class:`LevelFlightBest`), on :data:`AIRSPEED_SAMPLES`
    airspeeds."""
    speeds = np.linspace(low_m_s, high_m_s, AIRSPEED_SAMPLES)
    shaft = np.array([chain.shaft_power_for(_level_drag_N(polar, weight_N, float(v), altitude_m), float(v),
                                            altitude_m) for v in speeds])
    spare = [chain.maximum(float(v), altitude_m)[0] - p for v, p in zip(speeds, shaft)]
    return LevelFlightBest(float(speeds[int(np.argmax(spare))]), float(np.min(shaft / speeds)), float(np.min(shaft)))


def _level_flight(chain: "_DriveChain | _ThrustBound", polar: PolarConfig, weight_N: float, where: str,
                  altitude_m: float, airspeed_m_s: float) -> Finding:
    """``level flight at <where>``: the shaft power of steady level flight against the chain's maximum."""
    maximum, _, limited = chain.maximum(airspeed_m_s, altitude_m)
    needed = chain.shaft_power_for(_level_drag_N(polar, weight_N, airspeed_m_s, altitude_m), airspeed_m_s,
                                   altitude_m)
    return Finding(
        f"level flight at {where}", needed, maximum, "W",
        f"{chain.what} {_power(maximum)} ({limited}) is "
        f"{'below' if needed > maximum else 'within'} the {_power(needed)} needed for level flight "
        f"at {airspeed_m_s:g} m/s ({where}, {altitude_m:g} m)")


def _stall(config: UavConfig, polar: PolarConfig, weight_N: float, altitude_m: float, airspeed_m_s: float,
           name: str = "launch stall", against: str = "the start's airspeed") -> Finding:
    """``name``: the 1 g stall speed at the altitude against ``airspeed_m_s`` (``against`` says which)."""
    state = isa_troposphere(altitude_m)
    rho = float(state.density_kg_m3)
    reynolds = rho * airspeed_m_s * config.wing.mean_aerodynamic_chord_m / float(state.dynamic_viscosity_Pa_s)
    alpha_max = math.radians(config.mission.limits.alpha_max_deg)
    polar_cl = polar.zero_alpha_lift_coefficient + polar.lift_curve_slope_per_rad * alpha_max
    section_cl = float(section_cl_max_numpy(config.section_polar("wing"), reynolds))
    cl_max = min(polar_cl, section_cl)
    stall = math.sqrt(2.0 * weight_N / (rho * polar.reference_area_m2 * cl_max)) if cl_max > 0.0 else math.inf
    return Finding(name, stall, airspeed_m_s, "m/s",
                   f"the 1 g stall speed {stall:.3g} m/s (CL_max {cl_max:.2f}, the smaller of {polar_cl:.2f} at "
                   f"the {config.mission.limits.alpha_max_deg:g} deg alpha limit and the wing section's "
                   f"{section_cl:.2f}; {weight_N:.3g} N on {polar.reference_area_m2:.3g} m^2) is "
                   f"{'above' if stall > airspeed_m_s else 'below'} {against} {airspeed_m_s:g} m/s")


def _climb(config: UavConfig, polar: PolarConfig, chain: "_DriveChain | _ThrustBound", weight_N: float,
           problem: str, altitude: float, airspeed_bounds: tuple[float, float]) -> Finding:
    """``climb`` from ``altitude`` (m): DP's steepest baseline point, else some airspeed of
    ``airspeed_bounds`` (m/s) with power beyond level flight's."""
    mission = config.mission
    low, high = airspeed_bounds
    if problem == "DP":
        v = mission.initial_state.airspeed_m_per_s
        gamma = math.radians(mission.baseline_trajectory.climb_max_flight_path_angle_deg)
        thrust = _level_drag_N(polar, weight_N * math.cos(gamma), v, altitude) + weight_N * math.sin(gamma)
        needed = chain.shaft_power_for(thrust, v, altitude)
        maximum, _, limited = chain.maximum(v, altitude)
        return Finding("climb", needed, maximum, "W",
                       f"{chain.what} {_power(maximum)} ({limited}) is "
                       f"{'below' if needed > maximum else 'within'} the {_power(needed)} the baseline "
                       f"climb needs at its steepest point ({math.degrees(gamma):g} deg at {v:g} m/s)")
    best = None
    for v in np.linspace(low, high, AIRSPEED_SAMPLES):
        maximum = chain.maximum(float(v), altitude)[0]
        needed = chain.shaft_power_for(_level_drag_N(polar, weight_N, float(v), altitude), float(v), altitude)
        if best is None or maximum - needed > best[1] - best[2]:
            best = (float(v), maximum, needed)
    v, maximum, needed = best
    return Finding("climb", needed, maximum, "W",
                   f"at its best airspeed in the [{low:g}, {high:g}] m/s envelope ({v:.3g} m/s) {chain.what} "
                   f"{_power(maximum)} {'leaves nothing' if needed >= maximum else 'leaves power'} to "
                   f"climb beyond the {_power(needed)} of level flight")


def _energy(config: UavConfig, mass_kg: float, objective: str, leg_energy_Wh: float | None = None) -> Finding:
    """The energy finding; ``leg_energy_Wh``: the level leg's least shaft energy (its objective)."""
    mission = config.mission
    if objective == "min_energy_level":
        needed, what = leg_energy_Wh, "the least shaft energy of the level leg"
    elif objective == "max_range" and mission.cruise.on_usable_battery:
        needed, what = usable_energy_Wh(config), "the cruise's energy (the whole usable battery)"
    elif objective == "max_range":
        needed, what = mission.cruise.energy_budget_Wh, "the cruise's energy budget"
    else:
        rise = mission.climb.target_altitude_m - mission.initial_state.altitude_m
        needed = mass_kg * STANDARD_GRAVITY_M_PER_S2 * rise / 3600.0
        what = f"the potential energy of the {rise:g} m climb"
    return _battery_energy(config, needed, what)


def usable_energy_Wh(config: UavConfig) -> float:
    """The configured battery's usable energy (Wh), from the initial state of charge down to its minimum."""
    return (config.mission.initial_state.state_of_charge - config.battery.min_state_of_charge) * config.battery.energy_Wh


def _battery_energy(config: UavConfig, needed: float, what: str) -> Finding:
    """``energy``: the battery's usable energy against ``needed`` (Wh), which is ``what``."""
    usable = usable_energy_Wh(config)
    return Finding("energy", needed, usable, "Wh",
                   f"the battery's usable energy {usable:.4g} Wh (from a state of charge of "
                   f"{config.mission.initial_state.state_of_charge:g} down to {config.battery.min_state_of_charge:g}) is "
                   f"{'below' if needed > usable else 'equal to' if needed == usable else 'above'} {what}, "
                   f"{needed:.4g} Wh")
