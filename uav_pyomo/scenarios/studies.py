"""Trade studies: parameter sweeps and Pareto fronts, each point a full run, on Dask or in-process.

A study is a list of :class:`StudyPoint` (a full configuration, the problem, objective and
resolution, optionally a bound on the climb's duration and the point it starts from). Each point
is one call of :func:`uav_pyomo.scenarios.run.run_problem`; as soon as it ends, its results
folder (the run's files plus ``solution.json``, every variable value, the warm start of its
neighbours) is written under the study folder and one row is written into the study table
``study.csv`` (:func:`record_row`: under a lock file, by a temporary file and ``os.replace``, so
that points finishing at once never corrupt it).

- Keys: a point is keyed by :func:`point_hash` (the hash of its full configuration, problem,
  objective, resolution and duration bound). Running a study again skips every point whose key
  is in ``study.csv`` with a finished outcome (anything but ``interrupted``), so an interrupted
  study resumes where it stopped; a point run twice (a worker that died while writing it, and
  its rescheduled copy) writes the same folder and replaces its own row.
- Sweeps (:class:`SweepAxis`, :func:`sweep_points`): ``key=a:b:n`` (n values from a to b) or
  ``key=v1,v2,...``; the full grid of the axes or their values taken together (``zip``); every
  value is validated against the configuration's domain before anything runs
  (``ConfigError`` naming the key).
- Warm starts (``warm_start=True``): along the first axis, each point starts from the optimum of
  its neighbour on that axis (the other values equal), in two chains growing outward from the
  middle value, so that two workers can follow them at once. The dependent point builds its
  scenario and is initialised from the neighbour's saved solution (:func:`start_from_solution`)
  instead of the polar trajectory; a neighbour that did not reach its optimum starts nothing
  (the point starts from the polar trajectory, and its row says so), and so does a point whose
  initialization from its neighbour fails. Measured (DTP minimum energy, wing 2 x 7, 4
  elements): 80 m started from the 100 m optimum, 14 iterations against 23 on its own; 120 m
  from 100 m fails its trimmed flight, as the 100 m optimum dips to the altitude floor 2 m below
  the start after launch, and the longer climb flown on the same path dips below it (stretched
  to 120 m: 2.4 m), so it starts on its own.
- Pareto fronts (:func:`pareto_study`): minimum climb energy against minimum time to climb, by
  the epsilon constraint: the two single-objective optima are the ends, and between them the
  energy is minimised with the duration bounded above by eps (:class:`BoundedDurationScenario`),
  eps evenly spaced between the ends' durations, each point started from the one with the next
  larger eps (a chain from the minimum-energy end).
- Execution (:func:`execute`): without a Dask client, in dependency order in this process; with
  one, every point is a task (a future; a warm start's neighbour is a dependency), and a worker
  that dies mid-point has its point rescheduled by Dask.

The study table's columns: ``point``, ``point_hash``, the varied keys, ``problem``,
``objective``, ``outcome``, ``optimal``, ``kkt_passed``, ``iterations``, ``objective_value``,
``objective_units``, ``started_from``, ``duration_max_s``, ``objective_spec`` and
``components`` (the point's objective spec in words and its components as JSON, when its
options carry them), the scenario summary's scalar values
(masses, span, largest stress ratio, duration, energy...), the design variables
(``design.<name>_<units>``), the sensitivities of the objective to the varied requirements
(``d_objective_d.<key>``) and the timings (``<stage>_s``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from uav_pyomo.config import ConfigError, UavConfig, config_from_dict, parse_override
from uav_pyomo.results.files import config_hash
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.scenarios.registry import ProblemRegistry, RunOptions, canonical_names, default_registry

STUDY_TABLE = "study.csv"
SOLUTION_FILE = "solution.json"
#: Outcomes after which a point is not run again (an interrupted point is).
FINISHED_OUTCOMES = ("optimal", "not optimal", "failed")
COMBINATIONS = ("grid", "zip")
#: The epsilon bound of a Pareto point (the upper bound of the climb's duration).
DURATION_BOUND_VARIABLE = "climb.duration"
PARETO_OBJECTIVES = ("min_energy", "min_time")
#: ``started_from`` of a point initialised on its own (polar or coarse start, as its options say).
OWN_START = "own initialization"


# ---------------------------------------------------------------------------------- points
@dataclass(frozen=True)
class SweepAxis:
    """One swept configuration key and its values.

    Attributes
    ----------
    key : str
        Dotted configuration key (``uav-pyomo config`` lists them), e.g. ``battery.mass_kg``.
    values : tuple of float
        At least one value, each within the key's domain (checked by :func:`sweep_points`).
    """

    key: str
    values: tuple[float, ...]

    def __post_init__(self):
        if not self.values:
            raise ConfigError(self.key, list(self.values), "empty sweep: give at least one value")

    @classmethod
    def parse(cls, text: str) -> "SweepAxis":
        """``"key=a:b:n"`` (n evenly spaced values from a to b, n >= 1; a == b when n = 1) or
        ``"key=v1,v2,..."``.

        Raises
        ------
        ConfigError
            Naming the key (or ``--vary`` when there is none): no ``=``, a value that is not a
            number, n not a positive integer, an empty list.
        """
        key, sep, spec = text.partition("=")
        key, spec = key.strip(), spec.strip()
        if not sep or not key:
            raise ConfigError("--vary", text, "must be KEY=A:B:N or KEY=V1,V2,...")
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) != 3:
                raise ConfigError(key, spec, "a range is A:B:N (from A to B in N values)")
            low, high = (_number(key, spec, part) for part in parts[:2])
            count = _number(key, spec, parts[2])
            if count != int(count) or count < 1:
                raise ConfigError(key, spec, f"empty range: N = {parts[2]} must be an integer "
                                  ">= 1")
            if count == 1 and low != high:
                raise ConfigError(key, spec, "a range of one value needs A == B")
            return cls(key, tuple(float(v) for v in np.linspace(low, high, int(count))))
        items = [item for item in spec.split(",") if item.strip()]
        if not items:
            raise ConfigError(key, spec, "empty sweep: give at least one value")
        return cls(key, tuple(_number(key, spec, item) for item in items))


def _number(key: str, spec: str, text: str) -> float:
    _, value = parse_override(f"v={text.strip()}")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(key, spec, f"{text.strip()!r} is not a finite number")
    return float(value)


@dataclass(frozen=True)
class StudyPoint:
    """One run of a study.

    Attributes
    ----------
    index : int
        Position in the study (the folder ``point_<index>_<hash>``).
    values : dict
        The varied keys and their values at this point.
    configuration : dict
        The full validated configuration (:meth:`UavConfig.to_dict`).
    problem, objective : str
        Configuration names (``DTP``, ``min_energy``).
    options : RunOptions
    duration_max_s : float or None
        Upper bound of the climb's duration (a Pareto front's epsilon constraint).
    start_from : int or None
        Index of the point whose optimum starts this one (None: its own initialization).
    """

    index: int
    values: Mapping[str, float]
    configuration: Mapping
    problem: str
    objective: str
    options: RunOptions = field(default_factory=RunOptions)
    duration_max_s: float | None = None
    start_from: int | None = None

    @property
    def key(self) -> str:
        """:func:`point_hash` of the point."""
        return point_hash(self.configuration, self.problem, self.objective, self.options,
                          self.duration_max_s)

    @property
    def folder(self) -> str:
        """The point's results folder, relative to the study folder."""
        return f"point_{self.index:03d}_{self.key[:12]}"

    def config(self) -> UavConfig:
        return config_from_dict(self.configuration)


def point_hash(configuration: Mapping, problem: str, objective: str, options: RunOptions,
               duration_max_s: float | None = None) -> str:
    """The key of a study point: sha256 of its full configuration, problem, objective,
    resolution (nfe, mesh, start), airframe components and objective spec (each when given:
    the keys of studies without them are unchanged) and duration bound."""
    run_options = {"nfe": options.nfe, "mesh": options.mesh, "start": options.start}
    if options.components is not None:
        run_options["components"] = dataclasses.asdict(options.components)
    if options.objective_spec is not None:
        run_options["objective_spec"] = options.objective_spec.to_dict()
    return config_hash({"configuration": configuration, "problem": problem,
                        "objective": objective, "duration_max_s": duration_max_s,
                        "run_options": run_options})


def _point_config(base: UavConfig, values: Mapping[str, float], problem: str,
                  objective: str) -> UavConfig:
    """The base configuration with the point's values, validated; an error names the varied
    key it comes from."""
    overrides = {"mission.problem": problem, "mission.objective": objective}
    for key in values:
        if key in overrides:
            raise ConfigError(key, values[key], "set by the study's problem and objective, "
                              "not sweepable")
    try:
        return base.with_overrides({**values, **overrides})
    except ConfigError as err:
        if err.field in values:
            raise
        where = ", ".join(f"{k} = {v:g}" for k, v in values.items())
        raise ConfigError(next(iter(values)), dict(values),
                          f"the point ({where}) is outside the configuration's domain: {err}") \
            from None


def sweep_points(base: UavConfig, problem: str, objective: str, axes: Sequence[SweepAxis],
                 options: RunOptions | None = None, *, combine: str = "grid",
                 warm_start: bool = False) -> list[StudyPoint]:
    """The points of a sweep, every one validated before any runs.

    Parameters
    ----------
    base : UavConfig
        The configuration the swept values override.
    problem, objective : str
        E.g. ``"dtp"``, ``"min-energy"`` (any spelling :func:`canonical_names` accepts).
    axes : sequence of SweepAxis
        Distinct keys.
    options : RunOptions, optional
    combine : {"grid", "zip"}
        ``grid``: every combination of the axes' values (the first axis varies slowest);
        ``zip``: the i-th values of all axes together (an explicit list of points; the axes
        have equal lengths).
    warm_start : bool
        Start each point from its neighbour's optimum along the first axis (see the module
        docstring; a grid only).

    Raises
    ------
    ConfigError
        Naming the key: an unknown key, a value outside its domain, a repeated key, axes of
        unequal lengths for ``zip``, a bad ``combine``.
    """
    name, goal = canonical_names(problem, objective)
    options = options or RunOptions()
    if not axes:
        raise ConfigError("--vary", [], "a sweep needs at least one axis")
    keys = [axis.key for axis in axes]
    for key in keys:
        if keys.count(key) > 1:
            raise ConfigError(key, keys, "swept twice; give each key once")
    if combine not in COMBINATIONS:
        raise ConfigError("combine", combine, f"allowed: {', '.join(COMBINATIONS)}")
    if combine == "zip":
        lengths = {axis.key: len(axis.values) for axis in axes}
        if len(set(lengths.values())) > 1:
            raise ConfigError(keys[-1], lengths, "zip needs axes of equal lengths")
        combinations = list(zip(*(axis.values for axis in axes)))
    else:
        combinations = list(itertools.product(*(axis.values for axis in axes)))
    for axis in axes:  # each value alone first: the error names its key
        for value in axis.values:
            _point_config(base, {axis.key: value}, name, goal)
    points = []
    for index, combination in enumerate(combinations):
        values = dict(zip(keys, combination))
        config = _point_config(base, values, name, goal)
        points.append(StudyPoint(index, values, config.to_dict(), name, goal, options))
    if warm_start:
        if combine != "grid":
            raise ConfigError("combine", combine, "warm starts follow the first axis of a grid")
        points = _chain_along_first_axis(points, axes)
    return points


def _chain_along_first_axis(points: list[StudyPoint], axes: Sequence[SweepAxis]
                            ) -> list[StudyPoint]:
    """Each point starts from its neighbour on the first axis, the chains growing outward from
    the middle value; returned in an order where every start precedes the points it starts."""
    first = axes[0].values
    middle = (len(first) - 1) // 2
    stride = len(points) // len(first)  # the first axis varies slowest
    by_position = {(i, j): points[i * stride + j] for i in range(len(first)) for j in range(stride)}
    ordered = []
    for j in range(stride):
        ordered.append(by_position[(middle, j)])
        for direction in (1, -1):
            i = middle + direction
            while 0 <= i < len(first):
                start = by_position[(i - direction, j)].index
                by_position[(i, j)] = replace(by_position[(i, j)], start_from=start)
                ordered.append(by_position[(i, j)])
                i += direction
    return ordered


# ---------------------------------------------------------------------------- Pareto fronts
class BoundedDurationScenario(Scenario):
    """Minimum climb energy with the climb's duration at most ``duration_max_s`` (an
    epsilon-constraint point of the energy-time front).

    The bound is set after the initialization (whose trimmed flight holds the path and lets the
    duration follow) and before the solve; ``sensitivities.csv`` then reports d energy / d bound
    as the duration's upper-bound multiplier when the bound is active.

    Parameters
    ----------
    config : UavConfig
    problem : str
        ``TP`` or ``DTP`` (DP's duration is fixed by its path).
    options : ScenarioOptions, optional
    duration_max_s : float
        Positive upper bound of the duration (s).
    """

    def __init__(self, config: UavConfig, problem: str, options: ScenarioOptions | None = None,
                 *, duration_max_s: float):
        if not (math.isfinite(duration_max_s) and duration_max_s > 0.0):
            raise ConfigError("duration_max_s", duration_max_s, "must be a positive number of s")
        super().__init__(config, problem, "min_energy", options)
        self.duration_max_s = float(duration_max_s)

    def solve(self, progress=None, options: dict | None = None):
        """:meth:`Scenario.solve` with the duration bounded above by :attr:`duration_max_s`."""
        self.phase.block.duration.setub(self.duration_max_s)
        return super().solve(progress=progress, options=options)

    def summary(self) -> dict:
        return {**super().summary(), "duration_max_s": self.duration_max_s}


def bounded_duration_builder(duration_max_s: float) -> Callable:
    """A registry-style builder ``builder(config, options)`` of :class:`BoundedDurationScenario`
    (the problem is the configuration's ``mission.problem``)."""

    def build(config: UavConfig, options: RunOptions) -> BoundedDurationScenario:
        return BoundedDurationScenario(config, config.mission.problem, ScenarioOptions.from_run_options(options),
                                       duration_max_s=duration_max_s)

    return build


def pareto_ends(base: UavConfig, problem: str, options: RunOptions | None = None
                ) -> list[StudyPoint]:
    """The two ends of the energy-time front: the minimum-energy and the minimum-time optima
    (points 0 and 1)."""
    name, _ = canonical_names(problem, "min_energy")
    if name == "DP":
        raise ConfigError("problem", problem, "DP's climb time is fixed by its path: the "
                          "energy-time front is posed for TP and DTP")
    options = options or RunOptions()
    points = []
    for index, goal in enumerate(PARETO_OBJECTIVES):
        config = _point_config(base, {}, name, goal)
        points.append(StudyPoint(index, {}, config.to_dict(), name, goal, options))
    return points


def pareto_interior(ends: Sequence[StudyPoint], end_rows: Sequence[Mapping],
                    count: int) -> list[StudyPoint]:
    """The front's ``count - 2`` interior points between its solved ends: minimum energy with
    the duration at most eps, eps evenly spaced strictly between the minimum time and the
    minimum-energy climb's duration, from the largest; each starts from the previous one (the
    first from the minimum-energy end).

    Raises
    ------
    ValueError
        If an end is not optimal, or the minimum time is not shorter than the minimum-energy
        climb's duration (no front to trace).
    """
    for end, row in zip(ends, end_rows):
        if row["outcome"] != "optimal":
            raise ValueError(f"the {end.objective} end of the front is {row['outcome']}: "
                             "no front without both optima")
    slow = float(end_rows[0]["duration_s"])
    fast = float(end_rows[1]["duration_s"])
    if not fast < slow:
        raise ValueError(f"minimum time {fast} s is not shorter than the minimum-energy climb's "
                         f"{slow} s: no front to trace")
    energy_end = ends[0]
    points, previous = [], energy_end.index
    for k, eps in enumerate(np.linspace(slow, fast, count)[1:-1]):
        point = replace(energy_end, index=2 + k, duration_max_s=float(eps), start_from=previous)
        points.append(point)
        previous = point.index
    return points


def pareto_study(study_dir: str | Path, base: UavConfig, problem: str, count: int,
                 options: RunOptions | None = None, *, client=None,
                 progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """The energy-time front of the climb in ``count`` points (the ends included), run and
    recorded as a study; returns the front (the study table's rows of these points, by
    duration).

    Raises
    ------
    ConfigError
        ``count`` below 3, DP, or a configuration outside its domain.
    """
    if not isinstance(count, int) or count < 3:
        raise ConfigError("--points", count, "a front needs an integer of at least 3 points "
                          "(its two ends and one between)")
    ends = pareto_ends(base, problem, options)
    end_rows = execute(ends, study_dir, client=client, progress=progress)
    interior = pareto_interior(ends, end_rows, count)
    rows = end_rows + execute(interior, study_dir, client=client, progress=progress)
    front = pd.DataFrame(rows).sort_values("duration_s", ascending=False, ignore_index=True)
    return front


# ------------------------------------------------------------------------------- one point
def start_from_solution(configuration: Mapping, problem: str, objective: str,
                        options: RunOptions, path: str | Path) -> Scenario:
    """A built (not initialised) scenario holding the solution saved in ``path``: the start of
    another scenario of the same problem, objective and resolution
    (``Scenario.initialize(start=...)``, whose stages then run from it).

    Raises
    ------
    ValueError
        If the solution was saved for another model, mesh or grid
        (:func:`~uav_pyomo.scenarios.initialization.load_solution`).
    """
    from uav_pyomo.scenarios.initialization import load_solution

    start = Scenario(config_from_dict(configuration), problem, objective, ScenarioOptions.from_run_options(options))
    load_solution(start.model, path)
    return start


def _builder_of(point: StudyPoint, registry: ProblemRegistry | None) -> Callable:
    if point.duration_max_s is not None:
        return bounded_duration_builder(point.duration_max_s)
    return (registry or default_registry()).get(point.problem, point.objective)


def run_point(point: StudyPoint, study_dir: str | Path, start_row: Mapping | None = None,
              registry: ProblemRegistry | None = None) -> dict:
    """Run one point (unless ``study.csv`` has it finished) and record it: its results folder,
    then its row. Idempotent: a second call rewrites the same folder and row. Returns the row.

    Parameters
    ----------
    point : StudyPoint
    study_dir : path
    start_row : mapping, optional
        The row of the point this one starts from (``point.start_from``); its folder's
        ``solution.json`` starts the initialization when its outcome is optimal.
    registry : ProblemRegistry, optional
        Where the builders are (default: the package's).
    """
    from uav_pyomo.results.files import write_results
    from uav_pyomo.scenarios.initialization import solution_values
    from uav_pyomo.scenarios.run import run_problem

    study_dir = Path(study_dir)
    done = finished_rows(study_dir)
    if point.key in done:
        return done[point.key]
    config = point.config()
    builder = _builder_of(point, registry)
    start, started_from = None, OWN_START
    if start_row is not None and start_row.get("outcome") == "optimal":
        start = start_from_solution(
            json.loads((study_dir / start_row["folder"] / "configuration.json").read_text()),
            point.problem, point.objective, point.options,
            study_dir / start_row["folder"] / SOLUTION_FILE)
        started_from = f"point {start_row['point']}"
    began = time.perf_counter()
    try:
        record = run_problem(builder, config, point.options, label=f"point {point.index}",
                             start=start)
        if start is not None and record.outcome == "failed":
            # the neighbour's optimum did not lead to a trimmed flight: the point's own start
            reason = record.summary["status"].get("message", "").splitlines()[0]
            record = run_problem(builder, config, point.options, label=f"point {point.index}")
            started_from = f"{OWN_START} (the start from point {start_row['point']} failed: " \
                           f"{reason})"
    except ConfigError:
        raise
    except Exception as err:  # a point's own numerical failure is a result, not the study's
        row = _row(point, started_from, outcome="failed",
                   summary={"status": {"message": f"{type(err).__name__}: {err}"},
                            "timings_s": {"total": time.perf_counter() - began}})
        return record_row(study_dir, row)
    content = dict(record.content)
    if record.outcome == "optimal":
        content[SOLUTION_FILE] = solution_values(record.problem.model)
    write_results(study_dir / point.folder, content, overwrite=True)
    row = _row(point, started_from, record.outcome, record.summary, record.sensitivities,
               content.get("design.csv"))
    return record_row(study_dir, row)


def _units_suffix(units: str) -> str:
    text = str(units).strip()
    if not text or text in ("-", "1", "dimensionless"):
        return ""
    return "_" + text.replace("**", "").replace("/", "_per_").replace("*", "_").replace(" ", "")


def _row(point: StudyPoint, started_from: str, outcome: str, summary: Mapping,
         sensitivities: pd.DataFrame | None = None, design: pd.DataFrame | None = None) -> dict:
    status = summary.get("status", {})
    objective = summary.get("objective") or {}
    row: dict[str, object] = {
        "point": point.index, "point_hash": point.key, "folder": point.folder,
        **point.values,
        "problem": point.problem, "objective": point.objective, "outcome": outcome,
        "optimal": outcome == "optimal",
        "kkt_passed": (summary.get("kkt") or {}).get("passed"),
        "iterations": status.get("iterations"),
        "objective_value": objective.get("value"), "objective_units": objective.get("units"),
        "started_from": started_from, "duration_max_s": point.duration_max_s,
        "message": status.get("message", ""),
    }
    options = point.options
    if options.objective_spec is not None:
        row["objective_spec"] = options.objective_spec.describe()
    if options.components is not None:
        row["components"] = json.dumps(dataclasses.asdict(options.components), sort_keys=True)
    for name, value in (summary.get("details") or {}).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool) and name not in row:
            row[name] = value
    if design is not None:
        for entry in design.itertuples(index=False):
            row[f"design.{entry.name}{_units_suffix(entry.units)}"] = entry.value
    if sensitivities is not None:
        by_key = dict(zip(sensitivities["configuration_key"],
                          sensitivities["d_objective_d_parameter"]))
        for key in point.values:
            if key in by_key:  # a requirement the problem reports by its configuration key
                row[f"d_objective_d.{key}"] = by_key[key]
        if point.duration_max_s is not None:
            bound = sensitivities[(sensitivities["name"] == DURATION_BOUND_VARIABLE)
                                  & (sensitivities["kind"] == "upper bound")]
            row["d_objective_d.duration_max_s"] = (float(bound["d_objective_d_parameter"].iloc[0])
                                                   if len(bound) else 0.0)
    timings = summary.get("timings_s") or {}
    initialization = [s for k, s in timings.items() if k.startswith("initialization_")]
    if initialization:  # the stages' sum (summary.json has each stage once)
        row["initialization_s"] = sum(initialization)
    for stage in ("build", "solver_ipopt", "certificate", "reporting", "total"):
        if timings.get(stage) is not None:
            row[f"{stage}_s"] = timings[stage]
    return row


# ------------------------------------------------------------------------------ the table
class _TableLock:
    """An exclusive lock on the study table (``fcntl.flock`` on ``study.csv.lock``), held by one
    process at a time: processes of one machine, or of several sharing a file system that
    supports it."""

    def __init__(self, study_dir: Path) -> None:
        self.path = study_dir / f"{STUDY_TABLE}.lock"

    def __enter__(self) -> "_TableLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle = open(self.path, "a")
        fcntl.flock(self._handle, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc) -> None:
        import fcntl

        fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()


def read_study(study_dir: str | Path) -> pd.DataFrame:
    """The study table (empty if there is none yet)."""
    path = Path(study_dir) / STUDY_TABLE
    return pd.read_csv(path) if path.exists() else pd.DataFrame()


def finished_rows(study_dir: str | Path) -> dict[str, dict]:
    """The rows of finished points (:data:`FINISHED_OUTCOMES`), by point hash."""
    table = read_study(study_dir)
    if table.empty:
        return {}
    finished = table[table["outcome"].isin(FINISHED_OUTCOMES)]
    return {row["point_hash"]: _plain(row) for row in finished.to_dict("records")}


def _plain(row: Mapping) -> dict:
    """A table row with pandas' missing values as None."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}


def record_row(study_dir: str | Path, row: Mapping) -> dict:
    """Write ``row`` into the study table, replacing the row of the same point hash: under the
    table's lock, into a temporary file renamed over the table (a reader sees the old table or
    the new one, never a part). Returns the row."""
    study_dir = Path(study_dir)
    with _TableLock(study_dir):
        table = read_study(study_dir)
        if not table.empty:
            table = table[table["point_hash"] != row["point_hash"]]
        table = pd.concat([table, pd.DataFrame([dict(row)])], ignore_index=True) \
            if not table.empty else pd.DataFrame([dict(row)])
        table = table.sort_values("point", kind="stable", ignore_index=True)
        handle, temporary = tempfile.mkstemp(prefix=f".{STUDY_TABLE}.", dir=study_dir)
        try:
            with os.fdopen(handle, "w") as stream:
                table.to_csv(stream, index=False)
            os.replace(temporary, study_dir / STUDY_TABLE)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
    return dict(row)


# ------------------------------------------------------------------------------ execution
def execute(points: Sequence[StudyPoint], study_dir: str | Path, *, client=None,
            registry: ProblemRegistry | None = None,
            progress: Callable[[str], None] | None = None) -> list[dict]:
    """Run the points (skipping finished ones) and return their rows, in the points' order.

    Without ``client`` the points run one after the other in this process, in the given order
    (every start before the points it starts). With a ``distributed.Client`` each point is a
    task (a start's future is an argument of the point it starts, so Dask runs them in that
    order and hands over its row); ``progress`` receives a line ``done/total done, running,
    failed`` as each task ends.
    """
    study_dir = Path(study_dir)
    study_dir.mkdir(parents=True, exist_ok=True)
    by_index = {point.index: point for point in points}
    for point in points:
        if point.start_from is not None and point.start_from not in by_index:
            done = {row["point"]: row for row in finished_rows(study_dir).values()}
            if point.start_from not in done:
                raise ValueError(f"point {point.index} starts from point {point.start_from}, "
                                 "which is neither in the study nor finished")
    rows: dict[int, dict] = {}
    counts = {"done": 0, "failed": 0}

    def report(row: Mapping, running: int) -> None:
        counts["done"] += 1
        counts["failed"] += row["outcome"] != "optimal"
        if progress is not None:
            progress(f"study: {counts['done']}/{len(points)} done, {running} running, "
                     f"{counts['failed']} not optimal or failed (point {row['point']}: "
                     f"{row['outcome']})")

    if client is None:
        for point in points:
            start_row = None
            if point.start_from is not None:
                start_row = (rows[point.start_from] if point.start_from in rows
                             else _row_of_index(study_dir, point.start_from))
            rows[point.index] = run_point(point, study_dir, start_row, registry)
            report(rows[point.index], 0)
        return [rows[point.index] for point in points]

    from distributed import as_completed

    futures = {}
    for point in points:
        start = None
        if point.start_from is not None:
            start = (futures[point.start_from] if point.start_from in futures
                     else _row_of_index(study_dir, point.start_from))
        futures[point.index] = client.submit(run_point, point, str(study_dir), start, registry,
                                             key=f"study-point-{point.key}", pure=False)
    index_of = {future.key: index for index, future in futures.items()}
    for future in as_completed(list(futures.values())):
        rows[index_of[future.key]] = future.result()
        running = sum(len(tasks) for tasks in client.processing().values())
        report(rows[index_of[future.key]], running)
    return [rows[point.index] for point in points]


def _row_of_index(study_dir: Path, index: int) -> dict | None:
    for row in finished_rows(study_dir).values():
        if row["point"] == index:
            return row
    return None


def sweep(study_dir: str | Path, points: Sequence[StudyPoint], *, client=None,
          registry: ProblemRegistry | None = None,
          progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run a sweep's points (:func:`execute`) and return their rows as a table, in point order."""
    rows = execute(points, study_dir, client=client, registry=registry, progress=progress)
    return pd.DataFrame(rows).sort_values("point", ignore_index=True)


def local_cluster(workers: int | None = None):
    """A ``distributed.LocalCluster`` of ``workers`` processes (default: the number of cores),
    one thread each, and its client; the workers inherit this process's environment (e.g.
    ``PYTHONPATH``)."""
    from distributed import Client, LocalCluster

    workers = workers or os.cpu_count() or 1
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError("--workers", workers, "must be a positive integer")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return cluster, Client(cluster)


# ------------------------------------------------------------------------------ analysis
def finite_difference_check(table: pd.DataFrame, key: str) -> pd.DataFrame:
    """d objective / d ``key`` at each optimal point of a sweep: the adjoint sensitivity
    (``d_objective_d.<key>``) against the finite difference along the sweep (central where
    both neighbours along ``key`` are optimal, with the other varied values equal; one-sided
    at the ends).

    Returns
    -------
    pandas.DataFrame
        ``point``, ``key``, ``value``, ``objective_value``, ``adjoint``, ``finite_difference``,
        ``relative_difference``.
    """
    column = f"d_objective_d.{key}"
    others = [c for c in table.columns
              if c not in (key,) and c in _varied_columns(table) and c != "duration_max_s"]
    rows = []
    groups = table[table["optimal"].astype(bool)].groupby(others, dropna=False) if others \
        else [(None, table[table["optimal"].astype(bool)])]
    for _, line in groups:
        line = line.sort_values(key)
        x = line[key].to_numpy(float)
        y = line["objective_value"].to_numpy(float)
        if len(x) < 2:
            continue
        slopes = np.gradient(y, x)
        for (_, point), slope in zip(line.iterrows(), slopes):
            adjoint = point.get(column)
            adjoint = float(adjoint) if adjoint is not None and pd.notna(adjoint) else math.nan
            rows.append({"point": int(point["point"]), "key": key, "value": float(point[key]),
                         "objective_value": float(point["objective_value"]),
                         "adjoint": adjoint, "finite_difference": float(slope),
                         "relative_difference": abs(adjoint - slope) / max(abs(slope), 1e-300)})
    return pd.DataFrame(rows, columns=["point", "key", "value", "objective_value", "adjoint",
                                       "finite_difference", "relative_difference"])


def front_check(front: pd.DataFrame) -> pd.DataFrame:
    """The energy-time front with d energy / d eps: the duration bound's multiplier
    (``adjoint``, J/s; 0 at the minimum-energy end, where the bound is inactive; not defined at
    the minimum-time end, a minimum-time problem) against the finite difference of the optimal
    energies along the front (central between neighbours, one-sided at the ends).

    Returns
    -------
    pandas.DataFrame
        ``point``, ``objective``, ``duration_max_s``, ``duration_s``, ``energy_J``,
        ``kkt_passed``, ``adjoint``, ``finite_difference``, by decreasing duration.
    """
    ok = front[front["optimal"].astype(bool)].sort_values("duration_s", ascending=False)
    duration = ok["duration_s"].to_numpy(float)
    energy = ok["battery_energy_used_Wh"].to_numpy(float) * 3600.0
    slopes = np.gradient(energy, duration) if len(ok) > 1 else np.full(len(ok), math.nan)
    rows = []
    for (_, point), slope in zip(ok.iterrows(), slopes):
        if point["objective"] == "min_time":
            adjoint = math.nan
        elif pd.isna(point.get("duration_max_s")):
            adjoint = 0.0
        else:
            adjoint = float(point["d_objective_d.duration_max_s"])
        rows.append({"point": int(point["point"]), "objective": point["objective"],
                     "duration_max_s": point.get("duration_max_s"),
                     "duration_s": float(point["duration_s"]),
                     "energy_J": float(point["battery_energy_used_Wh"]) * 3600.0,
                     "kkt_passed": point["kkt_passed"], "adjoint": adjoint,
                     "finite_difference": float(slope)})
    return pd.DataFrame(rows)


def _varied_columns(table: pd.DataFrame) -> list[str]:
    start = list(table.columns).index("folder") + 1
    end = list(table.columns).index("problem")
    return list(table.columns)[start:end]


def study_figures(table: pd.DataFrame, keys: Iterable[str]) -> dict:
    """Each swept key against the objective and the span (``sweep_<key>``)."""
    from matplotlib.figure import Figure

    figures = {}
    optimal = table[table["optimal"].astype(bool)]
    units = optimal["objective_units"].dropna() if "objective_units" in optimal else []
    objective_label = f"objective ({units.iloc[0]})" if len(units) else "objective"
    for key in keys:
        figure = Figure(figsize=(9, 3.6), layout="constrained")
        left, right = figure.subplots(1, 2)
        for axes, column, label in ((left, "objective_value", objective_label),
                                    (right, "wing_span_m", "wing span (m)")):
            if column in optimal:
                line = optimal.sort_values(key)
                axes.plot(line[key], line[column], "o-")
            axes.set_xlabel(key)
            axes.set_ylabel(label)
            axes.grid(True, alpha=0.3)
        figures[f"sweep_{key}"] = figure
    return figures


def front_figure(front: pd.DataFrame, annotate: int = 3):
    """The energy-time front (energy against duration) with the wing span and the total mass
    annotated at ``annotate`` points spread along it."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(6.4, 4.4), layout="constrained")
    axes = figure.subplots()
    ok = front[front["optimal"].astype(bool)].sort_values("duration_s")
    energy_kJ = ok["battery_energy_used_Wh"].to_numpy(float) * 3.6
    axes.plot(ok["duration_s"], energy_kJ, "o-")
    axes.margins(0.12)
    middle_time = 0.5 * (ok["duration_s"].min() + ok["duration_s"].max())
    middle_energy = 0.5 * (energy_kJ.min() + energy_kJ.max()) if len(ok) else 0.0
    for position in np.unique(np.linspace(0, len(ok) - 1, min(annotate, len(ok))).round()):
        point = ok.iloc[int(position)]
        design = [f"span {point['wing_span_m']:.2f} m" if "wing_span_m" in point else "",
                  f"mass {point['total_mass_kg']:.2f} kg" if "total_mass_kg" in point else ""]
        energy = point["battery_energy_used_Wh"] * 3.6
        offset = (10 if point["duration_s"] < middle_time else -80,
                  -30 if energy > middle_energy else 12)
        axes.annotate("\n".join([f"point {int(point['point'])}", *filter(None, design)]),
                      (point["duration_s"], energy), textcoords="offset points",
                      xytext=offset, fontsize=8)
    axes.set_xlabel("time to climb (s)")
    axes.set_ylabel("climb energy (kJ)")
    axes.set_title("minimum energy against minimum time (epsilon constraint)")
    axes.grid(True, alpha=0.3)
    return figure


def write_study_outputs(study_dir: str | Path, figures: Mapping, tables: Mapping) -> None:
    """Write the study's figures (PNG) and tables (CSV) into the study folder, each by a
    temporary file and ``os.replace``."""
    study_dir = Path(study_dir)
    for name, figure in figures.items():
        handle, temporary = tempfile.mkstemp(prefix=f".{name}.", suffix=".png", dir=study_dir)
        os.close(handle)
        figure.savefig(temporary, dpi=120)
        os.replace(temporary, study_dir / f"{name}.png")
    for name, table in tables.items():
        handle, temporary = tempfile.mkstemp(prefix=f".{name}.", suffix=".csv", dir=study_dir)
        with os.fdopen(handle, "w") as stream:
            table.to_csv(stream, index=False)
        os.replace(temporary, study_dir / f"{name}.csv")


def write_sweep_outputs(study_dir: str | Path, table: pd.DataFrame, keys: Sequence[str]) -> None:
    """A sweep's figures (``sweep_<key>.png``) and ``sensitivity_check.csv`` (the adjoint
    sensitivities against the finite differences along each key,
    :func:`finite_difference_check`)."""
    checks = [finite_difference_check(table, key) for key in keys]
    write_study_outputs(study_dir, study_figures(table, keys),
                        {"sensitivity_check": pd.concat(checks, ignore_index=True)})


def write_front_outputs(study_dir: str | Path, front: pd.DataFrame) -> None:
    """A front's figure and table (``pareto_front.png``, ``pareto_front.csv``: :func:`front_check`)."""
    write_study_outputs(study_dir, {"pareto_front": front_figure(front)},
                        {"pareto_front": front_check(front)})
