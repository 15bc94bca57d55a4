"""Model diagnostics: degrees of freedom, structural singularity and violated constraints.

These answer the questions users ask most when IPOPT fails: how many degrees of freedom does the
model have, is the equality system structurally singular (and where), and which constraints are
violated at the last iterate. They work on the Pyomo model directly (variables found with
``identify_variables``), not on the solver's CasADi functions.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from pyomo.common.numeric_types import native_numeric_types
from pyomo.core.base.var import VarData
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from uav_pyomo.solver.pyomo_ad import ReverseTape


class _VariableFinder:
    """Free variables of expressions, each named Expression walked once.

    ``identify_variables`` walks a named Expression again wherever it is used, which costs
    ``N^3`` on vortex-lattice systems sharing ``N^2`` influence coefficients.
    """

    def __init__(self) -> None:
        self._named: dict[int, tuple[object, tuple]] = {}

    def __call__(self, expr) -> dict:
        found: dict[int, object] = {}
        stack = [expr]
        while stack:
            node = stack.pop()
            if type(node) in native_numeric_types:
                continue
            if isinstance(node, VarData):
                if not node.fixed:
                    found[id(node)] = node
                continue
            if getattr(node, "is_named_expression_type", lambda: False)():
                cached = self._named.get(id(node))
                if cached is None:
                    cached = (node, tuple(self(node.expr).values()) if node.expr is not None
                              else ())
                    self._named[id(node)] = cached
                for var in cached[1]:
                    found[id(var)] = var
                continue
            if not node.is_potentially_variable():
                continue
            stack.extend(node.args)
        return found


def _equality_incidence(model):
    constraints = []
    variables = []
    index: dict[int, int] = {}
    rows, cols = [], []
    variables_of = _VariableFinder()
    for con in model.component_data_objects(pyo.Constraint, active=True, descend_into=True):
        if not con.equality:
            continue
        row = len(constraints)
        constraints.append(con)
        for var in variables_of(con.body).values():
            col = index.setdefault(id(var), len(variables))
            if col == len(variables):
                variables.append(var)
            rows.append(row)
            cols.append(col)
    return constraints, variables, rows, cols


def degrees_of_freedom(model) -> int:
    """Free variables in active equality constraints minus the number of those constraints.

    Zero for a fully specified analysis (a square system); inequalities and the objective do not
    count, as in IDAES.
    """
    constraints, variables, _, _ = _equality_incidence(model)
    return len(variables) - len(constraints)


@dataclass
class StructuralReport:
    """Result of a maximum matching between active equality constraints and free variables.

    Attributes
    ----------
    unmatched_constraints : list of str
        Equality constraints that no variable can be assigned to: over-specified or redundant
        equations (structurally singular system).
    unmatched_variables : list of str
        Variables left over by the matching: degrees of freedom (or under-specified equations
        in a system meant to be square).
    """

    unmatched_constraints: list[str]
    unmatched_variables: list[str]

    @property
    def structurally_nonsingular(self) -> bool:
        """Whether every equality constraint has a variable of its own."""
        return not self.unmatched_constraints


def structural_analysis(model) -> StructuralReport:
    """Match equality constraints to variables (the Dulmage-Mendelsohn test for singularity)."""
    constraints, variables, rows, cols = _equality_incidence(model)
    if not constraints:
        return StructuralReport([], [v.name for v in variables])
    incidence = csr_matrix(
        (np.ones(len(rows)), (rows, cols)), shape=(len(constraints), len(variables))
    )
    matching = maximum_bipartite_matching(incidence, perm_type="column")
    matched_columns = set(int(c) for c in matching if c >= 0)
    return StructuralReport(
        unmatched_constraints=[c.name for c, match in zip(constraints, matching) if match < 0],
        unmatched_variables=[v.name for j, v in enumerate(variables) if j not in matched_columns],
    )


@contextlib.contextmanager
def _values_at(point):
    saved = [(var, var.value) for var in point] if point is not None else []
    try:
        for var, val in (point.items() if point is not None else []):
            var.set_value(val, skip_validation=True)
        yield
    finally:
        for var, val in saved:
            var.set_value(val, skip_validation=True)


def _doc(component) -> str:
    parent = component.parent_component()
    if parent.doc:
        return parent.doc
    if parent.local_name.endswith("_disc_eq"):
        return "pyomo.dae collocation equation"
    return ""


def constraint_violations(model, point=None, top: int = 10, tol: float = 0.0) -> pd.DataFrame:
    """The most violated active constraints and variable bounds.

    Parameters
    ----------
    model : pyomo Block
    point : mapping of VarData to float, optional
        Evaluate there instead of at the current values (for example ``results.final_point`` of
        a failed solve); the model's values are restored afterwards.
    top : int
        Number of rows returned.
    tol : float
        Only violations above ``tol`` are listed.

    Returns
    -------
    pandas.DataFrame
        Columns ``component``, ``kind`` (``constraint`` or ``bound``), ``value``, ``lower``,
        ``upper``, ``violation``, ``error`` (why the value could not be computed), ``doc`` (the
        component's documentation), largest violation first.
    """
    rows = []
    with _values_at(point):
        # one tape for all bodies: the named Expressions they share are evaluated once
        # (pyo.value walks them again in every constraint)
        tape = ReverseTape([])
        for con in model.component_data_objects(pyo.Constraint, active=True, descend_into=True):
            lower, body_expr, upper = con.to_bounded_expression(evaluate_bounds=True)
            try:
                body = tape.value(body_expr)
            except (ValueError, TypeError, ZeroDivisionError, OverflowError) as err:
                rows.append((con.name, "constraint", np.nan, lower, upper, np.inf,
                             str(err) or type(err).__name__, _doc(con)))
                continue
            lb = -np.inf if lower is None else lower
            ub = np.inf if upper is None else upper
            violation = max(lb - body, body - ub, 0.0)
            if violation > tol:
                rows.append((con.name, "constraint", body, lower, upper, violation, "",
                             _doc(con)))
        for var in model.component_data_objects(pyo.Var, descend_into=True):
            if var.fixed or var.value is None:
                continue
            lb = -np.inf if var.lb is None else var.lb
            ub = np.inf if var.ub is None else var.ub
            violation = max(lb - var.value, var.value - ub, 0.0)
            if violation > tol:
                rows.append((var.name, "bound", var.value, var.lb, var.ub, violation, "",
                             _doc(var)))
    table = pd.DataFrame(
        rows,
        columns=["component", "kind", "value", "lower", "upper", "violation", "error", "doc"],
    )
    return table.sort_values("violation", ascending=False).head(top).reset_index(drop=True)
