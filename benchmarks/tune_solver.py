"""Measurements behind the solver layer's tuning constants (benchmarks/TUNING_solver.md).

Each subcommand re-measures one number of that document on this machine and prints it:

    python benchmarks/tune_solver.py kernel-hessian   # tril(jacobian(gradient)) vs hessian
    python benchmarks/tune_solver.py sweep            # column sweep vs CasADi's map
    python benchmarks/tune_solver.py min-kernel       # small kernels vs flat
    python benchmarks/tune_solver.py keys             # key numbering, scatter sums
    python benchmarks/tune_solver.py operators        # CasADi operators vs SX.binary
    python benchmarks/tune_solver.py hessian-groups   # L_xx group by group vs whole
    python benchmarks/tune_solver.py fingerprint      # row-template fingerprints, default DTP
    python benchmarks/tune_solver.py workspace [NX NY K]  # shared vs separate sweep memory

Timings are the best of a few repeats; the machine's load moves them by tens of percent.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _best(run, repeats: int = 5) -> float:
    """Best wall time of ``repeats`` calls of ``run``, in seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def _ring_kernel():
    """The largest kernel of the free-planform wing + tail VLM (3 x 11 nodes, 2 conditions)."""
    from bench_aero import build_model

    from uav_pyomo.solver.nlp import CasadiNLP

    blocks = CasadiNLP(build_model(3, 11, 2, "free"), exact_hessian=False).template_blocks
    return max(blocks, key=lambda block: block.kernel.n_instructions())


def kernel_hessian(_) -> None:
    """Kernel Hessian as the lower triangle of the gradient's Jacobian vs casadi.hessian."""
    block = _ring_kernel()
    uk, ck = block.kernel.sx_in()
    gradient = ca.gradient(block.kernel(uk, ck), uk)
    lower = ca.tril(ca.jacobian(gradient, uk))
    symmetric = ca.tril(ca.hessian(block.kernel(uk, ck), uk)[0])
    for name, hessian in (("tril(jacobian(gradient))", lower), ("tril(casadi.hessian)", symmetric)):
        function = ca.Function("derivatives", [uk, ck], [gradient, hessian.nz[:]])
        print(f"{name:26s} {hessian.nnz()} of {block.n_arguments ** 2} values, "
              f"{function.n_instructions()} instructions, {function.sz_w()} registers")


def sweep(_) -> None:
    """Column sweep vs CasADi's map for the ring kernel's derivatives and for a small function."""
    from uav_pyomo.solver.evaluation import column_evaluator, evaluator

    block = _ring_kernel()
    uk, ck = block.kernel.sx_in()
    gradient = ca.gradient(block.kernel(uk, ck), uk)
    derivative = ca.Function("derivatives", [uk, ck],
                             [gradient, ca.tril(ca.jacobian(gradient, uk)).nz[:]])
    rng = np.random.default_rng(0)
    print(f"ring kernel derivatives: {derivative.n_instructions()} instructions")
    for n_columns in (25, 58, 70, 128, 180, 1000, 10000):
        u = rng.uniform(0.5, 1.5, derivative.nnz_in(0) * n_columns)
        c = np.repeat(block.constants[:, :1], n_columns, axis=1).ravel(order="F")
        swept = column_evaluator(derivative, n_columns)
        mapped = evaluator(derivative.map(n_columns))
        t_sweep, t_map = _best(lambda: swept(u, c)), _best(lambda: mapped(u, c))
        print(f"  {n_columns:6d} columns: sweep {t_sweep * 1e3:8.2f} ms, map {t_map * 1e3:8.2f} ms,"
              f" map / sweep {t_map / t_sweep:5.2f}; per instruction: sweep "
              f"{t_sweep / derivative.n_instructions() * 1e6:.2f} us, map "
              f"{t_map / derivative.n_instructions() / n_columns * 1e9:.2f} ns per column")


def min_kernel(_) -> None:
    """Set-up and one evaluation of f, g, J, H of the polar climb (nfe = 20): the per-node lift
    and drag as kernels (MIN_KERNEL_INSTRUCTIONS = 0) vs flat (the default)."""
    from bench_trajectory import build

    from uav_pyomo.solver import templates
    from uav_pyomo.solver.nlp import CasadiNLP

    default = templates.MIN_KERNEL_INSTRUCTIONS
    for threshold in (default, 0):
        templates.MIN_KERNEL_INSTRUCTIONS = threshold
        model = build("min_energy", 20).model

        def set_up_and_evaluate():
            nlp = CasadiNLP(model)
            x = nlp.initial_point()
            nlp.objective_and_constraints(x)
            nlp.jacobian_values(x)
            nlp.hessian_values(x, 1.0, np.ones(nlp.m))
            return nlp

        kernels = [block.kernel.n_instructions() for block in set_up_and_evaluate().template_blocks]
        print(f"MIN_KERNEL_INSTRUCTIONS = {threshold:2d}: kernels of {kernels} instructions, "
              f"set-up and evaluation {_best(set_up_and_evaluate, 3):.3f} s")
    templates.MIN_KERNEL_INSTRUCTIONS = default


def keys(_) -> None:
    """number_keys (sorting) vs numpy.unique; Scatter's bincount vs numpy.add.at."""
    from uav_pyomo.solver.sparse_plan import number_keys

    rng = np.random.default_rng(0)
    n = 5_000_000
    sparse_keys = rng.integers(0, 100 * n, n)
    t_sort = _best(lambda: number_keys(sparse_keys, 100 * n), 3)
    t_unique = _best(lambda: np.unique(sparse_keys, return_inverse=True), 3)
    print(f"{n} keys in a range of {100 * n}: number_keys {t_sort:.3f} s, numpy.unique "
          f"{t_unique:.3f} s ({t_unique / t_sort:.1f}x)")
    slots, values = rng.integers(0, n // 4, n), rng.standard_normal(n)
    target = np.zeros(n // 4)
    t_bincount = _best(lambda: np.bincount(slots, weights=values, minlength=target.size), 3)
    t_add_at = _best(lambda: np.add.at(target, slots, values), 3)
    print(f"{n} values into {n // 4} slots: bincount {t_bincount:.3f} s, numpy.add.at "
          f"{t_add_at:.3f} s ({t_add_at / t_bincount:.1f}x)")


def operators(_) -> None:
    """Per-operation cost of CasADi's Python operators vs SX.binary, and of a long linear row
    as one dot product vs a chain of additions."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    n = 20000
    t_operator = _best(lambda: [a * b for _ in range(n)], 3) / n
    t_binary = _best(lambda: [ca.SX.binary(ca.OP_MUL, a, b) for _ in range(n)], 3) / n
    print(f"a * b {t_operator * 1e6:.2f} us, SX.binary {t_binary * 1e6:.2f} us per operation")
    x = ca.SX.sym("x", 400)
    coefficients = np.random.default_rng(0).standard_normal(400)
    symbols = ca.vertsplit(x)

    def chain():
        total = ca.SX(0)
        for coefficient, symbol in zip(coefficients, symbols):
            term = ca.SX.binary(ca.OP_MUL, ca.SX(coefficient), symbol)
            total = ca.SX.binary(ca.OP_ADD, total, term)
        return total

    t_chain = _best(chain, 3)
    t_dot = _best(lambda: ca.dot(ca.DM(coefficients), ca.vertcat(*symbols)), 3)
    print(f"400-term linear row: chain {t_chain * 1e3:.2f} ms, dot {t_dot * 1e3:.2f} ms "
          f"({t_chain / t_dot:.1f}x)")


def _default_dtp_model():
    """The default DTP (minimum energy) model after its staged initialization."""
    from uav_pyomo.config import load_config
    from uav_pyomo.scenarios.problems import Scenario

    return Scenario(load_config(), "DTP", "min_energy").model


def hessian_groups(_) -> None:
    """L_xx of the default DTP (flat conversion) group by group vs all rows at once."""
    from uav_pyomo.solver.jacobian import lagrangian_hessian, structured_jacobian
    from uav_pyomo.solver.nlp import CasadiNLP

    nlp = CasadiNLP(_default_dtp_model(), templates=False, exact_hessian=False)
    x, f, g = nlp.x_sym, nlp.f_sym, nlp.g_sym
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lambda", nlp.m)
    jacobian = structured_jacobian(g, x)
    groups = {}
    for row, con in enumerate(nlp.constraints):
        groups.setdefault(id(con.parent_component()), []).append(row)
    for name, row_groups in (("by component", [np.array(r) for r in groups.values()]),
                             ("all rows", [np.arange(nlp.m)])):
        start = time.perf_counter()
        hessian = lagrangian_hessian(x, sigma, f, lam, g, row_groups, jacobian)
        print(f"{name:12s} {len(row_groups):4d} groups: {time.perf_counter() - start:.2f} s, "
              f"{hessian.nnz()} nonzeros")


def fingerprint(_) -> None:
    """Row-template fingerprints of every candidate block of the default DTP."""
    from uav_pyomo.solver import row_templates
    from uav_pyomo.solver.nlp import CasadiNLP

    model = _default_dtp_model()
    functions = []
    measured = row_templates.fingerprint

    def recording(function):
        functions.append(function)
        return measured(function)

    row_templates.fingerprint = recording
    try:
        CasadiNLP(model)
    finally:
        row_templates.fingerprint = measured
    t = _best(lambda: [measured(function) for function in functions], 3)
    print(f"{len(functions)} candidate blocks, "
          f"{sum(function.n_instructions() for function in functions)} instructions: "
          f"fingerprints {t:.2f} s")


def workspace(arguments) -> None:
    """Sweep memory of the kernels of the wing + tail VLM, shared vs one work array each."""
    from bench_aero import build_model

    from uav_pyomo.solver import evaluation
    from uav_pyomo.solver.nlp import CasadiNLP

    reservations = []
    reserve = evaluation.SweepWorkspace.reserve

    def recording(self, n_values):
        reservations.append(n_values)
        reserve(self, n_values)

    evaluation.SweepWorkspace.reserve = recording
    try:
        CasadiNLP(build_model(*arguments.size, "free"))
    finally:
        evaluation.SweepWorkspace.reserve = reserve
    megabytes = 8 / 1e6
    print(f"wing {arguments.size[0]} x {arguments.size[1]}, {arguments.size[2]} conditions: "
          f"{len(reservations)} sweeps, separate {sum(reservations) * megabytes:.0f} MB, "
          f"shared {max(reservations, default=0) * megabytes:.0f} MB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    for name, run in (("kernel-hessian", kernel_hessian), ("sweep", sweep),
                      ("min-kernel", min_kernel), ("keys", keys), ("operators", operators),
                      ("hessian-groups", hessian_groups), ("fingerprint", fingerprint),
                      ("workspace", workspace)):
        command = commands.add_parser(name, help=run.__doc__.splitlines()[0])
        command.set_defaults(run=run)
        if name == "workspace":
            command.add_argument("size", nargs="*", type=int, default=[7, 31, 20],
                                 help="wing nodes chordwise and spanwise, conditions")
    arguments = parser.parse_args()
    arguments.run(arguments)


if __name__ == "__main__":
    main()
