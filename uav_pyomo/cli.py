"""Command line: ``uav-pyomo run --problem dtp --objective min-energy --out results/dtp``.

Exit codes: 0 the optimum was found (IPOPT optimal termination), 1 it was not (the result files
are still written, from IPOPT's final iterate, and ``summary.json`` says so; when a problem cannot
even be started, e.g. an initialization stage fails, the message names the stage and nothing is
written), 2 bad input (a clear message naming the field on standard error; nothing is written).

Each run writes one results folder, atomically (:func:`uav_pyomo.results.files.write_results`):

- ``summary.json``: status, objective with units, KKT residuals, timings, package versions,
  configuration hash, the problem's own summary under ``details``;
- ``configuration.json``: the full validated configuration of the run;
- the problem's tables (``<name>.csv``) and figures (``<name>.png``);
- ``ipopt_history.csv`` and ``convergence.png``; ``kkt_certificate.csv`` and ``kkt_worst.csv``;
- ``sensitivities.csv`` when the run is optimal: d objective / d requirement for the problem's
  ``requirements()`` (if it has that method) and for every active variable bound;
- ``constraint_violations.csv`` when the run is not optimal.

With ``--compare`` the problems DP, TP and DTP are solved for the objective (DP is left out for
minimum time, its time being fixed), each in its own subfolder ``dp/``, ``tp/``, ``dtp/`` of the
one results folder, with ``comparison.csv`` and ``comparison.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence

import pyomo.environ as pyo

from uav_pyomo.config import OBJECTIVES, PROBLEMS, ConfigError, load_config, parse_override
from uav_pyomo.results.files import check_target, run_summary, write_results
from uav_pyomo.results.plots import convergence_figure
from uav_pyomo.results.sensitivity import sensitivity_table
from uav_pyomo.results.tables import (
    comparison_table,
    history_table,
    kkt_tables,
    markdown_table,
    objective_units,
)
from uav_pyomo.scenarios.initialization import InitializationError
from uav_pyomo.scenarios.registry import (
    ProblemRegistry,
    START_CHOICES,
    RunOptions,
    canonical_names,
    default_registry,
)
from uav_pyomo.solver import constraint_violations, kkt_certificate

EXIT_OPTIMAL, EXIT_NOT_OPTIMAL, EXIT_BAD_INPUT = 0, 1, 2

PROBLEM_CHOICES = tuple(p.lower() for p in PROBLEMS)
OBJECTIVE_CHOICES = tuple(o.replace("_", "-") for o in OBJECTIVES)
MISSION_KEYS = {"mission.problem": "--problem", "mission.objective": "--objective"}
#: Files the command line writes in every results folder besides the problem's own.
RESERVED_FILES = (
    "summary.json", "configuration.json", "ipopt_history.csv", "convergence.png",
    "kkt_certificate.csv", "kkt_worst.csv", "sensitivities.csv", "constraint_violations.csv",
)


class BadInput(Exception):
    """Bad command-line input: the message names the argument or configuration field."""


class NotSolved(Exception):
    """The problem could not be posed or started (e.g. an initialization stage failed): exit 1."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uav-pyomo",
        description="Coupled design and trajectory optimization of a small electric UAV.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser(
        "run", help="solve a problem and write its results folder",
        description="Solve DP (design), TP (trajectory) or DTP (both) for an objective and write "
        "tables, figures and a summary. Exit code 0 optimal, 1 not optimal, 2 bad input.",
    )
    run.add_argument("--problem", required=True, choices=PROBLEM_CHOICES,
                     help="dp: design, baseline trajectory; tp: trajectory, baseline aircraft; "
                     "dtp: both free")
    run.add_argument("--objective", required=True, choices=OBJECTIVE_CHOICES,
                     help="min-energy (climb), min-time (climb; not dp), max-range (cruise)")
    run.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    run.add_argument("--config", metavar="DATA_DIR",
                     help="folder with baseline.toml, propulsion.toml, materials.toml, "
                     "mission.toml (default: the repository's data/)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                     help="override one configuration value, e.g. --set battery.mass_kg=1.4 "
                     "(repeatable)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing results folder")
    run.add_argument("--nfe", type=int, help="finite elements per trajectory phase")
    run.add_argument("--mesh", type=int, nargs=2, metavar=("NX", "NY"),
                     help="wing mesh: chordwise nodes and (odd) full-span spanwise nodes")
    run.add_argument("--start", choices=START_CHOICES, default="auto",
                     help="initialization's start: coarse (the same problem solved first at the "
                     "default mesh and grid), polar (the polar aircraft's trajectory optimum), "
                     "auto (default: coarse when the wing mesh is finer than the default)")
    run.add_argument("--compare", action="store_true",
                     help="solve DP, TP and DTP for the objective and write a comparison table")
    run.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")
    return parser


def _overrides(texts: Sequence[str]) -> dict:
    overrides = {}
    for text in texts:
        path, value = parse_override(text)
        if path in MISSION_KEYS:
            raise ConfigError(path, value, f"set by the command line option {MISSION_KEYS[path]}")
        overrides[path] = value
    return overrides


class _Progress:
    """Prints one line per IPOPT iteration."""

    def __init__(self, label: str, units: str, stream) -> None:
        self._stream = stream
        units_note = f" [{units}]" if units else ""
        print(f"{label}: iter  objective{units_note:<14} inf_pr    inf_du    lg(mu)",
              file=stream)
        self._indent = " " * len(label)

    def __call__(self, row: dict) -> None:
        mu = row["barrier_parameter"]
        lg_mu = math.log10(mu) if mu > 0 else float("-inf")
        mark = "r" if row["restoration_phase"] else " "
        print(f"{self._indent}  {row['iteration']:4d}{mark} {row['objective']: .10e}  "
              f"{row['primal_infeasibility']:.2e}  {row['dual_infeasibility']:.2e}  {lg_mu:5.1f}",
              file=self._stream, flush=True)


def _solve_one(builder, config, options: RunOptions, label: str, quiet: bool, stream):
    """Build, solve and report one problem: (file content, summary, sensitivity table or None)."""
    start = time.perf_counter()
    try:
        problem = builder(config, options)
    except ConfigError as err:
        raise BadInput(f"{label}: {err}") from None
    except InitializationError as err:  # not optimal, and nothing to write
        raise NotSolved(f"{label}: {err}") from None
    build_time = time.perf_counter() - start
    model = problem.model
    f_units = objective_units(model)
    progress = None if quiet else _Progress(label, f_units, stream)
    results = problem.solve(progress=progress)
    optimal = bool(pyo.check_optimal_termination(results))

    report_start = time.perf_counter()
    if not results.solution_loaded:
        # Report the final iterate (tables, KKT residuals, violations) rather than the start.
        for var, value in results.final_point.items():
            var.set_value(value, skip_validation=True)
    certificate = kkt_certificate(model, results)
    kkt_residuals, kkt_worst = kkt_tables(certificate)
    history = history_table(results, f_units)
    content: dict[str, object] = {f"{name}.csv": table for name, table in problem.tables().items()}
    figures = getattr(problem, "figures", None)
    if figures is not None:
        content.update({f"{name}.png": figure for name, figure in figures().items()})
    clash = sorted(set(content) & set(RESERVED_FILES))
    if clash:
        raise ValueError(f"{label}: the problem's tables or figures {clash} would replace files "
                         "the command line writes itself; rename them")
    content.update({
        "ipopt_history.csv": history,
        "convergence.png": convergence_figure(history),
        "kkt_certificate.csv": kkt_residuals,
        "kkt_worst.csv": kkt_worst,
    })
    if optimal:
        requirements = getattr(problem, "requirements", None)
        parameters = requirements() if requirements is not None else []
        content["sensitivities.csv"] = sensitivity_table(model, results, parameters)
    else:
        content["constraint_violations.csv"] = constraint_violations(model, top=50, tol=1e-8)
    timings = {"build": build_time, "report": time.perf_counter() - report_start,
               "total": time.perf_counter() - start}
    summary = run_summary(model, results, configuration=config.to_dict(), timings=timings,
                          kkt=certificate, details=problem.summary())
    # The resolution is not part of the configuration (nor of its hash): record it too.
    summary["run_options"] = {"nfe": options.nfe, "mesh": options.mesh, "start": options.start}
    content["summary.json"] = summary
    content["configuration.json"] = config.to_dict()
    return content, summary, content.get("sensitivities.csv")


def _print_summary(summary: dict, label: str, sensitivities, stream) -> None:
    objective = summary["objective"] or {}
    status = summary["status"]
    kkt = summary.get("kkt", {})
    timings = summary["timings_s"]
    lines = [
        ("problem", label),
        ("status", "optimal" if status["optimal"]
         else f"NOT optimal: {status['termination_condition']} ({status['message']})"),
        ("objective", "not evaluable" if objective.get("value") is None
         else f"{objective['value']:.10g} {objective['units']}".strip()),
        ("iterations", status["iterations"]),
        ("KKT certificate", "passed" if kkt.get("passed") else "FAILED"),
        ("wall time", f"{timings['total']:.3g} s (build {timings['build']:.3g} s, IPOPT "
                      f"{timings.get('solver_ipopt', float('nan')):.3g} s)"),
    ]
    if sensitivities is not None:
        for row in sensitivities.head(3).itertuples(index=False):
            what = row.name if row.kind == "requirement" else f"{row.name} ({row.kind})"
            lines.append((f"d objective / d {what}",
                          f"{row.d_objective_d_parameter:.4g} {row.sensitivity_units}".strip()))
    width = max(len(key) for key, _ in lines)
    for key, value in lines:
        print(f"  {key:<{width}}  {value}", file=stream)


def _run(args, registry: ProblemRegistry, stream) -> int:
    try:
        options = RunOptions(nfe=args.nfe, mesh=tuple(args.mesh) if args.mesh else None,
                             start=args.start)
        problem, objective = canonical_names(args.problem, args.objective)
        if args.compare:
            problems = [p for p in PROBLEMS if (p, objective) != ("DP", "min_time")]
        else:
            problems = [problem]
        builders = {p: registry.get(p, objective) for p in problems}
        overrides = _overrides(args.overrides)
        configs = {
            p: load_config(args.config, overrides={**overrides, "mission.problem": p,
                                                   "mission.objective": objective})
            for p in problems
        }
        target = check_target(args.out, args.overwrite)
    except ConfigError as err:
        field = {"nfe": "--nfe", "mesh": "--mesh"}.get(err.field.split(".")[0], err.field)
        raise BadInput(f"{field}: {err}" if field != err.field else str(err)) from None
    except (FileNotFoundError, FileExistsError) as err:
        raise BadInput(str(err)) from None
    except ValueError as err:  # unreadable TOML: the message names the file
        raise BadInput(str(err)) from None

    content: dict[str, object] = {}
    summaries = {}
    for p in problems:
        label = f"{p} {objective}"
        run_content, summary, sensitivities = _solve_one(
            builders[p], configs[p], options, label, args.quiet, stream)
        summaries[p] = summary
        prefix = f"{p.lower()}/" if args.compare else ""
        content.update({prefix + name: item for name, item in run_content.items()})
        _print_summary(summary, label, sensitivities, stream)
    if args.compare:
        table = comparison_table(summaries)
        content["comparison.csv"] = table
        content["comparison.md"] = markdown_table(table)
        print(markdown_table(table), file=stream)
    try:
        written = write_results(target, content, overwrite=args.overwrite)
    except FileExistsError as err:  # created by someone else while solving
        raise BadInput(str(err)) from None
    print(f"  results written to {written}", file=stream)
    all_optimal = all(s["status"]["optimal"] for s in summaries.values())
    return EXIT_OPTIMAL if all_optimal else EXIT_NOT_OPTIMAL


def main(argv: Sequence[str] | None = None, registry: ProblemRegistry | None = None) -> int:
    """Entry point of the ``uav-pyomo`` console script; returns the exit code.

    ``registry`` replaces the package's problem registry (for tests and extensions).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse has printed the usage and the error
        return int(exit_.code) if exit_.code is not None else EXIT_OPTIMAL
    try:
        return _run(args, registry if registry is not None else default_registry(), sys.stdout)
    except BadInput as err:
        print(f"uav-pyomo: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NotSolved as err:
        print(f"uav-pyomo: not solved: {err}", file=sys.stderr)
        return EXIT_NOT_OPTIMAL


if __name__ == "__main__":
    sys.exit(main())
