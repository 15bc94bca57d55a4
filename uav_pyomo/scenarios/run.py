"""The run pipeline: build -> initialize -> solve -> certify -> report, for any registered problem.

:func:`run_problem` is the one function the command line, the per-objective scripts, trade
studies and tests call; it returns a :class:`RunRecord` (the results folder's content, its
summary and the outcome) and writes nothing itself, so that the caller decides where the folder
goes (:func:`uav_pyomo.results.files.write_results`). Each stage can also be called alone:

- build: the registered builder (``builder(config, options)``; a :class:`Scenario` declares its
  components and solves nothing);
- initialize: :func:`initialize` (a coarse start, when the options ask for one, is composed
  here: the default resolution is built, initialised and solved, then passed in as the start);
- solve: ``problem.solve(progress=...)``;
- certify: :func:`uav_pyomo.solver.kkt_certificate`;
- report: :func:`report` (tables, figures, history, certificate, sensitivities, summary).

Outcomes (:attr:`RunRecord.outcome`): ``optimal``; ``not optimal`` (IPOPT ended elsewhere: the
content is built from its final iterate and flagged); ``failed`` (a stage before the solve
failed: the content is the summary naming the stage, its message and the timings so far);
``interrupted`` (a signal stopped the run, :class:`InterruptGuard`: after the solve's current
iteration, the content is built from that iterate, with no certificate; before the solve, as for
``failed``).
"""

from __future__ import annotations

import functools
import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import pyomo.environ as pyo

from uav_pyomo.results.files import (
    GENERATOR,
    SUMMARY_FORMAT_VERSION,
    config_hash,
    package_versions,
)
from uav_pyomo.scenarios.initialization import InitializationError, StageLog, stage_timing_key
from uav_pyomo.scenarios.mission import MissionScenario
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.scenarios.registry import RunOptions
from uav_pyomo.solver.interruption import ipopt_running, stop_when

#: Files every results folder of a run holds besides the problem's own tables and figures.
RESERVED_FILES = (
    "summary.json", "configuration.json", "ipopt_history.csv", "convergence.png",
    "kkt_certificate.csv", "kkt_worst.csv", "sensitivities.csv", "constraint_violations.csv",
)
OUTCOMES = ("optimal", "not optimal", "failed", "interrupted")


class RunInterrupted(BaseException):
    """A signal stopped the run outside IPOPT's iterations (a ``BaseException``, like
    ``KeyboardInterrupt``, so that no ``except Exception`` swallows it)."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


class InterruptGuard:
    """Context in which SIGINT and SIGTERM stop a run cleanly.

    The first signal asks every IPOPT solve to stop at the end of its current iteration
    (:func:`uav_pyomo.solver.stop_when`; an exception inside IPOPT's callbacks would corrupt the
    iteration instead) or, outside IPOPT, raises :class:`RunInterrupted` at once. A second
    signal ends the process at once, without a traceback, with exit code 128 + signal number;
    a staging folder it may leave is removed by the next run into the same parent folder.
    Outside the main thread (e.g. a Dask worker's task) no handler is installed.

    Attributes
    ----------
    signum : int or None
        The first signal received.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, stream=None) -> None:
        self.signum: int | None = None
        self._stream = stream if stream is not None else sys.stderr
        self._previous: dict = {}
        self._stop = None

    @property
    def exit_code(self) -> int | None:
        """128 + the signal number, as a shell reports a process ended by it."""
        return None if self.signum is None else 128 + self.signum

    def _handle(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.signum is not None:
            print(f"uav-pyomo: {name} again: aborted", file=self._stream, flush=True)
            os._exit(128 + signum)
        self.signum = signum
        where = "at the end of the current IPOPT iteration" if ipopt_running() else "now"
        print(f"uav-pyomo: {name} received: stopping {where} and writing what there is "
              f"(send it again to abort at once)", file=self._stream, flush=True)
        if not ipopt_running():
            raise RunInterrupted(signum)

    def __enter__(self) -> "InterruptGuard":
        import threading

        if threading.current_thread() is threading.main_thread():
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        self._stop = stop_when(lambda: self.signum is not None)
        self._stop.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.__exit__(*exc)
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


def solve_coarse(scenario: Scenario, log: StageLog | None = None) -> Scenario:
    """The scenario's problem and objective at the default mesh and grid, built, initialised and
    solved to optimality (the start of a finer scenario).

    Raises
    ------
    InitializationError
        Stage ``coarse solve``, if one of the coarse scenario's stages fails or IPOPT does not
        reach its optimum.
    """
    try:
        coarse = Scenario(scenario.config, scenario.problem, scenario.objective,
                          scenario.options.coarse())
        coarse.initialize(log=None if log is None else lambda stage, s: log(f"coarse {stage}", s))
    except InitializationError as err:  # one of the coarse scenario's own stages
        raise InitializationError("coarse solve", str(err)) from err
    results = coarse.solve()
    if not pyo.check_optimal_termination(results):
        raise InitializationError("coarse solve", f"IPOPT ended with "
                                  f"{results.solver.termination_condition} at the default resolution")
    return coarse


def initialize(scenario: Scenario, start: Scenario | None = None,
               log: StageLog | None = None) -> dict:
    """Initialise a built scenario: from ``start`` if given, else from the coarse optimum when
    its options ask for it (:meth:`ScenarioOptions.starts_from_coarse`, stage ``coarse solve``),
    else from the polar trajectory. Returns the stages' seconds (also in ``scenario.timings``)."""
    coarse_seconds = None
    if start is None and scenario.options.starts_from_coarse():
        began = time.perf_counter()
        start = solve_coarse(scenario, log)
        coarse_seconds = time.perf_counter() - began
        if log is not None:
            log("coarse solve", coarse_seconds)
    timings = scenario.initialize(start=start, log=log)
    if coarse_seconds is not None:
        timings[stage_timing_key("coarse solve")] = coarse_seconds
        timings["initialization"] += coarse_seconds
        scenario.timings.update(timings)
    return timings


def prepare(config, problem: str, objective: str, options: ScenarioOptions | None = None,
            start: Scenario | None = None, log: StageLog | None = None) -> Scenario:
    """A scenario built and initialised, ready to solve (:func:`initialize`)."""
    scenario = Scenario(config, problem, objective, options)
    initialize(scenario, start=start, log=log)
    return scenario


@dataclass
class RunRecord:
    """What one run produced.

    Attributes
    ----------
    label : str
        E.g. ``"DTP min_energy"``.
    outcome : str
        One of :data:`OUTCOMES`.
    summary : dict
        The content of ``summary.json``.
    content : dict
        Results-folder content (file name -> object) for
        :func:`uav_pyomo.results.files.write_results`.
    problem : object or None
        The built problem (None if the build failed).
    sensitivities : pandas.DataFrame or None
        d objective / d requirement, for an optimal run.
    signum : int or None
        The signal that interrupted the run.
    """

    label: str
    outcome: str
    summary: dict
    content: dict = field(default_factory=dict)
    problem: object = None
    sensitivities: object = None
    signum: int | None = None


def _run_options(problem, options: RunOptions) -> dict:
    """The options as used: an initialised scenario's resolved ones, else the given (non-None)
    ones (a scenario that failed to initialise may not know where it started)."""
    if isinstance(problem, Scenario) and problem.initialized:
        from uav_pyomo.scenarios.reporting import scenario_run_options

        return scenario_run_options(problem)
    return {key: value for key, value in (("nfe", options.nfe), ("mesh", options.mesh),
                                          ("start", options.start)) if value is not None}


def _base_summary(config, options: RunOptions, outcome: str, timings: Mapping[str, float],
                  message: str = "", stage: str | None = None, problem=None) -> dict:
    return {
        "generator": GENERATOR,
        "format_version": SUMMARY_FORMAT_VERSION,
        "status": {"optimal": False, "outcome": outcome, "stage": stage, "message": message},
        "objective": None,
        "timings_s": dict(timings),
        "package_versions": package_versions(),
        "configuration_hash": config_hash(config.to_dict()),
        "run_options": _run_options(problem, options),
    }


def _stopped_before_solve(label, config, options, outcome, stage, message, timings, problem,
                          signum=None) -> RunRecord:
    summary = _base_summary(config, options, outcome, timings, message, stage, problem)
    if signum is not None:
        summary["status"]["signal"] = signal.Signals(signum).name
    return RunRecord(label, outcome, summary, {"summary.json": summary,
                                               "configuration.json": config.to_dict()},
                     problem, signum=signum)


def report(problem, results, config, options: RunOptions, timings: dict, *, certify: bool = True,
           ) -> tuple[dict, dict, object]:
    """The results folder's content of a solved (or stopped) problem at its current point:
    ``(content, summary, sensitivities)``; the certificate and sensitivities only with
    ``certify`` (and sensitivities only at an optimum). The figures (the problem's and
    ``convergence.png``) are the entry ``figures``, drawn when the folder is written
    (:class:`uav_pyomo.results.files.DrawnWhenWritten`): the summary comes first."""
    from uav_pyomo.results.files import DrawnWhenWritten, run_summary
    from uav_pyomo.results.sensitivity import sensitivity_table
    from uav_pyomo.results.tables import history_table, kkt_tables, objective_units
    from uav_pyomo.solver import constraint_violations, kkt_certificate

    model = problem.model
    optimal = bool(pyo.check_optimal_termination(results))
    began = time.perf_counter()
    certificate = kkt_certificate(model, results) if certify else None
    if certify:
        timings["certificate"] = time.perf_counter() - began
    report_began = time.perf_counter()
    history = history_table(results, objective_units(model))
    content: dict[str, object] = {f"{name}.csv": table for name, table in problem.tables().items()}
    _check_reserved(content)
    content["ipopt_history.csv"] = history
    content["figures"] = DrawnWhenWritten(lambda: _figures(problem, history))
    if certificate is not None:
        content["kkt_certificate.csv"], content["kkt_worst.csv"] = kkt_tables(certificate)
    sensitivities = None
    if optimal and certify:
        requirements = getattr(problem, "requirements", None)
        parameters = requirements() if requirements is not None else []
        sensitivities = sensitivity_table(model, results, parameters)
        content["sensitivities.csv"] = sensitivities
    elif not optimal:
        content["constraint_violations.csv"] = constraint_violations(model, top=50, tol=1e-8)
    timings["reporting"] = time.perf_counter() - report_began
    summary = run_summary(model, results, configuration=config.to_dict(), timings=timings,
                          kkt=certificate, run_options=_run_options(problem, options),
                          details=problem.summary())
    content["summary.json"] = summary
    content["configuration.json"] = config.to_dict()
    return content, summary, sensitivities


def _check_reserved(content) -> None:
    """Refuse a problem's table or figure that would replace a file the run writes itself."""
    clash = sorted(set(content) & set(RESERVED_FILES))
    if clash:
        raise ValueError(f"the problem's tables or figures {clash} would replace files "
                         "the run writes itself; rename them")


def _figures(problem, history) -> dict:
    """The problem's figures and the convergence figure, as results-folder content."""
    from uav_pyomo.results.plots import convergence_figure
    from uav_pyomo.scenarios.reporting import figure_title

    figures = getattr(problem, "figures", None)
    content = {f"{name}.png": figure for name, figure in (figures() if figures else {}).items()}
    _check_reserved(content)
    content["convergence.png"] = convergence_figure(
        history, figure_title(problem, "IPOPT convergence") if isinstance(problem, Scenario)
        else "IPOPT convergence")
    return content


def _model_frozen_for_the_run(run: Callable) -> Callable:
    """``run`` (which freezes its model's objects, :func:`gc.freeze`, once built and once
    initialised) followed by :func:`gc.unfreeze` however it ends.

    The model and its converted NLP (about 600,000 Python objects for the main job) live for the
    whole run; the cyclic garbage collector scanned all of them again at every full collection:
    the main job 24.6 -> 23.4 CPU s (benchmarks/TUNING.md). Frozen, they are left out of the
    collections; unfrozen at the end, they are collected as before once the caller drops them
    (a trade study runs many problems in one process). Objects frozen by the caller before the
    run are unfrozen with them.
    """
    @functools.wraps(run)
    def frozen_for_the_run(*args, **kwargs):
        try:
            return run(*args, **kwargs)
        finally:
            gc.unfreeze()

    return frozen_for_the_run


@_model_frozen_for_the_run
def run_problem(builder: Callable, config, options: RunOptions | None = None, *,
                label: str = "", progress: Callable[[dict], None] | None = None,
                log: StageLog | None = None, guard: InterruptGuard | None = None,
                start: Scenario | None = None) -> RunRecord:
    """Build, initialise, solve, certify and report one problem.

    Parameters
    ----------
    builder : callable
        ``builder(config, options) -> problem`` (:mod:`uav_pyomo.scenarios.registry`).
    config : UavConfig
    options : RunOptions, optional
    label : str
        Names the run in messages and the record.
    progress : callable, optional
        Called after every IPOPT iteration of the final solve (a dict per iteration).
    log : callable, optional
        ``log(stage, seconds)`` as each stage ends (build, initialization stages, solve, ...).
    guard : InterruptGuard, optional
        The guard whose signal marks the run ``interrupted``.
    start : Scenario, optional
        A solved scenario of the same problem and objective that starts the initialization
        (:meth:`Scenario.initialize`; e.g. a trade study's neighbouring point). Only for
        builders that return a :class:`Scenario`.

    Raises
    ------
    uav_pyomo.config.ConfigError
        If the builder rejects the configuration or the options (bad input: nothing to record).
    """
    options = options or RunOptions()
    timings: dict[str, float] = {}
    began = time.perf_counter()

    def signalled() -> int | None:
        return None if guard is None else guard.signum

    def ended(stage: str, since: float) -> None:
        timings[stage] = time.perf_counter() - since
        if log is not None:
            log(stage, timings[stage])

    problem = None
    stage = "build"
    try:
        problem = builder(config, options)
        ended("build", began)
        gc.freeze()
        stage = "initialization"
        if start is not None and not isinstance(problem, Scenario):
            raise TypeError(f"{label}: start= needs a builder returning a Scenario, "
                            f"not {type(problem).__name__}")
        if isinstance(problem, (Scenario, MissionScenario)):
            from uav_pyomo.scenarios.reporting import scenario_stage_times

            if isinstance(problem, Scenario):
                initialize(problem, start=start, log=log)
            else:
                problem.initialize(log=log)
            timings.update({k: v for k, v in scenario_stage_times(problem).items() if k != "build"})
        elif hasattr(problem, "initialize"):
            started = time.perf_counter()
            problem.initialize()
            ended("initialization", started)
        gc.freeze()
    except InitializationError as err:
        timings["total"] = time.perf_counter() - began
        if signalled() is not None:  # a stage's IPOPT solve was asked to stop
            return _stopped_before_solve(label, config, options, "interrupted", err.stage,
                                         str(err), timings, problem, signalled())
        return _stopped_before_solve(label, config, options, "failed", err.stage, str(err),
                                     timings, problem)
    except RunInterrupted as interrupt:
        timings["total"] = time.perf_counter() - began
        return _stopped_before_solve(label, config, options, "interrupted", stage,
                                     str(interrupt), timings, problem, interrupt.signum)

    started = time.perf_counter()
    results = problem.solve(progress=progress)
    if log is not None:  # the solve's own stages are in its results (run_summary splits them)
        log("solve", time.perf_counter() - started)
    optimal = bool(pyo.check_optimal_termination(results))
    if not results.solution_loaded:
        # Report the final iterate (tables, KKT residuals, violations) rather than the start.
        for var, value in results.final_point.items():
            var.set_value(value, skip_validation=True)
    interrupted = signalled()
    try:
        content, summary, sensitivities = report(problem, results, config, options, timings,
                                                 certify=interrupted is None)
    except RunInterrupted as interrupt:  # while reporting: keep what the solve left
        from uav_pyomo.results.tables import history_table

        timings["total"] = time.perf_counter() - began
        record = _stopped_before_solve(label, config, options, "interrupted", "report",
                                       str(interrupt), timings, problem, interrupt.signum)
        record.content["ipopt_history.csv"] = history_table(results)
        return record
    timings["total"] = time.perf_counter() - began
    summary["timings_s"]["total"] = timings["total"]
    outcome = ("interrupted" if interrupted is not None
               else "optimal" if optimal else "not optimal")
    summary["status"]["outcome"] = outcome
    if interrupted is not None:
        summary["status"]["signal"] = signal.Signals(interrupted).name
    return RunRecord(label, outcome, summary, content, problem, sensitivities, interrupted)


def run(config, problem: str, objective: str, options: RunOptions | None = None,
        **keywords) -> RunRecord:
    """:func:`run_problem` for a problem of the package's registry, e.g.
    ``run(load_config(), "DTP", "min_energy")``."""
    from uav_pyomo.scenarios.registry import canonical_names, default_registry

    name, goal = canonical_names(problem, objective)
    builder = default_registry().get(name, goal)
    return run_problem(builder, config, options, label=keywords.pop("label", f"{name} {goal}"),
                       **keywords)
