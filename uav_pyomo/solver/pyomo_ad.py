"""Reverse-mode numeric differentiation directly on Pyomo expression graphs.

Used by the KKT certificate, which must not reuse the CasADi functions the solver evaluated.
Pyomo's own :func:`~pyomo.core.expr.calculus.derivatives.differentiate` walks every occurrence of
a named Expression again, so a constraint set sharing ``N^2`` influence coefficients costs
``N^3`` node visits per certificate. :class:`ReverseTape` records the graph once as a DAG (every
node, named Expressions included, is one tape entry, however many expressions use it), evaluates
it forward once and then gives weighted gradients ``sum_r w_r grad root_r`` by one reverse sweep.

Node objects are keyed by ``id()`` only while the tape holds a reference to every one of them,
so ids cannot be recycled during its life.
"""

from __future__ import annotations

import math

import numpy as np
from pyomo.common.numeric_types import native_numeric_types, value
from pyomo.core.base.param import ParamData
from pyomo.core.base.var import VarData
from pyomo.core.expr import numeric_expr as ne
from pyomo.core.expr import relational_expr as rel

_SUM_TYPES = (ne.SumExpression, ne.LinearExpression)
_RELATIONAL = (rel.InequalityExpression, rel.EqualityExpression, rel.RangedExpression)

_UNARY_VALUE = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
    "atan": math.atan, "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh,
    "asinh": math.asinh, "acosh": math.acosh, "atanh": math.atanh, "exp": math.exp,
    "log": math.log, "log10": math.log10, "sqrt": math.sqrt, "ceil": math.ceil,
    "floor": math.floor,
}
_UNARY_DERIVATIVE = {
    "sin": lambda x, f: math.cos(x),
    "cos": lambda x, f: -math.sin(x),
    "tan": lambda x, f: 1.0 + f * f,
    "asin": lambda x, f: 1.0 / math.sqrt(1.0 - x * x),
    "acos": lambda x, f: -1.0 / math.sqrt(1.0 - x * x),
    "atan": lambda x, f: 1.0 / (1.0 + x * x),
    "sinh": lambda x, f: math.cosh(x),
    "cosh": lambda x, f: math.sinh(x),
    "tanh": lambda x, f: 1.0 - f * f,
    "asinh": lambda x, f: 1.0 / math.sqrt(x * x + 1.0),
    "acosh": lambda x, f: 1.0 / math.sqrt(x * x - 1.0),
    "atanh": lambda x, f: 1.0 / (1.0 - x * x),
    "exp": lambda x, f: f,
    "log": lambda x, f: 1.0 / x,
    "log10": lambda x, f: 1.0 / (x * math.log(10.0)),
    "sqrt": lambda x, f: 0.5 / f,
    "ceil": lambda x, f: 0.0,
    "floor": lambda x, f: 0.0,
}


def _relational_value(node, child_values):
    if isinstance(node, rel.RangedExpression):
        lo, mid, hi = child_values
        strict_lo, strict_hi = node.strict
        return (lo < mid if strict_lo else lo <= mid) and (mid < hi if strict_hi else mid <= hi)
    a, b = child_values
    if isinstance(node, rel.EqualityExpression):
        return a == b
    return a < b if node.strict else a <= b


class ReverseTape:
    """Tape of one or more Pyomo expressions (the roots) at the current variable values.

    Attributes
    ----------
    variables : list of VarData
        Free variables met, in order of first appearance (gradient columns).
    root_values : numpy.ndarray
        Value of every root.
    """

    def __init__(self, roots) -> None:
        self._index: dict[int, int] = {}
        self._nodes: list = []          # node objects (kept alive: ids stay unique)
        self._children: list[list[int]] = []
        self._values: list[float] = []
        self._variable_column: dict[int, int] = {}
        self.variables: list[VarData] = []
        self._roots = [self._record(root) for root in roots]
        self.root_values = np.array([self._values[i] for i in self._roots], dtype=float)

    def value(self, expr) -> float:
        """Value of ``expr`` at the current point, recording it on the tape if it is new.

        Expressions evaluated one after another share the nodes already recorded, so a table
        of many quantities built on the same named Expressions walks each of them once (Pyomo's
        ``value()`` walks a named Expression again at every use).
        """
        return self._values[self._record(expr)]

    # ------------------------------------------------------------------ recording
    def _leaf(self, node, val, variable=None) -> int:
        position = len(self._nodes)
        self._nodes.append(node)
        self._children.append([])
        self._values.append(val)
        if variable is not None:
            self._variable_column[position] = len(self.variables)
            self.variables.append(variable)
        return position

    def _record(self, root) -> int:
        """Record ``root`` and everything below it (iteratively, post-order)."""
        stack = [(root, False)]
        while stack:
            node, expanded = stack.pop()
            key = id(node)
            if key in self._index:
                continue
            node_type = type(node)
            if node_type in native_numeric_types:
                self._index[key] = self._leaf(node, float(node))
                continue
            if isinstance(node, VarData):
                if node.fixed:
                    self._index[key] = self._leaf(node, float(node.value))
                else:
                    self._index[key] = self._leaf(node, float(node.value), variable=node)
                continue
            named = getattr(node, "is_named_expression_type", lambda: False)()
            if not named and (isinstance(node, ParamData) or not node.is_potentially_variable()):
                self._index[key] = self._leaf(node, float(value(node)))
                continue
            children = [node.expr] if named else list(node.args)
            if not expanded:
                stack.append((node, True))
                stack.extend((child, False) for child in reversed(children)
                             if id(child) not in self._index)
                continue
            child_ids = [self._index[id(child)] for child in children]
            position = len(self._nodes)
            self._nodes.append(node)
            self._children.append(child_ids)
            self._values.append(self._evaluate(node, [self._values[c] for c in child_ids],
                                               named))
            self._index[key] = position
        return self._index[id(root)]

    @staticmethod
    def _evaluate(node, args, named):
        if named or isinstance(node, _SUM_TYPES):
            return float(sum(args))
        if isinstance(node, (ne.ProductExpression, ne.MonomialTermExpression)):
            return args[0] * args[1]
        if isinstance(node, ne.DivisionExpression):
            return args[0] / args[1]
        if isinstance(node, ne.PowExpression):
            return args[0] ** args[1]
        if isinstance(node, ne.NegationExpression):
            return -args[0]
        if isinstance(node, ne.AbsExpression):
            return abs(args[0])
        if isinstance(node, ne.UnaryFunctionExpression):
            return float(_UNARY_VALUE[node.getname()](args[0]))
        if isinstance(node, ne.Expr_ifExpression):
            return args[1] if args[0] else args[2]
        if isinstance(node, ne.MaxExpression):
            return max(args)
        if isinstance(node, ne.MinExpression):
            return min(args)
        if isinstance(node, _RELATIONAL):
            return _relational_value(node, args)
        raise TypeError(f"ReverseTape: unsupported expression node {type(node).__name__}")

    # ------------------------------------------------------------------ reverse sweep
    def gradient(self, weights) -> np.ndarray:
        """``sum_r weights[r] * d root_r / d variables`` (dense, over :attr:`variables`)."""
        adjoint = np.zeros(len(self._nodes))
        for root, weight in zip(self._roots, weights):
            adjoint[root] += weight
        values = self._values
        for position in range(len(self._nodes) - 1, -1, -1):
            bar = adjoint[position]
            children = self._children[position]
            if bar == 0.0 or not children:
                continue
            node = self._nodes[position]
            args = [values[c] for c in children]
            for child, partial in zip(children, self._partials(node, args, values[position])):
                if partial != 0.0:
                    adjoint[child] += bar * partial
        grad = np.zeros(len(self.variables))
        for position, column in self._variable_column.items():
            grad[column] += adjoint[position]
        return grad

    @staticmethod
    def _partials(node, args, result):
        if isinstance(node, (ne.ProductExpression, ne.MonomialTermExpression)):
            return (args[1], args[0])
        if isinstance(node, ne.DivisionExpression):
            return (1.0 / args[1], -args[0] / (args[1] * args[1]))
        if isinstance(node, ne.PowExpression):
            base, exponent = args
            d_base = exponent * base ** (exponent - 1.0) if exponent != 0.0 else 0.0
            d_exponent = result * math.log(base) if base > 0.0 else 0.0
            return (d_base, d_exponent)
        if isinstance(node, ne.NegationExpression):
            return (-1.0,)
        if isinstance(node, ne.AbsExpression):
            return (math.copysign(1.0, args[0]) if args[0] != 0.0 else 0.0,)
        if isinstance(node, ne.UnaryFunctionExpression):
            return (_UNARY_DERIVATIVE[node.getname()](args[0], result),)
        if isinstance(node, ne.Expr_ifExpression):
            return (0.0, 1.0, 0.0) if args[0] else (0.0, 0.0, 1.0)
        if isinstance(node, (ne.MaxExpression, ne.MinExpression)):
            chosen = args.index(result)
            return tuple(1.0 if i == chosen else 0.0 for i in range(len(args)))
        if isinstance(node, _RELATIONAL):
            return (0.0,) * len(args)
        return (1.0,) * len(args)  # sums, linear expressions and named expressions
