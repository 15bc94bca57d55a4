"""A study description: one scenario stated as data (TOML or Python), validated before any build.

A :class:`Study` says which problem (DP, TP, DTP) and objective are posed, at which resolution,
which design variables are free (with optional bounds), which airframe components are built,
the level leg of ``min_energy_level`` and which configuration values differ from the data. It
maps onto what the scenarios already take: :meth:`Study.scenario_options` gives the
:class:`~uav_pyomo.scenarios.problems.ScenarioOptions`, :meth:`Study.config` the configuration,
:meth:`Study.prepare` a built and initialised scenario (:func:`uav_pyomo.scenarios.run.prepare`)
and :meth:`Study.run` the whole run pipeline (:func:`uav_pyomo.scenarios.run.run_problem`).

The TOML form (the shipped descriptions in ``uav_pyomo/studies/`` are commented examples)::

    name = "dtp_min_energy"
    description = "..."
    problem = "DTP"                  # DP, TP or DTP
    objective = "min_energy"         # min_energy, min_time, max_range, min_energy_level
    # or a table: the mission of a built-in objective and what is optimised over it
    # (uav_pyomo.scenarios.objectives.ObjectiveSpec), e.g.
    # objective = {mission = "min_energy", kind = "weighted", energy_weight = 0.5, time_weight = 0.5}
    # objective = {mission = "min_energy", kind = "final", quantity = "distance", sense = "maximize"}

    [resolution]                     # all optional
    nfe = 8                          # omitted: the phase's default grid
    ncp = 3
    wing_mesh = [3, 11]
    start = "auto"

    [free_design]                    # omitted: the default design list
    wing_twist_cp = true             # free, the configuration's design bounds
    spar_thickness_cp = [1e-4, 5e-3] # free, these bounds (the configuration's units)

    [components]                     # all optional
    tail = true
    trim = true                      # omitted: as tail; false: the tail at a fixed incidence
    sizing = true
    propulsion = "electric"          # or "thrust_control" with [components.thrust_control]
    fixed_mass_kg = 7.2              # omitted: the computed total mass

    [level_leg]                      # min_energy_level only
    distance_m = 1000.0

    [[legs]]                         # a mission of several legs (uav_pyomo.scenarios.mission),
    kind = "climb"                   # TP or DTP; objective "max_range" when the last leg is
    target_altitude_m = 100.0        # "range", else "min_energy", or a table without mission:
    [[legs]]                         # {kind = "final", leg = "leg1_climb", quantity = "airspeed"}
    kind = "range"                   # kinds: "climb", "range", "level", "descent" (scenarios.legs)

    [overrides]                      # configuration keys (`uav-pyomo config` lists them)
    wing.span_m = 3.0

Every unknown key and every bad value raises :class:`~uav_pyomo.config.ConfigError` naming its
key path in the TOML (``components.propulsion``, ``overrides.wing.span_m``) and what is allowed.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.config import ConfigError, UavConfig, load_config
from uav_pyomo.dae.performance import ThrustControlPropulsion
from uav_pyomo.scenarios.airframe import DEFAULT_WING_MESH, AirframeOptions
from uav_pyomo.scenarios.legs import LEG_KINDS, LevelLeg, resolve_legs
from uav_pyomo.scenarios.mission import MissionOptions, MissionScenario, mission_objective, objective_leg
from uav_pyomo.scenarios.objectives import ObjectiveSpec
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.scenarios.registry import START_CHOICES, RunOptions, canonical_names
from uav_pyomo.scenarios.resolution import check_free_design, check_nfe, check_wing_mesh
from uav_pyomo.scenarios.run import RunRecord, prepare, run_problem
from uav_pyomo.studies import shipped_studies

#: The configuration keys a study sets through ``problem`` and ``objective``, not ``overrides``.
MISSION_KEYS = ("mission.problem", "mission.objective")
#: The objective whose study has a level leg.
LEVEL_LEG_OBJECTIVE = "min_energy_level"


def _prefixed(err: DomainError, prefix: str) -> ConfigError:
    """``err`` as a ConfigError whose field is ``prefix.<field>`` (unless it already is)."""
    path = err.field if err.field.startswith(prefix + ".") else f"{prefix}.{err.field}"
    return ConfigError(path, err.value, err.allowed)


def _check_keys(table, allowed, where: str) -> None:
    """ConfigError naming ``where.<key>`` for a key of ``table`` that is not in ``allowed``."""
    if not isinstance(table, Mapping):
        raise ConfigError(where, table, "must be a table")
    for key in table:
        if key not in allowed:
            path = f"{where}.{key}" if where else key
            raise ConfigError(path, table[key], f"unknown key; allowed: {', '.join(allowed)}")


@dataclass(frozen=True)
class Resolution:
    """Discretisation of a study (TOML table ``[resolution]``).

    Attributes
    ----------
    nfe : int or None
        Finite elements of the phase (None: the phase's default graded grid).
    ncp : int
        Radau collocation points per element, in [1, 5].
    wing_mesh : tuple of int
        Wing ``(num_x, num_y)`` nodes (num_y odd).
    start : str
        The initialization's start, one of :data:`~uav_pyomo.scenarios.registry.START_CHOICES`.
    """

    nfe: int | None = None
    ncp: int = 3
    wing_mesh: tuple[int, int] = DEFAULT_WING_MESH
    start: str = "auto"

    def __post_init__(self):
        if self.nfe is not None:
            check_nfe(self.nfe, "resolution.nfe")
        if isinstance(self.ncp, bool) or not isinstance(self.ncp, int) or not 1 <= self.ncp <= 5:
            raise ConfigError("resolution.ncp", self.ncp, "must be an integer in [1, 5]")
        object.__setattr__(self, "wing_mesh", check_wing_mesh(self.wing_mesh, "resolution.wing_mesh"))
        if self.start not in START_CHOICES:
            raise ConfigError("resolution.start", self.start, f"allowed: {', '.join(START_CHOICES)}")


@dataclass(frozen=True)
class Components:
    """The airframe components a study builds (TOML table ``[components]``; the fields of
    :class:`~uav_pyomo.scenarios.airframe.AirframeOptions` of the same names, which validates
    them).

    Attributes
    ----------
    tail : bool
        Build the horizontal tail (and, unless ``trim`` says otherwise, per-node trim).
    trim : bool or None
        Balance the pitching moment at every node by the tail incidence; None: as ``tail``;
        False with the tail: the tail at a fixed incidence, the moment not balanced.
    sizing : bool
        Build the n-g sizing pull-up.
    propulsion : str
        ``'electric'`` or ``'thrust_control'``.
    thrust_control : ThrustControlPropulsion
        Thrust bounds (N) and overall efficiency (-) of ``'thrust_control'`` (TOML table
        ``[components.thrust_control]``).
    fixed_mass_kg : float or None
        The mass the dynamics fly (kg); None: the computed total mass.
    """

    tail: bool = True
    sizing: bool = True
    propulsion: str = "electric"
    thrust_control: ThrustControlPropulsion = field(default_factory=ThrustControlPropulsion)
    fixed_mass_kg: float | None = None
    trim: bool | None = None

    def __post_init__(self):
        try:
            self.airframe_options()
        except ConfigError as err:
            raise _prefixed(err, "components") from None

    def airframe_options(self, **resolution_and_design) -> AirframeOptions:
        """The :class:`AirframeOptions` of these components and the given other fields."""
        return AirframeOptions(tail=self.tail, trim=self.trim, sizing=self.sizing, propulsion=self.propulsion,
                               thrust_control=self.thrust_control, fixed_mass_kg=self.fixed_mass_kg,
                               **resolution_and_design)


def _flat_overrides(table, prefix: str = "") -> dict:
    """``{"wing": {"span_m": 3.0}}`` (TOML's dotted keys) -> ``{"wing.span_m": 3.0}``; quoted
    dotted keys (``"wing.span_m" = 3.0``) pass through."""
    out = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flat_overrides(value, path + "."))
        else:
            out[path] = value
    return out


def _refuse_mission_keys(overrides: Mapping[str, object], prefix: str = "") -> None:
    """ConfigError naming ``prefix<key>`` for a key of :data:`MISSION_KEYS` in ``overrides``."""
    for key in MISSION_KEYS:
        if key in overrides:
            raise ConfigError(f"{prefix}{key}", overrides[key], "set by the study's problem and objective")


def check_overrides(overrides: Mapping[str, object], base: UavConfig | None = None) -> None:
    """Validate configuration overrides through the configuration's own domains (on ``base``,
    default the shipped data).

    Raises
    ------
    ConfigError
        Naming ``overrides.<key>`` for an unknown key, a value outside its domain, or a key the
        study sets itself (:data:`MISSION_KEYS`).
    """
    _refuse_mission_keys(overrides, "overrides.")
    try:
        (base or load_config()).with_overrides(overrides)
    except ConfigError as err:
        raise _prefixed(err, "overrides") from None


@dataclass(frozen=True)
class Study:
    """One scenario stated as data; validated on construction (see the module docstring).

    Attributes
    ----------
    problem : str
        ``'DP'``, ``'TP'`` or ``'DTP'`` (lower case accepted).
    objective : str
        One of :data:`uav_pyomo.config.OBJECTIVES` (hyphens accepted): with ``objective_spec``,
        the objective whose mission is flown.
    name : str
        Short name (the shipped descriptions: their file stem).
    description : str
        What the study poses, in words.
    resolution : Resolution
    free_design : tuple of str or None
        The design families DP and DTP free
        (:data:`~uav_pyomo.scenarios.resolution.DESIGN_VARIABLE_FAMILIES`); None: the default
        list.
    free_design_bounds : tuple of (str, float, float)
        Bounds of free families overriding the configuration's ``design_bounds``.
    components : Components
    level_leg : LevelLeg or None
        The leg of ``min_energy_level`` (None: its defaults); only with that objective.
    legs : tuple of ClimbLeg, RangeLeg, LevelLeg, DescentLeg, or None
        A mission of several legs (:class:`~uav_pyomo.scenarios.mission.MissionScenario`), TP or
        DTP, whose objective is ``max_range`` when the last leg is a range leg, else
        ``min_energy`` (:func:`~uav_pyomo.scenarios.mission.mission_objective`), unless
        ``objective_spec`` states another over the mission; in the TOML, an
        array of tables ``[[legs]]`` with ``kind`` and the leg's fields. None: the objective's
        own single-phase mission.
    overrides : tuple of (str, object)
        Configuration ``(dotted key, value)`` pairs, sorted by key, validated on the shipped data.
    objective_spec : ObjectiveSpec or None
        What is optimised over the objective's mission, or over the mission of ``legs`` (its
        ``leg`` one of them; None: the built-in objective's figure of merit); in the TOML, the
        ``objective`` table's keys besides ``mission``.

    Raises
    ------
    ConfigError
        Naming the TOML key path of the first bad value.
    """

    problem: str
    objective: str
    name: str = ""
    description: str = ""
    resolution: Resolution = field(default_factory=Resolution)
    free_design: tuple[str, ...] | None = None
    free_design_bounds: tuple[tuple[str, float, float], ...] = ()
    components: Components = field(default_factory=Components)
    level_leg: LevelLeg | None = None
    overrides: tuple[tuple[str, object], ...] = ()
    objective_spec: ObjectiveSpec | None = None
    legs: tuple | None = None

    def __post_init__(self):
        try:
            problem, objective = canonical_names(self.problem, self.objective)
        except ConfigError as err:  # with a spec, the TOML names the mission objective.mission
            if err.field != "objective" or self.objective_spec is None:
                raise
            raise ConfigError("objective.mission", err.value, err.allowed) from None
        object.__setattr__(self, "problem", problem)
        object.__setattr__(self, "objective", objective)
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(name, getattr(self, name), "must be a string")
        if not isinstance(self.resolution, Resolution):
            raise ConfigError("resolution", self.resolution, "must be a Resolution")
        if self.objective_spec is not None and not isinstance(self.objective_spec, ObjectiveSpec):
            raise ConfigError("objective", self.objective_spec, "must be an ObjectiveSpec or None")
        if not isinstance(self.components, Components):
            raise ConfigError("components", self.components, "must be a Components")
        if self.level_leg is not None and self.objective != LEVEL_LEG_OBJECTIVE:
            raise ConfigError("level_leg", self.level_leg,
                              f"only with objective {LEVEL_LEG_OBJECTIVE!r}, not {self.objective!r}")
        if self.level_leg is not None and not isinstance(self.level_leg, LevelLeg):
            raise ConfigError("level_leg", self.level_leg, "must be a LevelLeg")
        object.__setattr__(self, "free_design", check_free_design(self.free_design))
        overrides = dict(self.overrides)
        check_overrides(overrides)
        object.__setattr__(self, "overrides", tuple(sorted(overrides.items())))
        if self.legs is not None:
            self._check_legs()
        try:
            options = self.scenario_options()
        except ConfigError as err:  # the bounds are keys of [free_design] in the TOML
            raise ConfigError(err.field.replace("free_design_bounds", "free_design", 1), err.value,
                              err.allowed) from None
        object.__setattr__(self, "free_design_bounds", options.airframe.free_design_bounds)

    def _check_legs(self) -> None:
        """A mission of legs: TP or DTP, the objective its last leg states, no level leg of its
        own, the legs consistent with the study's configuration, the objective table's leg one
        of them."""
        object.__setattr__(self, "legs", MissionOptions(legs=self.legs).legs)
        if self.problem == "DP":
            raise ConfigError("problem", self.problem, "a mission of legs is posed as TP or DTP")
        if self.level_leg is not None:
            raise ConfigError("level_leg", self.level_leg, "not with legs: give the level leg as a [[legs]] entry")
        if self.resolution.start == "coarse":
            raise ConfigError("resolution.start", self.resolution.start,
                              "a mission of legs starts from its legs' polar trajectories: auto or polar")
        expected = mission_objective(self.legs)
        if self.objective != expected:
            raise ConfigError("objective" if self.objective_spec is None else "objective.mission", self.objective,
                              f"a mission whose last leg is a {self.legs[-1].kind} leg: {expected!r}")
        legs = resolve_legs(self.legs, self.config())
        if self.objective_spec is not None:
            objective_leg(self.objective_spec, legs)

    # -- mapping onto the scenarios ---------------------------------------------------------

    def scenario_options(self) -> ScenarioOptions | MissionOptions:
        """The :class:`~uav_pyomo.scenarios.problems.ScenarioOptions` of the study, or with
        ``legs`` the :class:`~uav_pyomo.scenarios.mission.MissionOptions`."""
        res = self.resolution
        airframe = self.components.airframe_options(wing_mesh=res.wing_mesh, free_design=self.free_design,
                                                    free_design_bounds=self.free_design_bounds)
        if self.legs is not None:
            return MissionOptions(legs=self.legs, nfe=res.nfe, ncp=res.ncp, airframe=airframe,
                                  objective_spec=self.objective_spec)
        return ScenarioOptions(nfe=res.nfe, ncp=res.ncp, airframe=airframe, start=res.start,
                               level_leg=self.level_leg or LevelLeg(), objective_spec=self.objective_spec)

    def run_options(self) -> RunOptions:
        """The study's resolution as the run pipeline records it (its ``run_options``)."""
        res = self.resolution
        return RunOptions(nfe=res.nfe, mesh=res.wing_mesh, start=res.start, free_design=self.free_design,
                          free_design_bounds=self.free_design_bounds)

    def config(self, base: UavConfig | None = None, overrides: Mapping[str, object] | None = None
               ) -> UavConfig:
        """The configuration of the study: ``base`` (default the shipped data) with the study's
        overrides, then ``overrides`` (e.g. the command line's ``--set``), and the mission's
        problem and objective set to the study's."""
        extra = dict(overrides or {})
        _refuse_mission_keys(extra)
        base = base if base is not None else load_config()
        return base.with_overrides({**dict(self.overrides), **extra, "mission.problem": self.problem,
                                    "mission.objective": self.objective})

    def with_resolution(self, **changes) -> "Study":
        """The study with some :class:`Resolution` fields replaced (None leaves a field), e.g.
        ``study.with_resolution(nfe=4, wing_mesh=(2, 7))``."""
        given = {key: value for key, value in changes.items() if value is not None}
        return dataclasses.replace(self, resolution=dataclasses.replace(self.resolution, **given))

    def builder(self):
        """A builder for :func:`uav_pyomo.scenarios.run.run_problem`: ``build(config, options)``
        returns the study's :class:`~uav_pyomo.scenarios.problems.Scenario` on ``config`` at the
        study's resolution (``options`` is the run's record of it, :meth:`run_options`)."""
        def build(config: UavConfig, options: RunOptions) -> Scenario | MissionScenario:
            if self.legs is not None:
                return MissionScenario(config, self.problem, self.scenario_options())
            return Scenario(config, self.problem, self.objective, self.scenario_options())

        build.__name__ = build.__qualname__ = f"build_study_{self.name or self.problem.lower()}"
        return build

    def prepare(self, base: UavConfig | None = None, **keywords) -> Scenario | MissionScenario:
        """The study's scenario built and initialised, ready to solve
        (:func:`uav_pyomo.scenarios.run.prepare`; ``keywords``: its ``start`` and ``log``; a
        mission of legs: :meth:`MissionScenario.initialize`, ``keywords``: its ``log``)."""
        if self.legs is not None:
            mission = MissionScenario(self.config(base), self.problem, self.scenario_options())
            mission.initialize(**keywords)
            return mission
        return prepare(self.config(base), self.problem, self.objective, self.scenario_options(), **keywords)

    def run(self, base: UavConfig | None = None, **keywords) -> RunRecord:
        """Build, initialise, solve, certify and report the study
        (:func:`uav_pyomo.scenarios.run.run_problem`; ``keywords``: its ``progress``, ``log``,
        ``guard``, ``start``)."""
        keywords.setdefault("label", f"{self.problem} {self.objective}")
        return run_problem(self.builder(), self.config(base), self.run_options(), **keywords)

    # -- TOML / dict form -------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping) -> "Study":
        """The study of a TOML-shaped dict (see the module docstring).

        Raises
        ------
        ConfigError
            Naming the key path of an unknown key, a missing ``problem``/``objective`` or a bad
            value.
        """
        top = ("name", "description", "problem", "objective", "resolution", "free_design",
               "components", "level_leg", "legs", "overrides")
        _check_keys(data, top, "")
        for key in ("problem", "objective"):
            if key not in data:
                raise ConfigError(key, None, "required")
        legs = cls._legs_from(data["legs"]) if "legs" in data else None
        objective, spec = cls._objective_from(data["objective"], legs)
        resolution_data = dict(data.get("resolution", {}))
        _check_keys(resolution_data, [f.name for f in dataclasses.fields(Resolution)], "resolution")
        components_data = dict(data.get("components", {}))
        _check_keys(components_data, [f.name for f in dataclasses.fields(Components)], "components")
        if "thrust_control" in components_data:
            table = components_data["thrust_control"]
            _check_keys(table, [f.name for f in dataclasses.fields(ThrustControlPropulsion)],
                        "components.thrust_control")
            try:
                components_data["thrust_control"] = ThrustControlPropulsion(**table)
            except DomainError as err:
                raise _prefixed(err, "components.thrust_control") from None
        free, bounds = cls._free_design_from(data.get("free_design"))
        level_leg = None
        if "level_leg" in data:
            _check_keys(data["level_leg"], [f.name for f in dataclasses.fields(LevelLeg)], "level_leg")
            level_leg = LevelLeg(**data["level_leg"])
        overrides = data.get("overrides", {})
        if not isinstance(overrides, Mapping):
            raise ConfigError("overrides", overrides, "must be a table of configuration key = value")
        return cls(problem=data["problem"], objective=objective, objective_spec=spec, name=data.get("name", ""),
                   description=data.get("description", ""), resolution=Resolution(**resolution_data),
                   free_design=free, free_design_bounds=bounds, components=Components(**components_data),
                   level_leg=level_leg, overrides=tuple(_flat_overrides(overrides).items()),
                   legs=legs)

    @staticmethod
    def _legs_from(tables) -> tuple:
        """``[[legs]]`` -> the legs: each table's ``kind`` (:data:`~uav_pyomo.scenarios.legs.LEG_KINDS`)
        and that leg's fields; errors name ``legs[i].<key>``."""
        if not isinstance(tables, list) or not tables:
            raise ConfigError("legs", tables, "a non-empty array of tables [[legs]], each with a kind")
        legs = []
        for i, table in enumerate(tables):
            where = f"legs[{i}]"
            if not isinstance(table, Mapping):
                raise ConfigError(where, table, "must be a table with a kind")
            table = dict(table)
            kind = table.pop("kind", None)
            if kind not in LEG_KINDS:
                raise ConfigError(f"{where}.kind", kind, f"allowed: {', '.join(LEG_KINDS)}")
            leg_class = LEG_KINDS[kind]
            _check_keys(table, [f.name for f in dataclasses.fields(leg_class)], where)
            try:
                legs.append(leg_class(**table))
            except ConfigError as err:  # the leg names its field as <kind>_leg.<field>
                raise ConfigError(f"{where}.{err.field.split('.', 1)[-1]}", err.value, err.allowed) from None
        return tuple(legs)

    @staticmethod
    def _objective_from(value, legs) -> tuple[str, ObjectiveSpec | None]:
        """``objective`` -> (built-in objective, spec): a name, or a table with ``mission`` (the
        built-in objective whose mission is flown; with ``legs``, optional: the legs state it,
        :func:`~uav_pyomo.scenarios.mission.mission_objective`) and the :class:`ObjectiveSpec`
        fields."""
        if not isinstance(value, Mapping):
            return value, None
        table = dict(value)
        if "mission" not in table and legs is None:
            raise ConfigError("objective.mission", None,
                              "required in an objective table: the built-in objective whose mission is flown")
        mission = table.pop("mission") if "mission" in table else mission_objective(legs)
        return mission, ObjectiveSpec.from_dict(table)

    @staticmethod
    def _free_design_from(table) -> tuple[tuple[str, ...] | None, dict]:
        """``[free_design]`` -> (families, bounds): each key a family, ``true`` (the configured
        bounds) or ``[lower, upper]``; no table: the default list."""
        if table is None:
            return None, {}
        if not isinstance(table, Mapping):
            raise ConfigError("free_design", table, "must be a table: family = true or [lower, upper]")
        check_free_design(list(table))
        bounds = {}
        for name, value in table.items():
            if value is True:
                continue
            if isinstance(value, bool) or not isinstance(value, list) or len(value) != 2:
                raise ConfigError(f"free_design.{name}", value,
                                  "true (the configured bounds) or [lower, upper] in the configuration's units")
            bounds[name] = tuple(value)
        return tuple(table), bounds

    @classmethod
    def from_toml(cls, path: str | Path) -> "Study":
        """The study of a TOML file (see :meth:`from_dict`).

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        ValueError
            If it is not TOML (the message names the file).
        ConfigError
            For a bad description.
        """
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{path}: not a valid TOML file: {err}") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict:
        """The TOML-shaped dict :meth:`from_dict` reads back into an equal study (defaults
        written out; the overrides as quoted dotted keys)."""
        res = self.resolution
        resolution = {"ncp": res.ncp, "wing_mesh": list(res.wing_mesh), "start": res.start}
        if res.nfe is not None:
            resolution["nfe"] = res.nfe
        comp = self.components
        components = {"tail": comp.tail, "sizing": comp.sizing, "propulsion": comp.propulsion,
                      "thrust_control": dataclasses.asdict(comp.thrust_control)}
        for name in ("fixed_mass_kg", "trim"):
            if getattr(comp, name) is not None:
                components[name] = getattr(comp, name)
        objective = self.objective if self.objective_spec is None \
            else {"mission": self.objective, **self.objective_spec.to_dict()}
        out = {"name": self.name, "description": self.description, "problem": self.problem,
               "objective": objective, "resolution": resolution, "components": components}
        if self.free_design is not None:
            bounds = {name: [lower, upper] for name, lower, upper in self.free_design_bounds}
            out["free_design"] = {name: bounds.get(name, True) for name in self.free_design}
        if self.level_leg is not None:
            out["level_leg"] = {k: v for k, v in dataclasses.asdict(self.level_leg).items() if v is not None}
        if self.legs is not None:
            out["legs"] = [{"kind": leg.kind, **{k: v for k, v in dataclasses.asdict(leg).items() if v is not None}}
                           for leg in self.legs]
        out["overrides"] = dict(self.overrides)
        return out


def load_study(name_or_path: str | Path) -> Study:
    """A shipped description by name (``"dtp_min_energy"``) or a TOML file by path.

    Raises
    ------
    FileNotFoundError
        If it is neither, listing the shipped names.
    """
    shipped = shipped_studies()
    if str(name_or_path) in shipped:
        return Study.from_toml(shipped[str(name_or_path)])
    path = Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(f"{name_or_path}: no such study file and no shipped study of that "
                                f"name; shipped: {', '.join(shipped)}")
    return Study.from_toml(path)
