"""The resolution domain of a run (finite elements, wing mesh) and its cost estimate.

One source for the limits that the command line, :class:`~uav_pyomo.scenarios.registry.RunOptions`,
:class:`~uav_pyomo.scenarios.problems.ScenarioOptions` and
:class:`~uav_pyomo.scenarios.airframe.AirframeOptions` check, and for the memory and time
estimate printed before a build (a run whose estimate exceeds the machine's available memory is
refused unless forced). This module imports nothing heavy: the command line checks its options
before loading the modelling stack.
"""

from __future__ import annotations

from dataclasses import dataclass

from uav_pyomo.config import ConfigError

#: Finite elements per trajectory phase. The scenarios' grids grow geometrically from both
#: phase ends (growth 1.4-1.5 per element), so the end elements shrink like growth^(-nfe/2):
#: at 80 they are ~1e-8 of the phase, and beyond about 230 they round to zero length.
NFE_RANGE = (2, 80)
#: Wing chordwise nodes.
WING_NUM_X_RANGE = (2, 11)
#: Wing full-span spanwise nodes (odd), as OpenAeroStruct counts them.
WING_NUM_Y_RANGE = (5, 61)


def check_nfe(nfe, field: str = "nfe") -> int:
    """``nfe`` if it is an integer in :data:`NFE_RANGE`, else ``ConfigError`` naming ``field``."""
    low, high = NFE_RANGE
    if isinstance(nfe, bool) or not isinstance(nfe, int) or not low <= nfe <= high:
        raise ConfigError(field, nfe, f"finite elements per phase: must be an integer in "
                                      f"[{low}, {high}]")
    return nfe


def check_wing_mesh(mesh, field: str = "mesh") -> tuple[int, int]:
    """``(num_x, num_y)`` checked against :data:`WING_NUM_X_RANGE` and :data:`WING_NUM_Y_RANGE`
    (``num_y`` odd), else ``ConfigError`` naming ``field``."""
    if (isinstance(mesh, (str, bytes)) or not hasattr(mesh, "__len__") or len(mesh) != 2
            or not all(isinstance(n, int) and not isinstance(n, bool) for n in mesh)):
        raise ConfigError(field, mesh, "must be two integers (num_x, num_y)")
    num_x, num_y = mesh
    (x_low, x_high), (y_low, y_high) = WING_NUM_X_RANGE, WING_NUM_Y_RANGE
    if not x_low <= num_x <= x_high:
        raise ConfigError(f"{field}.num_x", num_x,
                          f"chordwise nodes: must be an integer in [{x_low}, {x_high}]")
    if not y_low <= num_y <= y_high or num_y % 2 == 0:
        raise ConfigError(f"{field}.num_y", num_y,
                          f"full-span spanwise nodes: must be an odd integer in [{y_low}, {y_high}]")
    return num_x, num_y


@dataclass(frozen=True)
class ResourceEstimate:
    """Peak memory and wall time of a scenario run, estimated from its size.

    The free-planform vortex lattice dominates both: its influence coefficients and the
    per-condition aeroelastic rows grow with (panels)^2 per flight condition. Fitted to two
    measured runs on the 2-core reference machine (DTP minimum energy; wing 3 x 11, 25
    conditions: 0.45 GB, 17.5 s; wing 7 x 31, 61 conditions: 5.2 GB, 7.9 min); a rough
    guide, not a bound (not checked against other sizes).
    """

    panels: int
    conditions: int
    memory_GB: float
    seconds: float

    def text(self) -> str:
        minutes = self.seconds / 60.0
        duration = f"{self.seconds:.0f} s" if minutes < 2 else f"{minutes:.0f} min"
        return (f"{self.panels} panels x {self.conditions} flight conditions: estimated peak "
                f"memory {self.memory_GB:.2g} GB, time about {duration}")


_MEMORY_BASE_GB, _MEMORY_PER_CONDITION_PANEL2_GB = 0.42, 7.8e-6
_TIME_BASE_S, _TIME_PER_CONDITION_PANEL2_S = 14.0, 7.5e-4


def estimate_resources(wing_mesh: tuple[int, int], tail_mesh: tuple[int, int],
                       conditions: int) -> ResourceEstimate:
    """Estimate for a wing and tail mesh ``(num_x, num_y)`` at ``conditions`` flight conditions
    (collocation nodes plus the sizing point)."""
    panels = sum((nx - 1) * ((ny + 1) // 2 - 1) for nx, ny in (wing_mesh, tail_mesh))
    size = conditions * panels ** 2
    return ResourceEstimate(panels, conditions,
                            _MEMORY_BASE_GB + _MEMORY_PER_CONDITION_PANEL2_GB * size,
                            _TIME_BASE_S + _TIME_PER_CONDITION_PANEL2_S * size)


def available_memory_GB() -> float | None:
    """The memory available to a new process (Linux ``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024 ** 2
    except OSError:
        return None
    return None
