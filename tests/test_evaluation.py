"""The numpy column sweep of SX functions against CasADi's own map."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from uav_pyomo.solver.evaluation import SweepWorkspace, column_evaluator, evaluator


def _mapped_by_casadi(function, n, *args):
    return [out.copy() for out in evaluator(function.map(n))(*args)]


def _kernel_of_every_exact_operation():
    u = ca.SX.sym("u", 3)
    c = ca.SX.sym("c", 2)
    a, b, d = ca.vertsplit(u)
    p, q = ca.vertsplit(c)
    positive = a * a + 1.0
    values = [
        a + b, a - b, a * b, a / positive, -a, ca.sqrt(positive), b ** 2, ca.fabs(a),
        ca.sign(b), ca.floor(a), ca.ceil(b), 1.0 / positive, ca.fmin(a, b), ca.fmax(a, b),
        ca.fmod(a, 0.7), ca.if_else(a < b, p, q), ca.if_else(a <= b, d, 0.0),
        ca.if_else(a == b, 1.0, q), ca.if_else(a != b, p, 0.0),
        ca.logic_and(a < b, b < d), ca.logic_or(a < b, b < d), ca.logic_not(a < b),
        2.0 * a + 3.0 * p * q,
    ]
    return ca.Function("every_operation", [u, c], [ca.vertcat(*values), ca.gradient(values[-1], u)])


def test_column_sweep_equals_casadi_map_bitwise_for_every_exact_operation():
    function = _kernel_of_every_exact_operation()
    rng = np.random.default_rng(3)
    n = 1000
    u = rng.normal(size=3 * n)
    c = rng.normal(size=2 * n)
    sweep = column_evaluator(function, n)
    assert sweep is not None
    for ours, reference in zip(sweep(u, c), _mapped_by_casadi(function, n, u, c)):
        assert ours.shape == reference.shape
        np.testing.assert_array_equal(ours, reference)


@pytest.mark.parametrize("operation", [ca.sin, ca.cos, ca.exp, ca.log, ca.tanh, ca.atan,
                                       lambda x: x ** 2.5, lambda x: ca.atan2(x, 2.0)])
def test_inexactly_rounded_operations_are_left_to_casadi(operation):
    # numpy's and the C library's versions may differ in the last bit
    x = ca.SX.sym("x")
    assert column_evaluator(ca.Function("f", [x], [operation(x * x + 1.0)]), 10) is None


def test_biot_savart_like_kernel_is_bitwise_equal_in_chunks():
    p = ca.SX.sym("p", 3)
    a = ca.SX.sym("a", 3)
    b = ca.SX.sym("b", 3)
    r1, r2 = p - a, p - b
    cross = ca.cross(r1, r2)
    n1, n2 = ca.norm_2(r1), ca.norm_2(r2)
    velocity = cross * (n1 + n2) / (n1 * n2 * (n1 * n2 + ca.dot(r1, r2)))
    u = ca.vertcat(p, a, b)
    value = velocity[2]
    function = ca.Function("segment", [u], [value, ca.gradient(value, u),
                                            ca.tril(ca.hessian(value, u)[0]).nz[:]])
    rng = np.random.default_rng(7)
    n = 333
    args = rng.normal(size=9 * n)
    # a small work budget forces several sweeps, the last one partial
    sweep = column_evaluator(function, n, work_values=64 * 40)
    for ours, reference in zip(sweep(args), _mapped_by_casadi(function, n, args)):
        # only +, -, *, / and sqrt: IEEE-exact operations in CasADi's order
        np.testing.assert_array_equal(ours, reference)


def test_functions_calling_other_functions_are_left_to_casadi():
    x = ca.MX.sym("x", 2)
    inner = ca.Function("inner", [x], [ca.sin(x)])
    outer = ca.Function("outer", [x], [inner(x) * 2.0])
    assert column_evaluator(outer, 10) is None
    y = ca.SX.sym("y")
    assert column_evaluator(ca.Function("sx", [y], [y * 2.0]), 10) is not None


@pytest.mark.parametrize("n", [1, 5])
def test_few_columns_and_empty_inputs(n):
    y = ca.SX.sym("y", 2)
    empty = ca.SX.sym("e", 0)
    function = ca.Function("f", [y, empty], [y[0] * y[1] + 1.0])
    args = np.arange(2.0 * n)
    ours = column_evaluator(function, n)(args, np.zeros(0))
    reference = _mapped_by_casadi(function, n, args, np.zeros(0))
    np.testing.assert_array_equal(ours[0], reference[0])


def test_evaluators_sharing_a_workspace_equal_their_own():
    """Evaluators share one scratch buffer of the largest reservation, called in turn; one made
    after the first use (larger) gets its own buffer and every result stays bitwise equal."""
    function = _kernel_of_every_exact_operation()
    x = ca.SX.sym("x", 2)
    small = ca.Function("small", [x], [x[0] * x[1] + x[0] / (1.0 + x[1] * x[1])])
    rng = np.random.default_rng(11)
    u, c, y = rng.normal(size=3 * 300), rng.normal(size=2 * 300), rng.normal(size=2 * 200)
    workspace = SweepWorkspace()
    shared = [column_evaluator(function, 300, workspace), column_evaluator(small, 200, workspace)]
    own = [column_evaluator(function, 300), column_evaluator(small, 200)]
    for _ in range(2):  # in turn, each after the other has used the buffer
        for ours, reference in zip(shared[0](u, c), own[0](u, c)):
            np.testing.assert_array_equal(ours, reference)
        np.testing.assert_array_equal(shared[1](y)[0], own[1](y)[0])
    size = workspace.buffer().size
    later = column_evaluator(function, 900, workspace)
    args = rng.normal(size=3 * 900), rng.normal(size=2 * 900)
    for ours, reference in zip(later(*args), column_evaluator(function, 900)(*args)):
        np.testing.assert_array_equal(ours, reference)
    np.testing.assert_array_equal(shared[1](y)[0], own[1](y)[0])
    assert workspace.buffer().size > size
