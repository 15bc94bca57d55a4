"""Tests of the cyipopt_casadi solver path: conversion, derivatives, results, multipliers."""

import math

import casadi as ca
import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.opt import TerminationCondition, check_optimal_termination
from scipy.optimize import minimize_scalar

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.solver import (
    ReverseTape,
    UnsupportedExpressionError,
    assert_kkt,
    kkt_certificate,
    solve,
)
from uav_pyomo.solver.convert import PyomoToCasadi
from uav_pyomo.solver.nlp import CasadiNLP, FeasibilityProblem

# Hock & Schittkowski problem 71 optimum (Hock & Schittkowski 1981; the IPOPT documentation).
HS071_OBJECTIVE = 17.0140173
HS071_X = [1.0, 4.74299963, 3.82114998, 1.37940829]


def hs071(with_suffixes=True):
    m = pyo.ConcreteModel()
    m.x = pyo.Var([1, 2, 3, 4], bounds=(1, 5), initialize={1: 1, 2: 5, 3: 5, 4: 1})
    m.obj = pyo.Objective(expr=m.x[1] * m.x[4] * (m.x[1] + m.x[2] + m.x[3]) + m.x[3])
    m.product = pyo.Constraint(expr=m.x[1] * m.x[2] * m.x[3] * m.x[4] >= 25)
    m.sphere = pyo.Constraint(expr=sum(m.x[i] ** 2 for i in m.x) == 40)
    if with_suffixes:
        m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT_EXPORT)
        m.ipopt_zL_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
        m.ipopt_zU_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    return m


def box_model(sense=pyo.minimize):
    """min (x-2)^2 + (y-2)^2 s.t. x + y <= 2, 0 <= x <= 0.5: optimum (0.5, 1.5).

    Multipliers by hand: grad f = (-3, -1) = y_c (1, 1) + (zU, 0) -> y_c = -1, zU_x = -2
    (signs flip when the same problem is stated as a maximisation of -f).
    """
    m = pyo.ConcreteModel()
    m.x = pyo.Var(bounds=(0, 0.5), initialize=0.1)
    m.y = pyo.Var(initialize=0.1)
    f = (m.x - 2) ** 2 + (m.y - 2) ** 2
    m.obj = pyo.Objective(expr=f if sense == pyo.minimize else -f, sense=sense)
    m.budget = pyo.Constraint(expr=m.x + m.y <= 2)
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zL_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.ipopt_zU_out = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    return m


def test_hs071_through_solver_factory():
    m = hs071()
    results = pyo.SolverFactory("cyipopt_casadi").solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(results)
    assert pyo.value(m.obj) == pytest.approx(HS071_OBJECTIVE, rel=1e-8)
    assert [pyo.value(m.x[i]) for i in m.x] == pytest.approx(HS071_X, rel=1e-7)
    # Active >= constraint of a minimisation: nonnegative dual (Pyomo convention).
    assert m.dual[m.product] > 0
    assert m.ipopt_zL_out[m.x[1]] > 0  # x1 at its lower bound
    assert results.solver.iterations > 0
    assert set(results.timing) >= {"conversion", "derivatives", "ipopt", "total"}
    assert len(results.history) == results.solver.iterations + 1
    assert results.history["objective"].iloc[-1] == pytest.approx(HS071_OBJECTIVE, rel=1e-7)
    assert_kkt(m, results)
    assert_kkt(m)  # from the model's Suffixes alone


def test_progress_callback_sees_every_iteration():
    rows = []
    results = solve(hs071(), progress=rows.append)
    assert check_optimal_termination(results)
    assert [r["iteration"] for r in rows] == list(results.history["iteration"])
    assert rows[-1]["objective"] == pytest.approx(HS071_OBJECTIVE, rel=1e-7)


def test_constrained_rosenbrock_against_one_dimensional_search():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0)
    m.y = pyo.Var(initialize=0.0)
    m.obj = pyo.Objective(expr=(1 - m.x) ** 2 + 100 * (m.y - m.x**2) ** 2)
    m.disk = pyo.Constraint(expr=m.x**2 + m.y**2 <= 1)
    results = solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(results)
    assert_kkt(m, results)

    # Independent answer: the constraint is active, so search the unit circle.
    def on_circle(t):
        return (1 - math.cos(t)) ** 2 + 100 * (math.sin(t) - math.cos(t) ** 2) ** 2

    best = minimize_scalar(on_circle, bounds=(0.0, math.pi / 2), method="bounded",
                           options={"xatol": 1e-12})
    assert pyo.value(m.obj) == pytest.approx(best.fun, rel=1e-7)
    assert pyo.value(m.x) == pytest.approx(math.cos(best.x), abs=1e-6)
    assert pyo.value(m.x**2 + m.y**2) == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("sense", [pyo.minimize, pyo.maximize])
def test_active_bound_and_inequality_multipliers(sense):
    m = box_model(sense)
    results = solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(results)
    assert pyo.value(m.x) == pytest.approx(0.5, abs=1e-7)
    assert pyo.value(m.y) == pytest.approx(1.5, abs=1e-7)
    s = 1.0 if sense == pyo.minimize else -1.0
    assert m.dual[m.budget] == pytest.approx(-1.0 * s, rel=1e-6)
    assert m.ipopt_zU_out[m.x] == pytest.approx(-2.0 * s, rel=1e-6)
    assert abs(m.ipopt_zL_out[m.x]) < 1e-6
    assert results.problem.lower_bound == pytest.approx(pyo.value(m.obj), rel=1e-9)
    assert_kkt(m, results)


def test_fixed_variables_are_reread_and_ranged_constraints_hold():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0)
    m.y = pyo.Var(initialize=0.0)
    m.target = pyo.Param(initialize=10.0, mutable=True)
    m.obj = pyo.Objective(expr=(m.x - m.target) ** 2 + (m.y - 1) ** 2)
    m.band = pyo.Constraint(expr=pyo.inequality(1.0, m.x + m.y, 3.0))
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.y.fix(0.5)
    results = solve(m)
    assert check_optimal_termination(results)
    assert pyo.value(m.x) == pytest.approx(2.5, abs=1e-7)  # upper end of the band
    assert m.dual[m.band] < 0
    assert_kkt(m, results)

    m.y.fix(2.0)
    m.target = -10.0
    results = solve(m)
    assert check_optimal_termination(results)
    assert pyo.value(m.x) == pytest.approx(-1.0, abs=1e-7)  # lower end of the band
    assert m.dual[m.band] > 0
    assert m.y.value == 2.0
    assert_kkt(m, results)


def test_deactivated_and_unused_components_are_ignored():
    m = box_model()
    m.unused = pyo.Var(initialize=3.0)
    m.ignored = pyo.Constraint(expr=m.x + m.unused >= 100)
    m.ignored.deactivate()
    m.other = pyo.Objective(expr=m.unused)
    m.other.deactivate()
    results = solve(m)
    assert check_optimal_termination(results)
    assert results.problem.number_of_variables == 2
    assert results.problem.number_of_constraints == 1
    assert m.unused.value == 3.0


def test_square_system_without_objective():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.0)
    m.y = pyo.Var(initialize=1.0)
    m.circle = pyo.Constraint(expr=m.x**2 + m.y**2 == 2)
    m.line = pyo.Constraint(expr=m.x - 2 * m.y == -1)
    results = solve(m)
    assert check_optimal_termination(results)
    assert (pyo.value(m.x), pyo.value(m.y)) == pytest.approx((1.0, 1.0), abs=1e-8)
    assert_kkt(m, results)


def test_infeasible_problem_is_reported_and_nothing_written():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.2)
    m.y = pyo.Var(initialize=0.3)
    m.obj = pyo.Objective(expr=m.x + m.y)
    m.disk = pyo.Constraint(expr=m.x**2 + m.y**2 <= 1)
    m.far = pyo.Constraint(expr=m.x + m.y >= 3)
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    results = solve(m)
    assert not check_optimal_termination(results)
    assert results.solver.termination_condition == TerminationCondition.infeasible
    assert (m.x.value, m.y.value) == (0.2, 0.3)
    assert len(m.dual) == 0
    assert not results.solution_loaded
    assert len(results.final_point) == 2
    with pytest.raises(AssertionError, match="did not load a solution"):
        assert_kkt(m, results)


def test_max_iter_is_reported_as_such():
    m = hs071()
    results = solve(m, options={"max_iter": 2})
    assert results.solver.termination_condition == TerminationCondition.maxIterations
    assert not check_optimal_termination(results)
    assert m.x[2].value == 5  # initial value untouched
    assert results.solver.iterations == 2


def test_limited_memory_mode_skips_the_hessian():
    nlp = CasadiNLP(hs071(), exact_hessian=False)
    assert nlp.hessian_rows.size == 0
    m = hs071()
    results = solve(m, options={"hessian_approximation": "limited-memory", "tol": 1e-9})
    assert check_optimal_termination(results)
    assert pyo.value(m.obj) == pytest.approx(HS071_OBJECTIVE, rel=1e-7)
    assert_kkt(m, results)


def test_warm_start_from_stored_multipliers_needs_few_iterations():
    m = hs071()
    cold = solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(cold)
    warm = solve(m, options={"tol": 1e-10, "mu_init": 1e-9}, warm_start=True)
    assert check_optimal_termination(warm)
    assert warm.solver.iterations < cold.solver.iterations
    assert pyo.value(m.obj) == pytest.approx(HS071_OBJECTIVE, rel=1e-8)
    assert_kkt(m, warm)


def test_scaling_factor_suffix_reaches_ipopt():
    def build():
        m = pyo.ConcreteModel()
        m.b = pyo.Block()
        m.b.p = pyo.Var(initialize=1e5, bounds=(1e4, 1e6))  # a pressure-like variable [Pa]
        m.q = pyo.Var(initialize=1.0)
        m.obj = pyo.Objective(expr=(m.b.p / 1e5 - 2) ** 2 + (m.q - 1) ** 2)
        m.b.link = pyo.Constraint(expr=m.b.p * 1e-5 * m.q == 3.0)
        return m

    plain = build()
    scaled = build()
    scaled.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    scaled.b.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    scaled.b.scaling_factor[scaled.b.p] = 1e-5
    scaled.scaling_factor[scaled.obj] = 10.0
    r_plain = solve(plain, options={"tol": 1e-10})
    r_scaled = solve(scaled, options={"tol": 1e-10})
    assert check_optimal_termination(r_plain) and check_optimal_termination(r_scaled)
    assert pyo.value(scaled.b.p) == pytest.approx(pyo.value(plain.b.p), rel=1e-6)
    # The iteration path differs only if IPOPT saw the factors.
    assert not np.allclose(
        r_plain.history["dual_infeasibility"].iloc[:3],
        r_scaled.history["dual_infeasibility"].iloc[:3],
    )
    assert_kkt(scaled, r_scaled)


def _expression_zoo():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.3, units=pyo.units.m)
    m.y = pyo.Var(initialize=0.7)
    m.z = pyo.Var(initialize=1.4)
    m.k = pyo.Param(initialize=2.5, mutable=True)
    m.fixed = pyo.Var(initialize=0.25)
    m.fixed.fix()
    m.e = pyo.Expression(expr=m.y * m.z + m.k)
    terms = [
        pyo.sin(m.y), pyo.cos(m.y), pyo.tan(m.y), pyo.asin(m.y / 2), pyo.acos(m.y / 2),
        pyo.atan(m.y), pyo.sinh(m.y), pyo.cosh(m.y), pyo.tanh(m.y), pyo.exp(m.y),
        pyo.log(m.z), pyo.log10(m.z), pyo.sqrt(m.z), abs(m.y - 1), m.z**m.y, m.k**m.y,
        m.y**3, m.y**0.5, m.y / m.z, -m.z, 3.0 * m.y, m.e * m.e, m.fixed * m.y,
        pyo.Expr_if(IF=m.y <= 0.5, THEN=m.y, ELSE=m.z * m.y),
        pyo.Expr_if(IF=pyo.inequality(0.0, m.y, 1.0), THEN=2 * m.z, ELSE=m.z),
        m.x / pyo.units.m + m.y,
    ]
    return m, terms


def test_every_expression_type_matches_pyomo_values():
    m, terms = _expression_zoo()
    converter = PyomoToCasadi()
    converted = [converter.convert(t, "zoo") for t in terms]
    function = ca.Function("zoo", [ca.vertcat(*converter.symbols)], [ca.vertcat(*converted)])
    rng = np.random.default_rng(1)
    for _ in range(5):
        m.x.set_value(float(rng.uniform(0.2, 2.0)))
        m.y.set_value(float(rng.uniform(0.1, 0.95)))  # inside asin/acos(y/2) and the Expr_ifs
        m.z.set_value(float(rng.uniform(0.2, 2.0)))
        x = [v.value for v in converter.variables]
        expected = np.array([pyo.value(t) for t in terms])
        assert np.asarray(function(x)).ravel() == pytest.approx(expected, rel=1e-13)
    assert all(v is not m.fixed for v in converter.variables)


def test_named_expressions_are_converted_once():
    """Two uses of a named Expression share its converted graph; the same sub-expression
    written out twice (Pyomo builds two trees) converts twice: exp, sin and their product."""
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.0)
    m.shared = pyo.Expression(expr=pyo.exp(m.x) * pyo.sin(m.x))
    converter = PyomoToCasadi()
    a = converter.convert(m.shared + 1)
    b = converter.convert(m.shared * 2)
    assert ca.depends_on(a, converter.symbols[0]) and ca.depends_on(b, converter.symbols[0])
    converter = PyomoToCasadi()
    written_out = [converter.convert(pyo.exp(m.x) * pyo.sin(m.x) + 1),
                   converter.convert(pyo.exp(m.x) * pyo.sin(m.x) * 2)]
    assert ca.n_nodes(ca.vertcat(a, b)) == ca.n_nodes(ca.vertcat(*written_out)) - 3


def test_unsupported_components_raise_naming_the_component():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.0)
    m.ext = pyo.ExternalFunction(library="nonexistent.so", function="f")
    m.uses_external = pyo.Constraint(expr=m.ext(m.x) == 0)
    with pytest.raises(UnsupportedExpressionError, match="uses_external"):
        CasadiNLP(m)

    m2 = pyo.ConcreteModel()
    m2.x = pyo.Var(initialize=1.0)
    m2.b = pyo.BooleanVar()
    m2.obj = pyo.Objective(expr=m2.x**2)
    m2.rule = pyo.LogicalConstraint(expr=m2.b.implies(m2.b))
    with pytest.raises(UnsupportedExpressionError, match="rule"):
        CasadiNLP(m2)

    m3 = pyo.ConcreteModel()
    m3.n = pyo.Var(domain=pyo.Integers, initialize=1)
    m3.obj = pyo.Objective(expr=m3.n**2)
    with pytest.raises(UnsupportedExpressionError, match="discrete"):
        CasadiNLP(m3)


def test_two_active_objectives_are_rejected():
    m = box_model()
    m.second = pyo.Objective(expr=m.x)
    with pytest.raises(ValueError, match="2 active objectives"):
        solve(m)


def _finite_difference_model():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(range(4), initialize={0: 0.4, 1: 1.3, 2: -0.7, 3: 2.1})
    m.obj = pyo.Objective(expr=pyo.exp(m.x[0] * m.x[1]) + m.x[2] ** 4 * pyo.sin(m.x[3]))
    m.c1 = pyo.Constraint(expr=m.x[0] ** 2 * m.x[2] + pyo.log(1 + m.x[3] ** 2) == 1)
    m.c2 = pyo.Constraint(expr=m.x[1] / (1 + m.x[0] ** 2) - pyo.atan(m.x[2] * m.x[3]) <= 4)
    m.c3 = pyo.Constraint(expr=pyo.sqrt(m.x[1] ** 2 + m.x[3] ** 2) * m.x[0] >= -2)
    return m


def test_jacobian_and_hessian_match_finite_differences():
    nlp = CasadiNLP(_finite_difference_model())
    x = nlp.initial_point()
    lam = np.array([0.7, -1.3, 2.2])
    sigma = 0.8
    h = 1e-6

    def g(x):
        return nlp.objective_and_constraints(x)[1].copy()

    def lagrangian_gradient(x):
        grad = sigma * nlp.objective_gradient(x).copy()
        jac = np.zeros((nlp.m, nlp.n))
        jac[nlp.jacobian_rows, nlp.jacobian_cols] = nlp.jacobian_values(x)
        return grad + jac.T @ lam

    jac = np.zeros((nlp.m, nlp.n))
    jac[nlp.jacobian_rows, nlp.jacobian_cols] = nlp.jacobian_values(x)
    hess = np.zeros((nlp.n, nlp.n))
    hess[nlp.hessian_rows, nlp.hessian_cols] = nlp.hessian_values(x, sigma, lam)
    assert np.all(nlp.hessian_rows >= nlp.hessian_cols)  # lower triangle
    hess = np.tril(hess) + np.tril(hess, -1).T
    jac_fd = np.zeros_like(jac)
    hess_fd = np.zeros_like(hess)
    for j in range(nlp.n):
        step = np.zeros(nlp.n)
        step[j] = h
        jac_fd[:, j] = (g(x + step) - g(x - step)) / (2 * h)
        hess_fd[:, j] = (lagrangian_gradient(x + step) - lagrangian_gradient(x - step)) / (2 * h)
    assert jac == pytest.approx(jac_fd, rel=1e-7, abs=1e-8)
    assert hess == pytest.approx(hess_fd, rel=1e-6, abs=1e-7)


def test_kkt_certificate_rejects_perturbed_points_and_wrong_multipliers():
    m = hs071()
    results = solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(results)
    report = assert_kkt(m, results)
    assert report.n_variables == 4 and report.n_constraints == 2

    m.x[2].set_value(m.x[2].value + 1e-3)
    with pytest.raises(AssertionError, match="primal infeasibility"):
        assert_kkt(m, results)
    m.x[2].set_value(results.final_point[m.x[2]])

    results.multipliers.constraints[m.product] *= 1.01
    report = kkt_certificate(m, results)
    assert not report.passed()
    assert report.stationarity_relative > 1e-4
    assert "stationarity_relative" in set(report.worst["kind"])

    results.multipliers.constraints[m.product] *= -1.0 / 1.01  # wrong sign
    report = kkt_certificate(m, results)
    assert report.sign_violation > 0.1


def test_kkt_passed_is_a_python_bool_for_numpy_residuals():
    """Residuals computed with numpy are numpy floats; ``passed()`` must still give a ``bool``
    (the benchmark writes it to JSON, which rejects ``numpy.bool_``)."""
    import pandas as pd

    from uav_pyomo.solver.kkt import KKTReport

    for residual, expected in ((np.float64(1e-9), True), (np.float64(1e-3), False)):
        report = KKTReport(residual, residual, residual, residual, residual, np.float64(0.0),
                           pd.DataFrame(), n_variables=1, n_constraints=1)
        assert report.passed() is expected


def test_kkt_complementarity_is_measured_against_the_objective():
    """An inactive constraint written with variables on both sides (bound 0, slack 3e4): a
    multiplier at dual-tolerance level is complementary (its product is negligible against the
    objective), one whose product is a visible part of the objective is not."""
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.0)
    m.capacity = pyo.Var(initialize=3.0e4)
    m.capacity.fix()
    m.obj = pyo.Objective(expr=(m.x - 2.0) ** 2 + 1.0e4)
    m.limit = pyo.Constraint(expr=m.x - m.capacity <= 0.0)
    results = solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(results)
    assert results.constraint_violation == 0.0  # the only row is inactive (slack 3e4)
    slack = pyo.value(m.capacity - m.x)
    for multiplier, passes in ((-2e-10, True), (-1e-3, False)):
        results.multipliers.constraints[m.limit] = multiplier
        report = kkt_certificate(m, results)
        assert report.complementarity == pytest.approx(abs(multiplier) * slack / (1.0 + 1.0e4))
        assert report.passed() is passes, report.summary()


def test_kkt_feasibility_of_inequalities_follows_ipopts_bound_relaxation():
    """IPOPT relaxes an inequality's original bound by 1e-8 max(1, |bound|) before scaling: its
    optimum of a radius held below a thickness (bound 0, scaled 1e3) sits 1e-8 past the bound,
    1e-5 scaled. The certificate accepts that, rejects a violation beyond the relaxation, and
    keeps the scaled measure for an equality."""
    m = pyo.ConcreteModel()
    m.radius = pyo.Var(initialize=0.001, bounds=(0.0, 0.05))
    m.thickness = pyo.Var(initialize=0.003)
    m.thickness.fix()
    m.obj = pyo.Objective(expr=-100.0 * m.radius)
    m.within = pyo.Constraint(expr=m.radius - m.thickness <= 0.0)
    m.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    m.scaling_factor[m.within] = 1e3
    results = solve(m, options={"tol": 1e-10})
    assert check_optimal_termination(results)
    assert m.radius.value - 0.003 == pytest.approx(1e-8, rel=1e-3)
    report = assert_kkt(m, results)
    assert report.primal_infeasibility_scaled == pytest.approx(1e-8, rel=1e-3)
    m.radius.set_value(0.003 + 1e-5)
    assert kkt_certificate(m, results).primal_infeasibility_scaled == pytest.approx(1e-5, rel=1e-6)
    m.within.deactivate()
    m.pinned = pyo.Constraint(expr=m.radius - m.thickness == 0.0)
    m.scaling_factor[m.pinned] = 1e3
    m.radius.set_value(0.003 + 1e-8)
    assert kkt_certificate(m).primal_infeasibility_scaled == pytest.approx(1e-5, rel=1e-3)


def test_pyomo_cyipopt_interface_cross_check():
    from pyomo.contrib.pynumero.asl import AmplInterface

    if not AmplInterface.available():
        pytest.skip("PyNumero's ASL library is not built here (no registry ships it)")
    m = hs071()
    pyo.SolverFactory("cyipopt").solve(m)
    reference = pyo.value(m.obj)
    m2 = hs071()
    solve(m2)
    assert pyo.value(m2.obj) == pytest.approx(reference, rel=1e-7)


def test_reverse_tape_matches_finite_differences():
    m, terms = _expression_zoo()
    rng = np.random.default_rng(4)
    for _ in range(3):
        m.x.set_value(float(rng.uniform(0.2, 2.0)))
        m.y.set_value(float(rng.uniform(0.1, 0.95)))
        m.z.set_value(float(rng.uniform(0.2, 2.0)))
        weights = rng.standard_normal(len(terms))
        tape = ReverseTape(terms)
        assert tape.root_values == pytest.approx([pyo.value(t) for t in terms], rel=1e-12)
        gradient = tape.gradient(weights)
        h = 1e-6
        for var, derivative in zip(tape.variables, gradient):
            x0 = var.value
            var.set_value(x0 + h)
            upper = sum(w * pyo.value(t) for w, t in zip(weights, terms))
            var.set_value(x0 - h)
            lower = sum(w * pyo.value(t) for w, t in zip(weights, terms))
            var.set_value(x0)
            assert derivative == pytest.approx((upper - lower) / (2 * h), rel=1e-6, abs=1e-7)


def test_reverse_tape_on_a_deep_shared_graph_matches_the_analytic_gradient():
    """A chain of 300 named Expressions, each used by the next and by a root of its own: every
    node's adjoint must be complete before it passes to its children (level order)."""
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.3)
    m.y = pyo.Var(initialize=0.4)
    m.levels = pyo.RangeSet(0, 299)
    m.chain = pyo.Expression(m.levels, rule=lambda b, k: m.x if k == 0 else b.chain[k - 1] * (1 + 0.01 * m.y))
    roots = [m.chain[k] + m.y for k in m.levels]
    weights = np.linspace(-1.0, 2.0, len(roots))
    tape = ReverseTape(roots)
    assert [id(v) for v in tape.variables] == [id(m.x), id(m.y)]
    k = np.arange(300)
    growth = 1 + 0.01 * m.y.value
    d_x = np.sum(weights * growth**k)
    d_y = np.sum(weights * (1.0 + m.x.value * k * 0.01 * growth ** np.maximum(k - 1, 0)))
    np.testing.assert_allclose(tape.gradient(weights), [d_x, d_y], rtol=1e-13)
    assert tape.root_values == pytest.approx([pyo.value(r) for r in roots], rel=1e-14)


def test_long_linear_expressions_convert_exactly():
    m = pyo.ConcreteModel()
    m.i = pyo.RangeSet(0, 11)
    m.w = pyo.Var(m.i, initialize=lambda m, i: 0.1 * i - 0.3)
    m.scale = pyo.Param(initialize=1.5, mutable=True)
    m.w[4].fix(2.0)  # a fixed variable folds into the constant
    expr = sum((i + 1) * m.w[i] for i in m.i) + m.scale * m.w[1] + 7.0
    assert type(expr).__name__ == "LinearExpression"
    converter = PyomoToCasadi()
    converted = converter.convert(expr)
    function = ca.Function("linear", [ca.vertcat(*converter.symbols)], [converted])
    assert len(converter.variables) == 11
    values = [v.value for v in converter.variables]
    assert float(function(values)) == pytest.approx(pyo.value(expr), rel=1e-14)


def test_a_converted_nlp_is_reused_and_sees_new_bounds():
    m = hs071()
    nlp = CasadiNLP(m)
    results = solve(m, nlp=nlp)
    assert check_optimal_termination(results)
    assert results.timing["conversion"] == 0.0 and results.timing["derivatives"] == 0.0
    assert pyo.value(m.obj) == pytest.approx(HS071_OBJECTIVE, rel=1e-7)
    assert_kkt(m, results)
    # a tighter bound on x1 (the NLP reads bounds at every solve): x1 = 1 was active, now 1.2
    m.x[1].setlb(1.2)
    results = solve(m, nlp=nlp)
    assert check_optimal_termination(results)
    assert m.x[1].value == pytest.approx(1.2, abs=1e-7)
    assert_kkt(m, results)
    fresh = hs071()
    fresh.x[1].setlb(1.2)
    solve(fresh)
    assert pyo.value(m.obj) == pytest.approx(pyo.value(fresh.obj), rel=1e-9)


@pytest.mark.parametrize("change,reason", [
    (lambda m: m.x[2].fix(4.0), "variable x[2] has been fixed"),
    (lambda m: m.y.set_value(1.0), "value of y has changed"),
    (lambda m: m.y.unfix(), "set of fixed variables has changed"),
    (lambda m: m.p.set_value(3.0), "value of p has changed"),
    (lambda m: m.extra.deactivate(), "set of active constraints has changed"),
    (lambda m: setattr(m.obj, "sense", pyo.maximize), "sense of objective obj has changed"),
])
def test_a_stale_nlp_is_refused_with_the_reason(change, reason):
    m = pyo.ConcreteModel()
    m.x = pyo.Var([1, 2], initialize=1.0)
    m.y = pyo.Var(initialize=2.0)
    m.y.fix()
    m.p = pyo.Param(initialize=1.0, mutable=True)
    m.obj = pyo.Objective(expr=(m.x[1] - m.p) ** 2 + (m.x[2] - m.y) ** 2)
    m.extra = pyo.Constraint(expr=m.x[1] + m.x[2] >= 0.0)
    nlp = CasadiNLP(m)
    assert nlp.stale_reason() is None
    change(m)
    assert reason in nlp.stale_reason()
    with pytest.raises(ValueError, match="no longer matches"):
        solve(m, nlp=nlp)


def test_nlp_of_another_model_or_without_hessian_is_refused():
    m, other = hs071(), hs071()
    with pytest.raises(ValueError, match="built for model"):
        solve(m, nlp=CasadiNLP(other))
    without_hessian = CasadiNLP(m, exact_hessian=False)
    with pytest.raises(ValueError, match="no exact Hessian"):
        solve(m, nlp=without_hessian)
    results = solve(m, nlp=without_hessian, options={"hessian_approximation": "limited-memory"})
    assert check_optimal_termination(results)


def test_feasibility_problem_holds_relaxes_and_leaves_the_model_alone():
    """Square system x + y = 3, x y = 2 with x held at 2.5 after relaxing its bounds: y = 0.5;
    the objective, the inequality x <= 1.5 and x's bounds do not apply."""
    m = pyo.ConcreteModel()
    m.x = pyo.Var(bounds=(0.0, 2.0), initialize=2.5)
    m.y = pyo.Var(bounds=(1.0, 3.0), initialize=1.2)
    m.z = pyo.Var(initialize=0.0)
    m.obj = pyo.Objective(expr=(m.x - 1.0) ** 2 + m.y ** 2 + m.z ** 2)
    m.total = pyo.Constraint(expr=m.x + m.y + m.z == 3.0)
    m.relation = pyo.Constraint(expr=m.z == m.x * m.y - 1.25)
    m.cap = pyo.Constraint(expr=m.x <= 1.5)
    nlp = CasadiNLP(m)
    square = FeasibilityProblem(nlp, hold=[m.x], relax=[m.x, m.y])
    results = solve(m, nlp=square)
    assert check_optimal_termination(results)
    # y + z = 0.5 and z = 2.5 y - 1.25 -> y = 0.5, z = 0 (y below its bound of 1, relaxed)
    assert (m.x.value, m.y.value, m.z.value) == pytest.approx((2.5, 0.5, 0.0), abs=1e-8)
    assert m.x.bounds == (0.0, 2.0) and m.y.bounds == (1.0, 3.0) and m.cap.active
    assert m.obj.active and not m.x.fixed
    # the same NLP then solves the full problem
    results = solve(m, nlp=nlp)
    assert check_optimal_termination(results)
    assert_kkt(m, results)
    assert m.x.value <= 1.5 + 1e-7 and m.y.value >= 1.0 - 1e-7  # IPOPT: tol 1e-8, scaled


def test_constraint_violated_by_fixed_values_is_infeasible_without_ipopt():
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.3)
    m.mass = pyo.Var(initialize=4.0)
    m.mass.fix()
    m.obj = pyo.Objective(expr=(m.x - 1.0) ** 2)
    m.mtow = pyo.Constraint(expr=m.mass <= 3.75)
    m.tiny_violation = pyo.Constraint(expr=m.mass <= 4.0 - 1e-6)  # within constr_viol_tol
    results = solve(m)
    assert results.solver.termination_condition == TerminationCondition.infeasible
    assert results.solver.iterations == 0 and results.timing["ipopt"] == 0.0
    message = results.solver.message
    assert "1 constraint(s)" in message and "mtow: 4 outside [None, 3.75]" in message
    assert not results.solution_loaded and m.x.value == 0.3
    assert results.final_point[m.x] == 0.3
    # the tolerance is IPOPT's: loosened past the violation, the row is left to IPOPT
    assert CasadiNLP(m).violated_constant_rows(1.0) == []
