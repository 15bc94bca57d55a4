"""The Pyomo model as a CasADi NLP: variables, bounds, constraints, objective and derivatives.

:class:`CasadiNLP` converts the active part of a Pyomo model once and builds compiled CasADi
functions for

- ``f`` and ``g`` together (IPOPT always asks for both at a new point),
- ``grad f``,
- the sparse constraint Jacobian (values in the order of its fixed sparsity pattern),
- the sparse lower triangle of the Hessian of the Lagrangian ``sigma f + lambda' g``.

Objective sense is folded in: the NLP always *minimises* ``sense * f`` (``sense = -1`` for
``maximize``). Variables are the free variables that appear in an active constraint or in the
active objective; everything else (fixed variables, unused variables, deactivated components) is
left out.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pyomo.environ as pyo
from pyomo.core.base.constraint import ConstraintData
from pyomo.core.base.var import VarData

from uav_pyomo.solver.convert import PyomoToCasadi, UnsupportedExpressionError
from uav_pyomo.solver.evaluation import evaluator
from uav_pyomo.solver.jacobian import lagrangian_hessian, structured_jacobian
from uav_pyomo.solver.row_templates import AssembledMatrix, RowTemplates
from uav_pyomo.solver.sparse_plan import sparsity_pattern
from uav_pyomo.solver.templates import (
    DEFAULT_MIN_TEMPLATE_SIZE,
    TemplatedDerivatives,
    TemplatingConverter,
)


@dataclass
class ConversionTimes:
    """Wall times of the set-up stages, in seconds."""

    conversion: float = 0.0
    derivatives: float = 0.0


def check_min_template_size(min_template_size) -> None:
    """Raise ``ValueError`` naming the argument unless ``min_template_size`` is a positive
    integer (``bool`` is not accepted)."""
    if (isinstance(min_template_size, bool) or not isinstance(min_template_size, (int, np.integer))
            or min_template_size < 1):
        raise ValueError(f"min_template_size must be a positive integer (the smallest group of "
                         f"same-shaped entries that becomes a kernel), got {min_template_size!r}")


def _numeric_bound(bound, infinite: float) -> float:
    return infinite if bound is None else float(bound)


@dataclass
class _BakedValues:
    """The values a conversion turns into numbers: fixed variables and mutable Params."""

    fixed: list[VarData]
    fixed_values: np.ndarray
    parameters: list
    parameter_values: np.ndarray

    @staticmethod
    def _fixed_and_parameters(model):
        fixed = [v for v in model.component_data_objects(pyo.Var, descend_into=True) if v.fixed]
        parameters = [p for component in model.component_objects(pyo.Param, descend_into=True)
                      if component.mutable for p in component.values()]
        return fixed, parameters

    @classmethod
    def of(cls, model) -> "_BakedValues":
        fixed, parameters = cls._fixed_and_parameters(model)
        return cls(fixed, _values(fixed), parameters, _values(parameters))

    def difference(self, model) -> str | None:
        """The first baked-in value that has changed, or ``None``."""
        fixed, parameters = self._fixed_and_parameters(model)
        for old, new, kind in ((self.fixed, fixed, "fixed variables"),
                               (self.parameters, parameters, "mutable Params")):
            if len(old) != len(new) or any(a is not b for a, b in zip(old, new)):
                return f"the set of {kind} has changed"
        for items, before in ((fixed, self.fixed_values), (parameters, self.parameter_values)):
            now = _values(items)
            changed = np.flatnonzero(~((now == before) | (np.isnan(now) & np.isnan(before))))
            if changed.size:
                return f"the value of {items[changed[0]].name} has changed"
        return None


def _values(items) -> np.ndarray:
    return np.array([np.nan if item.value is None else float(item.value) for item in items],
                    dtype=float)


@dataclass
class CasadiNLP:
    """The active part of a Pyomo model as CasADi functions.

    Parameters
    ----------
    model : pyomo Block
        The model to convert.
    exact_hessian : bool
        Build the Hessian of the Lagrangian (``False`` for IPOPT's limited-memory mode).
    templates : bool
        Detect groups of same-shaped indexed Expressions and differentiate them through one
        kernel each (:mod:`uav_pyomo.solver.templates`); ``False`` converts everything flat.
    min_template_size : int
        Smallest group of same-shaped entries that becomes a kernel; a positive integer, else
        ``ValueError``.
    row_templates : bool
        With templates: differentiate blocks of constraint rows repeated per flight condition
        once each (:mod:`uav_pyomo.solver.row_templates`), with or without template kernels.
    log : callable, optional
        ``log(step, seconds)`` when the ``conversion`` and the ``derivatives`` are done (a
        progress line for a long conversion).

    Attributes
    ----------
    template_blocks : list of TemplateBlock
        The kernels found (empty on the flat path).
    declaration_fallbacks : list of (str, str)
        Component name and reason of every template declaration that did not match its
        entries and was replaced by the automatic detection.
    signature_walks : collections.Counter
        Entries visited by the templates' signature walk, per component name (empty on the
        flat path): a template declaration keeps this to its verification samples.
    """

    model: pyo.Block
    exact_hessian: bool = True
    templates: bool = True
    min_template_size: int = DEFAULT_MIN_TEMPLATE_SIZE
    row_templates: bool = True
    log: Callable[[str, float], None] | None = field(default=None, repr=False, compare=False)
    variables: list[VarData] = field(init=False)
    constraints: list[ConstraintData] = field(init=False)
    objective: object = field(init=False)
    sense: float = field(init=False)
    times: ConversionTimes = field(init=False)

    def __post_init__(self) -> None:
        check_min_template_size(self.min_template_size)
        self.times = ConversionTimes()
        start = time.perf_counter()
        self._reject_unsupported_components()
        self._baked = _BakedValues.of(self.model)
        converter = (
            TemplatingConverter(self.min_template_size) if self.templates else PyomoToCasadi()
        )
        self.objective = self._active_objective()
        if self.objective is None:
            self.sense = 1.0
            objective_sx = 0.0
        else:
            self.sense = 1.0 if self.objective.sense == pyo.minimize else -1.0
            objective_sx = self.sense * converter.convert(self.objective.expr, self.objective.name)

        self.constraints = []
        bodies = []
        constant_rows = []  # (row, value): every variable fixed, and the bounds violated
        for con in self.model.component_data_objects(
            pyo.Constraint, active=True, descend_into=True
        ):
            # one standardisation (has_lb, has_ub, body, lb and ub would each make one, and a
            # body with variables on both sides is built anew by each)
            lower, body_expr, upper = con.to_bounded_expression(evaluate_bounds=True)
            if lower is None and upper is None:
                continue
            body = converter.convert(body_expr, con.name)
            lb = _numeric_bound(lower, -np.inf)
            ub = _numeric_bound(upper, np.inf)
            if isinstance(body, float):
                if lb - 1e-9 <= body <= ub + 1e-9:
                    # Every variable of this constraint is fixed and it holds: not in the NLP.
                    continue
                constant_rows.append((len(bodies), body))
            bodies.append(body)
            self.constraints.append(con)
        self.variables = converter.variables
        self._constant_rows = np.array([row for row, _ in constant_rows], dtype=np.int64)
        self._constant_values = np.array([value for _, value in constant_rows], dtype=float)
        self._active_constraints = self._active_constraint_ids()
        self.x_sym = ca.vertcat(*converter.symbols) if converter.symbols else ca.SX(0, 1)
        self.f_sym = ca.SX(objective_sx)
        self.g_sym = ca.vertcat(*[ca.SX(b) for b in bodies]) if bodies else ca.SX(0, 1)
        self.refresh_bounds()
        self.template_blocks = getattr(converter, "template_blocks", [])
        self.declaration_fallbacks = getattr(converter, "declaration_fallbacks", [])
        self.signature_walks = getattr(converter, "signature_walks", Counter())
        self.bilinear_sums = converter.bilinear_sums() if self.templates else None
        self.times.conversion = time.perf_counter() - start
        if self.log is not None:
            self.log("conversion", self.times.conversion)

        start = time.perf_counter()
        self._templated = None
        if self.template_blocks:
            self._build_templated_functions()
        else:
            self._build_functions()
        self.times.derivatives = time.perf_counter() - start
        if self.log is not None:
            self.log("derivatives", self.times.derivatives)

    # ------------------------------------------------------------------ reuse
    def refresh_bounds(self) -> None:
        """Read the variable and constraint bounds from the model again (they are not part of
        the converted functions, so a reused NLP sees bounds changed since it was built)."""
        self.x_lower = np.array([_numeric_bound(v.lb, -np.inf) for v in self.variables],
                                dtype=float)
        self.x_upper = np.array([_numeric_bound(v.ub, np.inf) for v in self.variables],
                                dtype=float)
        # one standardisation per constraint (``con.lb`` and ``con.ub`` would each build it)
        bounds = [con.to_bounded_expression(evaluate_bounds=True) for con in self.constraints]
        self.g_lower = np.array([_numeric_bound(lb, -np.inf) for lb, _, _ in bounds], dtype=float)
        self.g_upper = np.array([_numeric_bound(ub, np.inf) for _, _, ub in bounds], dtype=float)

    def violated_constant_rows(self, tolerance: float, g_lower: np.ndarray | None = None,
                               g_upper: np.ndarray | None = None,
                               ) -> list[tuple[ConstraintData, float]]:
        """Constraints whose variables are all fixed and whose bounds their value violates by
        more than ``tolerance``, with that value: no solver can satisfy them.

        ``g_lower`` and ``g_upper`` are the row bounds to check against (default: the NLP's),
        for problems that share this NLP's rows with other bounds (:class:`FeasibilityProblem`).
        """
        lower = self.g_lower if g_lower is None else g_lower
        upper = self.g_upper if g_upper is None else g_upper
        rows, values = self._constant_rows, self._constant_values
        excess = np.maximum(lower[rows] - values, values - upper[rows])
        return [(self.constraints[row], float(value))
                for row, value, e in zip(rows, values, excess) if e > tolerance]

    def stale_reason(self) -> str | None:
        """Why the converted functions no longer describe the model, or ``None`` if they do.

        A conversion bakes in which variables are fixed and their values, the values of mutable
        Params, which constraints are active and the active objective; a change of any of these
        since the NLP was built makes it stale (bounds are re-read: :meth:`refresh_bounds`).
        """
        for var in self.variables:
            if var.fixed:
                return f"variable {var.name} has been fixed"
        reason = self._baked.difference(self.model)
        if reason is not None:
            return reason
        objective = self._active_objective()
        if objective is not self.objective:
            return "the active objective has changed"
        if objective is not None and (1.0 if objective.sense == pyo.minimize else -1.0) != self.sense:
            return f"the sense of objective {objective.name} has changed"
        if self._active_constraint_ids() != self._active_constraints:
            return "the set of active constraints has changed"
        return None

    def _active_constraint_ids(self) -> list[int]:
        return [id(con) for con in self.model.component_data_objects(
            pyo.Constraint, active=True, descend_into=True)]

    # ------------------------------------------------------------------ structure
    @property
    def templated_derivatives(self) -> TemplatedDerivatives | None:
        """The derivatives assembled through the template kernels
        (:mod:`uav_pyomo.solver.templates`), or ``None`` where no kernel was found."""
        return self._templated

    @property
    def templated_rows(self) -> RowTemplates:
        """The row templates found (:mod:`uav_pyomo.solver.row_templates`), with or without
        template kernels."""
        return self._templated.row_templates if self._templated is not None else self._row_templates

    @property
    def n(self) -> int:
        """Number of NLP variables."""
        return len(self.variables)

    @property
    def m(self) -> int:
        """Number of NLP constraints."""
        return len(self.constraints)

    def _reject_unsupported_components(self) -> None:
        for ctype in (pyo.LogicalConstraint, pyo.SOSConstraint):
            for component in self.model.component_data_objects(
                ctype, active=True, descend_into=True
            ):
                raise UnsupportedExpressionError(
                    f"{component.name}: active {ctype.__name__} components are not supported by "
                    "the cyipopt_casadi NLP solver (transform or deactivate them)"
                )

    def _active_objective(self):
        objectives = list(
            self.model.component_data_objects(pyo.Objective, active=True, descend_into=True)
        )
        if len(objectives) > 1:
            names = ", ".join(o.name for o in objectives[:5])
            raise ValueError(
                f"model has {len(objectives)} active objectives ({names}); deactivate all but one"
            )
        return objectives[0] if objectives else None

    def _row_groups(self) -> list[np.ndarray]:
        """Constraint rows grouped by their Pyomo component (rows of one shape)."""
        groups: dict[int, list[int]] = {}
        for row, con in enumerate(self.constraints):
            groups.setdefault(id(con.parent_component()), []).append(row)
        return [np.asarray(rows, dtype=np.int64) for rows in groups.values()]

    def _row_blocks(self) -> list[list[np.ndarray]]:
        """Per constraint component, its rows split by the first index of their Pyomo index
        (the flight condition of a per-condition component): candidate row templates."""
        components: dict[int, dict] = {}
        for row, con in enumerate(self.constraints):
            index = con.index()
            first = index[0] if isinstance(index, tuple) else index
            components.setdefault(id(con.parent_component()), {}).setdefault(first, []).append(row)
        return [[np.asarray(rows, dtype=np.int64) for rows in blocks.values()]
                for blocks in components.values()]

    def _build_functions(self) -> None:
        x, f, g = self.x_sym, self.f_sym, self.g_sym
        n, m = self.n, self.m
        fg = ca.Function("fg", [x], [f, g])
        self._fg = evaluator(fg, [1, m])
        gradient = ca.gradient(f, x)
        self._grad = evaluator(ca.Function("grad_f", [x], [gradient]), [n])

        row_blocks = self._row_blocks() if self.templates and self.row_templates else []
        self._row_templates = RowTemplates(g, x, row_blocks, self.exact_hessian)
        symbolic_g = self._row_templates.symbolic_rows(g)
        jac = structured_jacobian(symbolic_g, x)
        self._jacobian = AssembledMatrix(sparsity_pattern(jac),
                                         *self._row_templates.jacobian_block(0, n))
        self.jacobian_rows = self._jacobian.pattern.rows
        self.jacobian_cols = self._jacobian.pattern.cols
        self._jac = evaluator(ca.Function("jac_g", [x], [jac.nz[:]]), [jac.nnz()])

        self.hessian_rows = self.hessian_cols = np.zeros(0, dtype=np.int64)
        self._hess = None
        if self.exact_hessian:
            sigma = ca.SX.sym("sigma")
            lam = ca.SX.sym("lambda", m)
            templates = self._row_templates
            hessian = lagrangian_hessian(x, sigma, f, lam, symbolic_g,
                                         templates.symbolic_groups(self._row_groups()), jac)
            self._hessian = AssembledMatrix(sparsity_pattern(hessian),
                                            *templates.hessian_block(0, n, 0, n, lower=True))
            self.hessian_rows = self._hessian.pattern.rows
            self.hessian_cols = self._hessian.pattern.cols
            self._hess = evaluator(
                ca.Function("hess_lag", [x, sigma, lam], [hessian.nz[:]]), [hessian.nnz()]
            )

    def _build_templated_functions(self) -> None:
        self._templated = TemplatedDerivatives(
            self.x_sym, self.f_sym, self.g_sym, self.template_blocks, self.exact_hessian,
            self._row_groups(), self.bilinear_sums,
            self._row_blocks() if self.row_templates else None,
        )
        jacobian, hessian = self._templated.jacobian_pattern, self._templated.hessian_pattern
        self.jacobian_rows, self.jacobian_cols = jacobian.rows, jacobian.cols
        self.hessian_rows, self.hessian_cols = hessian.rows, hessian.cols

    # ------------------------------------------------------------------ evaluation
    def initial_point(self) -> np.ndarray:
        """Current variable values; missing values are 0 projected onto the bounds."""
        x0 = np.array([np.nan if v.value is None else float(v.value) for v in self.variables])
        missing = np.isnan(x0)
        x0[missing] = np.clip(0.0, self.x_lower[missing], self.x_upper[missing])
        return x0

    def objective_and_constraints(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Return ``(sense * f(x), g(x))``; ``g`` may be an internal buffer."""
        if self._templated is not None:
            return self._templated.objective_and_constraints(x)
        f_value, g_value = self._fg(x)
        return float(f_value[0]), g_value

    def objective_gradient(self, x: np.ndarray) -> np.ndarray:
        """Gradient of ``sense * f`` (may be an internal buffer)."""
        if self._templated is not None:
            return self._templated.objective_gradient(x)
        return self._grad(x)[0]

    def jacobian_values(self, x: np.ndarray) -> np.ndarray:
        """Jacobian nonzeros in the order of ``(jacobian_rows, jacobian_cols)``."""
        if self._templated is not None:
            return self._templated.jacobian_values(x)
        return self._jacobian.values(self._jac(x)[0], self._row_templates.jacobian_values(x))

    def hessian_values(self, x: np.ndarray, sigma: float, lam: np.ndarray) -> np.ndarray:
        """Lower-triangle Hessian nonzeros of ``sigma sense f + lam' g``."""
        lam = np.asarray(lam, dtype=float)
        if self._templated is not None:
            return self._templated.hessian_values(x, sigma, lam)
        return self._hessian.values(self._hess(x, sigma, lam)[0],
                                    self._row_templates.hessian_values(x, lam))


class FeasibilityProblem:
    """The constraints of a built :class:`CasadiNLP` as a feasibility problem, sharing its
    converted functions: no objective, some variables held at their current values, some
    variable bounds and (optionally) every inequality row relaxed.

    Used to solve a square system of the model's equalities (held variables make it square)
    without converting the model a second time. The exact Hessian, where the NLP has one, is
    that of ``lambda' g`` alone (the objective's factor is zero).

    Parameters
    ----------
    nlp : CasadiNLP
        The full problem.
    hold : iterable of VarData
        Variables kept at their current values (their bounds become that value). Variables the
        NLP does not contain (fixed, or in no active constraint) are ignored.
    relax : iterable of VarData
        Variables whose bounds are removed.
    relax_inequalities : bool
        Remove the bounds of every inequality row, leaving the equalities.
    """

    objective = None
    sense = 1.0

    def __init__(self, nlp: CasadiNLP, hold=(), relax=(), relax_inequalities: bool = True) -> None:
        self.nlp = nlp
        self.model = nlp.model
        self.variables, self.constraints = nlp.variables, nlp.constraints
        self.jacobian_rows, self.jacobian_cols = nlp.jacobian_rows, nlp.jacobian_cols
        self.exact_hessian = nlp.exact_hessian
        self.hessian_rows, self.hessian_cols = nlp.hessian_rows, nlp.hessian_cols
        self.times = ConversionTimes()  # nothing converted for this view
        position = {id(var): k for k, var in enumerate(nlp.variables)}
        self._held = np.array([position[id(v)] for v in hold if id(v) in position], dtype=np.int64)
        self._relaxed = np.array([position[id(v)] for v in relax if id(v) in position],
                                 dtype=np.int64)
        self._relax_inequalities = relax_inequalities
        self._zero_gradient = np.zeros(nlp.n)
        self.refresh_bounds()

    n = property(lambda self: self.nlp.n)
    m = property(lambda self: self.nlp.m)

    def refresh_bounds(self) -> None:
        """The full problem's bounds from the model, then this problem's changes."""
        nlp = self.nlp
        nlp.refresh_bounds()
        self.x_lower, self.x_upper = nlp.x_lower.copy(), nlp.x_upper.copy()
        self.x_lower[self._relaxed] = -np.inf
        self.x_upper[self._relaxed] = np.inf
        x = nlp.initial_point()
        self.x_lower[self._held] = self.x_upper[self._held] = x[self._held]
        self.g_lower, self.g_upper = nlp.g_lower.copy(), nlp.g_upper.copy()
        if self._relax_inequalities:
            inequality = self.g_lower < self.g_upper
            self.g_lower[inequality] = -np.inf
            self.g_upper[inequality] = np.inf

    def stale_reason(self) -> str | None:
        return self.nlp.stale_reason()

    def violated_constant_rows(self, tolerance: float) -> list[tuple[ConstraintData, float]]:
        """As :meth:`CasadiNLP.violated_constant_rows`, with this problem's row bounds."""
        return self.nlp.violated_constant_rows(tolerance, self.g_lower, self.g_upper)

    def initial_point(self) -> np.ndarray:
        return self.nlp.initial_point()

    def objective_and_constraints(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        return 0.0, self.nlp.objective_and_constraints(x)[1]

    def objective_gradient(self, x: np.ndarray) -> np.ndarray:
        return self._zero_gradient

    def jacobian_values(self, x: np.ndarray) -> np.ndarray:
        return self.nlp.jacobian_values(x)

    def hessian_values(self, x: np.ndarray, sigma: float, lam: np.ndarray) -> np.ndarray:
        return self.nlp.hessian_values(x, 0.0, lam)
