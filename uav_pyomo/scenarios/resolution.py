"""The resolution domain of a run (finite elements, wing mesh) and its cost estimate.

One source for the limits that the command line, :class:`~uav_pyomo.scenarios.registry.RunOptions`,
:class:`~uav_pyomo.scenarios.problems.ScenarioOptions` and
:class:`~uav_pyomo.scenarios.airframe.AirframeOptions` check, and for the memory and time
estimate printed before a build (a run whose estimate exceeds the machine's available memory is
refused unless forced). This module imports nothing heavy: the command line checks its options
before loading the modelling stack.
"""

from __future__ import annotations

import math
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
#: Families of aircraft design variables a design problem (DP, DTP) may free, in the order of
#: the design table: each wing twist control point but the root (``wing_twist_cp``), the root's
#: (``wing_twist_root``), every spar control point of a family, the others one variable each.
DESIGN_VARIABLE_FAMILIES = ("wing_span", "wing_root_chord", "wing_taper", "wing_sweep", "wing_twist_cp",
                            "wing_twist_root", "spar_radius_cp", "spar_thickness_cp", "tail_span",
                            "tail_root_chord", "tail_spar_radius_cp", "tail_spar_thickness_cp",
                            "battery_mass")
#: The families DP and DTP free unless told otherwise (sweep and battery mass: by their flags).
DEFAULT_FREE_DESIGN = ("wing_span", "wing_root_chord", "wing_taper", "wing_twist_cp", "spar_radius_cp",
                       "spar_thickness_cp", "tail_span", "tail_root_chord", "tail_spar_radius_cp",
                       "tail_spar_thickness_cp")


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


def check_free_design(names, field: str = "free_design") -> tuple[str, ...] | None:
    """``names`` as a tuple of distinct :data:`DESIGN_VARIABLE_FAMILIES` (None stays None: the
    default list), else ``ConfigError`` naming ``field`` and listing the allowed names."""
    if names is None:
        return None
    allowed = f"allowed names: {', '.join(DESIGN_VARIABLE_FAMILIES)}"
    if isinstance(names, (str, bytes)) or not hasattr(names, "__iter__"):
        raise ConfigError(field, names, f"must be a list of design-variable names; {allowed}")
    names = tuple(names)
    for name in names:
        if name not in DESIGN_VARIABLE_FAMILIES:
            raise ConfigError(field, name, f"unknown design variable; {allowed}")
    if len(set(names)) != len(names):
        raise ConfigError(field, list(names), "names a design variable twice")
    return names


def check_design_bounds(bounds, free: tuple[str, ...], field: str = "free_design_bounds"
                        ) -> tuple[tuple[str, float, float], ...]:
    """Per-family bounds ``{name: (lower, upper)}`` (or such pairs) of free families, as sorted
    ``(name, lower, upper)`` triples, else ``ConfigError`` naming ``field.name``: the name must be
    one of ``free``, the bounds two finite numbers, lower < upper (each family's physical domain
    is checked by the airframe against its configuration)."""
    items = bounds.items() if hasattr(bounds, "items") else [(b[0], tuple(b[1:])) for b in bounds]
    out = []
    for name, pair in items:
        if name not in free:
            raise ConfigError(f"{field}.{name}", pair, f"bounds of a design variable that is not free; "
                                                       f"free: {', '.join(free)}")
        try:
            lower, upper = (float(v) for v in pair)
        except (TypeError, ValueError):
            raise ConfigError(f"{field}.{name}", pair, "must be (lower, upper): two numbers") from None
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise ConfigError(f"{field}.{name}", pair, "must be finite with lower < upper")
        out.append((name, lower, upper))
    return tuple(sorted(out))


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
