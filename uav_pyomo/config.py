"""Typed, validated configuration of the UAV, its propulsion chain and its mission.

The baseline lives in TOML files in ``data/`` (``baseline.toml``, ``propulsion.toml``,
``materials.toml``, ``mission.toml``); :func:`load_config` reads them into a frozen
:class:`UavConfig`. Every value is checked before any model is built: unknown or missing keys,
wrong types, NaN/inf, values outside their physical range, bounds in the wrong order, baseline
values outside their design bounds, masses inconsistent with the MTOW, spar tubes that do not fit
the airfoil and unknown material, problem or objective names all raise :class:`ConfigError`, a
``ValueError`` whose message names the field (dotted path), the value and the allowed range.

Overrides use dotted paths, from Python or from a command line::

    cfg = load_config(overrides={"battery.mass_kg": 1.4})
    cfg = load_config(battery__mass_kg=1.4)                  # keyword form, "__" for "."
    cfg = cfg.with_overrides({"wing.spar.material": "aluminium"})
    cfg = load_config(overrides=dict(parse_override(s) for s in ["battery.mass_kg=1.4"]))

Units are in the field names (``mass_kg``, ``sweep_deg``); angles are degrees here and are
converted to radians by the blocks that use them.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from uav_pyomo.blocks.atmosphere import ALTITUDE_DOMAIN
from uav_pyomo.blocks.block_tools import Choice, ConfigError, Domain, DomainError, check_domains, number, ranged
from uav_pyomo.blocks.geometry import (ROOT_CHORD_DOMAIN, SPAN_DOMAIN, TAPER_DOMAIN, THICKNESS_TO_CHORD_DOMAIN,
                                       TWIST_CP_COUNT_DOMAIN)
from uav_pyomo.blocks.mass_balance import MassConfig
from uav_pyomo.blocks.propulsion import INITIAL_STATE_OF_CHARGE_DOMAIN, BatteryConfig, EscConfig, MotorConfig, PropellerConfig
from uav_pyomo.blocks.section_polar import STALL_MARGIN_DOMAIN, SectionPolarConfig, load_section_polar
from uav_pyomo.blocks.structures import SPAR_SIZE_DOMAIN, SparMaterial
from uav_pyomo.blocks.vlm import MAX_THICKNESS_POSITION_DOMAIN

DATA_FILES = ("baseline.toml", "propulsion.toml", "materials.toml", "mission.toml")
PROBLEMS = ("DP", "TP", "DTP")
OBJECTIVES = ("min_energy", "min_time", "max_range", "min_energy_level")


def default_data_dir() -> Path:
    """The data shipped with the package: ``uav_pyomo/data`` of an installed wheel (the
    repository's ``data/`` folder, which ``pyproject.toml`` maps into the package), else the
    ``data/`` folder of the source checkout the package is imported from (an editable install)."""
    import importlib.resources

    packaged = importlib.resources.files("uav_pyomo") / "data"
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[1] / "data"


class _Validated:
    """Mixin: type and range checks from field metadata, then the class's own ``_check``."""

    def __post_init__(self):
        try:
            check_domains(self)
        except DomainError as err:
            raise ConfigError(err.field, err.value, err.allowed) from None
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            hint = hints[f.name]
            if hint is str:
                if not isinstance(value, str) or not value:
                    raise ConfigError(f.name, value, "must be a non-empty string")
            elif dataclasses.is_dataclass(hint):
                if not isinstance(value, hint):
                    raise ConfigError(f.name, value, f"must be a {hint.__name__}")
            elif typing.get_origin(hint) is Mapping:
                item_type = typing.get_args(hint)[1]
                if not isinstance(value, Mapping) or not all(
                    isinstance(v, item_type) for v in value.values()
                ):
                    raise ConfigError(f.name, value, f"must map names to {item_type.__name__}")
                object.__setattr__(self, f.name, MappingProxyType(dict(value)))
        self._check()

    def _check(self) -> None:
        """Cross-field checks of a section (overridden where needed)."""


# ----------------------------------------------------------------------------------------------
# Sections
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SparConfig(_Validated):
    """Tube spar of a lifting surface (wing or tail); control points ordered tip -> root (as twist)."""

    chord_fraction: float = number("-", "chordwise position of the spar (x/c)", gt=0.0, lt=1.0)
    material: str = field(metadata={"doc": "name of a section of materials.toml"})
    radius_cp_m: tuple[float, ...] = number("m", "outer radius control points, tip -> root", domain=SPAR_SIZE_DOMAIN)
    thickness_cp_m: tuple[float, ...] = number("m", "wall thickness control points, tip -> root",
                                            domain=SPAR_SIZE_DOMAIN)

    def _check(self):
        if len(self.thickness_cp_m) != len(self.radius_cp_m):
            raise ConfigError(
                "thickness_cp_m", list(self.thickness_cp_m),
                f"needs as many control points as radius_cp_m ({len(self.radius_cp_m)})")
        for i, (t, r) in enumerate(zip(self.thickness_cp_m, self.radius_cp_m)):
            if t > r:
                raise ConfigError(f"thickness_cp_m[{i}]", t, f"must be <= radius_cp_m[{i}] = {r} m")


@dataclass(frozen=True)
class SurfaceConfig(_Validated):
    """Lifting-surface planform, section and position (OAS transformation conventions)."""

    span_m: float = number("m", "full span b", domain=SPAN_DOMAIN)
    root_chord_m: float = number("m", "root chord", domain=ROOT_CHORD_DOMAIN)
    taper: float = number("-", "tip chord / root chord", domain=dataclasses.replace(TAPER_DOMAIN, high=2.0))
    sweep_deg: float = number("deg", "quarter-chord sweep (OAS sweep input)", gt=-60.0, lt=60.0)
    dihedral_deg: float = number("deg", "dihedral", gt=-30.0, lt=30.0)
    twist_cp_deg: tuple[float, ...] = number("deg", "twist control points, tip -> root", ge=-30.0, le=30.0,
                                             min_len=int(TWIST_CP_COUNT_DOMAIN.low))
    incidence_deg: float = number("deg", "incidence of the root chord", ge=-20.0, le=20.0)
    root_leading_edge_x_m: float = number("m", "x of the root leading edge (aft of wing root LE)")
    root_leading_edge_z_m: float = number("m", "z of the root leading edge")
    thickness_to_chord: float = number("-", "airfoil t/c",
                                       domain=dataclasses.replace(THICKNESS_TO_CHORD_DOMAIN, high=0.4, high_open=True))
    max_thickness_chord_fraction: float = number("-", "x/c of maximum thickness", domain=MAX_THICKNESS_POSITION_DOMAIN)
    airfoil: str = field(metadata={"doc": "section polar: file stem in data/airfoils (e.g. sd7037)"})

    @property
    def tip_chord_m(self) -> float:
        return self.root_chord_m * self.taper

    @property
    def area_m2(self) -> float:
        """Projected trapezoidal planform area."""
        return 0.5 * self.span_m * (self.root_chord_m + self.tip_chord_m)

    @property
    def mean_aerodynamic_chord_m(self) -> float:
        lam = self.taper
        return 2.0 / 3.0 * self.root_chord_m * (1 + lam + lam**2) / (1 + lam)


@dataclass(frozen=True)
class SparredSurfaceConfig(SurfaceConfig):
    """A lifting surface with a tube spar."""

    spar: SparConfig = field(metadata={"doc": "tube spar"})


@dataclass(frozen=True)
class WingConfig(SparredSurfaceConfig):
    """Main wing: a lifting surface with a tube spar, its root clamped at the fuselage."""


@dataclass(frozen=True)
class TailConfig(SparredSurfaceConfig):
    """Horizontal tail: a lifting surface with a tube spar, its root clamped at the tail boom."""


@dataclass(frozen=True)
class DragConfig(_Validated):
    """Parasitic drag not computed by the wing and tail viscous model."""

    fuselage_cd0: float = number("-", "fuselage CD0 on the wing reference area", ge=0.0, lt=0.2)


@dataclass(frozen=True)
class Bound(_Validated):
    """Lower and upper bound of a design variable (same unit as the variable)."""

    lower: float = number("", "lower bound")
    upper: float = number("", "upper bound")

    def _check(self):
        if not self.lower < self.upper:
            raise ConfigError("lower", self.lower, f"must be < upper = {self.upper}")

    def contains(self, value: float) -> bool:
        return self.lower <= value <= self.upper


@dataclass(frozen=True)
class DesignBoundsConfig(_Validated):
    """Bounds of the aircraft design variables (vector variables: same bounds per control point)."""

    wing_span_m: Bound = field(metadata={"baseline": "wing.span_m"})
    wing_root_chord_m: Bound = field(metadata={"baseline": "wing.root_chord_m"})
    wing_taper: Bound = field(metadata={"baseline": "wing.taper"})
    wing_sweep_deg: Bound = field(metadata={"baseline": "wing.sweep_deg"})
    wing_twist_cp_deg: Bound = field(metadata={"baseline": "wing.twist_cp_deg"})
    spar_radius_cp_m: Bound = field(metadata={"baseline": "wing.spar.radius_cp_m"})
    spar_thickness_cp_m: Bound = field(metadata={"baseline": "wing.spar.thickness_cp_m"})
    tail_spar_radius_cp_m: Bound = field(metadata={"baseline": "tail.spar.radius_cp_m"})
    tail_spar_thickness_cp_m: Bound = field(metadata={"baseline": "tail.spar.thickness_cp_m"})
    tail_span_m: Bound = field(metadata={"baseline": "tail.span_m"})
    tail_root_chord_m: Bound = field(metadata={"baseline": "tail.root_chord_m"})
    tail_root_leading_edge_x_m: Bound = field(metadata={"baseline": "tail.root_leading_edge_x_m"})
    tail_incidence_deg: Bound = field(metadata={"baseline": "tail.incidence_deg"})

    def _check(self):
        """Both limits of every bound lie in the physical domain of the value they bound."""
        for f in dataclasses.fields(self):
            path = f.metadata["baseline"]
            domain = _domain_at(path)
            bound = getattr(self, f.name)
            for side in ("lower", "upper"):
                value = getattr(bound, side)
                if not domain.contains(value):
                    raise ConfigError(f"{f.name}.{side}", value,
                                      f"out of range; {domain.describe()} (the physical domain of {path})")


@dataclass(frozen=True)
class InitialStateConfig(_Validated):
    x_m: float = number("m", "initial horizontal position")
    altitude_m: float = number("m", "initial altitude", domain=ALTITUDE_DOMAIN)
    airspeed_m_per_s: float = number("m/s", "initial airspeed", gt=0.0)
    flight_path_angle_deg: float = number("deg", "initial flight-path angle", gt=-90.0, lt=90.0)
    state_of_charge: float = number("-", "initial battery state of charge", domain=INITIAL_STATE_OF_CHARGE_DOMAIN)


@dataclass(frozen=True)
class ClimbConfig(_Validated):
    target_altitude_m: float = number("m", "altitude to reach", domain=ALTITUDE_DOMAIN)


#: How the range cruise treats its altitude (``mission.cruise.altitude_mode``).
CRUISE_ALTITUDE_MODES = Choice(("level", "free"))
#: What limits the range cruise's energy (``mission.cruise.energy_limit``).
CRUISE_ENERGY_LIMITS = Choice(("budget", "usable_battery"))


@dataclass(frozen=True)
class CruiseConfig(_Validated):
    """The range mission's cruise.

    ``altitude_mode``: ``level`` holds the flight-path angle at zero (the altitude stays at
    ``altitude_m``); ``free`` makes altitude and flight-path angle free trajectory states
    between ``altitude_min_m`` and ``altitude_max_m``, from steady level flight at
    ``altitude_m``. ``energy_limit``: ``budget`` bounds the energy used by ``energy_budget_Wh``;
    ``usable_battery`` flies until the state of charge reaches ``battery.min_state_of_charge``
    (from ``initial_state.state_of_charge``), and ``energy_budget_Wh`` is not used.
    """

    energy_budget_Wh: float = number("Wh", "battery energy available for the range mission", gt=0.0)
    altitude_m: float = number("m", "cruise altitude (the start of a free-altitude cruise)",
                               domain=ALTITUDE_DOMAIN)
    altitude_mode: str = ranged(domain=CRUISE_ALTITUDE_MODES,
                                doc="'level' (gamma = 0 throughout) or 'free' (altitude and gamma free)")
    altitude_min_m: float = number("m", "altitude floor of a free-altitude cruise", domain=ALTITUDE_DOMAIN)
    altitude_max_m: float = number("m", "altitude ceiling of a free-altitude cruise", domain=ALTITUDE_DOMAIN)
    energy_limit: str = ranged(domain=CRUISE_ENERGY_LIMITS,
                               doc="'budget' (energy_budget_Wh) or 'usable_battery' (down to the "
                                   "battery's minimum state of charge)")

    def _check(self):
        if not self.altitude_min_m < self.altitude_max_m:
            raise ConfigError("altitude_min_m", self.altitude_min_m,
                              f"must be < altitude_max_m = {self.altitude_max_m}")
        if not self.altitude_min_m <= self.altitude_m <= self.altitude_max_m:
            raise ConfigError("altitude_m", self.altitude_m,
                              f"must lie in [altitude_min_m, altitude_max_m] = [{self.altitude_min_m}, "
                              f"{self.altitude_max_m}] m")

    @property
    def free_altitude(self) -> bool:
        """Whether altitude and flight-path angle are free in the cruise."""
        return self.altitude_mode == "free"

    @property
    def on_usable_battery(self) -> bool:
        """Whether the cruise runs on the whole usable battery instead of ``energy_budget_Wh``."""
        return self.energy_limit == "usable_battery"


@dataclass(frozen=True)
class LimitsConfig(_Validated):
    load_factor: float = number("-", "structural sizing load factor n", ge=1.0, le=20.0)
    airspeed_min_m_per_s: float = number("m/s", "lowest airspeed", gt=0.0)
    airspeed_max_m_per_s: float = number("m/s", "highest airspeed", gt=0.0, lt=340.0)
    alpha_min_deg: float = number("deg", "lowest angle of attack", ge=-30.0, le=30.0)
    alpha_max_deg: float = number("deg", "highest angle of attack", ge=-30.0, le=30.0)

    def _check(self):
        if not self.airspeed_min_m_per_s < self.airspeed_max_m_per_s:
            raise ConfigError("airspeed_min_m_per_s", self.airspeed_min_m_per_s,
                              f"must be < airspeed_max_m_per_s = {self.airspeed_max_m_per_s}")
        if not self.alpha_min_deg < self.alpha_max_deg:
            raise ConfigError("alpha_min_deg", self.alpha_min_deg,
                              f"must be < alpha_max_deg = {self.alpha_max_deg}")


@dataclass(frozen=True)
class FlightWorthinessConfig(_Validated):
    """Limits that make an optimum a flyable aircraft on a flyable path (issue 18)."""

    load_factor_min: float = number("-", "lowest load factor L / W at every node", ge=0.0, le=1.0)
    load_factor_max: float = number("-", "highest load factor L / W at every node", ge=1.0, le=20.0)
    altitude_margin_below_start_m: float = number(
        "m", "how far the path may go below its starting altitude", ge=0.0, le=100.0)
    launch_stall_speed_factor: float = number(
        "-", "k of V_launch >= k V_stall (steady level flight at launch)", ge=1.0, le=2.0)
    section_stall_cl_margin: float = number(
        "-", "sectional lift-coefficient margin kept from cl_max (and cl_min)", domain=STALL_MARGIN_DOMAIN)
    tail_incidence_margin_deg: float = number(
        "deg", "trim margin: tail incidence kept this far inside its limits", ge=0.0, le=10.0)
    static_margin_min_mac: float = number(
        "-", "lowest static margin (x_np - x_cg) / MAC", ge=-0.5, le=0.5)
    static_margin_alpha_step_deg: float = number(
        "deg", "alpha step of the neutral-point twin conditions", gt=0.0, le=3.0)

    def _check(self):
        if not self.load_factor_min < self.load_factor_max:
            raise ConfigError("load_factor_min", self.load_factor_min,
                              f"must be < load_factor_max = {self.load_factor_max}")


@dataclass(frozen=True)
class BaselineTrajectoryConfig(_Validated):
    """The given flight path the design problem (DP) flies.

    Climb: constant airspeed (the initial airspeed) and flight-path angle
    ``gamma(tau) = gamma_max sin^2(pi tau)`` in normalised time, level at both ends; the duration
    follows from the target altitude. Cruise: level at a constant airspeed; the duration is free.
    """

    climb_max_flight_path_angle_deg: float = number(
        "deg", "largest flight-path angle of the baseline climb", gt=0.0, lt=45.0)
    cruise_airspeed_m_per_s: float = number("m/s", "airspeed of the baseline cruise", gt=0.0)


@dataclass(frozen=True)
class MissionConfig(_Validated):
    """Mission requirements, problem and objective of a run."""

    problem: str = field(metadata={"doc": f"one of {PROBLEMS}"})
    objective: str = field(metadata={"doc": f"one of {OBJECTIVES}"})
    initial_state: InitialStateConfig = field(metadata={"doc": "state at the start"})
    climb: ClimbConfig = field(metadata={"doc": "climb requirement"})
    cruise: CruiseConfig = field(metadata={"doc": "cruise requirement"})
    limits: LimitsConfig = field(metadata={"doc": "envelope limits"})
    baseline_trajectory: BaselineTrajectoryConfig = field(
        metadata={"doc": "flight path of the design problem"})
    flight_worthiness: FlightWorthinessConfig = field(
        metadata={"doc": "stall, stability, trim and load-factor limits"})

    def _check(self):
        if self.problem not in PROBLEMS:
            raise ConfigError("problem", self.problem, f"unknown problem; allowed: {', '.join(PROBLEMS)}")
        if self.objective not in OBJECTIVES:
            raise ConfigError("objective", self.objective,
                              f"unknown objective; allowed: {', '.join(OBJECTIVES)}")
        v0, lim = self.initial_state.airspeed_m_per_s, self.limits
        if not lim.airspeed_min_m_per_s <= v0 <= lim.airspeed_max_m_per_s:
            raise ConfigError("initial_state.airspeed_m_per_s", v0,
                              f"must lie in the airspeed limits [{lim.airspeed_min_m_per_s}, "
                              f"{lim.airspeed_max_m_per_s}] m/s")
        cruise = self.baseline_trajectory.cruise_airspeed_m_per_s
        if not lim.airspeed_min_m_per_s <= cruise <= lim.airspeed_max_m_per_s:
            raise ConfigError("baseline_trajectory.cruise_airspeed_m_per_s", cruise,
                              f"must lie in the airspeed limits [{lim.airspeed_min_m_per_s}, "
                              f"{lim.airspeed_max_m_per_s}] m/s")


@dataclass(frozen=True)
class UavConfig(_Validated):
    """The whole configuration: aircraft, propulsion, materials, design bounds and mission."""

    mass: MassConfig = field(metadata={"file": "baseline.toml"})
    wing: WingConfig = field(metadata={"file": "baseline.toml"})
    tail: TailConfig = field(metadata={"file": "baseline.toml"})
    drag: DragConfig = field(metadata={"file": "baseline.toml"})
    design_bounds: DesignBoundsConfig = field(metadata={"file": "baseline.toml"})
    battery: BatteryConfig = field(metadata={"file": "propulsion.toml"})
    esc: EscConfig = field(metadata={"file": "propulsion.toml"})
    motor: MotorConfig = field(metadata={"file": "propulsion.toml"})
    propeller: PropellerConfig = field(metadata={"file": "propulsion.toml"})
    materials: Mapping[str, SparMaterial] = field(metadata={"file": "materials.toml"})
    mission: MissionConfig = field(metadata={"file": "mission.toml"})

    @property
    def spar_material(self) -> SparMaterial:
        """The wing spar's material."""
        return self.materials[self.wing.spar.material]

    @property
    def tail_spar_material(self) -> SparMaterial:
        """The tail spar's material."""
        return self.materials[self.tail.spar.material]

    def section_polar(self, surface: str) -> SectionPolarConfig:
        """The section polar of ``surface`` ('wing' or 'tail'): its airfoil's file shipped with
        the package (``data/airfoils``) with the configured stall margin.

        Raises
        ------
        ConfigError
            Naming ``<surface>.airfoil`` when no such file exists or the polar rejects the
            stall margin (its own checks, those of the section-polar block).
        """
        name = getattr(self, surface).airfoil
        path = default_data_dir() / "airfoils" / f"{name}.toml"
        field_path = f"{surface}.airfoil"
        if not path.is_file():
            shipped = ", ".join(sorted(p.stem for p in path.parent.glob("*.toml")))
            raise ConfigError(field_path, name, f"no section polar {path}; shipped: {shipped}")
        try:
            return load_section_polar(path, stall_margin=self.mission.flight_worthiness.section_stall_cl_margin)
        except DomainError as err:
            raise ConfigError(field_path, name, f"its section polar rejects the data: {err}") from None

    def _check(self):
        for surface in ("wing", "tail"):
            material = self.get(f"{surface}.spar.material")
            if material not in self.materials:
                raise ConfigError(f"{surface}.spar.material", material,
                                  f"unknown material; allowed: {', '.join(sorted(self.materials))}")
        m = self.mass
        fixed = m.empty_mass_kg + self.battery.mass_kg + m.payload_mass_kg
        if fixed >= m.mtow_kg:
            raise ConfigError(
                "mass.mtow_kg", m.mtow_kg,
                f"must exceed empty + battery + payload = {m.empty_mass_kg} + {self.battery.mass_kg}"
                f" + {m.payload_mass_kg} = {fixed:.6g} kg (spar mass comes on top)")
        for surface in ("wing", "tail"):
            self.section_polar(surface)
        self._check_positions_within_length_scale()
        self._check_spar_fits_airfoil()
        self._check_baseline_within_bounds()
        soc0 = self.mission.initial_state.state_of_charge
        if soc0 <= self.battery.min_state_of_charge:
            raise ConfigError("mission.initial_state.state_of_charge", soc0,
                              f"must be > battery.min_state_of_charge = "
                              f"{self.battery.min_state_of_charge}")

    def _check_positions_within_length_scale(self):
        """Positions lie within POSITION_RANGE_LENGTHS length scales of the wing root leading edge.

        The length scale is the largest planform dimension in the data (span or root chord of
        the wing or the tail; the wing span for this class of aircraft), so positions are judged
        by sizes, never by other positions.
        """
        scale = max(self.wing.span_m, self.wing.root_chord_m, self.tail.span_m, self.tail.root_chord_m)
        limit = POSITION_RANGE_LENGTHS * scale
        bound = self.design_bounds.tail_root_leading_edge_x_m
        for path, value in ([(p, self.get(p)) for p in POSITION_FIELDS]
                            + [("design_bounds.tail_root_leading_edge_x_m.lower", bound.lower),
                               ("design_bounds.tail_root_leading_edge_x_m.upper", bound.upper)]):
            if abs(value) > limit:
                raise ConfigError(path, value, f"out of range; allowed range [{-limit:g}, {limit:g}] m "
                                  f"({POSITION_RANGE_LENGTHS:g} x the aircraft's length scale {scale:g} m, "
                                  "its largest span or root chord, from the wing root leading edge)")

    def _check_spar_fits_airfoil(self):
        """Radius <= (t/c) c / 2 at each control point (evenly spaced tip -> root), wing and tail."""
        for name in ("wing", "tail"):
            surface = getattr(self, name)
            n = len(surface.spar.radius_cp_m)
            for i, r in enumerate(surface.spar.radius_cp_m):
                eta = i / (n - 1) if n > 1 else 1.0  # 0 at the tip, 1 at the root
                chord = surface.root_chord_m * (surface.taper + (1.0 - surface.taper) * eta)
                limit = 0.5 * surface.thickness_to_chord * chord
                if r > limit:
                    raise ConfigError(
                        f"{name}.spar.radius_cp_m[{i}]", r,
                        f"larger than the airfoil allows: must be <= (t/c) c / 2 = {limit:.6g} m "
                        f"(t/c = {surface.thickness_to_chord}, local chord {chord:.6g} m)")

    def _check_baseline_within_bounds(self):
        for f in dataclasses.fields(DesignBoundsConfig):
            bound = getattr(self.design_bounds, f.name)
            path = f.metadata["baseline"]
            value = self.get(path)
            values = value if isinstance(value, tuple) else (value,)
            for i, v in enumerate(values):
                if not bound.contains(v):
                    where = f"{path}[{i}]" if isinstance(value, tuple) else path
                    raise ConfigError(where, v, f"outside its design bounds design_bounds.{f.name}"
                                      f" = [{bound.lower}, {bound.upper}]")

    def get(self, path: str):
        """Value at a dotted path, e.g. ``cfg.get("battery.mass_kg")``."""
        node = self
        for part in path.split("."):
            node = node[part] if isinstance(node, Mapping) else getattr(node, part)
        return node

    def to_dict(self) -> dict:
        """Plain nested dict (lists for vectors), the form the TOML files have."""
        return _to_plain(self)

    def with_overrides(self, overrides: Mapping[str, object]) -> UavConfig:
        """A new, fully re-validated configuration with dotted-path overrides applied."""
        return config_from_dict(apply_overrides(self.to_dict(), overrides))


POSITION_FIELDS = ("mass.empty_cg_ahead_of_wing_trailing_edge_m", "mass.battery_cg_x_m", "mass.payload_cg_x_m",
                   "wing.root_leading_edge_x_m", "wing.root_leading_edge_z_m",
                   "tail.root_leading_edge_x_m", "tail.root_leading_edge_z_m")
POSITION_RANGE_LENGTHS = 2.0  # positions within this many aircraft length scales of the wing root LE


def _domain_at(path: str) -> Domain:
    """The domain of the number field at dotted ``path`` of :class:`UavConfig` (e.g. ``wing.span_m``)."""
    cls = UavConfig
    *sections, name = path.split(".")
    for part in sections:
        cls = typing.get_type_hints(cls)[part]
    return next(f for f in dataclasses.fields(cls) if f.name == name).metadata["domain"]


def _to_plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return list(obj)
    return obj


# ----------------------------------------------------------------------------------------------
# Loading
# ----------------------------------------------------------------------------------------------


def _build(cls, data, path: str):
    """Build dataclass ``cls`` from a mapping, rejecting unknown and missing keys."""
    if not isinstance(data, Mapping):
        raise ConfigError(path or "<root>", data, f"must be a table of {cls.__name__} fields")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    join = (lambda name: f"{path}.{name}") if path else (lambda name: name)
    for key in data:
        if key not in names:
            raise ConfigError(join(key), data[key], f"unknown key; allowed keys: {', '.join(names)}")
    kwargs = {}
    for name in names:
        if name not in data:
            raise ConfigError(join(name), "<missing>", f"required key of {cls.__name__} is missing")
        hint, value = hints[name], data[name]
        if dataclasses.is_dataclass(hint):
            value = _build(hint, value, join(name))
        elif typing.get_origin(hint) is Mapping:
            item_type = typing.get_args(hint)[1]
            if not isinstance(value, Mapping) or not value:
                raise ConfigError(join(name), value, f"must be a non-empty table of {item_type.__name__}")
            value = {k: _build(item_type, v, f"{join(name)}.{k}") for k, v in value.items()}
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise err.prefixed(path) from None
    except DomainError as err:  # a block option's own domain (e.g. a spar material)
        raise ConfigError(join(err.field), err.value, err.allowed) from None


def config_from_dict(data: Mapping) -> UavConfig:
    """Validate a plain nested dict (the merged TOML content) into a :class:`UavConfig`."""
    return _build(UavConfig, data, "")


def apply_overrides(data: dict, overrides: Mapping[str, object]) -> dict:
    """Copy of ``data`` with each dotted path set; the path must exist (names it otherwise)."""
    import copy

    out = copy.deepcopy(data)
    for path, value in overrides.items():
        parts = path.split(".")
        node = out
        for depth, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(path, value, f"unknown override path: no section "
                                  f"'{'.'.join(parts[:depth + 1])}'")
            node = node[part]
        if not isinstance(node, dict) or parts[-1] not in node:
            allowed = ", ".join(node) if isinstance(node, dict) else "none"
            raise ConfigError(path, value, f"unknown override path; keys here: {allowed}")
        if isinstance(node[parts[-1]], dict) and not isinstance(value, Mapping):
            raise ConfigError(path, value, "is a section; override one of its keys")
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return out


def parse_override(text: str) -> tuple[str, object]:
    """``"battery.mass_kg=1.4"`` -> ``("battery.mass_kg", 1.4)``; the value is parsed as TOML
    (numbers, booleans, ``[lists]``, quoted strings) and taken as a bare string otherwise."""
    path, sep, raw = text.partition("=")
    if not sep or not path.strip():
        raise ConfigError("override", text, "must be of the form dotted.path=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path.strip(), value


def read_data_files(data_dir: str | Path | None = None) -> dict:
    """Merged content of the TOML files in ``data_dir`` (default: :func:`default_data_dir`)."""
    directory = Path(data_dir) if data_dir is not None else default_data_dir()
    if not directory.is_dir():
        raise FileNotFoundError(
            f"data directory {directory} not found; pass data_dir= pointing at a folder with "
            f"{', '.join(DATA_FILES)} (the data shipped with the package is used by default)")
    merged: dict = {}
    for name in DATA_FILES:
        file = directory / name
        if not file.is_file():
            raise FileNotFoundError(f"{file} not found (needed: {', '.join(DATA_FILES)})")
        with file.open("rb") as handle:
            try:
                content = tomllib.load(handle)
            except tomllib.TOMLDecodeError as err:
                raise ValueError(f"{file}: not valid TOML: {err}") from None
        if name == "materials.toml":
            content = {"materials": content}
        elif name == "mission.toml":
            content = {"mission": content}
        for key, value in content.items():
            if key in merged:
                raise ConfigError(key, f"<{file.name}>", "section defined in more than one data file")
            merged[key] = value
    return merged


def load_config(
    data_dir: str | Path | None = None,
    overrides: Mapping[str, object] | None = None,
    **keyword_overrides,
) -> UavConfig:
    """Load and validate the configuration.

    Parameters
    ----------
    data_dir
        Folder with ``baseline.toml``, ``propulsion.toml``, ``materials.toml``, ``mission.toml``;
        default the data shipped with the package (:func:`default_data_dir`).
    overrides
        Dotted paths to values, e.g. ``{"battery.mass_kg": 1.4, "wing.twist_cp_deg": [-3, 0]}``.
    **keyword_overrides
        The same with ``__`` for ``.``: ``load_config(battery__mass_kg=1.4)``.
    """
    everything = dict(overrides or {})
    everything.update({key.replace("__", "."): v for key, v in keyword_overrides.items()})
    return config_from_dict(apply_overrides(read_data_files(data_dir), everything))


def describe_fields(config: UavConfig) -> list[tuple[str, str, str, str]]:
    """Every configuration key (the dotted path ``--set`` takes) as ``(key, units, value,
    allowed)`` text, in the order of the data files; ``allowed`` is the range checked on
    loading (constraints between keys, such as bounds in order, are checked too)."""
    rows: list[tuple[str, str, str, str]] = []

    def walk(node, path: str) -> None:
        if isinstance(node, Mapping):
            for key, item in node.items():
                walk(item, f"{path}.{key}")
            return
        for f in dataclasses.fields(node):
            value, key = getattr(node, f.name), f"{path}.{f.name}" if path else f.name
            if dataclasses.is_dataclass(value) or isinstance(value, Mapping):
                walk(value, key)
                continue
            unit = f.metadata.get("unit") or ""
            domain = f.metadata.get("domain")
            allowed = ("see the data file's comments" if domain is None
                       else domain.describe().removeprefix("allowed range "))
            shown = ", ".join(f"{v:g}" for v in value) if isinstance(value, tuple) else (
                f"{value:g}" if isinstance(value, float) else str(value))
            rows.append((key, unit, f"[{shown}]" if isinstance(value, tuple) else shown, allowed))

    walk(config, "")
    return rows
