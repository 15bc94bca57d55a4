"""Conversion of Pyomo expression trees to CasADi SX expressions.

The converter walks a Pyomo expression once and emits the equivalent CasADi SX graph:

- free (unfixed) variables become SX symbols, created on first sight and collected in order;
- fixed variables, mutable and immutable Params and units become their current numeric value
  (the converted model is rebuilt at every solve, so new values are always re-read);
- named Expressions and every other expression node are converted once per conversion and
  shared wherever they appear, which keeps common sub-expressions (for example the point-node
  distances shared by the Biot-Savart segments of neighbouring vortex rings) common in the CasADi
  graph: the walk costs the number of distinct nodes, not the size of the unfolded tree.

Any sub-tree that cannot contain a variable (Pyomo's "NPV" nodes, Params, units) is evaluated to a
number directly. Expression types without a smooth CasADi counterpart (external functions, logical
expressions) raise :class:`UnsupportedExpressionError` naming the component being converted.

Nodes are cached by ``id()`` together with a reference to the node itself: Pyomo creates constraint
bodies on the fly, and a temporary node that were released could hand its id to a different node;
holding it for the converter's lifetime keeps every cached id unique.
"""

from __future__ import annotations

import math
from typing import Callable

import casadi as ca
from pyomo.core.base.expression import ExpressionData
from pyomo.core.base.objective import ObjectiveData
from pyomo.core.base.param import ParamData
from pyomo.core.base.var import VarData
from pyomo.core.expr import numeric_expr as ne
from pyomo.core.expr import relational_expr as rel
from pyomo.common.numeric_types import native_numeric_types, value


class UnsupportedExpressionError(TypeError):
    """Raised when a Pyomo expression node has no CasADi equivalent."""


_SX = ca.SX
_binary = ca.SX.binary
_unary = ca.SX.unary

# Every operation goes through SX.binary and SX.unary: CasADi's Python operators resolve
# overloads in SWIG, several times slower (benchmarks/TUNING_solver.md).
_UNARY_OPS = {
    "sin": ca.OP_SIN,
    "cos": ca.OP_COS,
    "tan": ca.OP_TAN,
    "asin": ca.OP_ASIN,
    "acos": ca.OP_ACOS,
    "atan": ca.OP_ATAN,
    "sinh": ca.OP_SINH,
    "cosh": ca.OP_COSH,
    "tanh": ca.OP_TANH,
    "asinh": ca.OP_ASINH,
    "acosh": ca.OP_ACOSH,
    "atanh": ca.OP_ATANH,
    "exp": ca.OP_EXP,
    "log": ca.OP_LOG,
    "sqrt": ca.OP_SQRT,
    "ceil": ca.OP_CEIL,
    "floor": ca.OP_FLOOR,
}
_UNARY_FLOAT = {
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "asin": math.asin,
    "acos": math.acos,
    "atan": math.atan,
    "sinh": math.sinh,
    "cosh": math.cosh,
    "tanh": math.tanh,
    "asinh": math.asinh,
    "acosh": math.acosh,
    "atanh": math.atanh,
    "exp": math.exp,
    "log": math.log,
    "log10": math.log10,
    "sqrt": math.sqrt,
    "ceil": math.ceil,
    "floor": math.floor,
}
_LOG10 = math.log(10.0)
# From this many terms on, a linear expression is converted as one dot product.
_VECTORISED_SUM_LENGTH = 8


class PyomoToCasadi:
    """Convert Pyomo expressions to CasADi SX, collecting the free variables met on the way.

    Attributes
    ----------
    variables : list of VarData
        Free variables in order of first appearance; ``symbols[i]`` is the SX symbol of
        ``variables[i]``.
    symbols : list of casadi.SX
        Scalar SX symbols, one per free variable.
    """

    def __init__(self) -> None:
        self.variables: list[VarData] = []
        self.symbols: list[ca.SX] = []
        self._var_symbol: dict[int, ca.SX] = {}
        # Named expressions are model components (they outlive this conversion), so keying by
        # id is safe; the component is kept alive in the value tuple.
        self._named: dict[int, tuple[object, ca.SX]] = {}
        # Converted operator nodes by id, each kept alive in its value tuple (module docstring).
        self._converted: dict[int, tuple[object, object]] = {}
        self._context = ""
        self._constants: dict[float, ca.SX] = {}
        self._dispatch: dict[type, Callable] = {
            ne.SumExpression: self._sum,
            ne.LinearExpression: self._linear,
            ne._MutableSumExpression: self._sum,
            ne._MutableLinearExpression: self._sum,
            ne.MonomialTermExpression: self._product,
            ne.ProductExpression: self._product,
            ne.DivisionExpression: self._division,
            ne.PowExpression: self._power,
            ne.NegationExpression: self._negation,
            ne.UnaryFunctionExpression: self._unary,
            ne.AbsExpression: self._abs,
            ne.Expr_ifExpression: self._expr_if,
            ne.MaxExpression: self._max,
            ne.MinExpression: self._min,
            rel.InequalityExpression: self._inequality,
            rel.EqualityExpression: self._equality,
            rel.RangedExpression: self._ranged,
        }

    # ------------------------------------------------------------------ public API
    def convert(self, expr, context: str = "") -> ca.SX:
        """Return the SX expression of a Pyomo expression (or number).

        Parameters
        ----------
        expr
            Pyomo expression, component data or number.
        context : str
            Name of the component being converted, used in error messages.
        """
        self._context = context
        return self._node(expr)

    # ------------------------------------------------------------------ dispatch
    def _node(self, node):
        node_type = type(node)
        if node_type in native_numeric_types:
            return float(node)
        handler = self._dispatch.get(node_type)
        if handler is not None:
            key = id(node)
            cached = self._converted.get(key)
            if cached is not None:
                return cached[1]
            result = handler(node)
            self._converted[key] = (node, result)
            return result
        if isinstance(node, VarData):
            return self._variable(node)
        if isinstance(node, (ExpressionData, ObjectiveData)) or getattr(
            node, "is_named_expression_type", lambda: False
        )():
            return self._named_expression(node)
        if isinstance(node, ParamData) or not node.is_potentially_variable():
            return self._constant(node)
        for cls, handler in self._dispatch.items():
            if isinstance(node, cls):
                return handler(node)
        raise UnsupportedExpressionError(
            f"{self._context or 'expression'}: Pyomo expression node of type "
            f"{node_type.__name__} ({node}) has no CasADi equivalent in the cyipopt_casadi solver "
            "path (supported: sums, products, division, powers, negation, unary functions, abs, "
            "Expr_if, min/max, named Expressions, Params, fixed Vars)."
        )

    def _constant(self, node) -> float:
        try:
            return float(value(node))
        except ValueError as err:
            raise ValueError(f"{self._context}: cannot evaluate {node}: {err}") from err

    def _variable(self, var: VarData):
        if var.fixed:
            if var.value is None:
                raise ValueError(f"{self._context}: fixed variable {var.name} has no value")
            return float(var.value)
        key = id(var)
        symbol = self._var_symbol.get(key)
        if symbol is None:
            if not var.is_continuous():
                raise UnsupportedExpressionError(
                    f"{self._context}: variable {var.name} is discrete; the cyipopt_casadi "
                    "solver handles continuous NLPs only (fix it or relax its domain)."
                )
            symbol = ca.SX.sym(f"x{len(self.symbols)}")
            self._var_symbol[key] = symbol
            self.variables.append(var)
            self.symbols.append(symbol)
        return symbol

    def _named_expression(self, node):
        key = id(node)
        cached = self._named.get(key)
        if cached is not None:
            return cached[1]
        inner = node.expr
        result = self._node(inner) if inner is not None else 0.0
        self._named[key] = (node, result)
        return result

    # ------------------------------------------------------------------ SX arithmetic
    def _sx(self, value):
        """SX of a converted value (numbers are cached: one SX constant per distinct value)."""
        if type(value) is float:
            constant = self._constants.get(value)
            if constant is None:
                constant = self._constants[value] = _SX(value)
            return constant
        return value

    def _binary(self, op, a, b, fold):
        if type(a) is float and type(b) is float:
            return float(fold(a, b))
        return _binary(op, self._sx(a), self._sx(b))

    def _add(self, a, b):
        if type(a) is float and a == 0.0:
            return b
        if type(b) is float and b == 0.0:
            return a
        return self._binary(ca.OP_ADD, a, b, float.__add__)

    def _mul(self, a, b):
        if type(a) is float and a == 1.0:
            return b
        if type(b) is float and b == 1.0:
            return a
        return self._binary(ca.OP_MUL, a, b, float.__mul__)

    # ------------------------------------------------------------------ operators
    def _sum(self, node):
        total = 0.0
        for arg in node.args:
            total = self._add(total, self._node(arg))
        return total

    def _linear(self, node):
        """Sum of constant-coefficient terms: one vectorised dot product in CasADi, faster than
        a chain of binary operations for the long rows of circulation systems
        (benchmarks/TUNING_solver.md)."""
        coefficients: list[float] = []
        symbols: list = []
        constant = 0.0
        for arg in node.args:
            if type(arg) is ne.MonomialTermExpression:
                coefficient, var = arg.args
                coefficient = (float(coefficient) if type(coefficient) in native_numeric_types
                               else self._constant(coefficient))
                term = self._node(var)
            else:
                coefficient, term = 1.0, self._node(arg)
            if type(term) is float:
                constant += coefficient * term
            else:
                coefficients.append(coefficient)
                symbols.append(term)
        if len(symbols) < _VECTORISED_SUM_LENGTH:
            total = 0.0
            for coefficient, symbol in zip(coefficients, symbols):
                total = self._add(total, self._mul(coefficient, symbol))
        else:
            total = ca.dot(ca.DM(coefficients), ca.vertcat(*symbols))
        return self._add(total, constant)

    def _product(self, node):
        a, b = node.args
        return self._mul(self._node(a), self._node(b))

    def _division(self, node):
        a, b = node.args
        return self._binary(ca.OP_DIV, self._node(a), self._node(b), float.__truediv__)

    def _power(self, node):
        base, exponent = node.args
        base_sx = self._node(base)
        exponent_sx = self._node(exponent)
        if type(exponent_sx) is float:
            if type(base_sx) is float:
                return math.pow(base_sx, exponent_sx)
            return self._constant_power(base_sx, exponent_sx)
        return _binary(ca.OP_POW, self._sx(base_sx), exponent_sx)

    def _constant_power(self, base_sx, exponent: float):
        if exponent == 1.0:
            return base_sx
        if exponent == 2.0:
            return _unary(ca.OP_SQ, base_sx)
        if exponent == 0.5:
            return _unary(ca.OP_SQRT, base_sx)
        return _binary(ca.OP_CONSTPOW, base_sx, self._sx(exponent))

    def _negation(self, node):
        arg = self._node(node.args[0])
        return -arg if type(arg) is float else _unary(ca.OP_NEG, arg)

    def _unary(self, node):
        name = node.getname()
        arg = self._node(node.args[0])
        if name not in _UNARY_FLOAT:
            raise UnsupportedExpressionError(
                f"{self._context}: unary function {name!r} is not supported"
            )
        if type(arg) is float:
            return float(_UNARY_FLOAT[name](arg))
        if name == "log10":
            return _binary(ca.OP_DIV, _unary(ca.OP_LOG, arg), self._sx(_LOG10))
        return _unary(_UNARY_OPS[name], arg)

    def _abs(self, node):
        arg = self._node(node.args[0])
        return abs(arg) if type(arg) is float else _unary(ca.OP_FABS, arg)

    def _expr_if(self, node):
        condition, then_branch, else_branch = node.args
        condition_sx = self._node(condition)
        if isinstance(condition_sx, (bool, float)):
            return self._node(then_branch) if condition_sx else self._node(else_branch)
        return ca.if_else(
            condition_sx, self._sx(self._node(then_branch)), self._sx(self._node(else_branch))
        )

    def _max(self, node):
        result = self._node(node.args[0])
        for arg in node.args[1:]:
            result = self._binary(ca.OP_FMAX, result, self._node(arg), max)
        return result

    def _min(self, node):
        result = self._node(node.args[0])
        for arg in node.args[1:]:
            result = self._binary(ca.OP_FMIN, result, self._node(arg), min)
        return result

    # Relational nodes occur only inside Expr_if conditions here.
    def _compare(self, op, a, b, fold):
        if type(a) is float and type(b) is float:
            return bool(fold(a, b))
        return _binary(op, self._sx(a), self._sx(b))

    def _inequality(self, node):
        a, b = (self._node(arg) for arg in node.args)
        if node.strict:
            return self._compare(ca.OP_LT, a, b, float.__lt__)
        return self._compare(ca.OP_LE, a, b, float.__le__)

    def _equality(self, node):
        a, b = (self._node(arg) for arg in node.args)
        return self._compare(ca.OP_EQ, a, b, float.__eq__)

    def _ranged(self, node):
        lo, mid, hi = (self._node(arg) for arg in node.args)
        strict_lo, strict_hi = node.strict
        lower = (self._compare(ca.OP_LT, lo, mid, float.__lt__) if strict_lo
                 else self._compare(ca.OP_LE, lo, mid, float.__le__))
        upper = (self._compare(ca.OP_LT, mid, hi, float.__lt__) if strict_hi
                 else self._compare(ca.OP_LE, mid, hi, float.__le__))
        if isinstance(lower, bool) and isinstance(upper, bool):
            return lower and upper
        return _binary(ca.OP_AND, self._sx(float(lower) if isinstance(lower, bool) else lower),
                       self._sx(float(upper) if isinstance(upper, bool) else upper))
