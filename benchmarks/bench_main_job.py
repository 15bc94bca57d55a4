"""README's main job, command to written folder, split into where its CPU and wall time go.

The main job is ``uav-pyomo run --problem dtp --objective min-energy --out DIR --overwrite``
(DTP minimum-energy climb on the default data). Two measurements:

1. **The command** in a fresh process (``--repeat`` times): wall time, and CPU time (user +
   system) of the child.
2. **The split**, in this process: the imports the run needs (``RUN_MODULES``) timed on their
   own, then the command through :func:`uav_pyomo.cli.main` with the functions of ``SEGMENTS``
   wrapped to add up their CPU (``time.process_time``) and wall seconds. Each row is inclusive,
   indented under the row that holds it (the ``nlp`` stage holds the NLP's conversion and
   derivatives, ``IPOPT`` its callbacks); ``IPOPT without callbacks`` is IPOPT's own share
   (factorizations, backsolves, its convergence checks), over every solve of the run.

Usage: ``python benchmarks/bench_main_job.py [--repeat 1] [--out DIR] [--skip-command]``.
Run on an otherwise idle machine and state its load (printed from ``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from contextlib import contextmanager

#: The command line's arguments of the main job (README, "Install, run, test").
MAIN_JOB = ("run", "--problem", "dtp", "--objective", "min-energy", "--overwrite")
#: Modules the run imports, lazily, on its way (their import is a segment of its own here).
RUN_MODULES = ("uav_pyomo.cli", "uav_pyomo.scenarios.run", "uav_pyomo.scenarios.registry",
               "uav_pyomo.scenarios.problems", "uav_pyomo.solver", "uav_pyomo.results.files",
               "uav_pyomo.results.tables", "uav_pyomo.results.sensitivity",
               "uav_pyomo.results.plots", "uav_pyomo.scenarios.flight_worthiness",
               "uav_pyomo.scenarios.reporting")
#: ``(label, module, attribute path)`` of the wrapped functions, in the order printed; a label
#: with ``{stage}`` takes the initialization stage's name (the first argument), and the stages
#: print in the order run, the NLP's parts (:data:`NLP_PARTS`) under the ``nlp`` stage.
SEGMENTS = (
    ("build", "uav_pyomo.scenarios.problems", "Scenario.__init__"),
    ("stage {stage}", "uav_pyomo.scenarios.initialization", "run_stage"),
    ("  every NLP built (conversion, derivatives)", "uav_pyomo.solver.nlp",
     "CasadiNLP.__post_init__"),
    ("    row templates", "uav_pyomo.solver.row_templates", "RowTemplates.__init__"),
    ("      their fingerprints", "uav_pyomo.solver.row_templates", "fingerprint"),
    ("IPOPT (every solve)", "uav_pyomo.solver.cyipopt_solver", "_ipopt_problem_solve"),
    ("  callbacks: f and g", "uav_pyomo.solver.cyipopt_solver", "_Callbacks._update"),
    ("  callbacks: gradient", "uav_pyomo.solver.cyipopt_solver", "_Callbacks.gradient"),
    ("  callbacks: Jacobian", "uav_pyomo.solver.cyipopt_solver", "_Callbacks.jacobian"),
    ("  callbacks: Hessian", "uav_pyomo.solver.cyipopt_solver", "_CallbacksWithHessian.hessian"),
    ("  callbacks: residuals", "uav_pyomo.solver.cyipopt_solver",
     "_Callbacks._record_residuals"),
    ("loading the solution", "uav_pyomo.solver.cyipopt_solver", "_record_outcome"),
    ("KKT certificate", "uav_pyomo.solver.kkt", "kkt_certificate"),
    ("tables", "uav_pyomo.scenarios.problems", "Scenario.tables"),
    ("  trajectory table (every call)", "uav_pyomo.scenarios.reporting", "trajectory_table"),
    ("  spanwise table (every call)", "uav_pyomo.scenarios.reporting", "spanwise_table"),
    ("  flight worthiness (once per point)", "uav_pyomo.scenarios.flight_worthiness",
     "flight_worthiness_tables"),
    ("sensitivities", "uav_pyomo.results.sensitivity", "sensitivity_table"),
    ("summary details", "uav_pyomo.scenarios.problems", "Scenario.summary"),
    ("writing the folder", "uav_pyomo.results.files", "write_results"),
    ("  figures drawn (before saving)", "uav_pyomo.scenarios.run", "_figures"),
)
#: Segments printed under the ``nlp`` stage (they also count the polar trajectory's small NLP).
NLP_PARTS = ("uav_pyomo.solver.nlp", "uav_pyomo.solver.row_templates")
IPOPT_OWN = "  IPOPT without callbacks"


def command_seconds(out: str, working_directory: str) -> tuple[float, float]:
    """``(wall, CPU)`` seconds of the main job in a fresh process started in
    ``working_directory`` (``python -m`` puts its working directory first on the module path: a
    checkout there would shadow ``PYTHONPATH``)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    began = time.perf_counter()
    subprocess.run([sys.executable, "-m", "uav_pyomo.cli", *MAIN_JOB, "--out", out, "--quiet"],
                   check=True, stdout=subprocess.DEVNULL, cwd=working_directory)
    wall = time.perf_counter() - began
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


class Clock:
    """CPU and wall seconds per label; a recursive call (or a label under itself) counts once."""

    def __init__(self) -> None:
        self.seconds = defaultdict(lambda: [0.0, 0.0])
        self.order: list[str] = []
        self._running: set[str] = set()

    @contextmanager
    def segment(self, label: str):
        if label in self._running:
            yield
            return
        if label not in self.seconds:
            self.order.append(label)
        self._running.add(label)
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            yield
        finally:
            entry = self.seconds[label]
            entry[0] += time.process_time() - cpu
            entry[1] += time.perf_counter() - wall
            self._running.discard(label)

    def wrap(self, label: str, function):
        def wrapped(*args, **kwargs):
            name = label.format(stage=args[0]) if "{stage}" in label else label
            with self.segment(name):
                return function(*args, **kwargs)
        wrapped.__wrapped__ = function
        return wrapped


def _ipopt_problem_solve(clock: Clock) -> None:
    """Time ``cyipopt.Problem.solve`` (a C extension type: wrapped through the module's
    :func:`_ipopt_problem`, which makes every problem the run solves)."""
    from uav_pyomo.solver import cyipopt_solver

    make = cyipopt_solver._ipopt_problem

    class TimedProblem:
        def __init__(self, problem) -> None:
            self._problem = problem

        def solve(self, *args, **kwargs):
            with clock.segment("IPOPT (every solve)"):
                return self._problem.solve(*args, **kwargs)

        def __getattr__(self, name):
            return getattr(self._problem, name)

    cyipopt_solver._ipopt_problem = lambda *args: TimedProblem(make(*args))


def instrument(clock: Clock) -> None:
    """Wrap :data:`SEGMENTS` where the run looks them up (the defining module or class, and
    every loaded ``uav_pyomo`` module that imported the function by name)."""
    for label, module_name, path in SEGMENTS:
        if path == "_ipopt_problem_solve":
            _ipopt_problem_solve(clock)
            continue
        owner = importlib.import_module(module_name)
        *parents, name = path.split(".")
        for parent in parents:
            owner = getattr(owner, parent)
        original = getattr(owner, name)
        wrapped = clock.wrap(label, original)
        setattr(owner, name, wrapped)
        if not parents:
            for module in list(sys.modules.values()):
                if getattr(module, "__name__", "").startswith("uav_pyomo") and \
                        getattr(module, name, None) is original:
                    setattr(module, name, wrapped)


def split(out: str) -> Clock:
    """The main job run in this process under :func:`instrument`."""
    clock = Clock()
    with clock.segment("imports"):
        for module in RUN_MODULES:
            importlib.import_module(module)
    instrument(clock)
    from uav_pyomo.cli import main

    with clock.segment("command after imports"):
        code = main([*MAIN_JOB, "--out", out, "--quiet"])
    if code != 0:
        raise SystemExit(f"the main job exited with {code}")
    return clock


def print_split(clock: Clock) -> None:
    """The table of :func:`split` (module docstring)."""
    seconds = clock.seconds
    ipopt = seconds.get("IPOPT (every solve)")
    if ipopt is not None:
        callbacks = [v for k, v in seconds.items() if k.startswith("  callbacks")]
        seconds[IPOPT_OWN] = [ipopt[i] - sum(c[i] for c in callbacks) for i in (0, 1)]
    nlp_parts = [label for label, module, _ in SEGMENTS if module in NLP_PARTS]
    order = ["imports"]
    for label, module, _ in SEGMENTS:
        if "{stage}" in label:
            for stage in (s for s in clock.order if s.startswith("stage ")):
                order += [stage, *nlp_parts] if stage == "stage nlp" else [stage]
        elif module not in NLP_PARTS:
            order += [label, IPOPT_OWN] if label == "IPOPT (every solve)" else [label]
    print(f"{'segment':<46} {'CPU s':>8} {'wall s':>8}")
    for label in order:
        if label in seconds:
            cpu, wall = seconds[label]
            print(f"{label:<46} {cpu:8.2f} {wall:8.2f}")
    total_cpu = seconds["imports"][0] + seconds["command after imports"][0]
    total_wall = seconds["imports"][1] + seconds["command after imports"][1]
    print(f"{'total in process (imports and the command)':<46} {total_cpu:8.2f} {total_wall:8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=1, help="runs of the command")
    parser.add_argument("--out", help="results folder (default: a temporary one)")
    parser.add_argument("--skip-command", action="store_true",
                        help="only the split, not the command in a fresh process")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        out = os.path.abspath(args.out) if args.out else os.path.join(scratch, "main_job")
        print(f"load average before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs")
        if not args.skip_command:
            for _ in range(args.repeat):
                wall, cpu = command_seconds(out, scratch)
                print(f"command in a fresh process: wall {wall:.2f} s, CPU {cpu:.2f} s")
        print_split(split(out))
        with open(os.path.join(out, "summary.json")) as file:
            summary = json.load(file)
        print(f"objective {summary['objective']['value']:.10f} {summary['objective']['units']}, "
              f"{summary['status']['iterations']} IPOPT iterations, KKT certificate "
              f"{'passed' if summary['kkt']['passed'] else 'failed'}")
        print(f"load average after: {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
