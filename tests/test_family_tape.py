"""The certificate's tape by shape family equals the node-by-node reverse tape."""

import sys
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest

from uav_pyomo.solver.family_tape import FamilyTape
from uav_pyomo.solver.pyomo_ad import ReverseTape

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_aero import build_model as wing_and_tail  # noqa: E402
from test_solver import _expression_zoo  # noqa: E402


def assert_same_as_reverse_tape(roots, rng, rtol=1e-12):
    """Values and a random weighted gradient of both tapes agree (columns matched by Var)."""
    weights = rng.standard_normal(len(roots))
    family, reverse = FamilyTape(roots), ReverseTape(roots)
    assert len(family.variables) == len(reverse.variables)
    np.testing.assert_allclose(family.root_values, reverse.root_values, rtol=rtol, atol=1e-14)
    column = {id(var): j for j, var in enumerate(reverse.variables)}
    expected = reverse.gradient(weights)[[column[id(var)] for var in family.variables]]
    gradient = family.gradient(weights)
    np.testing.assert_allclose(gradient, expected, rtol=rtol,
                               atol=rtol * max(1.0, np.abs(expected).max()))


def test_every_expression_type_shared_nodes_and_bilinear_sums():
    m, terms = _expression_zoo()
    shared = m.y * m.z + 1.0  # one Python object in several expressions (not named)
    m.i = pyo.RangeSet(0, 20)
    m.g = pyo.Var(m.i, initialize=lambda m, i: 0.1 * i + 0.3)
    m.c = pyo.Expression(m.i, rule=lambda m, i: m.y * i + m.z)
    m.twice = pyo.Expression(expr=shared * 2)
    terms += [
        shared * shared, shared + shared, shared / 3 + m.x, pyo.sqrt(shared), m.twice + shared,
        m.x,  # a leaf root
        sum(m.c[i] * m.g[i] for i in m.i),  # a bilinear sum, recorded in bulk
        sum(m.c[i] * m.g[20 - i] for i in m.i) + sum(m.g[i] * m.g[i] for i in m.i),
        sum(m.c[i] * m.c[i] for i in m.i),
        sum(m.c[i] * m.g[i] for i in m.i if i != 3) + 2.0 * m.g[3],  # numbers as factors
        sum((i + 1.5) * m.g[i] for i in m.i) + m.x,  # a linear expression and a new variable
        sum(m.c[i] * m.g[i] for i in m.i) * m.k,  # a Param: left to the walk
        pyo.log(m.z) + 1.0, pyo.log(m.z) + 2.0,  # one family of two instances
    ]
    rng = np.random.default_rng(3)
    for _ in range(3):
        m.x.set_value(float(rng.uniform(0.2, 2.0)))
        m.y.set_value(float(rng.uniform(0.1, 0.95)))
        m.z.set_value(float(rng.uniform(0.2, 2.0)))
        assert_same_as_reverse_tape(terms, rng)


def test_deep_named_expressions_are_swept_in_order():
    """A chain of 2000 named Expressions (deeper than Python's recursion limit allows to
    recurse), each used by the next and by a root of its own."""
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.3)
    m.y = pyo.Var(initialize=0.4)
    m.levels = pyo.RangeSet(0, 1999)
    m.chain = pyo.Expression(
        m.levels, rule=lambda b, k: m.x if k == 0 else b.chain[k - 1] * (1 + 1e-4 * m.y))
    assert_same_as_reverse_tape([m.chain[k] + m.y for k in m.levels], np.random.default_rng(0),
                                rtol=1e-11)


@pytest.mark.parametrize("geometry", ["free", "fixed"])
def test_vortex_lattice_wing_and_tail(geometry):
    """Influence coefficients sharing Biot-Savart segments and circulation systems."""
    m = wing_and_tail(3, 9, 2, geometry)
    roots = [c.body for c in m.component_data_objects(pyo.Constraint, active=True)]
    rng = np.random.default_rng(1)
    for var in m.component_data_objects(pyo.Var):
        if not var.fixed and var.value is not None:
            var.set_value(var.value * (1.0 + 0.01 * rng.standard_normal()), skip_validation=True)
    assert_same_as_reverse_tape(roots, rng)
