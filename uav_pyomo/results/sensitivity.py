"""Post-optimal sensitivities of the optimal objective to requirements and to active bounds.

At a KKT point with multipliers in Pyomo's convention (``grad f = sum_c y_c grad c.body + zL +
zU``, see :mod:`uav_pyomo.solver.cyipopt_solver`) the Lagrangian is

    L(x, p) = f(x, p) - sum_c y_c (body_c(x, p) - bound_c(p)) - zL (x - lb) - zU (x - ub)

and, by the envelope theorem (strict complementarity, unchanged active set), the derivative of
the optimal objective f* with respect to a requirement p (a fixed Var or a mutable Param) is

    d f*/d p = dL/dp = df/dp - sum_c y_c (d body_c/dp - d bound_c/dp),

where ``bound_c`` is the constraint's active bound (an equality's right-hand side, the lower
bound of an inequality whose multiplier says so, else the upper one). The derivatives are taken
by Pyomo's ``differentiate`` on the Pyomo expressions themselves, independently of the solver.
The bound multipliers are themselves sensitivities: ``d f*/d lb = zL``, ``d f*/d ub = zU`` for a
free variable at its bound. Signs refer to the objective as the model states it (for a
maximisation, d f*/d p of the maximised quantity).

:func:`sensitivity_table` reports them as an engineer states requirements: a
:class:`Requirement` names the configuration key that sets it, says it in plain words and in the
units the user gives it in, and may set several model components at once (the airspeed at launch
and at arrival) or be the bound of a free variable (an energy budget); d f*/d p is shown per
user unit, with the change of the optimal objective that a 1 % change of the requirement
predicts. :func:`finite_difference_sensitivity` re-solves with a requirement perturbed, for checks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from pyomo.common.collections import ComponentSet
from pyomo.common.numeric_types import native_numeric_types
from pyomo.core.base.param import ParamData
from pyomo.core.base.var import VarData
from pyomo.core.expr.calculus.derivatives import differentiate

from uav_pyomo.results.tables import display_units, units_of, units_text

_REVERSE = differentiate.Modes.reverse_numeric

#: Columns of :func:`sensitivity_table`.
COLUMNS = [
    "configuration_key", "name", "kind", "value", "units", "d_objective_d_parameter",
    "sensitivity_units", "objective_change_for_1_percent", "objective_units", "component",
]
#: What a requirement is of its components: their value, or the lower or upper bound of one.
BOUND_KINDS = {None: "requirement", "lower": "lower bound", "upper": "upper bound"}


def _check_entry(entry) -> None:
    """A requirement's value is a fixed Var's or a mutable Param's."""
    if isinstance(entry, VarData):
        if not entry.fixed:
            raise ValueError(
                f"{entry.name} is a free variable, not a requirement: fix it to take "
                "d f*/d of it (the sensitivities to its bounds are the bound multipliers)"
            )
    elif not (isinstance(entry, ParamData) and entry.parent_component().mutable):
        raise ValueError(
            f"{entry!r} is neither a fixed Var nor a mutable Param entry "
            "(declare the Param with mutable=True)"
        )


def _entries(parameters: Iterable) -> list:
    entries = []
    for component in parameters:
        for entry in (component.values() if component.is_indexed() else [component]):
            _check_entry(entry)
            entries.append(entry)
    return entries


@dataclass(frozen=True)
class Requirement:
    """A requirement as the user states it, and the model components it sets.

    Attributes
    ----------
    components : tuple
        Without ``bound``: the fixed VarData / mutable ParamData the requirement sets, all to its
        value (e.g. the airspeed at launch and at arrival, which one configuration value sets).
        With ``bound``: the free VarData whose bound it is, all with that same bound (e.g. the
        angle of attack at every node).
    config_key : str
        The configuration key that sets it (``mission.climb.target_altitude_m``); ``""`` when no
        key does (a model component given as itself).
    name : str
        Plain-language name (``target altitude``).
    units : pyomo units
        The units the user states it in (those of the configuration key: ``W*h`` for a key
        ending in ``_Wh``); convertible from the components' model units.
    bound : {None, "lower", "upper"}
        None: the requirement is the components' value; otherwise that bound of the variables.
    """

    components: tuple
    config_key: str
    name: str
    units: object
    bound: str | None = None

    def __post_init__(self):
        components = tuple(self.components)
        object.__setattr__(self, "components", components)
        if not components:
            raise ValueError(f"Requirement.components of {self.name!r}: empty; give the model "
                             "components the requirement sets")
        if not isinstance(self.config_key, str):
            raise ValueError(f"Requirement.config_key = {self.config_key!r}: must be a str")
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"Requirement.name = {self.name!r}: must be a non-empty str")
        if self.bound not in BOUND_KINDS:
            raise ValueError(f"Requirement.bound = {self.bound!r}: allowed None, 'lower', 'upper'")
        if self.bound is None:
            for entry in components:
                _check_entry(entry)
        else:
            if not all(isinstance(var, VarData) and not var.fixed for var in components):
                raise ValueError(f"Requirement.components of {self.name!r}: a {self.bound} bound "
                                 "requirement is a bound of free variables")
            bounds = {var.lb if self.bound == "lower" else var.ub for var in components}
            if len(bounds) != 1 or None in bounds:
                raise ValueError(f"Requirement.components of {self.name!r}: their {self.bound} "
                                 f"bounds {sorted(map(str, bounds))} differ or are missing; a "
                                 "requirement sets one value")
        try:
            self.factor()
        except Exception as err:
            raise ValueError(f"Requirement.units of {self.name!r} = {self.units}: not convertible "
                             f"from the model units {self.model_units()} ({err})") from None

    @classmethod
    def of(cls, entry, units=None) -> "Requirement":
        """A fixed Var or mutable Param entry as a requirement of itself (named by its model
        name, no configuration key), stated in ``units`` (default: its model units)."""
        _check_entry(entry)
        return cls((entry,), "", entry.name, units_of(entry) if units is None else units)

    def model_units(self):
        return units_of(self.components[0])

    def factor(self) -> float:
        """The requirement in its user units per model unit."""
        return pyo.units.convert_value(1.0, from_units=self.model_units(), to_units=self.units)

    def model_value(self) -> float:
        """The requirement's value in model units (its first component's, or the bound)."""
        entry = self.components[0]
        if self.bound is None:
            return float(pyo.value(entry))
        return float(entry.lb if self.bound == "lower" else entry.ub)

    def set_model_value(self, value: float) -> None:
        """Set every component (or its bound) to ``value`` in model units."""
        for entry in self.components:
            if self.bound == "lower":
                entry.setlb(value)
            elif self.bound == "upper":
                entry.setub(value)
            else:
                entry.set_value(value)


def _requirements(items: Iterable, units_of_entry: Callable) -> list[Requirement]:
    """Requirement records as given; a Pyomo component becomes one per entry, in the units
    ``units_of_entry(entry)``."""
    out = []
    for item in items:
        if isinstance(item, Requirement):
            out.append(item)
        else:
            out += [Requirement.of(entry, units_of_entry(entry)) for entry in _entries([item])]
    return out


class _Differentiator:
    """Gradients of expressions with respect to the entries, skipping (by a cheaper walk than
    differentiation) the many expressions that do not contain any of them."""

    def __init__(self, entries: list) -> None:
        self._entries = entries
        self._ids = {id(entry) for entry in entries}
        self._named: dict[int, bool] = {}  # id of a named Expression -> contains an entry

    def _contains(self, expr) -> bool:
        """Whether ``expr`` contains an entry; each named Expression is walked once (the
        scenario models share deep geometry Expressions among thousands of constraints)."""
        stack = [expr]
        while stack:
            node = stack.pop()
            if id(node) in self._ids:
                return True
            if type(node) in native_numeric_types or not hasattr(node, "is_expression_type"):
                continue
            if node.is_named_expression_type():
                known = self._named.get(id(node))
                if known is None:
                    known = self._named[id(node)] = node.expr is not None and self._contains(node.expr)
                if known:
                    return True
                continue
            if node.is_expression_type():
                stack.extend(node.args)
        return False

    def gradient(self, expr) -> np.ndarray | None:
        """The gradient, or ``None`` when ``expr`` contains none of the entries."""
        if expr is None or isinstance(expr, (int, float)):
            return None
        if not self._contains(expr):
            return None
        derivatives = differentiate(expr, wrt_list=self._entries, mode=_REVERSE)
        return np.asarray(derivatives, dtype=float)


def _active_bound(con, y: float, sense: float):
    if con.equality or not con.has_ub():
        return con.lower
    if not con.has_lb():
        return con.upper
    return con.lower if sense * y > 0.0 else con.upper


def requirement_gradient(model, results, parameters: Iterable) -> pd.Series:
    """d f*/d p for every entry of ``parameters`` (fixed Vars or mutable Params), in model units.

    Parameters
    ----------
    model : pyomo Block
        Solved, with the optimum loaded.
    results : CyipoptCasadiResults
        Its ``multipliers.constraints`` are used.
    parameters : iterable of Pyomo components
        Scalar or indexed fixed Vars / mutable Params.

    Returns
    -------
    pandas.Series
        Indexed by entry name, in the order given.
    """
    entries = _entries(parameters)
    objectives = list(model.component_data_objects(pyo.Objective, active=True, descend_into=True))
    if len(objectives) != 1:
        raise ValueError(f"need exactly one active objective, found {len(objectives)}")
    objective = objectives[0]
    sense = 1.0 if objective.sense == pyo.minimize else -1.0
    differentiator = _Differentiator(entries)
    gradient = np.zeros(len(entries))
    objective_part = differentiator.gradient(objective.expr)
    if objective_part is not None:
        gradient += objective_part
    for con, y in results.multipliers.constraints.items():
        if y == 0.0 or not con.active:
            continue
        body_part = differentiator.gradient(con.body)
        if body_part is not None:
            gradient -= y * body_part
        bound_part = differentiator.gradient(_active_bound(con, y, sense))
        if bound_part is not None:
            gradient += y * bound_part
    return pd.Series(gradient, index=[entry.name for entry in entries], dtype=float)


def requirement_sensitivities(model, results, requirements: Iterable[Requirement]) -> np.ndarray:
    """d f*/d requirement in model units, one per requirement: the sum over its components of
    :func:`requirement_gradient`, or of their multipliers of its bound."""
    requirements = list(requirements)
    entries = [entry for r in requirements if r.bound is None for entry in r.components]
    gradient = requirement_gradient(model, results, entries) if entries else pd.Series(dtype=float)
    multipliers = {"lower": results.multipliers.lower_bounds,
                   "upper": results.multipliers.upper_bounds}
    out, position = [], 0
    for requirement in requirements:
        if requirement.bound is None:
            count = len(requirement.components)
            out.append(float(gradient.iloc[position:position + count].sum()))
            position += count
        else:
            bound_multipliers = multipliers[requirement.bound]
            out.append(float(sum(bound_multipliers.get(var, 0.0)
                                 for var in requirement.components)))
    return np.asarray(out, dtype=float)


def _row(requirement: Requirement, derivative: float, f_units) -> tuple:
    factor = requirement.factor()
    value = requirement.model_value() * factor
    per_user_unit = derivative / factor
    return (
        requirement.config_key, requirement.name, BOUND_KINDS[requirement.bound], value,
        units_text(requirement.units), per_user_unit, units_text(f_units / requirement.units),
        0.01 * value * per_user_unit, units_text(f_units),
        ", ".join(entry.name for entry in requirement.components),
    )


def sensitivity_table(
    model,
    results,
    requirements: Iterable = (),
    include_bounds: bool = True,
    bound_tol: float = 1e-6,
) -> pd.DataFrame:
    """Sensitivities of the optimal objective, largest predicted effect first.

    Parameters
    ----------
    model, results
        The solved model and the results of its solve.
    requirements : iterable
        :class:`Requirement` records, or Pyomo components (fixed Vars or mutable Params, scalar
        or indexed: one row per entry, named by its model name, no configuration key, in its
        model units with angles in degrees).
    include_bounds : bool
        Add the bound multipliers of free variables at a bound (within ``bound_tol * max(1,
        |bound|)``) as sensitivities to those bounds, unless a requirement is that bound.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`: ``configuration_key`` (empty when none sets it), ``name``
        (plain words, or the model name), ``kind`` (``requirement``, ``lower bound`` or ``upper
        bound``), ``value`` in ``units``, ``d_objective_d_parameter`` in ``sensitivity_units``
        (objective units per requirement unit), ``objective_change_for_1_percent`` = d f*/d p
        times 1 % of p, the first-order change of the optimal objective (``objective_units``)
        when the requirement grows by 1 %, ``component`` the model components it sets. Sorted
        by the size of that change.
    """
    objectives = list(model.component_data_objects(pyo.Objective, active=True, descend_into=True))
    if len(objectives) != 1:
        raise ValueError(f"need exactly one active objective, found {len(objectives)}")
    f_units = units_of(objectives[0].expr)
    records = _requirements(requirements, lambda entry: display_units(units_of(entry))[1])
    derivatives = requirement_sensitivities(model, results, records)
    rows = [_row(r, d, f_units) for r, d in zip(records, derivatives)]
    if include_bounds:
        stated = {side: ComponentSet(var for r in records if r.bound == side
                                     for var in r.components)
                  for side in ("lower", "upper")}
        multipliers = results.multipliers
        for side, bounds in (("lower", multipliers.lower_bounds),
                             ("upper", multipliers.upper_bounds)):
            for var, z in bounds.items():
                bound = var.lb if side == "lower" else var.ub
                if var.fixed or bound is None or var.value is None or var in stated[side]:
                    continue
                if abs(var.value - bound) <= bound_tol * max(1.0, abs(bound)):
                    record = Requirement((var,), "", var.name,
                                         display_units(units_of(var))[1], bound=side)
                    rows.append(_row(record, float(z), f_units))
    table = pd.DataFrame(rows, columns=COLUMNS)
    order = table["objective_change_for_1_percent"].abs().sort_values(
        ascending=False, kind="stable").index
    return table.loc[order].reset_index(drop=True)


def finite_difference_sensitivity(
    model,
    requirement,
    solve: Callable,
    relative_step: float = 1e-4,
) -> float:
    """Central finite difference of the optimal objective with respect to one requirement.

    The requirement (a :class:`Requirement`, or a fixed VarData or mutable ParamData) is moved
    to ``p +- h`` in its units, ``h = relative_step * max(1, |p|)``, the model re-solved by
    ``solve(model)`` from the current point each time; the requirement and every variable value
    are restored afterwards.

    Returns
    -------
    float
        d f*/d p in objective units per unit of the requirement (a :class:`Requirement`'s
        ``units``; a model entry's model units).

    Raises
    ------
    RuntimeError
        If a perturbed solve does not end optimal.
    """
    if not relative_step > 0 or not math.isfinite(relative_step):
        raise ValueError(f"relative_step = {relative_step!r}: must be a finite number > 0")
    if not isinstance(requirement, Requirement):
        (entry,) = _entries([requirement])
        requirement = Requirement.of(entry)
    objective = next(model.component_data_objects(pyo.Objective, active=True, descend_into=True))
    saved = [(var, var.value) for var in model.component_data_objects(pyo.Var, descend_into=True)]
    factor = requirement.factor()
    p0 = requirement.model_value()
    h = relative_step * max(1.0, abs(p0 * factor))
    values = []
    try:
        for p in (p0 + h / factor, p0 - h / factor):
            requirement.set_model_value(p)
            results = solve(model)
            if not pyo.check_optimal_termination(results):
                raise RuntimeError(
                    f"finite difference of {requirement.name}: the solve at {p!r} (model units) "
                    f"ended {results.solver.termination_condition}"
                )
            values.append(pyo.value(objective))
            for var, val in saved:
                var.set_value(val, skip_validation=True)
    finally:
        requirement.set_model_value(p0)
        for var, val in saved:
            var.set_value(val, skip_validation=True)
    return (values[0] - values[1]) / (2.0 * h)
