"""Cubic-spline tables (uav_pyomo.blocks.interpolation) against scipy, inside Pyomo and CasADi.

Expected values come from scipy's own splines (``CubicSpline``, ``RectBivariateSpline``), which
compute the same interpolants by other algorithms (B-spline collocation for the 2-D case).
"""

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.core.expr.visitor import identify_variables
from pyomo.util.check_units import assert_units_consistent
from scipy.interpolate import CubicSpline, RectBivariateSpline

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.blocks.interpolation import CubicTable1D, CubicTable2D, build_table, initialize_table
from uav_pyomo.solver import CasadiNLP, solve

u = pyo.units
X = np.array([0.0, 0.3, 0.45, 1.0, 1.6, 2.0, 3.1])
Y = np.sin(X) + 0.2 * X**2
POINTS = np.array([-0.2, 0.0, 0.1, 0.3, 0.44, 0.9, 1.55, 2.5, 3.1, 3.3])  # incl. grid points, extrapolation


@pytest.mark.parametrize("boundary", ["natural", "clamped", "not-a-knot"])
def test_1d_table_equals_scipy_cubic_spline(boundary):
    table, reference = CubicTable1D(X, Y, boundary), CubicSpline(X, Y, bc_type=boundary)
    for order in range(4):
        np.testing.assert_allclose(table.evaluate(POINTS, order), reference(POINTS, order), rtol=1e-11,
                                   atol=1e-11 * np.abs(reference(X, order)).max(), err_msg=f"derivative {order}")


def test_2d_not_a_knot_table_equals_rect_bivariate_spline():
    x, y = np.array([0.0, 0.5, 1.2, 2.0, 2.4]), np.array([-1.0, 0.0, 0.7, 1.5, 3.0, 3.5])
    z = np.cos(x)[:, None] * np.exp(0.3 * y)[None, :] + 0.1 * np.outer(x, y)
    table, reference = CubicTable2D(x, y, z, "not-a-knot"), RectBivariateSpline(x, y, z, kx=3, ky=3, s=0)
    px, py = np.meshgrid(np.linspace(0.0, 2.4, 9), np.linspace(-1.0, 3.5, 11))
    px, py = px.ravel(), py.ravel()
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        np.testing.assert_allclose(table.evaluate(px, py, dx, dy), reference.ev(px, py, dx, dy), rtol=1e-10,
                                   atol=1e-10 * np.abs(z).max(), err_msg=f"d{dx}{dy}")


def test_2d_natural_table_is_the_tensor_product_of_1d_natural_splines():
    x, y = np.array([0.0, 1.0, 1.5, 3.0]), np.array([0.0, 2.0, 2.5, 4.0, 5.0])
    z = np.add.outer(x**2, np.sqrt(y + 1.0))
    table = CubicTable2D(x, y, z)
    for px, py in ((0.3, 4.5), (2.2, 0.1), (1.5, 2.5)):
        along_y = [CubicSpline(y, row, bc_type="natural")(py) for row in z]
        assert table.evaluate(px, py) == pytest.approx(CubicSpline(x, along_y, bc_type="natural")(px), rel=1e-12)


def table_model(table, points):
    m = pyo.ConcreteModel()
    m.table = pyo.Block()
    build_table(m.table, pyo.Set(initialize=range(len(points))), table, u.N, u.m)
    for c, x in enumerate(points):
        m.table.argument[c].fix(x)
    initialize_table(m.table)
    return m


def test_pyomo_table_values_units_and_leaf_argument():
    table = CubicTable1D(X, Y, "natural")
    m = table_model(table, POINTS)
    assert_units_consistent(m)
    values = [pyo.value(m.table.value[c]) for c in range(len(POINTS))]
    np.testing.assert_allclose(values, table.evaluate(POINTS), rtol=1e-13)
    # the piecewise polynomial refers to its own normalised argument only (fast walks)
    assert [v.name for v in identify_variables(m.table.value[0].expr)] == ["table.normalized_argument[0]"]


def test_exact_derivatives_through_casadi_and_an_optimum():
    """Gradient of the converted NLP equals the spline's derivative; IPOPT finds the spline's
    minimum where scipy's derivative vanishes (exact first and second derivatives)."""
    table = CubicTable1D(X, -Y * (3.2 - X), "not-a-knot")
    m = table_model(table, [1.3])
    m.table.argument[0].unfix()
    m.objective = pyo.Objective(expr=m.table.value[0] / u.N)
    nlp = CasadiNLP(m)
    point = nlp.initial_point()
    gradient = dict(zip((v.name for v in nlp.variables), nlp.objective_gradient(point)))
    span = X[-1] - X[0]
    t = (1.3 - X[0]) / span
    assert gradient["table.normalized_argument[0]"] == pytest.approx(table.evaluate(1.3, 1) * span, rel=1e-12)
    assert point[[v.name for v in nlp.variables].index("table.normalized_argument[0]")] == pytest.approx(t)
    results = solve(m, options={"tol": 1e-12})
    assert pyo.check_optimal_termination(results)
    reference = CubicSpline(X, -Y * (3.2 - X), bc_type="not-a-knot")
    roots = [r for r in reference.derivative().roots(extrapolate=False) if reference(r, 2) > 0]
    assert pyo.value(m.table.argument[0]) == pytest.approx(roots[0], rel=1e-8)


def test_2d_table_in_pyomo():
    x, y = np.linspace(0.0, 1.0, 5), np.linspace(10.0, 20.0, 4)
    table = CubicTable2D(x, y, np.add.outer(np.exp(x), 0.01 * y**2))
    m = pyo.ConcreteModel()
    m.table = pyo.Block()
    build_table(m.table, pyo.Set(initialize=[0, 1]), table, u.N, (u.dimensionless, u.m))
    for c, (px, py) in enumerate(((0.12, 13.0), (0.9, 19.5))):
        m.table.argument_x[c].fix(px)
        m.table.argument_y[c].fix(py)
    initialize_table(m.table)
    assert_units_consistent(m)
    for c, (px, py) in enumerate(((0.12, 13.0), (0.9, 19.5))):
        assert pyo.value(m.table.value[c]) == pytest.approx(table.evaluate(px, py), rel=1e-13)


def test_bad_grids_are_rejected_with_the_field_name():
    with pytest.raises(DomainError, match="x"):
        CubicTable1D([0.0, 1.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(DomainError, match="y"):
        CubicTable1D([0.0, 1.0, 2.0], [1.0, 2.0])
    with pytest.raises(DomainError, match="boundary"):
        CubicTable1D([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], "periodic")
