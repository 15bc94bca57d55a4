"""Mission legs: the level leg of ``min_energy_level`` and the legs of a mission of several.

:class:`LevelLeg` is what a user states (distance, altitude, airspeed bounds; None takes the
mission's value), :class:`LegPoint` the same resolved against a configuration, in SI units, as
the scenario (:class:`~uav_pyomo.scenarios.problems.Scenario`), its initialization and the
requirements check read it.

A mission of several legs (:class:`~uav_pyomo.scenarios.mission.MissionScenario`) is a list of
:class:`ClimbLeg` (to a target altitude, ending in steady level flight), :class:`RangeLeg`
(level, until the mission's energy budget is used; the last leg only) and :class:`LevelLeg`
(level over a fixed distance or a fixed duration) and :class:`DescentLeg` (to a target altitude
below, no steeper than a stated flight-path angle, ending in steady level flight), flown one
after the other from the mission's initial state.
:func:`resolve_legs` checks the list as a whole and gives each leg's :class:`MissionLeg`; its
errors name the leg as ``legs[i].<field>`` (``i`` from 0, as in the TOML's ``[[legs]]`` array and
the Python list), the leg's phase is ``leg<i+1>_<kind>`` (``leg1_climb``, ``leg2_range``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

from uav_pyomo.blocks.atmosphere import ALTITUDE_DOMAIN
from uav_pyomo.blocks.block_tools import Domain, DomainError
from uav_pyomo.config import ConfigError, UavConfig

#: Length of a level leg (m): above zero, at most 1000 km.
LEG_DISTANCE_DOMAIN = Domain(0.0, 1e6, low_open=True, unit="m")
#: Duration of a level leg (s): above zero, at most the phases' two hours
#: (``PhaseConfig.duration_max_s``).
LEG_DURATION_DOMAIN = Domain(0.0, 7200.0, low_open=True, unit="s")
#: Length of a level leg when neither its distance nor its duration is given (m).
DEFAULT_LEG_DISTANCE_M = 1000.0
#: Airspeed bounds of a level leg (m/s): forward, subsonic flight.
LEG_AIRSPEED_DOMAIN = Domain(0.0, 340.0, low_open=True, high_open=True, unit="m/s")


class LegPoint(NamedTuple):
    """A level leg with every value resolved against the mission (SI units): one of
    ``distance_m`` and ``duration_s`` is fixed, the other None (free)."""

    distance_m: float | None
    altitude_m: float
    airspeed_min_m_s: float
    airspeed_max_m_s: float
    duration_s: float | None = None


@dataclass(frozen=True)
class LevelLeg:
    """A level leg: the leg of the ``min_energy_level`` objective, or a leg of a mission.

    Attributes
    ----------
    distance_m : float or None
        Ground distance flown (m), in (0, 1e6], the duration free; default
        :data:`DEFAULT_LEG_DISTANCE_M` when ``duration_s`` is not given either.
    duration_s : float or None
        Time flown (s), in (0, 7200], the distance free; only without ``distance_m``.
    altitude_m : float or None
        Constant altitude (m) in the configuration's altitude domain; None: the mission's
        ``cruise.altitude_m``.
    airspeed_min_m_s, airspeed_max_m_s : float or None
        Airspeed bounds along the leg (m/s), in (0, 340); None: the mission's envelope
        (``mission.limits``). The resolved lower bound must be below the upper.
    """

    kind: ClassVar[str] = "level"
    distance_m: float | None = None
    altitude_m: float | None = None
    airspeed_min_m_s: float | None = None
    airspeed_max_m_s: float | None = None
    duration_s: float | None = None

    def __post_init__(self):
        if self.distance_m is not None and self.duration_s is not None:
            raise ConfigError("level_leg.duration_s", self.duration_s,
                              f"a level leg flies a fixed distance or a fixed duration, not both (distance_m = "
                              f"{self.distance_m!r} is given): omit one; {LEG_DURATION_DOMAIN.describe()}")
        if self.distance_m is None and self.duration_s is None:
            object.__setattr__(self, "distance_m", DEFAULT_LEG_DISTANCE_M)
        _check_fields(self, "level_leg", {"distance_m": LEG_DISTANCE_DOMAIN, "duration_s": LEG_DURATION_DOMAIN,
                                          "altitude_m": ALTITUDE_DOMAIN, "airspeed_min_m_s": LEG_AIRSPEED_DOMAIN,
                                          "airspeed_max_m_s": LEG_AIRSPEED_DOMAIN})

    def resolved(self, config: UavConfig) -> LegPoint:
        """The leg with the mission's values where this one has None.

        Raises
        ------
        ConfigError
            Naming ``level_leg.airspeed_min_m_s`` when the resolved bounds leave no airspeed.
        """
        low, high = _airspeed_bounds(self, config, "level_leg")
        altitude = config.mission.cruise.altitude_m if self.altitude_m is None else self.altitude_m
        return LegPoint(_optional_float(self.distance_m), float(altitude), low, high, _optional_float(self.duration_s))


def _optional_float(value) -> float | None:
    return None if value is None else float(value)


def _check_fields(leg, prefix: str, domains: dict, required: tuple[str, ...] = ()) -> None:
    """Raise ConfigError naming ``prefix.<field>`` for a field of ``leg`` outside its domain
    (None, the mission's value, is allowed but for the ``required`` fields)."""
    try:
        for name, domain in domains.items():
            value = getattr(leg, name)
            if value is not None or name in required:
                domain.check(name, value)
    except DomainError as err:
        raise ConfigError(f"{prefix}.{err.field}", err.value, err.allowed) from None


def _airspeed_bounds(leg, config: UavConfig, prefix: str) -> tuple[float, float]:
    """The leg's (lower, upper) airspeed bounds (m/s), the mission's envelope where None.

    Raises
    ------
    ConfigError
        Naming ``prefix.airspeed_min_m_s`` when the bounds leave no airspeed.
    """
    limits = config.mission.limits
    low = limits.airspeed_min_m_per_s if leg.airspeed_min_m_s is None else leg.airspeed_min_m_s
    high = limits.airspeed_max_m_per_s if leg.airspeed_max_m_s is None else leg.airspeed_max_m_s
    if not low < high:
        raise ConfigError(f"{prefix}.airspeed_min_m_s", low, f"must be below the upper bound {high:g} m/s")
    return float(low), float(high)


@dataclass(frozen=True)
class ClimbLeg:
    """A climb of a mission: from where the previous leg ends (the first: the mission's steady
    initial state) to a target altitude, ending in steady level flight (gamma = 0,
    dV/dt = dgamma/dt = 0).

    Attributes
    ----------
    target_altitude_m : float or None
        Altitude at the end of the climb (m), in the configuration's altitude domain and above
        the altitude the leg starts at; None: the mission's ``climb.target_altitude_m``.
    final_airspeed_m_s : float or None
        Airspeed at the top (m/s), in (0, 340); None: free within the envelope (the next leg
        chooses it).
    """

    kind: ClassVar[str] = "climb"
    target_altitude_m: float | None = None
    final_airspeed_m_s: float | None = None

    def __post_init__(self):
        _check_fields(self, "climb_leg", {"target_altitude_m": ALTITUDE_DOMAIN,
                                          "final_airspeed_m_s": LEG_AIRSPEED_DOMAIN})


@dataclass(frozen=True)
class RangeLeg:
    """A level cruise for range: at the altitude it starts at, until the mission's energy limit
    is used (``mission.cruise.energy_budget_Wh``, or the usable battery with
    ``energy_limit = "usable_battery"``), ending in steady flight. Only the last leg.

    Attributes
    ----------
    airspeed_min_m_s, airspeed_max_m_s : float or None
        Airspeed bounds along the leg (m/s), in (0, 340); None: the mission's envelope.
    """

    kind: ClassVar[str] = "range"
    airspeed_min_m_s: float | None = None
    airspeed_max_m_s: float | None = None

    def __post_init__(self):
        _check_fields(self, "range_leg", {"airspeed_min_m_s": LEG_AIRSPEED_DOMAIN,
                                          "airspeed_max_m_s": LEG_AIRSPEED_DOMAIN})


#: Steepest flight-path angle of a descent leg by default (deg): the baseline's best glide.
#: The electric chain's thrust cannot be negative (no airbrakes, no reverse thrust), so no
#: steady descent is steeper than the idle glide (thrust 0) at the airspeed flown; a bound
#: steeper than that glide leaves the aircraft only unsteady ways down, a dive it must pull out
#: of or a porpoise that burns height in drag. The baseline's polar (100 m, 13 m/s) glides at
#: -2.47 deg at its best lift-to-drag ratio, 23 at 11.5 m/s, and at -2.54 deg at 13 m/s; the
#: full model, with the tail's trim drag, at -2.85 deg at 13 m/s (measured at thrust 0).
DESCENT_ANGLE_DEG = -2.5
#: Steepest flight-path angle a descent leg may state (deg): descending, no steeper than the
#: phases' own -45 deg bound.
DESCENT_ANGLE_DOMAIN = Domain(-45.0, 0.0, high_open=True, unit="deg")


@dataclass(frozen=True)
class DescentLeg:
    """A descent of a mission: from where the previous leg ends to a target altitude below it,
    no steeper than a stated flight-path angle, ending in steady level flight (gamma = 0,
    dV/dt = dgamma/dt = 0).

    Attributes
    ----------
    target_altitude_m : float or None
        Altitude at the end of the descent (m), in the configuration's altitude domain and below
        the altitude the leg starts at; None: the launch altitude (``mission.initial_state``).
    flight_path_angle_min_deg : float
        Steepest descent (deg), the flight-path angle's lower bound along the leg, in
        [-45, 0); default :data:`DESCENT_ANGLE_DEG`. The requirements check refuses an angle
        steeper than the aircraft's steepest steady glide within the leg's airspeed bounds.
    airspeed_min_m_s, airspeed_max_m_s : float or None
        Airspeed bounds along the leg (m/s), in (0, 340); None: the mission's envelope.
    """

    kind: ClassVar[str] = "descent"
    target_altitude_m: float | None = None
    flight_path_angle_min_deg: float = DESCENT_ANGLE_DEG
    airspeed_min_m_s: float | None = None
    airspeed_max_m_s: float | None = None

    def __post_init__(self):
        _check_fields(self, "descent_leg", {"target_altitude_m": ALTITUDE_DOMAIN,
                                            "flight_path_angle_min_deg": DESCENT_ANGLE_DOMAIN,
                                            "airspeed_min_m_s": LEG_AIRSPEED_DOMAIN,
                                            "airspeed_max_m_s": LEG_AIRSPEED_DOMAIN},
                     required=("flight_path_angle_min_deg",))


#: The leg classes by the ``kind`` of their TOML table.
LEG_KINDS = {leg.kind: leg for leg in (ClimbLeg, RangeLeg, LevelLeg, DescentLeg)}


class MissionLeg(NamedTuple):
    """One leg of a mission resolved against the configuration and the legs before it (SI).

    ``name`` is its phase (``leg<i+1>_<kind>``); ``start_altitude_m`` and ``end_altitude_m``
    where it starts and ends; the airspeed bounds along it; ``final_airspeed_m_s`` the
    climb's airspeed at the top (None: free); ``distance_m`` and ``duration_s`` the level leg's
    distance or duration, the one it fixes (None: free, and for the other kinds);
    ``flight_path_angle_min_deg`` a descent's steepest angle (None for the other kinds).
    """

    name: str
    kind: str
    start_altitude_m: float
    end_altitude_m: float
    airspeed_min_m_s: float
    airspeed_max_m_s: float
    final_airspeed_m_s: float | None
    distance_m: float | None
    duration_s: float | None = None
    flight_path_angle_min_deg: float | None = None


def resolve_legs(legs, config: UavConfig) -> tuple[MissionLeg, ...]:
    """Check a mission's legs as a whole and resolve each against the configuration.

    Parameters
    ----------
    legs : sequence of ClimbLeg, RangeLeg, LevelLeg, DescentLeg
        Flown in order from ``mission.initial_state``.
    config : UavConfig

    Returns
    -------
    tuple of MissionLeg

    Raises
    ------
    ConfigError
        ``legs`` when it is empty or holds something else than legs; ``legs[i].kind`` for a
        range leg that is not the last; ``legs[i].target_altitude_m`` for a climb that does not
        climb or a descent that does not descend; ``legs[i].altitude_m`` for a level leg at another
        altitude than the one it starts at; ``legs[i].airspeed_min_m_s`` when a leg's bounds leave no airspeed.
    """
    if isinstance(legs, (str, bytes)) or not hasattr(legs, "__len__") or len(legs) == 0:
        raise ConfigError("legs", legs, "a non-empty list of legs (ClimbLeg, RangeLeg, LevelLeg, DescentLeg)")
    altitude = config.mission.initial_state.altitude_m
    resolved = []
    for i, leg in enumerate(legs):
        where = f"legs[{i}]"
        if not isinstance(leg, tuple(LEG_KINDS.values())):
            raise ConfigError(where, leg, f"a leg: one of {', '.join(c.__name__ for c in LEG_KINDS.values())}")
        if leg.kind == "range" and i != len(legs) - 1:
            raise ConfigError(f"{where}.kind", leg.kind,
                              "a range leg flies until the energy limit is used: only as the last leg")
        start = end = altitude
        final_airspeed = distance = duration = steepest = None
        if leg.kind == "descent":
            end = config.mission.initial_state.altitude_m if leg.target_altitude_m is None else leg.target_altitude_m
            if not end < start:
                raise ConfigError(f"{where}.target_altitude_m", end,
                                  f"must be below the altitude the leg starts at, {start:g} m")
            steepest = float(leg.flight_path_angle_min_deg)
        if leg.kind == "climb":
            end = config.mission.climb.target_altitude_m if leg.target_altitude_m is None else leg.target_altitude_m
            if not end > start:
                raise ConfigError(f"{where}.target_altitude_m", end,
                                  f"must be above the altitude the leg starts at, {start:g} m")
            final_airspeed = leg.final_airspeed_m_s
            low, high = config.mission.limits.airspeed_min_m_per_s, config.mission.limits.airspeed_max_m_per_s
        else:
            low, high = _airspeed_bounds(leg, config, where)
        if leg.kind == "level":
            if leg.altitude_m is not None and leg.altitude_m != start:
                raise ConfigError(f"{where}.altitude_m", leg.altitude_m,
                                  f"a level leg of a mission flies at the altitude it starts at, {start:g} m "
                                  "(omit it)")
            distance, duration = _optional_float(leg.distance_m), _optional_float(leg.duration_s)
        resolved.append(MissionLeg(f"leg{i + 1}_{leg.kind}", leg.kind, float(start), float(end), float(low),
                                   float(high), final_airspeed, distance, duration, steepest))
        altitude = end
    return tuple(resolved)
