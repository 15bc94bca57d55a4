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
# Derivatives of the unary functions, on numpy arrays of arguments x and results f.
_UNARY_DERIVATIVE = {
    "sin": lambda x, f: np.cos(x),
    "cos": lambda x, f: -np.sin(x),
    "tan": lambda x, f: 1.0 + f * f,
    "asin": lambda x, f: 1.0 / np.sqrt(1.0 - x * x),
    "acos": lambda x, f: -1.0 / np.sqrt(1.0 - x * x),
    "atan": lambda x, f: 1.0 / (1.0 + x * x),
    "sinh": lambda x, f: np.cosh(x),
    "cosh": lambda x, f: np.sinh(x),
    "tanh": lambda x, f: 1.0 - f * f,
    "asinh": lambda x, f: 1.0 / np.sqrt(x * x + 1.0),
    "acosh": lambda x, f: 1.0 / np.sqrt(x * x - 1.0),
    "atanh": lambda x, f: 1.0 / (1.0 - x * x),
    "exp": lambda x, f: f,
    "log": lambda x, f: 1.0 / x,
    "log10": lambda x, f: 1.0 / (x * math.log(10.0)),
    "sqrt": lambda x, f: 0.5 / f,
    "ceil": lambda x, f: np.zeros_like(x),
    "floor": lambda x, f: np.zeros_like(x),
}

# Node kinds on the tape. Leaves have no children; every other kind is an operation whose
# partial derivatives with respect to its children are computed in bulk (ReverseTape._partials).
(_NUMBER, _VARIABLE, _CONSTANT, _NAMED, _SUM, _PRODUCT, _DIVISION, _POWER, _NEGATION, _ABS,
 _UNARY, _IF, _MAX, _MIN, _RELATION) = range(15)
_OPERATION_KINDS = (
    (_SUM_TYPES, _SUM), ((ne.ProductExpression, ne.MonomialTermExpression), _PRODUCT),
    ((ne.DivisionExpression,), _DIVISION), ((ne.PowExpression,), _POWER),
    ((ne.NegationExpression,), _NEGATION), ((ne.AbsExpression,), _ABS),
    ((ne.UnaryFunctionExpression,), _UNARY), ((ne.Expr_ifExpression,), _IF),
    ((ne.MaxExpression,), _MAX), ((ne.MinExpression,), _MIN), (_RELATIONAL, _RELATION),
)
_KIND_OF_TYPE: dict[type, int] = {}


def _kind_of_type(node) -> int:
    """The tape kind of ``type(node)`` (classified once per type; a Var's fixed status is the
    caller's to check)."""
    node_type = type(node)
    kind = _KIND_OF_TYPE.get(node_type)
    if kind is not None:
        return kind
    if node_type in native_numeric_types:
        kind = _NUMBER
    elif isinstance(node, VarData):
        kind = _VARIABLE
    elif getattr(node, "is_named_expression_type", lambda: False)():
        kind = _NAMED
    elif isinstance(node, ParamData) or not node.is_potentially_variable():
        kind = _CONSTANT
    else:
        kind = next((k for types, k in _OPERATION_KINDS if isinstance(node, types)), None)
        if kind is None:
            raise TypeError(f"ReverseTape: unsupported expression node {node_type.__name__}")
    _KIND_OF_TYPE[node_type] = kind
    return kind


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

    Recording walks the graph once in Python (each distinct node one entry, with its kind, its
    children and its value); the reverse sweep is numpy: the partial derivative of every edge is
    computed in bulk by kind, and adjoints are accumulated level by level (a node's level is one
    more than its highest child's, so every parent is swept before its children).

    Public as ``uav_pyomo.solver.ReverseTape``: besides the KKT certificate, reporting evaluates
    many quantities built on shared named Expressions with it (``ReverseTape([])``, then
    :meth:`value` per quantity), walking each shared node once.

    Parameters
    ----------
    roots : iterable of Pyomo expressions
        The expressions whose weighted gradients :meth:`gradient` gives (may be empty).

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
        self._kinds: list[int] = []
        self._levels: list[int] = []
        self._child_start: list[int] = [0]
        self._children: list[int] = []  # children of node p: _children[_child_start[p]:_child_start[p+1]]
        self._values: list[float] = []
        self._variable_positions: list[int] = []
        self.variables: list[VarData] = []
        self._sweep = None              # edge arrays of the reverse sweep, built on first use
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
    def _append(self, node, kind, level, val, children=()) -> int:
        position = len(self._nodes)
        self._nodes.append(node)
        self._kinds.append(kind)
        self._levels.append(level)
        self._children.extend(children)
        self._child_start.append(len(self._children))
        self._values.append(val)
        return position

    def _record(self, root) -> int:
        """Record ``root`` and everything below it (iteratively, children before parents)."""
        index = self._index
        if id(root) in index:
            return index[id(root)]
        self._sweep = None
        values, levels = self._values, self._levels
        stack = [root]
        while stack:
            node = stack[-1]
            key = id(node)
            if key in index:
                stack.pop()
                continue
            kind = _kind_of_type(node)
            if kind < _NAMED:  # a leaf
                stack.pop()
                if kind == _NUMBER:
                    index[key] = self._append(node, kind, 0, float(node))
                elif kind == _VARIABLE:
                    index[key] = self._append(node, kind, 0, float(node.value))
                    if not node.fixed:
                        self._variable_positions.append(index[key])
                        self.variables.append(node)
                else:
                    index[key] = self._append(node, kind, 0, float(value(node)))
                continue
            children = (node.expr,) if kind == _NAMED else node.args
            pending = [child for child in children if id(child) not in index]
            if pending:
                stack.extend(reversed(pending))
                continue
            stack.pop()
            positions = [index[id(child)] for child in children]
            args = [values[c] for c in positions]
            level = 1 + max(levels[c] for c in positions)
            index[key] = self._append(node, kind, level, self._evaluate(node, kind, args), positions)
        return index[id(root)]

    @staticmethod
    def _evaluate(node, kind, args):
        if kind == _SUM or kind == _NAMED:
            return float(sum(args))
        if kind == _PRODUCT:
            return args[0] * args[1]
        if kind == _DIVISION:
            return args[0] / args[1]
        if kind == _POWER:
            return args[0] ** args[1]
        if kind == _NEGATION:
            return -args[0]
        if kind == _ABS:
            return abs(args[0])
        if kind == _UNARY:
            return float(_UNARY_VALUE[node.getname()](args[0]))
        if kind == _IF:
            return args[1] if args[0] else args[2]
        if kind == _MAX:
            return max(args)
        if kind == _MIN:
            return min(args)
        return _relational_value(node, args)

    # ------------------------------------------------------------------ reverse sweep
    def _edges(self):
        """Edge arrays ordered by their parent's level, descending, with level boundaries."""
        if self._sweep is None:
            start = np.array(self._child_start, dtype=np.int64)
            child = np.array(self._children, dtype=np.int64)
            parent = np.repeat(np.arange(len(self._nodes), dtype=np.int64), np.diff(start))
            partial = self._partials(start, parent, child)
            level = np.array(self._levels, dtype=np.int64)[parent]
            order = np.argsort(-level, kind="stable")
            bounds = np.flatnonzero(np.diff(level[order])) + 1
            self._sweep = (parent[order], child[order], partial[order],
                           np.concatenate([[0], bounds, [len(order)]]))
        return self._sweep

    def _partials(self, start, parent, child):
        """d parent / d child of every edge, by the parent's kind (numpy, in bulk)."""
        values = np.array(self._values, dtype=float)
        kinds = np.array(self._kinds, dtype=np.int8)[parent]
        position = np.arange(len(child)) - start[parent]
        arg = values[child]
        partial = np.ones(len(child))
        with np.errstate(all="ignore"):
            for kind in (_PRODUCT, _DIVISION, _POWER):
                first = np.flatnonzero((kinds == kind) & (position == 0))  # the second is first + 1
                a, b = arg[first], arg[first + 1]
                if kind == _PRODUCT:
                    partial[first], partial[first + 1] = b, a
                elif kind == _DIVISION:
                    partial[first], partial[first + 1] = 1.0 / b, -a / (b * b)
                else:
                    partial[first] = np.where(b != 0.0, b * a ** (b - 1.0), 0.0)
                    partial[first + 1] = np.where(a > 0.0, values[parent[first]] * np.log(np.where(a > 0.0, a, 1.0)),
                                                  0.0)
            partial[kinds == _NEGATION] = -1.0
            edges = np.flatnonzero(kinds == _ABS)
            partial[edges] = np.sign(arg[edges])
            edges = np.flatnonzero(kinds == _UNARY)
            names = np.array([self._nodes[p].getname() for p in parent[edges]], dtype=object)
            for name in set(names):
                chosen = edges[names == name]
                partial[chosen] = _UNARY_DERIVATIVE[name](arg[chosen], values[parent[chosen]])
            edges = np.flatnonzero(kinds == _IF)
            condition = values[child[edges - position[edges]]] != 0.0
            partial[edges] = np.where(position[edges] == 0, 0.0,
                                      np.where(position[edges] == 1, condition, ~condition))
            partial[kinds == _RELATION] = 0.0
            for edges in (np.flatnonzero(kinds == _MAX), np.flatnonzero(kinds == _MIN)):
                for node in np.unique(parent[edges]):
                    own = edges[parent[edges] == node]
                    partial[own] = 0.0
                    partial[own[np.flatnonzero(arg[own] == values[node])[0]]] = 1.0
        return partial

    def gradient(self, weights) -> np.ndarray:
        """``sum_r weights[r] * d root_r / d variables`` (dense, over :attr:`variables`)."""
        parent, child, partial, bounds = self._edges()
        adjoint = np.zeros(len(self._nodes))
        np.add.at(adjoint, np.array(self._roots, dtype=np.int64), np.asarray(weights, dtype=float))
        with np.errstate(all="ignore"):
            for low, high in zip(bounds[:-1], bounds[1:]):
                bar, d = adjoint[parent[low:high]], partial[low:high]
                np.add.at(adjoint, child[low:high], np.where((bar != 0.0) & (d != 0.0), bar * d, 0.0))
        return adjoint[np.array(self._variable_positions, dtype=np.int64)]
