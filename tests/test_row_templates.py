"""Row templates: repeated per-condition constraint rows differentiated once, equal to the
symbolic paths' derivatives, and merged only when proven identical."""

import casadi as ca
import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.opt import check_optimal_termination

from uav_pyomo.solver import solve
from uav_pyomo.solver.nlp import CasadiNLP
from uav_pyomo.solver.row_templates import MIN_ROW_TEMPLATE_MEMBERS, fingerprint


def repeated_conditions_model(n_conditions=16, n_nodes=4):
    """``n_conditions`` flight conditions sharing the design variables ``span`` and ``chord``,
    each with the same nonlinear rows in its own variables: a kernel per (condition, node)
    (a template block, so the rows read placeholders), node rows, one row per condition, and a
    limit whose constant alternates between two values with the condition's parity (two
    row templates, never one)."""
    m = pyo.ConcreteModel()
    m.k = pyo.RangeSet(0, n_conditions - 1)
    m.i = pyo.RangeSet(0, n_nodes - 1)
    m.span = pyo.Var(initialize=1.2, bounds=(0.5, 3.0))
    m.chord = pyo.Var(initialize=0.3, bounds=(0.1, 1.0))
    m.alpha = pyo.Var(m.k, initialize=lambda m, k: 0.05 + 0.01 * k, bounds=(-0.3, 0.3))
    m.u = pyo.Var(m.k, m.i, initialize=lambda m, k, i: 0.2 + 0.05 * i - 0.01 * k)
    m.influence = pyo.Expression(
        m.k, m.i,
        rule=lambda m, k, i: pyo.exp(-m.span * m.alpha[k] * (i + 2))
        / (1 + m.chord ** 2 * (i + 1.5))
        + pyo.sin(m.span * m.chord * (i + 2))
        * pyo.sqrt(m.span ** 2 + m.alpha[k] ** 2 + 0.1 * (i + 2))
        + pyo.atan(m.alpha[k] * m.chord * (i + 3)) * pyo.log(1 + (m.span * (i + 2)) ** 2)
        / (2 + pyo.tanh(m.alpha[k] - m.chord) ** 2),
    )
    m.balance = pyo.Constraint(
        m.k, m.i, rule=lambda m, k, i: m.influence[k, i] * m.u[k, i]
        + sum(m.u[k, j] ** 2 for j in m.i) * m.chord / (i + 2) - pyo.sin(m.alpha[k]) == 0.1)
    m.lift = pyo.Constraint(
        m.k, rule=lambda m, k: m.span * m.chord * sum(m.u[k, i] for i in m.i)
        * pyo.cos(m.alpha[k]) >= 0.2)
    m.limit = pyo.Constraint(
        m.k, rule=lambda m, k: m.alpha[k] ** 2 * (1.5 + 0.25 * (k % 2)) + m.span * m.alpha[k]
        <= 2.0)
    # the variables of every kernel entry come first, so both paths number the variables alike
    m.obj = pyo.Objective(
        expr=sum((m.alpha[k] - 0.1) ** 2 for k in m.k) + (m.span - 1.5) ** 2 + m.chord ** 2
        + sum(m.influence[k, i] * m.u[k, i] ** 2 for k in m.k for i in m.i) / n_conditions)
    return m


def _names_of_rows(nlp, rows):
    return {nlp.constraints[r].parent_component().name for r in rows}


@pytest.fixture
def assert_same_derivatives(dense_matrix, row_scaled_difference):
    """``check(reference, other, x, sigma, lam)``: Jacobian and Hessian values of two NLPs of
    one model equal to rounding at ``x``."""

    def check(reference, other, x, sigma, lam):
        jacobians = [dense_matrix(nlp.jacobian_rows, nlp.jacobian_cols, nlp.jacobian_values(x),
                                  (nlp.m, nlp.n)) for nlp in (reference, other)]
        assert row_scaled_difference(jacobians[1], jacobians[0]) <= 1e-12
        hessians = [dense_matrix(nlp.hessian_rows, nlp.hessian_cols,
                                 nlp.hessian_values(x, sigma, lam), (nlp.n, nlp.n))
                    for nlp in (reference, other)]
        assert row_scaled_difference(hessians[1], hessians[0], lower_triangle=True) <= 1e-12

    return check


def test_row_templates_equal_flat_and_symbolic_templated_paths(compare_derivatives,
                                                                 assert_same_derivatives):
    model = repeated_conditions_model()
    _, templated = compare_derivatives(model, n_points=2)
    found = templated.templated_rows
    # every row is in a template: 16 node blocks, 16 lift rows, 2 x 8 limit rows
    assert found.rows.size == templated.m
    assert sorted(t.n_members for t in found.templates) == [8, 8, 16, 16]
    symbolic = CasadiNLP(model, row_templates=False)
    assert symbolic.templated_rows.templates == []
    assert set(zip(symbolic.jacobian_rows, symbolic.jacobian_cols)) == set(
        zip(templated.jacobian_rows, templated.jacobian_cols))
    assert set(zip(symbolic.hessian_rows, symbolic.hessian_cols)) == set(
        zip(templated.hessian_rows, templated.hessian_cols))
    rng = np.random.default_rng(11)
    x = symbolic.initial_point() * (1 + 0.05 * rng.standard_normal(symbolic.n))
    lam = rng.standard_normal(symbolic.m)
    assert_same_derivatives(symbolic, templated, x, 0.8, lam)


def test_rows_differing_in_a_constant_are_not_merged():
    templated = CasadiNLP(repeated_conditions_model())
    limit_templates = [t for t in templated.templated_rows.templates
                       if _names_of_rows(templated, t.rows.ravel()) == {"limit"}]
    assert len(limit_templates) == 2
    parities = [{templated.constraints[r].index() % 2 for r in t.rows.ravel()}
                for t in limit_templates]
    assert sorted(map(tuple, parities)) == [(0,), (1,)]


def test_fingerprint_sees_constants_to_the_last_bit():
    z = ca.SX.sym("z")
    third = ca.Function("rows", [z], [z / 3.0 + 1.0 / 3.0])
    nearly_third = ca.Function("rows", [z], [z / 3.0 + (1.0 / 3.0 + 1e-16)])
    assert 1.0 / 3.0 + 1e-16 != 1.0 / 3.0
    assert fingerprint(third)[0] == fingerprint(nearly_third)[0]  # one program
    assert fingerprint(third) != fingerprint(nearly_third)
    # the same program in other symbols is the same template
    w = ca.SX.sym("w")
    assert fingerprint(ca.Function("rows", [w], [w / 3.0 + 1.0 / 3.0])) == fingerprint(third)


def test_fingerprint_sees_registers_and_outputs():
    """Programs of the same operations that read other registers or write other outputs."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    programs = [ca.Function("rows", [x, y], [expr]) for expr in (
        x - y, y - x, ca.vertcat(x * y, x), ca.vertcat(x, x * y), ca.vertcat(x * y, y))]
    assert len({fingerprint(function) for function in programs}) == len(programs)


def test_every_operation_has_its_own_fingerprint():
    """The proof of identity rests on the fingerprint naming every operation unambiguously."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    programs = {}
    for op in range(max(getattr(ca, name) for name in dir(ca) if name.startswith("OP_")) + 1):
        for expr in (ca.SX.binary(op, x, y), ca.SX.unary(op, x)):
            function = ca.Function("rows", [x, y], [expr])
            operations = tuple(function.instruction_id(k) for k in range(function.n_instructions()))
            assert programs.setdefault(fingerprint(function), operations) == operations, operations
    assert len(programs) > 50


def test_too_few_conditions_keep_the_symbolic_path():
    nlp = CasadiNLP(repeated_conditions_model(n_conditions=MIN_ROW_TEMPLATE_MEMBERS - 1),
                    min_template_size=8)
    assert nlp.template_blocks
    # the limit rows' 4 + 3 copies are too few; 7 node blocks and lift rows too
    assert nlp.templated_rows.templates == []


@pytest.mark.parametrize("min_template_size", [32, 10 ** 6], ids=["kernels", "no kernels"])
def test_row_templates_same_iterations_as_flat(min_template_size):
    results = []
    for templates in (False, True):
        model = repeated_conditions_model()
        nlp = CasadiNLP(model, templates=templates, min_template_size=min_template_size)
        assert nlp.templated_rows.rows.size == (
            nlp.m if templates else 0)
        result = solve(model, options={"tol": 1e-9}, nlp=nlp)
        assert check_optimal_termination(result)
        results.append((result.solver.iterations, pyo.value(model.obj)))
    assert results[1][0] == results[0][0]
    assert results[1][1] == pytest.approx(results[0][1], rel=1e-10)


def test_row_templates_without_kernels_equal_flat(assert_same_derivatives):
    """No kernel in the model (the flat derivative path), the rows still repeat per condition."""
    model = repeated_conditions_model()
    flat = CasadiNLP(model, templates=False)
    rows_only = CasadiNLP(model, min_template_size=10 ** 6)
    assert rows_only.template_blocks == [] and rows_only.templated_derivatives is None
    assert rows_only.templated_rows.rows.size == rows_only.m
    assert flat.templated_rows.templates == []
    assert set(zip(flat.jacobian_rows, flat.jacobian_cols)) == set(
        zip(rows_only.jacobian_rows, rows_only.jacobian_cols))
    assert set(zip(flat.hessian_rows, flat.hessian_cols)) == set(
        zip(rows_only.hessian_rows, rows_only.hessian_cols))
    rng = np.random.default_rng(5)
    for _ in range(2):
        x = flat.initial_point() * (1 + 0.05 * rng.standard_normal(flat.n))
        lam = rng.standard_normal(flat.m)
        assert_same_derivatives(flat, rows_only, x, 1.3, lam)
