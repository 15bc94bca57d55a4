"""Sparse products and sums with fixed patterns, planned once and evaluated by index arithmetic.

IPOPT needs Jacobian and Hessian values in one fixed order at every iteration. scipy's sparse
products and sums drop entries that happen to be zero, which changes the pattern, so the bridge
derivatives of :mod:`uav_pyomo.solver.templates` use plans instead: for ``R = P Q`` the plan
stores, for every pair of nonzeros that meet, the output slot and the two input slots, and
evaluates ``R`` with one ``numpy.bincount`` (:class:`ProductPlan`). A right factor nearly dense
in a few columns (the derivatives of template arguments by the design variables) is laid out
dense and multiplied by scipy instead (:class:`DenseColumnsPlan`), which keeps ``R``'s pattern:
a dense product drops nothing.

Planning numbers the distinct ``(row, column)`` keys of millions of entries. Where the keys fall
in a range at most :data:`DENSE_KEY_FACTOR` times their count (products into the few design
variables the template arguments depend on, the argument-space Hessian), a table over the range
numbers them without sorting; elsewhere they are sorted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_array

#: Keys are numbered by a table over their range where it is at most this many times their count.
DENSE_KEY_FACTOR = 4


@dataclass(frozen=True)
class Pattern:
    """Sparsity pattern: the k-th value of a matrix sits at ``(rows[k], cols[k])``."""

    rows: np.ndarray
    cols: np.ndarray
    shape: tuple[int, int]

    @property
    def nnz(self) -> int:
        """Number of stored entries."""
        return int(self.rows.size)

    def transpose(self) -> "Pattern":
        """Pattern of the transpose (same value order)."""
        return Pattern(self.cols, self.rows, (self.shape[1], self.shape[0]))


def pattern(rows, cols, shape) -> Pattern:
    """Build a :class:`Pattern` from index sequences."""
    return Pattern(np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64),
                   (int(shape[0]), int(shape[1])))


def sparsity_pattern(matrix) -> Pattern:
    """The :class:`Pattern` of a CasADi matrix's structural nonzeros, in the order of its
    ``nz``."""
    rows, cols = matrix.sparsity().get_triplet()
    return pattern(rows, cols, matrix.shape)


@dataclass(frozen=True)
class ProductPlan:
    """Plan of ``R = P Q`` by its meeting pairs:
    ``R.values = bincount(out, P.values[p] * Q.values[q])``."""

    result: Pattern
    out: np.ndarray
    p: np.ndarray
    q: np.ndarray

    def __call__(self, p_values: np.ndarray, q_values: np.ndarray) -> np.ndarray:
        return np.bincount(
            self.out, weights=p_values[self.p] * q_values[self.q], minlength=self.result.nnz
        )


class DenseColumnsPlan:
    """Plan of ``R = P Q`` for a right factor nearly dense in its few distinct columns (the
    design variables that template arguments depend on): ``Q`` is laid out as a dense array
    over those columns and multiplied by ``P`` (CSR) in scipy, one multiply-add per entry of
    ``P`` and column, where :class:`ProductPlan` gathers and scatters every meeting pair.

    Each entry of ``R`` sums the same products in the same order as :class:`ProductPlan` does
    (entries of ``Q`` repeated at one position summed first), plus products with the dense
    array's zeros (exact for finite values of ``P``).

    Parameters
    ----------
    left, right : Pattern
        Patterns of ``P`` and ``Q``.
    columns : numpy.ndarray
        The distinct columns of ``right``, increasing.
    column_codes : numpy.ndarray
        Position of every entry's column of ``right`` in ``columns``.
    """

    def __init__(self, left: Pattern, right: Pattern, columns: np.ndarray,
                 column_codes: np.ndarray) -> None:
        self._n_columns = n_columns = columns.size
        self._left_order = np.argsort(left.rows, kind="stable")
        row_starts = np.concatenate(([0], np.cumsum(np.bincount(left.rows,
                                                                minlength=left.shape[0]))))
        self._left = csr_array((np.ones(left.nnz), left.cols[self._left_order], row_starts),
                               shape=left.shape)
        self._right_rows = right.shape[0]
        self._right_slots = right.rows * n_columns + column_codes
        present = np.bincount(self._right_slots, minlength=self._right_rows * n_columns) > 0
        # meeting pairs per (row, column): positive exactly where R has a structural entry
        pairs = self._left @ present.reshape(self._right_rows, n_columns).astype(float)
        self._result_slots = np.flatnonzero(pairs.ravel())
        self.result = Pattern(self._result_slots // n_columns,
                              columns[self._result_slots % n_columns],
                              (left.shape[0], right.shape[1]))

    def __call__(self, p_values: np.ndarray, q_values: np.ndarray) -> np.ndarray:
        self._left.data[:] = p_values[self._left_order]
        dense = np.bincount(self._right_slots, weights=q_values,
                            minlength=self._right_rows * self._n_columns)
        product = self._left @ dense.reshape(self._right_rows, self._n_columns)
        return product.ravel()[self._result_slots]


def plan_product(left: Pattern, right: Pattern) -> ProductPlan | DenseColumnsPlan:
    """Plan the product of two sparse matrices with the given patterns: a
    :class:`DenseColumnsPlan` where the right factor is nearly dense in its distinct columns
    (at most :data:`DENSE_KEY_FACTOR` times its entries) and the left factor's rows times those
    columns are at most that many times the meeting pairs, else a :class:`ProductPlan`."""
    if left.shape[1] != right.shape[0]:
        raise ValueError(f"shapes {left.shape} and {right.shape} do not multiply")
    counts = np.bincount(right.rows, minlength=right.shape[0])
    repeats = counts[left.cols]
    total = int(repeats.sum())
    shape = (left.shape[0], right.shape[1])
    if not total:
        empty = np.zeros(0, dtype=np.int64)
        return ProductPlan(pattern(empty, empty, shape), empty, empty, empty)
    # the result's columns numbered among the right factor's distinct columns (often a few)
    columns, column_codes = number_keys(right.cols, right.shape[1])
    if (right.shape[0] * columns.size <= DENSE_KEY_FACTOR * right.nnz
            and left.shape[0] * columns.size <= DENSE_KEY_FACTOR * total):
        return DenseColumnsPlan(left, right, columns, column_codes)
    order = np.argsort(right.rows, kind="stable")
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    p_index = np.repeat(np.arange(left.nnz, dtype=np.int64), repeats)
    # pair t of left entry e meets the right entry at sorted position starts[col e] + (t - first t of e)
    q_index = np.arange(total, dtype=np.int64)
    q_index += np.repeat(starts[left.cols] - (np.cumsum(repeats) - repeats), repeats)
    q_index = order[q_index]
    keys = left.rows[p_index] * columns.size + column_codes[q_index]
    unique_keys, out = number_keys(keys, left.shape[0] * columns.size)
    result = Pattern(unique_keys // columns.size, columns[unique_keys % columns.size], shape)
    return ProductPlan(result, out, p_index, q_index)


def number_keys(keys: np.ndarray, key_range: int) -> tuple[np.ndarray, np.ndarray]:
    """Sorted distinct values of non-negative integer ``keys`` below ``key_range``, and the
    position of every key among them (module docstring)."""
    if key_range <= DENSE_KEY_FACTOR * keys.size:
        present = np.zeros(key_range, dtype=bool)
        present[keys] = True
        return np.flatnonzero(present), (np.cumsum(present) - 1)[keys]
    # sorted: the distinct keys and every key's position in one pass (benchmarks/TUNING_solver.md)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    first = np.ones(keys.size, dtype=bool)
    np.not_equal(sorted_keys[1:], sorted_keys[:-1], out=first[1:])
    positions = np.empty(keys.size, dtype=np.int64)
    positions[order] = np.cumsum(first) - 1
    return sorted_keys[first], positions


def pattern_of_keys(keys: np.ndarray, shape) -> tuple[Pattern, np.ndarray]:
    """The pattern of the distinct column-major keys ``col * shape[0] + row`` (sorted
    column-major) and the position of every key's entry in it."""
    distinct, slots = number_keys(keys, shape[0] * shape[1])
    return Pattern(distinct % shape[0], distinct // shape[0], (int(shape[0]), int(shape[1]))), slots


@dataclass(frozen=True)
class Scatter:
    """Adds the values of a term into the slots of a target pattern (with weights; ``None``:
    all ones, which spares storing millions of them for the argument-space Hessian)."""

    slots: np.ndarray
    weights: np.ndarray | None
    source: np.ndarray

    def add_into(self, target: np.ndarray, values: np.ndarray) -> None:
        """``target[slots] += weights * values[source]``, repeated slots summed."""
        selected = values[self.source]
        if self.weights is not None:
            selected = selected * self.weights
        # bincount sums repeated slots faster than numpy.add.at (benchmarks/TUNING_solver.md)
        target += np.bincount(self.slots, weights=selected, minlength=target.size)


class PatternUnion:
    """The union of several patterns, each term mapped to it by a :class:`Scatter`.

    Parameters
    ----------
    shape : tuple of int
        Shape of every term.
    lower : bool
        Build a lower-triangular (Hessian) target. Terms are then declared as ``lower``
        (entries already on or below the diagonal), ``symmetric`` (a full symmetric matrix:
        only its lower entries are used) or ``plus_transpose`` (``T + T'`` is added).
    """

    def __init__(self, shape, lower: bool = False) -> None:
        self.shape = shape
        self.lower = lower
        self._terms: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add_term(self, term: Pattern, kind: str = "general", source=None) -> int:
        """Register a term; returns its index in the scatters of :meth:`finalize`.

        ``source`` (optional) gives, per entry of ``term``, the position of its value in the
        value vectors the scatter will receive (default: entry ``k`` reads value ``k``).
        """
        rows, cols = term.rows, term.cols
        source = (np.arange(term.nnz, dtype=np.int64) if source is None
                  else np.asarray(source, dtype=np.int64))
        weights = None
        if self.lower:
            if kind == "lower":
                if np.any(rows < cols):
                    raise ValueError("a 'lower' term has entries above the diagonal")
            elif kind == "symmetric":
                keep = rows >= cols
                rows, cols, source = rows[keep], cols[keep], source[keep]
            elif kind == "plus_transpose":
                rows, cols = np.maximum(term.rows, term.cols), np.minimum(term.rows, term.cols)
                weights = np.where(term.rows == term.cols, 2.0, 1.0)
            else:
                raise ValueError(f"unknown Hessian term kind {kind!r}")
        self._terms.append((rows, cols, source, weights))
        return len(self._terms) - 1

    def finalize(self) -> tuple[Pattern, list[Scatter]]:
        """Return the union pattern (sorted column-major) and one scatter per term."""
        all_keys = [cols * self.shape[0] + rows for rows, cols, _, _ in self._terms]
        union, slots = pattern_of_keys(
            np.concatenate(all_keys) if all_keys else np.zeros(0, np.int64), self.shape)
        ends = np.cumsum([term_keys.size for term_keys in all_keys])
        scatters = [Scatter(term_slots, weights, source) for (_, _, source, weights), term_slots
                    in zip(self._terms, np.split(slots, ends[:-1]))]
        return union, scatters
