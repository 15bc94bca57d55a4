"""Mission legs beyond the climb and the range cruise: the level leg of ``min_energy_level``.

:class:`LevelLeg` is what a user states (distance, altitude, airspeed bounds; None takes the
mission's value), :class:`LegPoint` the same resolved against a configuration, in SI units, as
the scenario (:class:`~uav_pyomo.scenarios.problems.Scenario`), its initialization and the
requirements check read it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from uav_pyomo.blocks.atmosphere import ALTITUDE_DOMAIN
from uav_pyomo.blocks.block_tools import Domain, DomainError
from uav_pyomo.config import ConfigError, UavConfig

#: Length of a level leg (m): above zero, at most 1000 km.
LEG_DISTANCE_DOMAIN = Domain(0.0, 1e6, low_open=True, unit="m")
#: Airspeed bounds of a level leg (m/s): forward, subsonic flight.
LEG_AIRSPEED_DOMAIN = Domain(0.0, 340.0, low_open=True, high_open=True, unit="m/s")


class LegPoint(NamedTuple):
    """A level leg with every value resolved against the mission (SI units)."""

    distance_m: float
    altitude_m: float
    airspeed_min_m_s: float
    airspeed_max_m_s: float


@dataclass(frozen=True)
class LevelLeg:
    """The level leg of the ``min_energy_level`` objective.

    Attributes
    ----------
    distance_m : float
        Ground distance flown (m), in (0, 1e6]; default 1 km.
    altitude_m : float or None
        Constant altitude (m) in the configuration's altitude domain; None: the mission's
        ``cruise.altitude_m``.
    airspeed_min_m_s, airspeed_max_m_s : float or None
        Airspeed bounds along the leg (m/s), in (0, 340); None: the mission's envelope
        (``mission.limits``). The resolved lower bound must be below the upper.
    """

    distance_m: float = 1000.0
    altitude_m: float | None = None
    airspeed_min_m_s: float | None = None
    airspeed_max_m_s: float | None = None

    def __post_init__(self):
        try:
            LEG_DISTANCE_DOMAIN.check("distance_m", self.distance_m)
            for name in ("airspeed_min_m_s", "airspeed_max_m_s"):
                if getattr(self, name) is not None:
                    LEG_AIRSPEED_DOMAIN.check(name, getattr(self, name))
            if self.altitude_m is not None:
                ALTITUDE_DOMAIN.check("altitude_m", self.altitude_m)
        except DomainError as err:
            raise ConfigError(f"level_leg.{err.field}", err.value, err.allowed) from None

    def resolved(self, config: UavConfig) -> LegPoint:
        """The leg with the mission's values where this one has None.

        Raises
        ------
        ConfigError
            Naming ``level_leg.airspeed_min_m_s`` when the resolved bounds leave no airspeed.
        """
        mission = config.mission
        low = mission.limits.airspeed_min_m_per_s if self.airspeed_min_m_s is None else self.airspeed_min_m_s
        high = mission.limits.airspeed_max_m_per_s if self.airspeed_max_m_s is None else self.airspeed_max_m_s
        if not low < high:
            raise ConfigError("level_leg.airspeed_min_m_s", low, f"must be below the upper bound {high:g} m/s")
        altitude = mission.cruise.altitude_m if self.altitude_m is None else self.altitude_m
        return LegPoint(float(self.distance_m), float(altitude), float(low), float(high))
