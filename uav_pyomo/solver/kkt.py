"""Independent KKT certificate of a solved Pyomo model.

The certificate re-derives every derivative it needs by reverse-mode differentiation directly on
the Pyomo expression graph (:class:`uav_pyomo.solver.family_tape.FamilyTape`, evaluated in numpy
by families of expressions of one shape; two sweeps: the objective gradient and ``J' y``), so it
shares nothing with the CasADi functions the solver used: a wrong conversion, a wrong Jacobian or
Hessian, or a wrong multiplier sign shows up here. The residual checks are numpy over all
constraints and variables; only the worst entries' names are looked up.

With the multiplier convention of :mod:`uav_pyomo.solver.cyipopt_solver` (sensitivities of the
objective as stated to each bound), the KKT conditions checked are

- primal feasibility: ``lb <= c.body <= ub`` for every active constraint, ``v.lb <= v <= v.ub``;
- stationarity: ``grad f - sum_c y_c grad c.body - zL - zU = 0``;
- multiplier signs (``s = +1`` minimise, ``-1`` maximise): ``s y_c >= 0`` unless ``c`` has an upper
  bound, ``s y_c <= 0`` unless it has a lower bound (equalities: free); ``s zL >= 0``, ``s zU <= 0``,
  and a bound multiplier of a missing bound is 0;
- complementarity: multiplier times slack of the bound it belongs to is 0 (measured as
  ``|y s| / max(1, |y|)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from pyomo.common.collections import ComponentMap
from pyomo.core.base.suffix import SuffixFinder

from uav_pyomo.solver.family_tape import FamilyTape


@dataclass
class KKTReport:
    """Residuals of the first-order optimality conditions at the model's current point.

    Attributes
    ----------
    primal_infeasibility : float
        Largest violation of a constraint or variable bound, in the constraint's own units.
    primal_infeasibility_scaled : float
        The same, relative to the size of the bound the way IPOPT relaxes bounds
        (``bound_relax_factor``), so large physical bounds (an energy budget of 1e5 J) are held to
        the same relative accuracy as small ones: a constraint's violation is multiplied by its
        ``scaling_factor`` (1 if none) and divided by ``max(1, scaled |bound|)``; a variable's
        bound violation is divided by ``max(1, |bound|)`` unscaled, because IPOPT relaxes the
        original variable bounds before scaling (a 1e-8 relaxation of a 1e-4 m wall-thickness
        bound is IPOPT's documented behaviour whatever the variable's scaling factor). It relaxes
        the original bounds of inequality constraints the same way, so an inequality's violation
        is the smaller of the two measures (IPOPT's optimum of a spar radius held below the
        airfoil's thickness, scaled 1e2, sits 1e-8 m past the bound: 1e-6 scaled); equalities,
        which it does not relax, keep the scaled one.
    stationarity : float
        Infinity norm of the gradient of the Lagrangian.
    stationarity_relative : float
        Infinity norm of the gradient of the Lagrangian, each entry divided by
        ``1 + max(|df/dx_j|, |(J' y)_j|, |zL_j|, |zU_j|)``.
    complementarity : float
        Largest over inequality constraints and bounds of the smaller of
        ``|multiplier * slack| / (max(1, |multiplier|) max(1, |bound|))`` (the plain product for
        small multipliers, the slack itself, which must vanish, for large ones, relative to the
        bound's size as the feasibility measure: a 1e-4 J slack on a 3.6e5 J energy budget is
        complementary) and ``|multiplier * slack| / (1 + |f|)`` (the product is in the
        objective's units, whatever the constraint's: the objective's change it stands for,
        relative to the objective). The second covers constraints written with variables on both
        sides (bound 0) whose slack is large: a multiplier at IPOPT's dual tolerance, 2e-10 m/J on
        a 3.4e4 J state-of-charge slack, is 7e-6 m of a 1.2e4 m range.
    sign_violation : float
        Largest magnitude of a multiplier with the wrong sign (or on a missing bound).
    worst : pandas.DataFrame
        The largest entries of every residual kind (columns ``kind``, ``component``, ``value``).
    n_variables, n_constraints : int
        Sizes of the checked problem.
    """

    primal_infeasibility: float
    primal_infeasibility_scaled: float
    stationarity: float
    stationarity_relative: float
    complementarity: float
    sign_violation: float
    worst: pd.DataFrame
    n_variables: int
    n_constraints: int

    def passed(
        self,
        feasibility_tol: float = 1e-6,
        stationarity_tol: float = 1e-6,
        complementarity_tol: float = 1e-6,
    ) -> bool:
        """Whether every residual is within its tolerance (a Python ``bool``: the residuals may
        be numpy floats, whose comparisons give ``numpy.bool_``, which e.g. ``json`` rejects)."""
        return bool(
            self.primal_infeasibility_scaled <= feasibility_tol
            and self.stationarity_relative <= stationarity_tol
            and self.complementarity <= complementarity_tol
            and self.sign_violation <= max(complementarity_tol, stationarity_tol)
        )

    def summary(self) -> str:
        """One line per residual kind."""
        return (
            f"KKT certificate ({self.n_variables} variables, {self.n_constraints} constraints):\n"
            f"  primal infeasibility   {self.primal_infeasibility:.3e} "
            f"(scaled {self.primal_infeasibility_scaled:.3e})\n"
            f"  stationarity           {self.stationarity:.3e} "
            f"(relative {self.stationarity_relative:.3e})\n"
            f"  complementarity        {self.complementarity:.3e}\n"
            f"  multiplier signs       {self.sign_violation:.3e}"
        )

    def to_frame(self) -> pd.DataFrame:
        """The scalar residuals as a one-column table."""
        return pd.DataFrame(
            {
                "value": [
                    self.primal_infeasibility,
                    self.primal_infeasibility_scaled,
                    self.stationarity,
                    self.stationarity_relative,
                    self.complementarity,
                    self.sign_violation,
                ]
            },
            index=[
                "primal_infeasibility",
                "primal_infeasibility_scaled",
                "stationarity",
                "stationarity_relative",
                "complementarity",
                "sign_violation",
            ],
        )


def _relative(violation, val, lb, ub, scale) -> np.ndarray:
    """Scaled violations relative to the bounds they violate (see KKTReport), elementwise."""
    bound = np.abs(np.where(val < lb, lb, ub))
    with np.errstate(invalid="ignore"):
        return np.where(violation == 0.0, 0.0,
                        violation * scale / np.maximum(1.0, bound * scale))


def _complementarity(multiplier, slack, bound, objective_size: float) -> np.ndarray:
    """See :attr:`KKTReport.complementarity` (elementwise)."""
    product = np.abs(multiplier * slack)
    return np.minimum(product / (np.maximum(1.0, np.abs(multiplier))
                                 * np.maximum(1.0, np.abs(bound))),
                      product / (1.0 + objective_size))


def _multiplier_maps(model, results):
    if results is not None and hasattr(results, "multipliers"):
        m = results.multipliers
        return m.constraints, m.lower_bounds, m.upper_bounds
    maps = []
    for name in ("dual", "ipopt_zL_out", "ipopt_zU_out"):
        suffix = model.component(name)
        maps.append(suffix if isinstance(suffix, pyo.Suffix) else ComponentMap())
    return tuple(maps)


def _values_of(mapping, components) -> np.ndarray:
    """``mapping[c]`` of every component (0 where missing or None)."""
    return np.array([float(v or 0.0) for v in map(mapping.get, components)], dtype=float)


def _bounds(values) -> np.ndarray:
    """Bounds as floats, ``None`` as NaN (replaced by the caller with the right infinity)."""
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


@dataclass
class _Residuals:
    """Residual entries by kind: values and the components they belong to, in the order the
    entries are reported (constraints before variables: the order of equal residuals)."""

    feasibility: list = field(default_factory=list)
    feasibility_scaled: list = field(default_factory=list)
    complementarity: list = field(default_factory=list)
    signs: list = field(default_factory=list)

    @staticmethod
    def add(kind: list, components, values, chosen) -> None:
        """Append the ``chosen`` entries (a boolean mask) of ``values`` to ``kind``."""
        where = np.flatnonzero(chosen)
        kind.append((np.asarray(values, dtype=float)[where], [components[k] for k in where]))


@dataclass
class _Derivatives:
    """The values and first derivatives the certificate needs, from the Pyomo graph.

    Attributes
    ----------
    variables : list of VarData
        The variables the objective and the constraints depend on, in the tape's order.
    bodies : numpy.ndarray
        The constraint bodies' values.
    objective_size : float
        ``|f|`` (0 without an objective).
    y : numpy.ndarray
        The constraint multipliers.
    objective_gradient, constraint_term : numpy.ndarray
        ``grad f`` and ``J' y`` over ``variables``.
    """

    variables: list
    bodies: np.ndarray
    objective_size: float
    y: np.ndarray
    objective_gradient: np.ndarray
    constraint_term: np.ndarray


def _derivatives(objective, bodies, constraints, duals) -> _Derivatives:
    """Constraint bodies, ``grad f`` and ``J' y`` by two reverse sweeps of one tape."""
    roots = ([objective.expr] if objective is not None else []) + bodies
    tape = FamilyTape(roots)
    offset = 1 if objective is not None else 0
    objective_size = abs(float(tape.root_values[0])) if objective is not None else 0.0
    y = _values_of(duals, constraints)
    weights = np.zeros(len(roots))
    if objective is not None:
        weights[0] = 1.0
    objective_gradient = tape.gradient(weights)
    weights[:] = 0.0
    weights[offset:] = y
    return _Derivatives(tape.variables, tape.root_values[offset:], objective_size, y,
                        objective_gradient, tape.gradient(weights))


def _check_constraints(constraints, lb, ub, scale, derivatives, sense, residuals) -> None:
    """Feasibility, complementarity and multiplier signs of the constraints."""
    body, y = derivatives.bodies, derivatives.y
    violation = np.maximum(np.maximum(lb - body, body - ub), 0.0)
    residuals.add(residuals.feasibility, constraints, violation, np.ones(len(body), bool))
    inequality = lb != ub
    scaled = _relative(violation, body, lb, ub, scale)
    scaled = np.where(inequality, np.minimum(scaled, _relative(violation, body, lb, ub, 1.0)),
                      scaled)
    residuals.add(residuals.feasibility_scaled, constraints, scaled, np.ones(len(body), bool))
    # a multiplier acts on one bound: the lower one if sense * y > 0, else the upper one
    lower_part = np.where(inequality, np.maximum(sense * y, 0.0), 0.0)
    upper_part = np.where(inequality, np.maximum(-sense * y, 0.0), 0.0)
    part = np.maximum(lower_part, upper_part)
    on_lower = lower_part > 0.0
    bound = np.where(on_lower, lb, ub)
    slack = np.where(on_lower, body - lb, ub - body)
    finite = np.isfinite(bound)
    with np.errstate(invalid="ignore"):
        complementarity = _complementarity(part, slack, bound, derivatives.objective_size)
    # one list per kind, in constraint order (each constraint adds at most one entry)
    residuals.add(residuals.complementarity, constraints, complementarity, (part > 0.0) & finite)
    residuals.add(residuals.signs, constraints, part, (part > 0.0) & ~finite)


def _check_variables(derivatives, lower_duals, upper_duals, sense, residuals):
    """Bound feasibility, complementarity and signs of the variables; return the gradient of
    the Lagrangian and the size of its largest part, per variable."""
    variables = derivatives.variables
    zl, zu = _values_of(lower_duals, variables), _values_of(upper_duals, variables)
    residual = derivatives.objective_gradient - derivatives.constraint_term - (zl + zu)
    scale = np.maximum.reduce([np.abs(derivatives.objective_gradient),
                               np.abs(derivatives.constraint_term), np.abs(zl), np.abs(zu)])
    val = np.array([v.value for v in variables], dtype=float)
    lb, ub = _bounds(v.lb for v in variables), _bounds(v.ub for v in variables)
    lb, ub = np.where(np.isnan(lb), -np.inf, lb), np.where(np.isnan(ub), np.inf, ub)
    bound_violation = np.maximum(np.maximum(lb - val, val - ub), 0.0)
    violated = bound_violation > 0.0
    residuals.add(residuals.feasibility, variables, bound_violation, violated)
    residuals.add(residuals.feasibility_scaled, variables,
                  _relative(bound_violation, val, lb, ub, 1.0), violated)
    # per variable its lower then its upper bound multiplier: shape (n, 2), read row by row
    z = np.stack([zl, zu], axis=1)
    bound = np.stack([lb, ub], axis=1)
    wrong_sign = np.stack([sense * zl < 0.0, sense * zu > 0.0], axis=1)
    given = z != 0.0
    sign_entry = given & (~np.isfinite(bound) | wrong_sign)
    with np.errstate(invalid="ignore"):
        complementarity = _complementarity(z, val[:, None] - bound, bound,
                                           derivatives.objective_size)
    pairs = [var for var in variables for _ in range(2)]
    residuals.add(residuals.complementarity, pairs, complementarity.ravel(),
                  (given & ~sign_entry).ravel())
    residuals.add(residuals.signs, pairs, np.abs(z).ravel(), sign_entry.ravel())
    return residual, scale


def _report(residuals, variables, residual, scale, n_constraints, n_worst) -> KKTReport:
    """The largest residual of every kind and the table of the worst entries (the names of
    the worst entries only are looked up)."""
    stationarity = np.abs(residual)
    stationarity_relative = stationarity / (1.0 + scale)
    rows = []  # kind, component, value

    def worst(kind, parts):
        values = np.concatenate([v for v, _ in parts]) if parts else np.zeros(0)
        components = [c for _, part in parts for c in part]
        order = np.argsort(-values, kind="stable")[:n_worst]
        rows.extend((kind, components[k].name, float(values[k])) for k in order
                    if values[k] > 0.0)
        return float(values[order[0]]) if len(order) else 0.0

    order = np.argsort(-stationarity_relative)[:n_worst]
    scaled = [v for v, _ in residuals.feasibility_scaled]
    return KKTReport(
        primal_infeasibility=worst("primal_infeasibility", residuals.feasibility),
        primal_infeasibility_scaled=float(np.concatenate(scaled).max(initial=0.0)),
        stationarity=float(stationarity.max(initial=0.0)),
        stationarity_relative=worst(
            "stationarity_relative",
            [(stationarity_relative[order], [variables[j] for j in order])],
        ),
        complementarity=worst("complementarity", residuals.complementarity),
        sign_violation=worst("sign_violation", residuals.signs),
        worst=pd.DataFrame(rows, columns=["kind", "component", "value"]),
        n_variables=len(variables),
        n_constraints=n_constraints,
    )


def kkt_certificate(model, results=None, n_worst: int = 10) -> KKTReport:
    """Check the KKT conditions of ``model`` at its current variable values.

    Parameters
    ----------
    model : pyomo Block
        A solved model (primal values loaded).
    results : CyipoptCasadiResults, optional
        Results of the solve, whose multipliers are used. Without it, the model's ``dual``,
        ``ipopt_zL_out`` and ``ipopt_zU_out`` Suffixes are read (missing entries count as 0).
    n_worst : int
        Number of worst entries of each kind reported in :attr:`KKTReport.worst`.

    Returns
    -------
    KKTReport
    """
    duals, lower_duals, upper_duals = _multiplier_maps(model, results)
    objectives = list(model.component_data_objects(pyo.Objective, active=True, descend_into=True))
    if len(objectives) > 1:
        raise ValueError("kkt_certificate: more than one active objective")
    objective = objectives[0] if objectives else None
    sense = 1.0 if objective is None or objective.sense == pyo.minimize else -1.0
    scaling = SuffixFinder("scaling_factor", default=1.0, context=model)
    constraints, bodies, lower, upper = [], [], [], []
    for con in model.component_data_objects(pyo.Constraint, active=True, descend_into=True):
        lb, body, ub = con.to_bounded_expression(evaluate_bounds=True)
        if lb is not None or ub is not None:
            constraints.append(con)
            bodies.append(body)
            lower.append(lb)
            upper.append(ub)
    lb, ub = _bounds(lower), _bounds(upper)
    lb, ub = np.where(np.isnan(lb), -np.inf, lb), np.where(np.isnan(ub), np.inf, ub)
    scale = np.array([float(scaling.find(con)) for con in constraints], dtype=float)
    derivatives = _derivatives(objective, bodies, constraints, duals)
    residuals = _Residuals()
    # constraints before variables: the order in which equal residuals are reported
    _check_constraints(constraints, lb, ub, scale, derivatives, sense, residuals)
    residual, scale = _check_variables(derivatives, lower_duals, upper_duals, sense, residuals)
    return _report(residuals, derivatives.variables, residual, scale, len(constraints), n_worst)


def assert_kkt(
    model,
    results=None,
    feasibility_tol: float = 1e-6,
    stationarity_tol: float = 1e-6,
    complementarity_tol: float = 1e-6,
) -> KKTReport:
    """Assert that the model's current point satisfies the KKT conditions (for pytest).

    Raises
    ------
    AssertionError
        With the residual summary and the worst entries, when a tolerance is exceeded or when
        ``results`` says that no solution was loaded.
    """
    if results is not None and not getattr(results, "solution_loaded", True):
        raise AssertionError(
            "assert_kkt: the solve did not load a solution "
            f"(termination {results.solver.termination_condition})"
        )
    report = kkt_certificate(model, results)
    if not report.passed(feasibility_tol, stationarity_tol, complementarity_tol):
        raise AssertionError(
            f"{report.summary()}\n"
            f"tolerances: feasibility {feasibility_tol:g}, stationarity {stationarity_tol:g}, "
            f"complementarity {complementarity_tol:g}\nworst entries:\n"
            f"{report.worst.to_string(index=False)}"
        )
    return report
