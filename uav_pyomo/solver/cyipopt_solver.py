"""IPOPT through cyipopt on a Pyomo model converted to CasADi: the ``cyipopt_casadi`` solver.

Why this path: Pyomo's own ``SolverFactory('cyipopt')`` evaluates the model through PyNumero's
compiled AMPL solver library, which no package registry ships. Here the model is converted to
CasADi SX (:mod:`uav_pyomo.solver.convert`), exact first and second derivatives are built by
CasADi (:mod:`uav_pyomo.solver.nlp`) and IPOPT (PyPI ``cyipopt-wheels``: Ipopt 3.14 with MUMPS)
is driven directly through cyipopt's callbacks.

Multiplier sign convention (Pyomo's, as with the ASL ``ipopt`` plugin)
----------------------------------------------------------------------
Every multiplier is the sensitivity of the optimal objective, *as the model states it* (minimise or
maximise), to the bound it belongs to:

- ``model.dual[c] = d f* / d(bound of c)``: for a minimisation, >= 0 on an active lower bound
  (``c.body >= lb``), <= 0 on an active upper bound; signs flip for a maximisation;
- ``ipopt_zL_out[v] = d f* / d(v.lb)`` (>= 0 when minimising) and
  ``ipopt_zU_out[v] = d f* / d(v.ub)`` (<= 0 when minimising);
- stationarity then reads ``grad f = sum_c dual[c] grad c.body + zL + zU``.

Multipliers are written into the model's ``dual``, ``ipopt_zL_out`` and ``ipopt_zU_out`` Suffixes
when those exist with import enabled, and are always kept on the results object
(:attr:`CyipoptCasadiResults.multipliers`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cyipopt
import numpy as np
import pandas as pd
import pyomo.environ as pyo
from pyomo.common.collections import ComponentMap
from pyomo.core.base.suffix import SuffixFinder
from pyomo.opt import SolverFactory, SolverResults, SolverStatus, TerminationCondition

from uav_pyomo.solver.interruption import running_ipopt, stop_requested
from uav_pyomo.solver.nlp import CasadiNLP, FeasibilityProblem, check_min_template_size
from uav_pyomo.solver.templates import DEFAULT_MIN_TEMPLATE_SIZE

SOLVER_NAME = "cyipopt_casadi"

DEFAULT_OPTIONS = {"linear_solver": "mumps", "sb": "yes"}
# IPOPT's default of constr_viol_tol: the largest unscaled violation it accepts at an optimum.
IPOPT_CONSTRAINT_VIOLATION_TOLERANCE = 1e-4

#: IPOPT's ApplicationReturnStatus Solved_To_Acceptable_Level.
ACCEPTABLE_STATUS = 1
# IPOPT ApplicationReturnStatus -> (termination condition, solver status, load the point?)
_STATUS_MAP = {
    0: (TerminationCondition.optimal, SolverStatus.ok, True),
    1: (TerminationCondition.feasible, SolverStatus.warning, True),
    2: (TerminationCondition.infeasible, SolverStatus.warning, False),
    3: (TerminationCondition.minStepLength, SolverStatus.warning, False),
    4: (TerminationCondition.unbounded, SolverStatus.warning, False),
    5: (TerminationCondition.userInterrupt, SolverStatus.aborted, False),
    6: (TerminationCondition.feasible, SolverStatus.warning, True),
    -1: (TerminationCondition.maxIterations, SolverStatus.warning, False),
    -2: (TerminationCondition.other, SolverStatus.warning, False),
    -3: (TerminationCondition.solverFailure, SolverStatus.error, False),
    -4: (TerminationCondition.maxTimeLimit, SolverStatus.warning, False),
    -5: (TerminationCondition.maxTimeLimit, SolverStatus.warning, False),
    -10: (TerminationCondition.invalidProblem, SolverStatus.error, False),
    -11: (TerminationCondition.invalidProblem, SolverStatus.error, False),
    -12: (TerminationCondition.invalidProblem, SolverStatus.error, False),
    -13: (TerminationCondition.solverFailure, SolverStatus.error, False),
}

HISTORY_COLUMNS = [
    "iteration",
    "objective",
    "primal_infeasibility",
    "dual_infeasibility",
    "barrier_parameter",
    "step_norm",
    "regularization",
    "dual_step_size",
    "primal_step_size",
    "line_search_trials",
    "restoration_phase",
]


@dataclass
class Multipliers:
    """Multipliers of a solve in Pyomo's sign convention (see module docstring)."""

    constraints: ComponentMap = field(default_factory=ComponentMap)
    lower_bounds: ComponentMap = field(default_factory=ComponentMap)
    upper_bounds: ComponentMap = field(default_factory=ComponentMap)


class CyipoptCasadiResults(SolverResults):
    """Pyomo ``SolverResults`` with the extra information of this solver path.

    Attributes
    ----------
    timing : dict
        Wall times in seconds: ``conversion`` (Pyomo to CasADi), ``derivatives`` (CasADi
        functions, Jacobian, Hessian), ``ipopt`` (IPOPT including callbacks), ``total``.
    history : pandas.DataFrame
        One row per IPOPT iteration (columns :data:`HISTORY_COLUMNS`); ``objective`` in the
        model's own sense.
    multipliers : Multipliers
        Constraint and bound multipliers at the final point.
    final_point : ComponentMap
        IPOPT's final iterate by variable, also when it was not loaded into the model.
    ipopt_status : int
        IPOPT's ApplicationReturnStatus.
    constraint_violation : float
        Largest violation of a constraint's bounds at the final iterate, unscaled, in the
        constraint's own units (IPOPT's constraints as solved; NaN if IPOPT was not run).
    solution_loaded : bool
        Whether primal values (and multipliers) were written into the model.
    final_residuals : dict
        IPOPT's own optimality residuals at its last iterate, unscaled (as its final log
        prints them): ``primal_infeasibility`` (largest constraint or bound violation),
        ``dual_infeasibility`` (largest entry of the gradient of the Lagrangian) and
        ``complementarity`` (largest multiplier times slack); empty if IPOPT was not run.
    acceptable : bool
        Whether IPOPT stopped at its acceptable level (``Solved_To_Acceptable_Level``:
        termination ``feasible``, the point loaded) instead of its tolerance.
    """

    def __init__(self):
        super().__init__()
        self._timing = {}
        self._history = pd.DataFrame(columns=HISTORY_COLUMNS)
        self._multipliers = Multipliers()
        self._final_point = ComponentMap()
        self._ipopt_status = None
        self._constraint_violation = float("nan")
        self._solution_loaded = False
        self._final_residuals = {}

    timing = property(lambda self: self._timing)
    history = property(lambda self: self._history)
    multipliers = property(lambda self: self._multipliers)
    final_point = property(lambda self: self._final_point)
    ipopt_status = property(lambda self: self._ipopt_status)
    constraint_violation = property(lambda self: self._constraint_violation)
    solution_loaded = property(lambda self: self._solution_loaded)
    final_residuals = property(lambda self: self._final_residuals)
    acceptable = property(lambda self: self._ipopt_status == ACCEPTABLE_STATUS)


def termination_text(results) -> str:
    """One line on how a solve ended: ``optimal``, ``solved to acceptable level`` with IPOPT's
    final residuals, or IPOPT's message and termination condition."""
    residuals = getattr(results, "final_residuals", {})
    measured = ", ".join(f"{name.replace('_', ' ')} {value:.3e}" for name, value in residuals.items())
    if getattr(results, "acceptable", False):
        return f"solved to acceptable level (not to tol; final residuals: {measured})"
    if pyo.check_optimal_termination(results):
        return "optimal"
    return (f"IPOPT ended with '{results.solver.message}' (termination "
            f"{results.solver.termination_condition})" + (f"; final residuals: {measured}"
                                                           if measured else ""))


class _Callbacks:
    """cyipopt callbacks over a :class:`CasadiNLP`, evaluating ``f`` and ``g`` once per point.

    The arrays returned are the evaluators' own buffers: cyipopt copies them into IPOPT's
    memory before the next callback, so no copy is made here.
    """

    def __init__(self, nlp: CasadiNLP, history: list, progress=None) -> None:
        self._nlp = nlp
        self._history = history
        self._progress = progress
        self.problem = None  # the cyipopt problem, set once it exists
        self.residuals = {}
        self._last_x = None
        self._f = 0.0
        self._g = np.zeros(nlp.m)
        self._jacobian_structure = (nlp.jacobian_rows, nlp.jacobian_cols)

    def _update(self, x: np.ndarray) -> None:
        if self._last_x is None or not np.array_equal(x, self._last_x):
            f_value, g_value = self._nlp.objective_and_constraints(x)
            self._f = f_value
            self._g = g_value
            self._last_x = x.copy()

    def objective(self, x):
        self._update(x)
        return self._f

    def gradient(self, x):
        return self._nlp.objective_gradient(x)

    def constraints(self, x):
        self._update(x)
        return self._g

    def jacobianstructure(self):
        return self._jacobian_structure

    def jacobian(self, x):
        return self._nlp.jacobian_values(x)

    def intermediate(
        self, alg_mod, iter_count, obj_value, inf_pr, inf_du, mu, d_norm,
        regularization_size, alpha_du, alpha_pr, ls_trials,
    ):
        row = (
            iter_count, self._nlp.sense * obj_value, inf_pr, inf_du, mu, d_norm,
            regularization_size, alpha_du, alpha_pr, ls_trials, bool(alg_mod),
        )
        self._history.append(row)
        self._record_residuals()
        if self._progress is not None:
            self._progress(dict(zip(HISTORY_COLUMNS, row)))
        return not stop_requested()  # False: IPOPT stops after this iteration


    def _record_residuals(self) -> None:
        """IPOPT's unscaled residuals at this iterate (the last call's are the final ones)."""
        violations = self.problem.get_current_violations(scaled=False)
        if violations is None:
            return

        def largest(*keys):
            return max((float(np.max(np.abs(violations[key]), initial=0.0)) for key in keys))

        self.residuals = {
            "primal_infeasibility": largest("g_violation", "x_L_violation", "x_U_violation"),
            "dual_infeasibility": largest("grad_lag_x"),
            "complementarity": largest("compl_x_L", "compl_x_U", "compl_g"),
        }


class _CallbacksWithHessian(_Callbacks):
    def __init__(self, nlp: CasadiNLP, history: list, progress=None) -> None:
        super().__init__(nlp, history, progress)
        self._hessian_structure = (nlp.hessian_rows, nlp.hessian_cols)

    def hessianstructure(self):
        return self._hessian_structure

    def hessian(self, x, lagrange, obj_factor):
        return self._nlp.hessian_values(x, obj_factor, lagrange)


def _scaling(model, nlp: CasadiNLP):
    """Return (objective, variable, constraint) scaling factors, or None without any Suffix."""
    if not any(
        True for _ in model.component_data_objects(pyo.Suffix, descend_into=True)
        if _.local_name == "scaling_factor"
    ):
        return None
    finder = SuffixFinder("scaling_factor", default=1.0, context=model)
    objective_scale = 1.0 if nlp.objective is None else float(finder.find(nlp.objective))
    variable_scale = np.array([float(finder.find(v)) for v in nlp.variables])
    constraint_scale = np.array([float(finder.find(c)) for c in nlp.constraints])
    return objective_scale, variable_scale, constraint_scale


def _import_suffix(model, name):
    suffix = model.component(name)
    if isinstance(suffix, pyo.Suffix) and suffix.import_enabled():
        return suffix
    return None


def _warm_start_multipliers(model, nlp: CasadiNLP):
    """Stored multipliers (Pyomo convention) converted to IPOPT's, or ``None`` if absent."""
    duals = model.component("dual")
    lower = model.component("ipopt_zL_out") or model.component("ipopt_zL_in")
    upper = model.component("ipopt_zU_out") or model.component("ipopt_zU_in")
    if not isinstance(duals, pyo.Suffix):
        return None
    s = nlp.sense
    lam = np.array([-s * duals.get(c, 0.0) for c in nlp.constraints])
    zl = np.array([s * lower.get(v, 0.0) if lower is not None else 0.0 for v in nlp.variables])
    zu = np.array([-s * upper.get(v, 0.0) if upper is not None else 0.0 for v in nlp.variables])
    zl[~np.isfinite(nlp.x_lower)] = 0.0
    zu[~np.isfinite(nlp.x_upper)] = 0.0
    return lam, zl, zu


def solve(
    model,
    tee: bool = False,
    options: dict | None = None,
    load_solutions: bool = True,
    warm_start: bool = False,
    templates: bool = True,
    progress: Callable[[dict], None] | None = None,
    nlp: CasadiNLP | FeasibilityProblem | None = None,
    min_template_size: int = DEFAULT_MIN_TEMPLATE_SIZE,
) -> CyipoptCasadiResults:
    """Solve the active part of a Pyomo model with IPOPT through CasADi and cyipopt.

    Parameters
    ----------
    model : pyomo Block
        Model with at most one active objective (none: a feasibility problem, e.g. a square
        analysis system).
    tee : bool
        Stream IPOPT's log to standard output (``print_level`` 5 unless given in ``options``).
    options : dict, optional
        IPOPT options, passed through unchanged (``linear_solver`` defaults to ``mumps``).
        ``hessian_approximation='limited-memory'`` skips building the exact Hessian.
    load_solutions : bool
        Write primal values and multipliers into the model when IPOPT ends on an optimal or
        acceptable point. Otherwise the model is left as it was (its final iterate is in
        ``results.final_point``).
    warm_start : bool
        Start from the multipliers stored in the model's ``dual`` / ``ipopt_zL_out`` /
        ``ipopt_zU_out`` Suffixes (IPOPT ``warm_start_init_point``); primal values always
        start from the current variable values.
    templates : bool
        Differentiate large groups of same-shaped indexed Expressions through one kernel each
        (:mod:`uav_pyomo.solver.templates`); ``False`` forces the flat conversion.
    progress : callable, optional
        Called after every IPOPT iteration with that iteration's row of ``results.history``
        (a dict keyed by :data:`HISTORY_COLUMNS`), e.g. to print one progress line.
    nlp : CasadiNLP or FeasibilityProblem, optional
        The model already converted (for example shared by an initialization solve and the
        final one): no conversion and no derivative construction, and ``templates`` and
        ``min_template_size`` are ignored. Bounds are re-read from the model; a
        ``ValueError`` says why when the model has changed in a way the conversion baked in
        (:meth:`CasadiNLP.stale_reason`), or when the exact Hessian is asked of an NLP built
        without it.
    min_template_size : int
        With templates: the smallest group of same-shaped entries of an indexed Expression
        that is differentiated through one kernel (smaller groups are converted flat), as
        :class:`~uav_pyomo.solver.nlp.CasadiNLP` takes it. A positive integer; anything else
        raises ``ValueError``.

    A constraint whose variables are all fixed and whose value violates its bounds by more than
    ``constr_viol_tol`` makes the problem infeasible as stated: the results say so at once
    (termination ``infeasible``, the message naming the constraint) without running IPOPT.

    Returns
    -------
    CyipoptCasadiResults
        Pyomo results; ``pyomo.opt.check_optimal_termination(results)`` works on it.
    """
    start_total = time.perf_counter()
    ipopt_options = dict(DEFAULT_OPTIONS)
    ipopt_options["print_level"] = 5 if tee else 0
    ipopt_options.update(options or {})
    exact_hessian = ipopt_options.get("hessian_approximation", "exact") == "exact"

    check_min_template_size(min_template_size)
    nlp, conversion, derivatives = _converted(model, nlp, exact_hessian, templates,
                                              min_template_size)
    results = CyipoptCasadiResults()
    results._timing.update(conversion=conversion, derivatives=derivatives)
    results.problem.number_of_variables = nlp.n
    results.problem.number_of_constraints = nlp.m
    results.problem.sense = pyo.minimize if nlp.sense > 0 else pyo.maximize
    if nlp.n == 0:
        raise ValueError(
            f"model {model.name!r} has no free variables in its active constraints or objective"
        )

    tolerance = float(ipopt_options.get("constr_viol_tol", IPOPT_CONSTRAINT_VIOLATION_TOLERANCE))
    violated = nlp.violated_constant_rows(tolerance)
    if violated:
        return _infeasible_as_stated(results, nlp, violated, tolerance, start_total)

    history: list = []
    callbacks = (_CallbacksWithHessian if exact_hessian else _Callbacks)(nlp, history, progress)
    multipliers0 = _warm_start_multipliers(model, nlp) if warm_start else None
    problem = _ipopt_problem(model, nlp, callbacks, ipopt_options, multipliers0 is not None)

    start = time.perf_counter()
    with running_ipopt():
        if multipliers0 is None:
            x, info = problem.solve(nlp.initial_point())
        else:
            lam0, zl0, zu0 = multipliers0
            x, info = problem.solve(nlp.initial_point(), lagrange=lam0, zl=zl0, zu=zu0)
    results._timing["ipopt"] = time.perf_counter() - start
    results._final_residuals = dict(callbacks.residuals)

    loadable = _record_outcome(results, nlp, x, info, history)
    if load_solutions and loadable:
        _load(model, nlp, x, results._multipliers)
        results._solution_loaded = True
    results._timing["total"] = time.perf_counter() - start_total
    results.solver.wallclock_time = results._timing["total"]
    return results


def _converted(model, nlp, exact_hessian: bool, templates: bool, min_template_size: int):
    """``(nlp, conversion seconds, derivative seconds)``: ``model`` converted now, or the given
    NLP checked for reuse with its bounds re-read (nothing converted: zero seconds)."""
    if nlp is None:
        nlp = CasadiNLP(model, exact_hessian=exact_hessian, templates=templates,
                        min_template_size=min_template_size)
        return nlp, nlp.times.conversion, nlp.times.derivatives
    _check_reusable(nlp, model, exact_hessian)
    nlp.refresh_bounds()
    return nlp, 0.0, 0.0


def _ipopt_problem(model, nlp, callbacks, ipopt_options: dict, warm: bool) -> cyipopt.Problem:
    """The cyipopt problem with the model's user scaling (if any) and the IPOPT options; a warm
    start adds IPOPT's warm-start options unless given."""
    problem = cyipopt.Problem(
        n=nlp.n, m=nlp.m, problem_obj=callbacks,
        lb=nlp.x_lower, ub=nlp.x_upper, cl=nlp.g_lower, cu=nlp.g_upper,
    )
    callbacks.problem = problem
    scaling = _scaling(model, nlp)
    if scaling is not None:
        ipopt_options.setdefault("nlp_scaling_method", "user-scaling")
        objective_scale, variable_scale, constraint_scale = scaling
        problem.set_problem_scaling(
            obj_scaling=objective_scale, x_scaling=variable_scale, g_scaling=constraint_scale
        )
    if warm:
        ipopt_options.setdefault("warm_start_init_point", "yes")
        ipopt_options.setdefault("warm_start_bound_push", 1e-9)
        ipopt_options.setdefault("warm_start_mult_bound_push", 1e-9)
    for key, val in ipopt_options.items():
        problem.add_option(key, val)
    return problem


def _record_outcome(results, nlp, x, info, history: list) -> bool:
    """Status, message, iterations, history, final point, multipliers (Pyomo's signs), bounds
    and constraint violation of IPOPT's run into ``results``; returns whether the point may be
    loaded (an optimal or acceptable end)."""
    status = int(info["status"])
    termination, solver_status, loadable = _STATUS_MAP.get(
        status, (TerminationCondition.internalSolverError, SolverStatus.error, False)
    )
    results._ipopt_status = status
    results.solver.status = solver_status
    results.solver.termination_condition = termination
    message = info["status_msg"]
    results.solver.message = message.decode() if isinstance(message, bytes) else str(message)
    results.solver.iterations = len(history) - 1 if history else 0
    results._history = pd.DataFrame(history, columns=HISTORY_COLUMNS)

    s = nlp.sense
    for var, val in zip(nlp.variables, x):
        results._final_point[var] = float(val)
    multipliers = results._multipliers
    for con, lam in zip(nlp.constraints, info["mult_g"]):
        multipliers.constraints[con] = float(-s * lam)
    for var, zl, zu in zip(nlp.variables, info["mult_x_L"], info["mult_x_U"]):
        multipliers.lower_bounds[var] = float(s * zl)
        multipliers.upper_bounds[var] = float(-s * zu)
    results.problem.lower_bound = results.problem.upper_bound = s * float(info["obj_val"])
    g_final = np.asarray(info["g"], dtype=float)
    results._constraint_violation = float(np.max(
        np.maximum(nlp.g_lower - g_final, g_final - nlp.g_upper), initial=0.0))
    return loadable


def _infeasible_as_stated(results, nlp, violated, tolerance: float, start_total: float):
    """Results of a problem that a constraint without free variables makes infeasible; IPOPT is
    not run (it would search its restoration phase for a point that cannot exist)."""
    con, body = violated[0]
    results.solver.status = SolverStatus.warning
    results.solver.termination_condition = TerminationCondition.infeasible
    results.solver.message = (
        f"{len(violated)} constraint(s) with every variable fixed violate their bounds by more "
        f"than constr_viol_tol = {tolerance:g}, e.g. {con.name}: {body:.6g} outside "
        f"[{con.lb}, {con.ub}]; IPOPT was not run")
    results.solver.iterations = 0
    for var, val in zip(nlp.variables, nlp.initial_point()):
        results._final_point[var] = float(val)
    results._timing["ipopt"] = 0.0
    results._timing["total"] = time.perf_counter() - start_total
    results.solver.wallclock_time = results._timing["total"]
    return results


def _check_reusable(nlp, model, exact_hessian: bool) -> None:
    if nlp.model is not model:
        raise ValueError(f"the NLP given to solve() was built for model {nlp.model.name!r}, "
                         f"not {model.name!r}")
    reason = nlp.stale_reason()
    if reason is not None:
        raise ValueError(f"the NLP given to solve() no longer matches model {model.name!r}: "
                         f"{reason} since it was built; build it again (CasadiNLP(model))")
    if exact_hessian and not nlp.exact_hessian:
        raise ValueError("the NLP given to solve() has no exact Hessian; build it with "
                         "exact_hessian=True or solve with "
                         "hessian_approximation='limited-memory'")


def _load(model, nlp: CasadiNLP, x: np.ndarray, multipliers: Multipliers) -> None:
    for var, val in zip(nlp.variables, x):
        var.set_value(float(val), skip_validation=True)
    duals = _import_suffix(model, "dual")
    if duals is not None:
        for con, val in multipliers.constraints.items():
            duals[con] = val
    lower = _import_suffix(model, "ipopt_zL_out")
    if lower is not None:
        for var, val in multipliers.lower_bounds.items():
            lower[var] = val
    upper = _import_suffix(model, "ipopt_zU_out")
    if upper is not None:
        for var, val in multipliers.upper_bounds.items():
            upper[var] = val


@SolverFactory.register(SOLVER_NAME, doc="IPOPT (cyipopt) on a CasADi conversion of the model")
class CyipoptCasadiSolver:
    """Pyomo solver plugin: ``SolverFactory('cyipopt_casadi').solve(model, tee=..., options=...)``.

    Options given to the constructor (``SolverFactory(name, options={...})``) or set on
    ``solver.options`` are IPOPT options; options given to :meth:`solve` override them.
    """

    def __init__(self, **kwds):
        self.options = dict(kwds.pop("options", {}) or {})
        self.name = SOLVER_NAME

    def available(self, exception_flag: bool = True) -> bool:
        """cyipopt and CasADi are hard dependencies, so the solver is always available."""
        return True

    def license_is_valid(self) -> bool:
        return True

    def version(self) -> tuple:
        return tuple(int(p) for p in cyipopt.IPOPT_VERSION[:3]) if hasattr(
            cyipopt, "IPOPT_VERSION"
        ) else (3, 14)

    def solve(
        self, model, tee: bool = False, options: dict | None = None,
        load_solutions: bool = True, warm_start: bool = False, templates: bool = True,
        progress: Callable[[dict], None] | None = None,
        min_template_size: int = DEFAULT_MIN_TEMPLATE_SIZE, **kwds,
    ) -> CyipoptCasadiResults:
        """Solve ``model``; see :func:`uav_pyomo.solver.solve`."""
        if kwds:
            raise TypeError(
                f"{SOLVER_NAME}.solve() got unexpected arguments {sorted(kwds)}; "
                "accepted: tee, options, load_solutions, warm_start, templates, progress, "
                "min_template_size"
            )
        merged = dict(self.options)
        merged.update(options or {})
        return solve(
            model, tee=tee, options=merged, load_solutions=load_solutions,
            warm_start=warm_start, templates=templates, progress=progress,
            min_template_size=min_template_size,
        )
