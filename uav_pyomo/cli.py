"""Command line: ``uav-pyomo run --problem dtp --objective min-energy --out results/dtp``, or the
same from a study description, ``uav-pyomo run --study dtp_min_energy --out results/dtp`` (a
shipped name or a TOML file; :mod:`uav_pyomo.scenarios.study_description`). The airframe's
components (``--no-tail``, ``--no-trim``, ``--no-sizing``, ``--propulsion``, ``--thrust-range``,
``--thrust-efficiency``, ``--fixed-mass``) and the figure of merit (``--minimize``,
``--maximize``: :meth:`uav_pyomo.scenarios.objectives.ObjectiveSpec.from_text`) are options of
``run`` and ``sweep`` (the components of ``pareto`` too).

This module parses arguments and prints; the work is the run pipeline's
(:func:`uav_pyomo.scenarios.run.run_problem`).

Exit codes:

- 0: the optimum was found (IPOPT optimal termination); the results folder is written;
- 1: it was not: IPOPT ended elsewhere (the folder is written from its final iterate and
  ``summary.json`` flags it) or a stage before the solve failed (the folder holds
  ``summary.json`` naming the stage, its message and the timings, and ``configuration.json``);
- 2: bad input, found before anything is built (a message naming the field and its allowed
  range on standard error; nothing is written): options, configuration values, an output folder
  that cannot be written, is another run's (locked), or may not be replaced, a run whose memory
  estimate exceeds the machine's available memory (``--force`` runs it anyway);
- 130 / 143: interrupted by SIGINT (Ctrl-C) / SIGTERM: IPOPT stops at the end of its current
  iteration and the folder is written from that iterate, flagged ``interrupted`` (no
  certificate); a second signal aborts at once.

Each run writes one results folder, atomically (:func:`uav_pyomo.results.files.write_results`):

- ``summary.json``: status, objective with units, KKT residuals, timings, package versions,
  configuration hash, the problem's own summary under ``details``;
- ``configuration.json``: the full validated configuration of the run;
- the problem's tables (``<name>.csv``) and figures (``<name>.png``);
- ``ipopt_history.csv`` and ``convergence.png``; ``kkt_certificate.csv`` and ``kkt_worst.csv``;
- ``sensitivities.csv`` when the run is optimal: d objective / d requirement for the problem's
  ``requirements()`` (if it has that method) and for every active variable bound;
- ``constraint_violations.csv`` when the run is not optimal;
- ``uav_pyomo_manifest.json``: the list of files written (``--overwrite`` replaces only a folder
  holding nothing else).

With ``--compare`` the problems DP, TP and DTP are solved for the objective (DP is left out for
minimum time, its time being fixed), each in its own subfolder ``dp/``, ``tp/``, ``dtp/`` of the
one results folder, with ``comparison.csv`` and ``comparison.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence

from uav_pyomo import __version__
from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.config import OBJECTIVES, PROBLEMS, ConfigError, load_config, parse_override
from uav_pyomo.scenarios.registry import START_CHOICES, RunOptions, canonical_names, posable_problems
from uav_pyomo.scenarios.resolution import (DEFAULT_FREE_DESIGN, DESIGN_VARIABLE_FAMILIES, NFE_RANGE, WING_NUM_X_RANGE,
                                            WING_NUM_Y_RANGE)

EXIT_OPTIMAL, EXIT_NOT_OPTIMAL, EXIT_BAD_INPUT = 0, 1, 2

PROBLEM_CHOICES = tuple(p.lower() for p in PROBLEMS)
OBJECTIVE_CHOICES = tuple(o.replace("_", "-") for o in OBJECTIVES)
MISSION_KEYS = {"mission.problem": "--problem", "mission.objective": "--objective"}


#: The flag of each airframe component field (and of the thrust-control model's fields).
COMPONENT_FLAGS = {"tail": "--no-tail", "trim": "--no-trim", "sizing": "--no-sizing",
                   "propulsion": "--propulsion", "fixed_mass_kg": "--fixed-mass",
                   "thrust_min_N": "--thrust-range", "thrust_max_N": "--thrust-range",
                   "efficiency": "--thrust-efficiency"}
PROPULSION_CHOICES = ("electric", "thrust-control")


class BadInput(Exception):
    """Bad command-line input: the message names the argument or configuration field."""


def _add_component_arguments(parser: argparse.ArgumentParser) -> None:
    """The airframe components' options (``AirframeOptions``' tail, trim, sizing, propulsion,
    fixed mass); each left out keeps the default airframe's (or a study description's) value."""
    from uav_pyomo.dae.performance import ThrustControlPropulsion

    thrust = ThrustControlPropulsion()
    group = parser.add_argument_group(
        "airframe components", "default: every component of the baseline airframe (with --study: "
        "the description's); the README's 'Components' section says what each leaves out")
    group.add_argument("--no-tail", dest="tail", action="store_const", const=False,
                       help="a wing-only aircraft: no horizontal tail, tail spar, trim or static "
                       "margin (the tail design variables cannot be freed)")
    group.add_argument("--no-trim", dest="trim", action="store_const", const=False,
                       help="build the tail but fly it at its configured incidence, the pitching "
                       "moment not balanced (a study simplification)")
    group.add_argument("--no-sizing", dest="sizing", action="store_const", const=False,
                       help="no n-g sizing pull-up: stresses limited at the flown conditions only")
    group.add_argument("--propulsion", choices=PROPULSION_CHOICES,
                       help="electric (default): the battery, ESC, motor and propeller chain; "
                       "thrust-control: thrust is the control, battery power thrust x speed / "
                       "efficiency, no battery model")
    group.add_argument("--thrust-range", type=float, nargs=2, metavar=("MIN_N", "MAX_N"),
                       help="thrust bounds (N) of --propulsion thrust-control, MIN < MAX, MAX > 0, "
                       f"in [-1e4, 1e4] (default: {thrust.thrust_min_N:g} {thrust.thrust_max_N:g})")
    group.add_argument("--thrust-efficiency", type=float, metavar="ETA",
                       help="overall efficiency of --propulsion thrust-control, in (0, 1] "
                       f"(default: {thrust.efficiency:g})")
    group.add_argument("--fixed-mass", type=float, metavar="KG", dest="fixed_mass_kg",
                       help="the dynamics and the sizing pull-up fly this mass, in (0, 1000) kg "
                       "(default: the computed total mass)")


def _add_objective_arguments(parser: argparse.ArgumentParser) -> None:
    """``--minimize`` / ``--maximize``: the figure of merit over the objective's mission."""
    from uav_pyomo.scenarios.objectives import FINAL_QUANTITIES

    quantities = ", ".join(FINAL_QUANTITIES)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--minimize", metavar="SPEC",
                       help="what is minimised over the objective's mission (default: its own "
                       "figure of merit): energy=W_E,time=W_T, the weighted sum W_E E / E_ref + "
                       "W_T t / t_ref (a weight left out is 0; add energy_ref_J=..., time_ref_s=... "
                       "to change E_ref = 1e4 J, t_ref = 60 s), or a quantity at the phase's end: "
                       f"{quantities}")
    group.add_argument("--maximize", metavar="QUANTITY",
                       help=f"maximise a quantity at the phase's end: {quantities}")


def _objective_spec(args):
    """The :class:`~uav_pyomo.scenarios.objectives.ObjectiveSpec` of ``--minimize`` /
    ``--maximize``, or None when neither is given."""
    from uav_pyomo.scenarios.objectives import ObjectiveSpec

    for flag, text, sense in (("--minimize", args.minimize, "minimize"),
                              ("--maximize", args.maximize, "maximize")):
        if text is not None:
            try:
                return ObjectiveSpec.from_text(text, sense)
            except ConfigError as err:
                raise BadInput(f"{flag}: {err}") from None
    return None


def _components(args, base=None):
    """The airframe components the component options choose over ``base`` (a
    :class:`~uav_pyomo.scenarios.study_description.Components`, a study's; None: the default
    airframe's), or ``base`` when none is given. A bad value or combination raises
    :class:`BadInput` naming the option (the options given, when one of them clashes with the
    description's value)."""
    from uav_pyomo.dae.performance import ThrustControlPropulsion
    from uav_pyomo.scenarios.study_description import Components

    given = {name: getattr(args, name) for name in ("tail", "trim", "sizing", "fixed_mass_kg")
             if getattr(args, name) is not None}
    if args.propulsion is not None:
        given["propulsion"] = args.propulsion.replace("-", "_")
    thrust = {}
    if args.thrust_range is not None:
        thrust["thrust_min_N"], thrust["thrust_max_N"] = args.thrust_range
    if args.thrust_efficiency is not None:
        thrust["efficiency"] = args.thrust_efficiency
    if not given and not thrust:
        return base
    base = base if base is not None else Components()
    flags = sorted({COMPONENT_FLAGS[name] for name in (*given, *thrust)})
    if thrust and given.get("propulsion", base.propulsion) != "thrust_control":
        raise BadInput(f"{', '.join(sorted({COMPONENT_FLAGS[name] for name in thrust}))}: only with "
                       "--propulsion thrust-control (the electric chain's data are configuration "
                       "keys: `uav-pyomo config`)")
    try:
        if thrust:
            given["thrust_control"] = ThrustControlPropulsion(
                **{**dataclasses.asdict(base.thrust_control), **thrust})
        return dataclasses.replace(base, **given)
    except DomainError as err:  # ConfigError too: a field of Components or its thrust model
        flag = COMPONENT_FLAGS.get(err.field.removeprefix("components."))
        raise BadInput(f"{flag if flag in flags else ', '.join(flags)}: {err}") from None


def _add_run_arguments(run: argparse.ArgumentParser, *, script: str | None = None) -> None:
    """The ``run`` options; a per-objective ``script`` makes --problem and --out optional."""
    if script is None:
        run.add_argument("--problem", choices=PROBLEM_CHOICES,
                         help="dp: design, baseline trajectory; tp: trajectory, baseline "
                         "aircraft; dtp: both free (required without --study)")
        run.add_argument("--objective", choices=OBJECTIVE_CHOICES,
                         help="min-energy (climb), min-time (climb; not dp), max-range (cruise), "
                         "min-energy-level (level leg) (required without --study)")
        run.add_argument("--study", metavar="FILE_OR_NAME",
                         help="a study description (TOML) stating problem, objective, resolution, "
                         "free design, components and overrides: a file or a shipped name "
                         f"({', '.join(_shipped_study_names())}); --nfe, --mesh, --start and "
                         "--set given with it override its values")
        run.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    else:
        run.add_argument("--problem", choices=PROBLEM_CHOICES,
                         help="solve this problem only (default: DP, TP and DTP compared)")
        run.add_argument("--out", metavar="DIR", default=f"results/{script.replace('-', '_')}",
                         help="results folder to create (default: %(default)s)")
    run.add_argument("--config", metavar="DATA_DIR",
                     help="folder with baseline.toml, propulsion.toml, materials.toml, "
                     "mission.toml (default: the data shipped with the package)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                     help="override one configuration value, e.g. --set battery.mass_kg=1.4 "
                     "(repeatable; `uav-pyomo config` lists the keys and their ranges)")
    run.add_argument("--overwrite", action="store_true",
                     help="replace an existing results folder, if it is empty or holds only "
                     "what uav-pyomo wrote there")
    run.add_argument("--nfe", type=int,
                     help=f"finite elements per trajectory phase, in [{NFE_RANGE[0]}, "
                     f"{NFE_RANGE[1]}] (default: 8 on the climb, 10 on the cruise)")
    run.add_argument("--mesh", type=int, nargs=2, metavar=("NX", "NY"),
                     help=f"wing mesh: chordwise nodes in [{WING_NUM_X_RANGE[0]}, "
                     f"{WING_NUM_X_RANGE[1]}] and odd full-span spanwise nodes in "
                     f"[{WING_NUM_Y_RANGE[0]}, {WING_NUM_Y_RANGE[1]}] (default: 3 11)")
    run.add_argument("--start", choices=START_CHOICES, default=None if script is None else "auto",
                     help="initialization's start: coarse (the same problem solved first at the "
                     "default mesh and grid), polar (the polar aircraft's trajectory optimum), "
                     "auto (default: coarse when the wing mesh is finer than the default)")
    run.add_argument("--free-design", nargs="+", metavar="NAME",
                     help="the design variables DP and DTP free (default: "
                     f"{' '.join(DEFAULT_FREE_DESIGN)}); any of {', '.join(DESIGN_VARIABLE_FAMILIES)}")
    if script is None:
        run.add_argument("--compare", action="store_true",
                         help="solve DP, TP and DTP for the objective and write a comparison "
                         "table")
    _add_objective_arguments(run)
    _add_component_arguments(run)
    run.add_argument("--force", action="store_true",
                     help="run even when the memory estimate exceeds the available memory")
    noise = run.add_mutually_exclusive_group()
    noise.add_argument("--quiet", action="store_true",
                       help="print the summary only (no stage or iteration lines)")
    noise.add_argument("--verbose", action="store_true",
                       help="also print every timing of the summary")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uav-pyomo",
        description="Coupled design and trajectory optimization of a small electric UAV.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser(
        "run", help="solve a problem and write its results folder",
        description="Solve DP (design), TP (trajectory) or DTP (both) for an objective and write "
        "tables, figures and a summary. Exit code 0 optimal, 1 not optimal or failed (folder "
        "written and flagged), 2 bad input (nothing written), 130/143 interrupted.",
    )
    _add_run_arguments(run)
    config = commands.add_parser(
        "config", help="list every configuration key with its units, value and allowed range",
        description="List the configuration keys (for --set) with units, the value the data "
        "give (after --set overrides) and the allowed range.")
    config.add_argument("--config", metavar="DATA_DIR", help="data folder (default: shipped data)")
    config.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        dest="overrides", help="override a value first (repeatable)")
    _add_study_parsers(commands)
    return parser


def _overrides(texts: Sequence[str]) -> dict:
    overrides = {}
    for text in texts:
        path, value = parse_override(text)
        if path in MISSION_KEYS:
            raise ConfigError(path, value, f"set by the command line option {MISSION_KEYS[path]}")
        overrides[path] = value
    return overrides


class _Printer:
    """Progress lines: one per stage as it ends and one per IPOPT iteration."""

    def __init__(self, stream, quiet: bool, verbose: bool) -> None:
        self.stream, self.quiet, self.verbose = stream, quiet, verbose
        self.label = ""
        self._header_done = False

    def line(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def start(self, label: str) -> None:
        self.label = label
        self._header_done = False

    def stage(self, name: str, seconds: float) -> None:
        if self.quiet:
            return
        self.line(f"{self.label}: {name:<24} {seconds:8.2f} s")

    def iteration(self, row: dict) -> None:
        if self.quiet:
            return
        if not self._header_done:
            self.line(f"{self.label}: iter  objective          inf_pr    inf_du    lg(mu)")
            self._header_done = True
        mu = row["barrier_parameter"]
        lg_mu = math.log10(mu) if mu > 0 else float("-inf")
        mark = "r" if row["restoration_phase"] else " "
        indent = " " * len(self.label)
        self.line(f"{indent}  {row['iteration']:4d}{mark} {row['objective']: .10e}  "
                  f"{row['primal_infeasibility']:.2e}  {row['dual_infeasibility']:.2e}  "
                  f"{lg_mu:5.1f}")


def _print_summary(record, printer: _Printer) -> None:
    summary = record.summary
    status = summary["status"]
    objective = summary.get("objective") or {}
    timings = summary.get("timings_s", {})
    if record.outcome == "optimal":
        state = "optimal"
    elif record.outcome == "not optimal":
        state = f"NOT optimal: {status.get('description') or status['termination_condition']}"
    elif record.outcome == "failed":
        state = f"FAILED in stage '{status['stage']}': {status['message']}"
    else:
        state = f"INTERRUPTED ({status.get('signal')}) in stage '{status.get('stage') or 'solve'}'"
    lines = [("problem", record.label), ("status", state)]
    if record.outcome in ("optimal", "not optimal") or objective.get("value") is not None:
        lines.append(("objective", "not evaluable" if objective.get("value") is None
                      else f"{objective['value']:.10g} {objective['units']}".strip()))
    if "iterations" in status:
        lines.append(("iterations", status["iterations"]))
    if "kkt" in summary:
        lines.append(("KKT certificate", "passed" if summary["kkt"].get("passed") else "FAILED"))
    lines.append(("wall time", f"{timings.get('total', float('nan')):.3g} s (build "
                               f"{timings.get('build', float('nan')):.3g} s, IPOPT "
                               f"{timings.get('solver_ipopt', float('nan')):.3g} s)"))
    if printer.verbose:
        lines.extend((f"  {key}", f"{value:.3g} s") for key, value in timings.items()
                     if isinstance(value, float))
    if record.sensitivities is not None:
        for row in record.sensitivities.head(3).itertuples(index=False):
            what = row.name if row.kind == "requirement" else f"{row.name} ({row.kind})"
            lines.append((f"d objective / d {what}",
                          f"{row.d_objective_d_parameter:.4g} {row.sensitivity_units}".strip()))
    width = max(len(key) for key, _ in lines)
    for key, value in lines:
        printer.line(f"  {key:<{width}}  {value}")


def _resource_check(scenario_options, objective: str, force: bool, printer: _Printer) -> None:
    from uav_pyomo.scenarios.resolution import available_memory_GB

    estimate = scenario_options.estimate(objective)
    available = available_memory_GB()
    if not printer.quiet:
        printer.line(f"uav-pyomo: {estimate.text()}"
                     + (f" ({available:.3g} GB available)" if available is not None else ""))
    if available is not None and estimate.memory_GB > available and not force:
        raise BadInput(f"--mesh/--nfe: {estimate.text()}, more than the {available:.3g} GB "
                       "available; choose a coarser mesh or grid, or pass --force to try anyway")


def _prepare(args) -> tuple[list, dict, dict, RunOptions, object, str]:
    """Everything checked before a build: (problems, builders, configs, run options, scenario
    options, objective)."""
    from uav_pyomo.scenarios.problems import ScenarioOptions
    from uav_pyomo.scenarios.registry import default_registry

    resolution = RunOptions(nfe=args.nfe, mesh=tuple(args.mesh) if args.mesh else None,
                            start=args.start or "auto", free_design=args.free_design)
    spec = _objective_spec(args)
    if args.study is not None:
        return _prepare_study(args, resolution, spec)
    options = _with_components(resolution, _components(args), spec)
    problem, objective = canonical_names(args.problem, args.objective)
    if args.compare:
        problems = posable_problems(objective)
    else:
        problems = [problem]
    registry = args.registry if args.registry is not None else default_registry()
    builders = {p: registry.get(p, objective) for p in problems}
    overrides = _overrides(args.overrides)
    configs = {
        p: load_config(args.config, overrides={**overrides, "mission.problem": p,
                                               "mission.objective": objective})
        for p in problems
    }
    return problems, builders, configs, options, ScenarioOptions.from_run_options(options), objective


def _with_components(options: RunOptions, components, spec) -> RunOptions:
    """``options`` carrying the airframe components and the objective spec; a design list that
    frees what the components do not build raises :class:`BadInput`."""
    try:
        return dataclasses.replace(options, components=components, objective_spec=spec)
    except ConfigError as err:
        raise BadInput(f"--free-design, --no-tail: {err}") from None


def _shipped_study_names() -> list[str]:
    from uav_pyomo.studies import shipped_studies

    return list(shipped_studies())


def _prepare_study(args, flags: RunOptions, spec) -> tuple[list, dict, dict, RunOptions, object, str]:
    """:func:`_prepare` for ``--study`` (``flags``: the checked resolution options, ``spec``
    the objective spec of ``--minimize`` / ``--maximize``; those given and the component
    options override the study's)."""
    from uav_pyomo.scenarios.study_description import load_study

    try:
        study = load_study(args.study).with_resolution(nfe=flags.nfe, wing_mesh=flags.mesh,
                                                       start=args.start)
    except ConfigError as err:
        raise BadInput(f"--study {args.study}: {err}") from None
    study = _study_with_choices(args, study, spec)
    config = study.config(load_config(args.config), _overrides(args.overrides))
    p = study.problem
    return ([p], {p: study.builder()}, {p: config}, study.run_options(), study.scenario_options(),
            study.objective)


def _study_with_choices(args, study, spec):
    """``study`` with the components the component options choose over its own and ``spec``
    (when given) as its objective spec; a clash with the description raises :class:`BadInput`
    naming the options and the description's key."""
    components = _components(args, study.components)
    try:
        return dataclasses.replace(study, components=components,
                                   objective_spec=spec if spec is not None else study.objective_spec)
    except ConfigError as err:
        given = [flag for flag, value in (("--minimize/--maximize", spec),
                                          ("the component options", components is not study.components))
                 if value]
        raise BadInput(f"{', '.join(given)} with --study {args.study}: {err}") from None


def _check_run_arguments(parser: argparse.ArgumentParser, args) -> None:
    """``run`` and ``sweep`` need --problem and --objective, or --study without them (nor
    ``run``'s --free-design and --compare): argparse's exit 2."""
    chosen = {"--problem": args.problem, "--objective": args.objective}
    if args.command == "run":
        chosen.update({"--free-design": args.free_design, "--compare": args.compare or None})
    if args.study is None:
        missing = [flag for flag in ("--problem", "--objective") if chosen[flag] is None]
        if missing:
            parser.error(f"the following arguments are required: {', '.join(missing)} (or --study)")
        return
    given = [flag for flag, value in chosen.items() if value is not None]
    if given:
        parser.error(f"{', '.join(given)}: not with --study (the study description states it)")


def _run(args, stream) -> int:
    from uav_pyomo.results.files import ResultsFolderError, ResultsLock, check_target, write_results
    from uav_pyomo.scenarios.run import InterruptGuard, run_problem

    printer = _Printer(stream, args.quiet, args.verbose)
    try:
        problems, builders, configs, options, scenario_options, objective = _prepare(args)
        _resource_check(scenario_options, objective, args.force, printer)
        target = check_target(args.out, args.overwrite)
        lock = ResultsLock(target)
    except ConfigError as err:
        field = {"nfe": "--nfe", "mesh": "--mesh", "free_design": "--free-design"}.get(err.field.split(".")[0], err.field)
        raise BadInput(f"{field}: {err}" if field != err.field else str(err)) from None
    except (ResultsFolderError, FileNotFoundError) as err:
        raise BadInput(str(err)) from None
    except ValueError as err:  # unreadable TOML: the message names the file
        raise BadInput(str(err)) from None

    with lock, InterruptGuard() as guard:
        content: dict[str, object] = {}
        records = {}
        for p in problems:
            label = f"{p} {objective}"
            printer.start(label)
            try:
                record = run_problem(builders[p], configs[p], options, label=label,
                                     progress=printer.iteration, log=printer.stage, guard=guard)
            except ConfigError as err:  # the builder rejected its input: nothing written
                raise BadInput(f"{label}: {err}") from None
            records[p] = record
            prefix = f"{p.lower()}/" if args.compare else ""
            content.update({prefix + name: item for name, item in record.content.items()})
            _print_summary(record, printer)
            if record.outcome == "interrupted":
                break
        if args.compare and len(records) == len(problems) and all(
                r.outcome in ("optimal", "not optimal") for r in records.values()):
            from uav_pyomo.results.tables import comparison_table, markdown_table

            table = comparison_table({p: r.summary for p, r in records.items()})
            content["comparison.csv"] = table
            content["comparison.md"] = markdown_table(table)
            printer.line(markdown_table(table))
        written = write_results(target, content, overwrite=args.overwrite)
        printer.line(f"  results written to {written}")
    if guard.signum is not None:
        return guard.exit_code
    return EXIT_OPTIMAL if all(r.outcome == "optimal" for r in records.values()) \
        else EXIT_NOT_OPTIMAL


def _config_listing(args, stream) -> int:
    from uav_pyomo.config import describe_fields

    try:
        config = load_config(args.config, overrides=_overrides(args.overrides))
    except (ConfigError, FileNotFoundError, ValueError) as err:
        raise BadInput(str(err)) from None
    rows = describe_fields(config)
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    header = ("key", "units", "value")
    widths = [max(w, len(h)) for w, h in zip(widths, header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)) + "  allowed", file=stream)
    for key, unit, value, allowed in rows:
        print(f"{key.ljust(widths[0])}  {unit.ljust(widths[1])}  {value.ljust(widths[2])}  "
              f"{allowed}", file=stream)
    return EXIT_OPTIMAL


def _dispatch(args, stream) -> int:
    try:
        if args.command == "config":
            return _config_listing(args, stream)
        if args.command in STUDY_COMMANDS:
            return _study(args, stream)
        return _run(args, stream)
    except BadInput as err:
        print(f"uav-pyomo: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # before the guard was installed, or after it was removed
        print("uav-pyomo: interrupted", file=sys.stderr)
        return 130
    except BaseException as err:
        from uav_pyomo.scenarios.run import RunInterrupted

        if isinstance(err, RunInterrupted):  # while writing: nothing was left behind
            print(f"uav-pyomo: {err}; no results folder written", file=sys.stderr)
            return 128 + err.signum
        raise


STUDY_COMMANDS = ("sweep", "pareto")


def _add_study_options(parser: argparse.ArgumentParser) -> None:
    """Options a sweep and a front share: data, resolution, output and execution."""
    parser.add_argument("--out", required=True, metavar="STUDY_DIR",
                        help="study folder (created; an existing one is resumed: points "
                        "already finished in its study.csv are not run again)")
    parser.add_argument("--config", metavar="DATA_DIR",
                        help="data folder (default: the data shipped with the package)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        dest="overrides", help="override a configuration value at every point "
                        "(repeatable)")
    parser.add_argument("--nfe", type=int, help="finite elements of the phase, as for `run`")
    parser.add_argument("--mesh", type=int, nargs=2, metavar=("NX", "NY"),
                        help="wing mesh, as for `run`")
    parser.add_argument("--start", choices=START_CHOICES,
                        help="initialization's start of points that no neighbour starts "
                        "(default: auto, or the study description's)")
    _add_component_arguments(parser)
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N",
                       help="start a local Dask cluster of N worker processes, one thread each "
                       "(default: the number of cores); 0 runs the points in this process")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    parser.add_argument("--quiet", action="store_true", help="print the summary only")


def _add_study_parsers(commands) -> None:
    sweep = commands.add_parser(
        "sweep", help="solve a problem over a grid or a list of configuration values",
        description="Each point is a full run (its results folder under STUDY_DIR and a row of "
        "STUDY_DIR/study.csv as soon as it ends). Exit code 0 every point optimal, 1 some not, "
        "2 bad input (nothing run).")
    sweep.add_argument("--problem", choices=PROBLEM_CHOICES, help="required without --study")
    sweep.add_argument("--objective", choices=OBJECTIVE_CHOICES, help="required without --study")
    sweep.add_argument("--study", metavar="FILE_OR_NAME",
                       help="sweep a study description (as `run --study`; not one with a "
                       "[level_leg] table or ncp other than 3): its problem, objective, "
                       "resolution, free design, components and overrides at every point")
    _add_objective_arguments(sweep)
    sweep.add_argument("--vary", action="append", required=True, metavar="KEY=SPEC",
                       help="a swept key: KEY=A:B:N (N values from A to B) or KEY=V1,V2,... "
                       "(repeatable)")
    sweep.add_argument("--combine", choices=("grid", "zip"), default="grid",
                       help="grid: every combination of the axes; zip: the i-th values of all "
                       "axes together (a list of points)")
    sweep.add_argument("--warm-start", action="store_true",
                       help="start each point from its neighbour's optimum along the first "
                       "axis (chains outward from its middle value)")
    _add_study_options(sweep)
    pareto = commands.add_parser(
        "pareto", help="the front between minimum climb energy and minimum time to climb",
        description="Epsilon constraint: the two single-objective optima, and between them the "
        "minimum energy with the climb's duration bounded, each point started from its "
        "neighbour's optimum.")
    pareto.add_argument("--problem", choices=("tp", "dtp"), default="dtp")
    pareto.add_argument("--objectives", nargs=2, required=True, metavar=("F1", "F2"),
                        help="the two objectives: min-energy min-time")
    pareto.add_argument("--points", type=int, default=5,
                        help="points on the front, its two ends included (at least 3)")
    _add_study_options(pareto)


def _study_inputs(args):
    """Everything a study needs, checked before any solve: (points or None, base configuration,
    options); bad input raises :class:`BadInput`."""
    from uav_pyomo.scenarios import studies

    try:
        resolution = RunOptions(nfe=args.nfe, mesh=tuple(args.mesh) if args.mesh else None,
                                start=args.start or "auto")
        spec = _objective_spec(args) if args.command == "sweep" else None
        if args.command == "sweep" and args.study is not None:
            problem, objective, base, options = _swept_study(args, spec)
        else:
            problem = args.problem
            objective = args.objective if args.command == "sweep" else None  # a front poses its own
            base = load_config(args.config, overrides=_overrides(args.overrides))
            options = _with_components(resolution, _components(args), spec)
        if args.workers is not None and args.workers < 0:
            raise ConfigError("--workers", args.workers, "must be 0 (this process) or more")
        if args.command == "sweep":
            axes = [studies.SweepAxis.parse(text) for text in args.vary]
            points = studies.sweep_points(base, problem, objective, axes, options,
                                          combine=args.combine, warm_start=args.warm_start)
        else:
            goals = sorted(g.replace("-", "_") for g in args.objectives)
            if goals != sorted(studies.PARETO_OBJECTIVES):
                raise ConfigError("--objectives", args.objectives,
                                  "the front is posed between min-energy and min-time")
            if args.points < 3:
                raise ConfigError("--points", args.points, "at least 3 (the two ends and one "
                                  "point between)")
            studies.pareto_ends(base, args.problem, options)  # validates the problem
            points = None
    except ConfigError as err:
        raise BadInput(str(err)) from None
    except (FileNotFoundError, ValueError) as err:
        raise BadInput(str(err)) from None
    from pathlib import Path

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise BadInput(f"--out: {args.out} exists and is not a folder")
    return points, base, options


def _swept_study(args, spec):
    """(problem, objective, base configuration, run options) of ``sweep --study``: the
    description's, with the resolution, component and objective options given over its own.

    Raises
    ------
    BadInput
        For a bad description, or one a sweep point cannot carry (a level leg, ``ncp`` other
        than 3: a point's :class:`RunOptions` has neither).
    """
    from uav_pyomo.scenarios.study_description import load_study

    try:
        study = load_study(args.study).with_resolution(
            nfe=args.nfe, wing_mesh=tuple(args.mesh) if args.mesh else None, start=args.start)
    except ConfigError as err:
        raise BadInput(f"--study {args.study}: {err}") from None
    study = _study_with_choices(args, study, spec)
    if study.level_leg is not None or study.resolution.ncp != 3:
        raise BadInput(f"--study {args.study}: a sweep point carries the resolution's nfe, mesh "
                       "and start, the free design, the components and the objective spec only; "
                       "this description also sets "
                       + ("a [level_leg] table" if study.level_leg is not None
                          else f"resolution.ncp = {study.resolution.ncp}"))
    options = dataclasses.replace(study.run_options(), components=study.components,
                                  objective_spec=study.objective_spec)
    base = study.config(load_config(args.config), _overrides(args.overrides))
    return study.problem, study.objective, base, options


def _study_client(args):
    """(cluster or None, client or None) for the study's execution."""
    if args.workers == 0:
        return None, None
    try:
        import distributed  # noqa: F401  (an optional dependency)
    except ImportError:
        raise BadInput("--workers/--scheduler: Dask is not installed; pip install "
                       "'uav_pyomo[studies]', or run the points in this process with "
                       "--workers 0") from None
    if args.scheduler is not None:
        from distributed import Client

        return None, Client(args.scheduler)
    from uav_pyomo.scenarios.studies import local_cluster

    return local_cluster(args.workers)


def _study(args, stream) -> int:
    from uav_pyomo.scenarios import studies

    points, base, options = _study_inputs(args)
    printer = _Printer(stream, args.quiet, False)
    progress = None if args.quiet else printer.line
    cluster, client = _study_client(args)
    try:
        if client is not None and not args.quiet:
            printer.line(f"uav-pyomo: Dask scheduler {client.scheduler.address}, "
                         f"{len(client.scheduler_info()['workers'])} workers")
        if args.command == "sweep":
            table = studies.sweep(args.out, points, client=client, registry=args.registry,
                                  progress=progress)
            keys = list(points[0].values)
            studies.write_sweep_outputs(args.out, table, keys)
            shown = ["point", *keys, "outcome", "objective_value", "iterations"]
        else:
            table = studies.pareto_study(args.out, base, args.problem, args.points, options,
                                         client=client, progress=progress)
            studies.write_front_outputs(args.out, table)
            shown = ["point", "objective", "duration_max_s", "duration_s",
                     "battery_energy_used_Wh", "outcome", "kkt_passed", "iterations"]
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    printer.line(table[[c for c in shown if c in table]].to_string(index=False))
    printer.line(f"  study written to {args.out}")
    return EXIT_OPTIMAL if bool(table["optimal"].astype(bool).all()) else EXIT_NOT_OPTIMAL


def main(argv: Sequence[str] | None = None, registry=None) -> int:
    """Entry point of the ``uav-pyomo`` console script; returns the exit code.

    ``registry`` replaces the package's problem registry (for tests and extensions).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command in ("run", "sweep"):
            _check_run_arguments(parser, args)
    except SystemExit as exit_:  # argparse has printed the usage, the error or the version
        return int(exit_.code) if exit_.code is not None else EXIT_OPTIMAL
    args.registry = registry
    return _guard_pipe(lambda: _dispatch(args, sys.stdout))


def _guard_pipe(function) -> int:
    """Run ``function``; a reader that closed our standard output (``| head``) ends the printing,
    not the run's exit code."""
    try:
        return function()
    except BrokenPipeError:
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OPTIMAL


def objective_script(objective: str, argv: Sequence[str] | None = None, registry=None) -> int:
    """``python -m uav_pyomo.scenarios.<objective>``: ``uav-pyomo run --objective <objective>``
    with DP, TP and DTP compared unless ``--problem`` names one, and ``--out`` defaulting to
    ``results/<objective>``. Every option form of ``run`` is accepted (``--out=DIR`` too)."""
    parser = argparse.ArgumentParser(
        prog=f"python -m uav_pyomo.scenarios.{objective.replace('-', '_')}",
        description=f"{objective}: DP, TP and DTP compared (or --problem alone); options as "
        "`uav-pyomo run`.", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    _add_run_arguments(parser, script=objective)
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exit_:
        return int(exit_.code) if exit_.code is not None else EXIT_OPTIMAL
    args.command, args.objective, args.registry, args.study = "run", objective, registry, None
    args.compare = args.problem is None
    if args.compare:
        args.problem = "dtp"
    return _guard_pipe(lambda: _dispatch(args, sys.stdout))


if __name__ == "__main__":
    sys.exit(main())
