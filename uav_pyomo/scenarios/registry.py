"""Registry of problem builders: (problem, objective) -> builder, used by the command line.

A builder is a callable ``builder(config, options) -> problem`` taking the validated
:class:`uav_pyomo.config.UavConfig` and the :class:`RunOptions`; the problem object it returns
has

- ``model``: the Pyomo model (one active objective), declared by the builder (building solves
  nothing);
- ``solve(progress=None) -> results``: solves it (``progress`` is passed to
  :func:`uav_pyomo.solver.solve`, called once per IPOPT iteration with a dict);
- ``tables() -> dict[str, pandas.DataFrame]``: result tables (file stem -> table, units in the
  column names), built from the model's current values;
- ``summary() -> dict``: problem-specific summary entries (JSON-serialisable);
- optionally ``figures() -> dict[str, matplotlib.figure.Figure]`` (file stem -> figure);
- optionally ``requirements() -> list`` of the fixed Vars / mutable Params that state the
  requirements (target altitude, energy budget...), or of
  :class:`uav_pyomo.results.sensitivity.Requirement` records naming each by its configuration
  key: the run then writes the optimal objective's sensitivities to them (and to the active
  bounds) as ``sensitivities.csv``;
- optionally ``initialize()``: the run pipeline calls it between the build and the solve
  (a :class:`~uav_pyomo.scenarios.problems.Scenario` is initialised by
  :func:`uav_pyomo.scenarios.run.initialize`, which composes its coarse start).

Registering::

    from uav_pyomo.scenarios.registry import register_problem

    @register_problem("DTP", "min_energy")
    def build_dtp_min_energy(config, options):
        ...

Names are the configuration's (``DTP``, ``min_energy``); the command line's lower-case and
hyphenated spellings (``dtp``, ``min-energy``) are accepted too.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from uav_pyomo.config import OBJECTIVES, PROBLEMS, ConfigError
from uav_pyomo.scenarios.resolution import DESIGN_VARIABLE_FAMILIES, check_design_bounds, check_free_design, check_nfe, check_wing_mesh

if TYPE_CHECKING:
    from uav_pyomo.scenarios.objectives import ObjectiveSpec
    from uav_pyomo.scenarios.study_description import Components

#: Modules that register the package's own problems when imported (by :func:`default_registry`).
SCENARIO_MODULES: tuple[str, ...] = ("uav_pyomo.scenarios.problems",)

#: Starts of a scenario's initialization: from the coarse (default-resolution) optimum, from the
#: polar aircraft's trajectory optimum, or chosen by the resolution.
START_CHOICES = ("auto", "coarse", "polar")

FIXED_TIME_MESSAGE = (
    "DP flies the baseline trajectory, so its flight time is fixed and cannot be minimised; "
    "minimum time to climb is posed for TP and DTP"
)
#: (problem, objective) pairs that cannot be posed, with the reason: the one source of the rule.
EXCLUDED_PAIRS = {("DP", "min_time"): FIXED_TIME_MESSAGE}


def posable_problems(objective: str) -> list[str]:
    """The problems (in the order of ``PROBLEMS``) that can be posed for ``objective``."""
    return [p for p in PROBLEMS if (p, objective) not in EXCLUDED_PAIRS]


class Problem(Protocol):
    """What a builder returns (see the module docstring)."""

    model: Any

    def solve(self, progress: Callable[[dict], None] | None = None) -> Any: ...

    def tables(self) -> dict: ...

    def summary(self) -> dict: ...


Builder = Callable[[Any, "RunOptions"], Problem]


@dataclass(frozen=True)
class RunOptions:
    """Resolution of a run; ``None`` leaves the builder's default.

    Attributes
    ----------
    nfe : int or None
        Finite elements per trajectory phase, in :data:`~uav_pyomo.scenarios.resolution.NFE_RANGE`.
    mesh : tuple of int or None
        Wing mesh ``(num_x, num_y)``: chordwise nodes and odd full-span spanwise nodes, as
        OpenAeroStruct counts them, within
        :data:`~uav_pyomo.scenarios.resolution.WING_NUM_X_RANGE` and
        :data:`~uav_pyomo.scenarios.resolution.WING_NUM_Y_RANGE`.
    start : str
        The initialization's start, one of :data:`START_CHOICES` (see
        :class:`uav_pyomo.scenarios.problems.ScenarioOptions`).
    free_design : tuple of str or None
        The design variables DP and DTP free, by family
        (:data:`~uav_pyomo.scenarios.resolution.DESIGN_VARIABLE_FAMILIES`); None: the default
        list (see :class:`uav_pyomo.scenarios.airframe.AirframeOptions`).
    free_design_bounds : mapping of str to (float, float)
        Bounds of free families overriding the configuration's ``design_bounds``.
    components : Components or None
        The airframe components built (tail, trim, sizing pull-up, propulsion model, fixed
        mass; :class:`~uav_pyomo.scenarios.study_description.Components`); None: every
        component of the default airframe.
    objective_spec : ObjectiveSpec or None
        What is optimised over the objective's mission
        (:class:`~uav_pyomo.scenarios.objectives.ObjectiveSpec`); None: the built-in
        objective's own figure of merit.
    """

    nfe: int | None = None
    mesh: tuple[int, int] | None = None
    start: str = "auto"
    free_design: tuple[str, ...] | None = None
    free_design_bounds: tuple[tuple[str, float, float], ...] = ()
    components: Components | None = None
    objective_spec: ObjectiveSpec | None = None

    def __post_init__(self):
        if self.nfe is not None:
            check_nfe(self.nfe)
        if self.mesh is not None:
            object.__setattr__(self, "mesh", check_wing_mesh(self.mesh))
        if self.start not in START_CHOICES:
            raise ConfigError("start", self.start, f"allowed: {', '.join(START_CHOICES)}")
        object.__setattr__(self, "free_design", check_free_design(self.free_design))
        families = self.free_design if self.free_design is not None else DESIGN_VARIABLE_FAMILIES
        object.__setattr__(self, "free_design_bounds", check_design_bounds(self.free_design_bounds, families))
        if self.components is not None:
            from uav_pyomo.scenarios.study_description import Components

            if not isinstance(self.components, Components):
                raise ConfigError("components", self.components, "must be a Components or None")
            # the design list against the components (a wing-only aircraft frees no tail family)
            self.components.airframe_options(free_design=self.free_design,
                                             free_design_bounds=self.free_design_bounds)
        if self.objective_spec is not None:
            from uav_pyomo.scenarios.objectives import ObjectiveSpec

            if not isinstance(self.objective_spec, ObjectiveSpec):
                raise ConfigError("objective_spec", self.objective_spec, "must be an ObjectiveSpec or None")


def canonical_names(problem: str, objective: str) -> tuple[str, str]:
    """``("dtp", "min-energy")`` -> ``("DTP", "min_energy")``, checked against the known names.

    Raises
    ------
    ConfigError
        For an unknown problem or objective, or DP with minimum time (its time is fixed).
    """
    name = str(problem).upper()
    goal = str(objective).replace("-", "_").lower()
    if name not in PROBLEMS:
        raise ConfigError("problem", problem, f"unknown problem; allowed: {', '.join(PROBLEMS)}")
    if goal not in OBJECTIVES:
        raise ConfigError("objective", objective,
                          f"unknown objective; allowed: {', '.join(OBJECTIVES)}")
    if (name, goal) in EXCLUDED_PAIRS:
        raise ConfigError("objective", objective, EXCLUDED_PAIRS[name, goal])
    return name, goal


class ProblemRegistry:
    """Builders by (problem, objective)."""

    def __init__(self) -> None:
        self._builders: dict[tuple[str, str], Builder] = {}

    def register(self, problem: str, objective: str, *, replace: bool = False):
        """Decorator registering ``builder`` for the pair; a second registration needs
        ``replace=True``."""
        key = canonical_names(problem, objective)

        def decorator(builder: Builder) -> Builder:
            if key in self._builders and not replace:
                raise ValueError(f"a builder for {key[0]} {key[1]} is already registered "
                                 f"({self._builders[key].__qualname__}); pass replace=True")
            self._builders[key] = builder
            return builder

        return decorator

    def available(self) -> list[tuple[str, str]]:
        """Registered (problem, objective) pairs, in the order of PROBLEMS and OBJECTIVES."""
        return sorted(self._builders, key=lambda k: (PROBLEMS.index(k[0]), OBJECTIVES.index(k[1])))

    def __contains__(self, key) -> bool:
        try:
            return canonical_names(*key) in self._builders
        except ConfigError:
            return False

    def get(self, problem: str, objective: str) -> Builder:
        """The builder of the pair.

        Raises
        ------
        ConfigError
            Unknown names, DP minimum time, or a pair without a builder (the message lists the
            registered pairs).
        """
        key = canonical_names(problem, objective)
        if key not in self._builders:
            listing = ", ".join(f"{p} {o}" for p, o in self.available()) or "none"
            raise ConfigError("problem/objective", f"{key[0]} {key[1]}",
                              f"no builder registered for this pair; available: {listing}")
        return self._builders[key]


DEFAULT_REGISTRY = ProblemRegistry()


def register_problem(problem: str, objective: str, *, replace: bool = False):
    """Register a builder in the package's registry (decorator); see the module docstring."""
    return DEFAULT_REGISTRY.register(problem, objective, replace=replace)


def default_registry() -> ProblemRegistry:
    """The package's registry, after importing the modules that fill it."""
    for module in SCENARIO_MODULES:
        importlib.import_module(module)
    return DEFAULT_REGISTRY
