"""Independent KKT certificate of a solved Pyomo model.

The certificate re-derives every derivative it needs by reverse-mode differentiation directly on
the Pyomo expression graph (:class:`uav_pyomo.solver.pyomo_ad.ReverseTape`, two sweeps: the
objective gradient and ``J' y``), so it shares nothing with the CasADi functions the solver used:
a wrong conversion, a wrong Jacobian or Hessian, or a wrong multiplier sign shows up here.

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

from uav_pyomo.solver.pyomo_ad import ReverseTape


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


def _relative(violation, val, lb, ub, scale) -> float:
    """Scaled violation relative to the bound it violates (see KKTReport)."""
    if violation == 0.0:
        return 0.0
    bound = lb if val < lb else ub
    scale = float(scale)
    return violation * scale / max(1.0, abs(bound) * scale)


def _complementarity(multiplier: float, slack: float, bound: float, objective_size: float) -> float:
    """See :attr:`KKTReport.complementarity`."""
    product = abs(multiplier * slack)
    return min(product / (max(1.0, abs(multiplier)) * max(1.0, abs(bound))),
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


@dataclass
class _Residuals:
    """Per-entry residuals as ``(component name, value)``, collected by kind."""

    feasibility: list = field(default_factory=list)
    feasibility_scaled: list = field(default_factory=list)
    complementarity: list = field(default_factory=list)
    signs: list = field(default_factory=list)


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


def _derivatives(objective, constraints, duals) -> _Derivatives:
    """Constraint bodies, ``grad f`` and ``J' y`` by two reverse sweeps of one tape."""
    roots = ([objective.expr] if objective is not None else []) + [c.body for c in constraints]
    tape = ReverseTape(roots)
    bodies = tape.root_values[1:] if objective is not None else tape.root_values
    objective_size = abs(float(tape.root_values[0])) if objective is not None else 0.0
    y = np.array([float(duals.get(con, 0.0) or 0.0) for con in constraints])
    offset = 1 if objective is not None else 0
    weights = np.zeros(len(roots))
    if objective is not None:
        weights[0] = 1.0
    objective_gradient = tape.gradient(weights)
    weights[:] = 0.0
    weights[offset:] = y
    return _Derivatives(tape.variables, bodies, objective_size, y, objective_gradient,
                        tape.gradient(weights))


def _check_constraints(constraints, derivatives, sense, scaling, residuals) -> None:
    """Feasibility, complementarity and multiplier signs of the constraints."""
    objective_size = derivatives.objective_size
    for con, body, multiplier in zip(constraints, derivatives.bodies, derivatives.y):
        lb = -np.inf if con.lb is None else float(con.lb)
        ub = np.inf if con.ub is None else float(con.ub)
        violation = max(lb - body, body - ub, 0.0)
        residuals.feasibility.append((con.name, violation))
        scaled_violation = _relative(violation, body, lb, ub, scaling.find(con))
        if lb != ub:
            scaled_violation = min(scaled_violation, _relative(violation, body, lb, ub, 1.0))
        residuals.feasibility_scaled.append((con.name, scaled_violation))
        if lb != ub:
            lower_part, upper_part = max(sense * multiplier, 0.0), max(-sense * multiplier, 0.0)
            if lower_part > 0.0:
                if np.isfinite(lb):
                    residuals.complementarity.append((con.name, _complementarity(
                        lower_part, body - lb, lb, objective_size)))
                else:
                    residuals.signs.append((con.name, lower_part))
            if upper_part > 0.0:
                if np.isfinite(ub):
                    residuals.complementarity.append((con.name, _complementarity(
                        upper_part, ub - body, ub, objective_size)))
                else:
                    residuals.signs.append((con.name, upper_part))


def _check_variables(derivatives, lower_duals, upper_duals, sense, residuals):
    """Bound feasibility, complementarity and signs of the variables; return the gradient of
    the Lagrangian and the size of its largest part, per variable."""
    objective_gradient = derivatives.objective_gradient
    constraint_term = derivatives.constraint_term
    residual = objective_gradient - constraint_term
    scale = np.maximum(np.abs(objective_gradient), np.abs(constraint_term))
    for j, var in enumerate(derivatives.variables):
        zl = float(lower_duals.get(var, 0.0) or 0.0)
        zu = float(upper_duals.get(var, 0.0) or 0.0)
        residual[j] -= zl + zu
        scale[j] = max(scale[j], abs(zl), abs(zu))
        val = float(var.value)
        lb, ub = var.lb, var.ub
        bound_violation = max((lb - val) if lb is not None else 0.0,
                              (val - ub) if ub is not None else 0.0, 0.0)
        if bound_violation > 0.0:
            residuals.feasibility.append((var.name, bound_violation))
            residuals.feasibility_scaled.append((var.name, _relative(
                bound_violation, val, -np.inf if lb is None else lb, np.inf if ub is None else ub,
                1.0)))
        for z, bound, wrong_sign in ((zl, lb, sense * zl < 0.0), (zu, ub, sense * zu > 0.0)):
            if z == 0.0:
                continue
            if bound is None or wrong_sign:
                residuals.signs.append((var.name, abs(z)))
            else:
                residuals.complementarity.append((var.name, _complementarity(
                    z, val - bound, bound, derivatives.objective_size)))
    return residual, scale


def _report(residuals, variables, residual, scale, n_constraints, n_worst) -> KKTReport:
    """The largest residual of every kind and the table of the worst entries."""
    stationarity = np.abs(residual)
    stationarity_relative = stationarity / (1.0 + scale)
    rows = []  # kind, component, value

    def worst(kind, entries):
        entries = sorted(entries, key=lambda item: -item[1])[:n_worst]
        rows.extend((kind, name, val) for name, val in entries if val > 0.0)
        return entries[0][1] if entries else 0.0

    order = np.argsort(-stationarity_relative)[:n_worst]
    return KKTReport(
        primal_infeasibility=worst("primal_infeasibility", residuals.feasibility),
        primal_infeasibility_scaled=max((v for _, v in residuals.feasibility_scaled), default=0.0),
        stationarity=float(stationarity.max(initial=0.0)),
        stationarity_relative=worst(
            "stationarity_relative",
            [(variables[j].name, float(stationarity_relative[j])) for j in order],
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
    constraints = [
        con for con in model.component_data_objects(pyo.Constraint, active=True, descend_into=True)
        if con.has_lb() or con.has_ub()
    ]
    derivatives = _derivatives(objective, constraints, duals)
    residuals = _Residuals()
    # constraints before variables: the order in which equal residuals are reported
    _check_constraints(constraints, derivatives, sense, scaling, residuals)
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
