"""Row-grouped Jacobians and group-wise Lagrangian Hessians against CasADi's own."""

from __future__ import annotations

import casadi as ca
import numpy as np

from uav_pyomo.solver.jacobian import lagrangian_hessian, structured_jacobian


def _circulation_like_system(k_conditions=12, n=15):
    """``K`` dense systems ``sum_j a_ij(d) G_kj = b_k(alpha_k)`` sharing design variables ``d``
    (columns in every row) plus one sparse equation per condition: CasADi's colouring needs
    about ``n`` colours, the row groups about ``K``."""
    d = ca.SX.sym("d", 2)
    gamma = ca.SX.sym("gamma", k_conditions, n)
    alpha = ca.SX.sym("alpha", k_conditions)
    rows = []
    for k in range(k_conditions):
        for i in range(n):
            influence = [ca.sin(d[0] * (i + 1) + d[1] * (j + 1)) / (1 + (i - j) ** 2) for j in range(n)]
            rows.append(sum(a * gamma[k, j] for j, a in enumerate(influence)) - ca.sin(alpha[k]))
        rows.append(alpha[k] ** 2 * gamma[k, 0] - d[0])
    x = ca.vertcat(d, ca.vec(gamma), alpha)
    return x, ca.vertcat(*rows)


def _dense(expr, x, values):
    return np.array(ca.Function("f", [x], [expr])(values))


def test_structured_jacobian_equals_casadi_jacobian():
    x, g = _circulation_like_system()
    values = np.random.default_rng(1).normal(size=x.numel())
    ours, reference = structured_jacobian(g, x), ca.jacobian(g, x)
    assert ours.sparsity() == reference.sparsity()
    np.testing.assert_allclose(_dense(ours, x, values), _dense(reference, x, values),
                               rtol=1e-13, atol=1e-13)


def test_lagrangian_hessian_by_groups_equals_the_whole_hessian():
    x, g = _circulation_like_system(k_conditions=4, n=6)
    sigma, lam = ca.SX.sym("sigma"), ca.SX.sym("lambda", g.numel())
    f = ca.sumsqr(x) * x[0]
    n_rows = g.numel()
    groups = [np.arange(0, n_rows, 2), np.arange(1, n_rows, 2)]
    ours = lagrangian_hessian(x, sigma, f, lam, g, groups, structured_jacobian(g, x))
    reference = ca.tril(ca.hessian(sigma * f + ca.dot(lam, g), x)[0])
    rng = np.random.default_rng(2)
    point = [rng.normal(size=x.numel()), 0.7, rng.normal(size=n_rows)]
    evaluate = [ca.Function("h", [x, sigma, lam], [h]) for h in (ours, reference)]
    ours_value, reference_value = (np.array(h(*point)) for h in evaluate)
    np.testing.assert_allclose(ours_value, reference_value, rtol=1e-12, atol=1e-12)


def test_structured_jacobian_with_unused_columns_and_empty_rows():
    """Rows made structural zeros (templated elsewhere) and variables no row reads."""
    x, g = _circulation_like_system()
    rows = ca.vertsplit(g)
    for empty in (5, 40, 100):
        rows[empty] = ca.SX(1, 1)
    g = ca.vertcat(*rows)
    unused = ca.SX.sym("unused", 3)
    x = ca.vertcat(unused[0], x, unused[1:])
    values = np.random.default_rng(4).normal(size=x.numel())
    ours, reference = structured_jacobian(g, x), ca.jacobian(g, x)
    assert ours.sparsity() == reference.sparsity()
    np.testing.assert_allclose(_dense(ours, x, values), _dense(reference, x, values),
                               rtol=1e-13, atol=1e-13)
