"""Repeated blocks of constraint rows differentiated once and evaluated over all their copies.

A coupled design/trajectory NLP states the same physics once per flight condition: every
condition's block of rows of a constraint component has one shape, in other variables. The
outer SX graph, and with it the cost of differentiating it symbolically, grows with the number
of conditions although the rows repeat. Here:

1. **Blocks.** The caller splits each component's rows into candidate blocks (one per first
   index of the Pyomo index: one flight condition). A block becomes the function
   ``G(z) = rows(z)`` of its symbols ``z = symvar(rows)`` (NLP variables and the template
   placeholders of :mod:`uav_pyomo.solver.templates`).
2. **Proof of identity.** Two blocks share a template only if their CasADi functions are the
   same program (:func:`fingerprint`, read from CasADi's instruction API): the same numbers of
   inputs and outputs, the same instructions (operation, operand registers or input nonzeros,
   result register or output nonzero) and bitwise the same constants. Then
   ``G_k(z) = G_0(z)`` for every ``z``.
3. **Derivatives.** With at least :data:`MIN_ROW_TEMPLATE_MEMBERS` members, the template's
   Jacobian ``dG/dz`` and the lower triangle of ``d2(mu'G)/dz2`` are built once, evaluated over
   the members' input columns (:func:`uav_pyomo.solver.evaluation.mapped_evaluator`) and
   placed at the members' global rows and columns. Every other row stays on the symbolic path.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from uav_pyomo.solver.evaluation import mapped_evaluator
from uav_pyomo.solver.sparse_plan import Pattern, PatternUnion, pattern

# Fewer copies than this stay symbolic, so small models keep the symbolic path (a choice,
# not a measured break-even).
MIN_ROW_TEMPLATE_MEMBERS = 8


@dataclass
class RowTemplate:
    """Blocks of constraint rows proven to be one function of their own inputs.

    Attributes
    ----------
    rows : numpy.ndarray
        ``(n_members, n_rows)`` global row of each member's rows.
    inputs : numpy.ndarray
        ``(n_members, n_inputs)`` position of each member's inputs in the outer symbols.
    jacobian : callable
        Mapped ``dG/dz`` nonzeros, member after member.
    jacobian_local : tuple of numpy.ndarray
        Local ``(row, input)`` of each Jacobian nonzero.
    hessian : callable or None
        Mapped lower-triangle nonzeros of ``d2(mu'G)/dz2`` (inputs ``z`` and ``mu``); ``None``
        if the rows are affine or no Hessian is wanted.
    hessian_local : tuple of numpy.ndarray
        Local ``(input, input)`` of each Hessian nonzero, lower triangle.
    """

    rows: np.ndarray
    inputs: np.ndarray
    jacobian: object
    jacobian_local: tuple
    hessian: object
    hessian_local: tuple

    @property
    def n_members(self) -> int:
        return int(self.rows.shape[0])


def fingerprint(function: ca.Function) -> tuple[bytes, bytes]:
    """What identifies the program of the SX function ``function`` (module docstring, item 2).

    The codes of the program (the numbers of inputs and outputs and the output's shape, then
    per instruction its operation, operands and results: registers, or input and output
    nonzeros for the copies in and out) and the constants' bits. Two functions with equal
    fingerprints compute the same outputs from the same inputs by the same operations.
    """
    codes = [function.n_in(), function.n_out(), *function.size_out(0)]
    constants = []
    for k in range(function.n_instructions()):
        operation = function.instruction_id(k)
        operands, results = function.instruction_input(k), function.instruction_output(k)
        codes += (operation, len(operands), *operands, len(results), *results)
        if operation == ca.OP_CONST:
            constants.append(function.instruction_constant(k))
    return (np.array(codes, dtype=np.int64).tobytes(),
            np.array(constants, dtype=np.float64).tobytes())


class RowTemplates:
    """Row templates of the constraints ``g(y)`` and their derivatives in ``y``.

    Parameters
    ----------
    g : casadi.SX
        Constraint column.
    y : casadi.SX
        Column of every symbol ``g`` depends on.
    candidate_blocks : sequence of sequence of numpy.ndarray
        Per constraint component, its candidate blocks of rows (each in increasing order).
    exact_hessian : bool
        Build the templates' Hessians too.
    min_members : int
        Smallest number of identical blocks that makes a template.
    """

    def __init__(self, g: ca.SX, y: ca.SX, candidate_blocks, exact_hessian: bool = True,
                 min_members: int = MIN_ROW_TEMPLATE_MEMBERS) -> None:
        self.shape = (g.numel(), y.numel())
        position = {symbol.element_hash(): k for k, symbol in enumerate(ca.vertsplit(y))}
        g_rows = ca.vertsplit(g)
        members: dict[tuple, list] = {}
        for blocks in candidate_blocks:
            if len(blocks) < min_members:
                continue
            for rows in blocks:
                expr = ca.vertcat(*[g_rows[i] for i in rows])
                inputs = ca.symvar(expr)
                if not inputs or expr.nnz() != expr.numel():
                    continue
                # one scalar input per symbol: no column of them to build
                function = ca.Function("rows", inputs, [expr])
                members.setdefault(fingerprint(function), []).append(
                    (rows, [position[s.element_hash()] for s in inputs], function))
        self.templates = [self._template(found, exact_hessian)
                          for found in members.values() if len(found) >= min_members]
        self.rows = (np.sort(np.concatenate([t.rows.ravel() for t in self.templates]))
                     if self.templates else np.zeros(0, dtype=np.int64))
        self.jacobian_pattern = self._global_pattern(
            [(t.rows[:, t.jacobian_local[0]], t.inputs[:, t.jacobian_local[1]])
             for t in self.templates], self.shape)
        lower = []
        for t in self.templates:
            if t.hessian is not None:
                first, second = t.inputs[:, t.hessian_local[0]], t.inputs[:, t.hessian_local[1]]
                lower.append((np.maximum(first, second), np.minimum(first, second)))
        self.hessian_pattern = self._global_pattern(lower, (self.shape[1], self.shape[1]))
        self._jacobian_at = None

    @staticmethod
    def _template(found, exact_hessian: bool) -> RowTemplate:
        rows = np.array([block for block, _, _ in found], dtype=np.int64)
        inputs = np.array([columns for _, columns, _ in found], dtype=np.int64)
        function = found[0][2]
        z = ca.SX.sym("z", function.n_in())
        expr = function(*ca.vertsplit(z))
        jacobian = ca.jacobian(expr, z)
        n_members = len(found)
        jacobian_fun = mapped_evaluator(ca.Function("rows_jacobian", [z], [jacobian.nz[:]]),
                                        n_members)
        jacobian_local = tuple(np.asarray(i, dtype=np.int64)
                               for i in jacobian.sparsity().get_triplet())
        hessian_fun, hessian_local = None, (np.zeros(0, np.int64), np.zeros(0, np.int64))
        if exact_hessian and ca.depends_on(jacobian, z):
            mu = ca.SX.sym("mu", expr.numel())
            hessian = ca.tril(ca.hessian(ca.dot(mu, expr), z)[0])
            hessian_fun = mapped_evaluator(
                ca.Function("rows_hessian", [z, mu], [hessian.nz[:]]), n_members)
            hessian_local = tuple(np.asarray(i, dtype=np.int64)
                                  for i in hessian.sparsity().get_triplet())
        return RowTemplate(rows, inputs, jacobian_fun, jacobian_local, hessian_fun, hessian_local)

    @staticmethod
    def _global_pattern(parts, shape) -> Pattern:
        rows = [r.ravel() for r, _ in parts]
        cols = [c.ravel() for _, c in parts]
        if not parts:
            return pattern([], [], shape)
        return pattern(np.concatenate(rows), np.concatenate(cols), shape)

    def symbolic_rows(self, g: ca.SX) -> ca.SX:
        """``g`` with the templated rows made structural zeros: what stays symbolic."""
        if not self.rows.size:
            return g
        g_rows = ca.vertsplit(g)
        for row in self.rows:
            g_rows[row] = ca.SX(1, 1)
        return ca.vertcat(*g_rows)

    def symbolic_groups(self, row_groups) -> list[np.ndarray]:
        """``row_groups`` without the templated rows; groups left empty are dropped."""
        templated = np.zeros(self.shape[0], dtype=bool)
        templated[self.rows] = True
        remaining = [rows[~templated[rows]] for rows in row_groups]
        return [rows for rows in remaining if rows.size]

    def jacobian_values(self, y: np.ndarray) -> np.ndarray:
        """Templated rows' ``dg/dy`` in the order of :attr:`jacobian_pattern` (cached per y)."""
        if self._jacobian_at is not None and np.array_equal(y, self._jacobian_at):
            return self._jacobian_values
        parts = [t.jacobian(y[t.inputs].ravel())[0] for t in self.templates]
        self._jacobian_values = np.concatenate(parts) if parts else np.zeros(0)
        self._jacobian_at = y.copy()
        return self._jacobian_values

    def hessian_values(self, y: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Lower triangle of ``sum_r lam_r d2 g_r / dy2`` over the templated rows, in the order of
        :attr:`hessian_pattern` (entries may repeat: their values add)."""
        parts = [t.hessian(y[t.inputs].ravel(), lam[t.rows].ravel())[0]
                 for t in self.templates if t.hessian is not None]
        return np.concatenate(parts) if parts else np.zeros(0)

    def jacobian_block(self, first_column: int, n_columns: int):
        """``(rows, cols, source)`` of the templated Jacobian entries in columns
        ``first_column ..`` (``cols`` counted from there; ``source`` indexes the values of
        :meth:`jacobian_values`)."""
        rows, cols = self.jacobian_pattern.rows, self.jacobian_pattern.cols
        source = np.flatnonzero((cols >= first_column) & (cols < first_column + n_columns))
        return rows[source], cols[source] - first_column, source

    def hessian_block(self, first_row: int, n_rows: int, first_column: int, n_columns: int,
                      lower: bool = False):
        """``(rows, cols, source)`` of the entries of the whole symmetric Hessian (both
        triangles) in the given block, counted from its corner; ``lower`` keeps those on or
        below the diagonal of the whole matrix. ``source`` indexes :meth:`hessian_values`."""
        stored_rows, stored_cols = self.hessian_pattern.rows, self.hessian_pattern.cols
        off_diagonal = np.flatnonzero(stored_rows != stored_cols)
        rows = np.concatenate([stored_rows, stored_cols[off_diagonal]])
        cols = np.concatenate([stored_cols, stored_rows[off_diagonal]])
        source = np.concatenate([np.arange(stored_rows.size), off_diagonal])
        keep = ((rows >= first_row) & (rows < first_row + n_rows)
                & (cols >= first_column) & (cols < first_column + n_columns))
        if lower:
            keep &= rows >= cols
        return rows[keep] - first_row, cols[keep] - first_column, source[keep]


class AssembledMatrix:
    """A sparse matrix whose nonzeros are a symbolic part's plus row-template values.

    Parameters
    ----------
    symbolic : Pattern
        Pattern of the symbolic part (its values come in this order).
    template_rows, template_cols, template_source : numpy.ndarray
        Position of every template contribution and the index of its value in the template
        value vector (contributions to one position add).
    """

    def __init__(self, symbolic: Pattern, template_rows, template_cols, template_source) -> None:
        union = PatternUnion(symbolic.shape)
        union.add_term(symbolic)
        union.add_term(pattern(template_rows, template_cols, symbolic.shape),
                       source=template_source)
        self.pattern, (self._symbolic, self._template) = union.finalize()

    def values(self, symbolic_values: np.ndarray, template_values: np.ndarray) -> np.ndarray:
        """Nonzeros in the order of :attr:`pattern`."""
        out = np.zeros(self.pattern.nnz)
        self._symbolic.add_into(out, symbolic_values)
        self._template.add_into(out, template_values)
        return out
