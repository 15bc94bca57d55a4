"""Smooth interpolation tables (1-D and 2-D cubic splines on a grid) for use inside the NLP.

A table is a cubic spline on a rectangular grid, stored as piecewise polynomials: per interval
(1-D) or cell (2-D) the coefficients of ``sum_a c_a d^a`` (``d`` the offset from the interval's
lower grid point), so a value is a polynomial in the argument and its derivatives are exact. The
spline is C2: end conditions 'natural' (zero second derivative), 'clamped' (zero first
derivative) or 'not-a-knot' (the third derivative continuous at the second and second-last grid
points, the interpolating spline of FITPACK and scipy's ``RectBivariateSpline``). A 2-D table is
the tensor product of 1-D splines with the same end condition along both axes. Outside the grid
the end polynomials continue (extrapolation); the numpy twin :meth:`~CubicTable1D.evaluate` gives
the same numbers.

Inside Pyomo (:func:`build_table`) the argument of the table is a dimensionless Var
``normalized_argument[c] = (x[c] - x_0) / (x_n - x_0)`` tied to the caller's input by one equality
per condition. The piecewise polynomial then refers to that leaf only, however large the input's
own expression (an atmosphere, a Mach number from states) is. This is what keeps the unit check and
``pyo.value`` fast: Pyomo's walkers do not memoise named Expressions, so a table written directly
in terms of a shared subexpression re-walks it once per occurrence, and a table evaluates its
argument once per interval. The interval is selected by a balanced tree of ``Expr_if`` on the
normalised argument (depth log2 of the interval count), each leaf a polynomial in Horner form; at
a grid point the two neighbouring polynomials agree in value and first two derivatives, so the
selection introduces no kink. CasADi evaluates the tree as ``if_else`` nodes with exact
derivatives of the selected branch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyomo.environ as pyo
from scipy.interpolate import CubicSpline

from uav_pyomo.blocks.block_tools import Choice, DomainError, check_domains, declare_input, ranged

__all__ = ["BOUNDARY_CONDITIONS", "CubicTable1D", "CubicTable2D", "build_table", "initialize_table"]

BOUNDARY_CONDITIONS = ("natural", "clamped", "not-a-knot")


def _grid(name: str, values) -> np.ndarray:
    """A strictly increasing grid of at least 3 finite points, as floats; DomainError otherwise."""
    grid = np.asarray(values, dtype=float)
    if grid.ndim != 1 or grid.size < 3 or not np.all(np.isfinite(grid)) or np.any(np.diff(grid) <= 0.0):
        raise DomainError(name, values, "must be at least 3 finite, strictly increasing numbers")
    return grid


def _coefficients(grid: np.ndarray, values: np.ndarray, boundary: str) -> np.ndarray:
    """Spline coefficients ``[4, n - 1, ...]`` along axis 0 of ``values``, lowest power first."""
    spline = CubicSpline(grid, values, axis=0, bc_type=boundary)
    return spline.c[::-1]  # scipy stores the highest power first


def _normalized(grid: np.ndarray) -> np.ndarray:
    """Grid mapped to [0, 1]."""
    return (grid - grid[0]) / (grid[-1] - grid[0])


def _select(t, breaks, leaf, first: int, last: int):
    """Balanced ``Expr_if`` tree over intervals first..last (inclusive) of normalised ``breaks``."""
    if first == last:
        return leaf(first)
    middle = (first + last + 1) // 2
    return pyo.Expr_if(IF=t < float(breaks[middle]), THEN=_select(t, breaks, leaf, first, middle - 1),
                       ELSE=_select(t, breaks, leaf, middle, last))


def _horner(coefficients, d):
    """``sum_a coefficients[a] d^a`` in Horner form (numbers or expressions)."""
    result = float(coefficients[-1])
    for c in coefficients[-2::-1]:
        result = result * d + float(c)
    return result


def _interval(breaks: np.ndarray, t) -> np.ndarray:
    """Index of the interval of each normalised point (end intervals extend outwards)."""
    return np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(breaks) - 2)


@dataclass(frozen=True, eq=False)
class CubicTable1D:
    """A 1-D cubic-spline table ``y(x)`` on a grid.

    Attributes
    ----------
    x : tuple of float
        Grid, at least 3 strictly increasing points (in the argument's units).
    y : tuple of float
        Values at the grid points (in the table's units).
    boundary : str
        End condition: 'natural' (default), 'clamped' or 'not-a-knot' (see the module docstring).
    coefficients : numpy.ndarray
        Computed: ``[4, n - 1]``, power a of interval k in the normalised argument (lowest first).
    """

    x: tuple
    y: tuple
    boundary: str = ranged("natural", domain=Choice(BOUNDARY_CONDITIONS))
    coefficients: np.ndarray = field(init=False, repr=False, default=None)

    def __post_init__(self):
        check_domains(self)
        grid = _grid("x", self.x)
        values = np.asarray(self.y, dtype=float)
        if values.shape != grid.shape or not np.all(np.isfinite(values)):
            raise DomainError("y", self.y, f"must be {grid.size} finite numbers, one per grid point of x")
        span = grid[-1] - grid[0]
        # coefficients in the normalised argument t = (x - x0) / span: c_a(t) = c_a(x) span^a
        coefficients = _coefficients(grid, values, self.boundary) * (span ** np.arange(4))[:, None]
        object.__setattr__(self, "x", tuple(grid))
        object.__setattr__(self, "y", tuple(values))
        object.__setattr__(self, "coefficients", coefficients)

    @property
    def breaks(self) -> np.ndarray:
        """Grid normalised to [0, 1] (the intervals of the normalised argument)."""
        return _normalized(np.asarray(self.x))

    def normalize(self, x):
        """Normalised argument ``(x - x_0) / (x_n - x_0)`` (numbers or expressions)."""
        return (x - self.x[0]) / (self.x[-1] - self.x[0])

    def evaluate(self, x, derivative: int = 0) -> np.ndarray:
        """Values (or the ``derivative``-th derivative in x, 0..3) at ``x`` (numpy)."""
        t = self.normalize(np.asarray(x, dtype=float))
        breaks = self.breaks
        k = _interval(breaks, t)
        d = t - breaks[k]
        c = self.coefficients[:, k]
        factors = {0: (1, 1, 1, 1), 1: (0, 1, 2, 3), 2: (0, 0, 2, 6), 3: (0, 0, 0, 6)}[derivative]
        total = sum(factors[a] * c[a] * d ** (a - derivative) for a in range(derivative, 4))
        return total / (self.x[-1] - self.x[0]) ** derivative

    def expression(self, t):
        """Pyomo expression of the table at the normalised argument ``t`` (pass a Var: see the module)."""
        breaks = self.breaks
        return _select(t, breaks, lambda k: _horner(self.coefficients[:, k], t - float(breaks[k])),
                       0, len(breaks) - 2)


@dataclass(frozen=True, eq=False)
class CubicTable2D:
    """A 2-D tensor-product cubic-spline table ``z(x, y)`` on a rectangular grid.

    Attributes
    ----------
    x, y : tuple of float
        Grids, each at least 3 strictly increasing points.
    z : array-like
        Values ``z[i][j]`` at ``(x[i], y[j])``.
    boundary : str
        End condition along both axes: 'natural' (default), 'clamped' or 'not-a-knot'.
    coefficients : numpy.ndarray
        Computed: ``[4, 4, nx - 1, ny - 1]``, powers (a, b) of ``(t - t_i)^a (s - s_j)^b`` in cell (i, j).
    """

    x: tuple
    y: tuple
    z: object
    boundary: str = ranged("natural", domain=Choice(BOUNDARY_CONDITIONS))
    coefficients: np.ndarray = field(init=False, repr=False, default=None)

    def __post_init__(self):
        check_domains(self)
        gx, gy = _grid("x", self.x), _grid("y", self.y)
        values = np.asarray(self.z, dtype=float)
        if values.shape != (gx.size, gy.size) or not np.all(np.isfinite(values)):
            raise DomainError("z", "...", f"must be finite with shape {(gx.size, gy.size)}")
        powers = np.arange(4)
        along_x = _coefficients(gx, values, self.boundary)  # [4 (a), nx - 1, ny]
        both = _coefficients(gy, np.moveaxis(along_x, 2, 0), self.boundary)  # [4 (b), ny - 1, 4 (a), nx - 1]
        scale = np.multiply.outer((gy[-1] - gy[0]) ** powers, (gx[-1] - gx[0]) ** powers)  # [b, a]
        coefficients = np.transpose(both, (2, 0, 3, 1)) * scale.T[:, :, None, None]  # [a, b, i, j]
        object.__setattr__(self, "x", tuple(gx))
        object.__setattr__(self, "y", tuple(gy))
        object.__setattr__(self, "z", values)
        object.__setattr__(self, "coefficients", coefficients)

    def normalize(self, x, y):
        """Normalised arguments ``(t, s)`` on [0, 1] x [0, 1] (numbers or expressions)."""
        return (x - self.x[0]) / (self.x[-1] - self.x[0]), (y - self.y[0]) / (self.y[-1] - self.y[0])

    def evaluate(self, x, y, dx: int = 0, dy: int = 0) -> np.ndarray:
        """Values (or the mixed derivative of orders ``dx``, ``dy`` in 0..1) at points (numpy)."""
        t, s = self.normalize(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        bx, by = _normalized(np.asarray(self.x)), _normalized(np.asarray(self.y))
        i, j = _interval(bx, t), _interval(by, s)
        dt, ds = t - bx[i], s - by[j]

        def basis(d, order):
            return [(a if order else 1) * d ** (a - order) if a >= order else 0.0 * d for a in range(4)]

        pt, ps = basis(dt, dx), basis(ds, dy)
        total = sum(self.coefficients[a, b, i, j] * pt[a] * ps[b] for a in range(4) for b in range(4))
        return total / ((self.x[-1] - self.x[0]) ** dx * (self.y[-1] - self.y[0]) ** dy)

    def expression(self, t, s):
        """Pyomo expression at the normalised arguments ``t``, ``s`` (pass Vars: see the module)."""
        bx, by = _normalized(np.asarray(self.x)), _normalized(np.asarray(self.y))

        def cell(i, j):
            # Horner in s of Horner polynomials in t
            in_t = [_horner(self.coefficients[:, b, i, j], t - float(bx[i])) for b in range(4)]
            ds = s - float(by[j])
            result = in_t[3]
            for term in in_t[2::-1]:
                result = result * ds + term
            return result

        return _select(t, bx, lambda i: _select(s, by, lambda j: cell(i, j), 0, len(by) - 2), 0, len(bx) - 2)


def build_table(block: pyo.Block, conditions: pyo.Set, table, units, argument_units, arguments=None,
                doc: str = "table value") -> None:
    """Populate ``block`` with a table evaluated at each condition.

    Parameters
    ----------
    block, conditions
        Empty block and the index set (flight conditions, collocation points).
    table : CubicTable1D or CubicTable2D
        The table (grids in ``argument_units``, values in ``units``).
    units : pyomo units
        Units of the table's values.
    argument_units : pyomo units or tuple of them
        Units of the argument (2-D: one per argument).
    arguments : indexed component, tuple of them, or None
        Sources of the arguments (2-D: a pair); None declares input Vars ``argument[c]`` (1-D) or
        ``argument_x[c]``, ``argument_y[c]`` (2-D).

    Declares ``normalized_argument[c]`` (1-D) or ``normalized_x[c]``, ``normalized_y[c]`` (2-D),
    dimensionless Vars tied by ``normalized_argument_definition`` constraints; output: the
    Expression ``value[c]`` (``units``). ``initialize`` is :func:`initialize_table`.
    """
    two_d = isinstance(table, CubicTable2D)
    names = ("argument_x", "argument_y") if two_d else ("argument",)
    sources = tuple(arguments) if two_d and arguments is not None else (arguments,) * len(names)
    axes = (table.x, table.y) if two_d else (table.x,)
    argument_units = tuple(argument_units) if two_d else (argument_units,)
    normalized_names = ("normalized_x", "normalized_y") if two_d else ("normalized_argument",)
    for name, normalized, source, grid, unit in zip(names, normalized_names, sources, axes, argument_units):
        declare_input(block, name, conditions, source, unit, f"table argument ({name})", initialize=grid[0])
        block.add_component(normalized, pyo.Var(conditions, units=pyo.units.dimensionless, initialize=0.0,
                                                doc=f"{name} mapped to [0, 1] over the table's grid"))
        block.add_component(normalized + "_definition", pyo.Constraint(
            conditions,
            rule=lambda b, c, n=normalized, a=name, g=grid, un=unit:
                getattr(b, n)[c] * ((g[-1] - g[0]) * un) == getattr(b, a)[c] - g[0] * un,
            doc=f"{normalized} is the argument's position on the grid, (x - x_0) / (x_n - x_0)"))
    block.value = pyo.Expression(
        conditions,
        rule=lambda b, c: units * table.expression(*(getattr(b, n)[c] for n in normalized_names)),
        doc=f"{doc} (piecewise cubic in the normalised arguments)")
    block.table = table
    block.normalized_names = normalized_names
    block.argument_names = names


def initialize_table(block: pyo.Block) -> None:
    """Set the normalised arguments from the current argument values; scale their definitions."""
    table = block.table
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    grids = (table.x, table.y) if isinstance(table, CubicTable2D) else (table.x,)
    for normalized, argument, grid in zip(block.normalized_names, block.argument_names, grids):
        for c, var in getattr(block, normalized).items():
            var.set_value((pyo.value(getattr(block, argument)[c]) - grid[0]) / (grid[-1] - grid[0]))
            block.scaling_factor[getattr(block, normalized + "_definition")[c]] = 1.0 / (grid[-1] - grid[0])
