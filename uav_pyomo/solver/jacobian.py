"""Symbolic Jacobians of SX graphs whose rows are dense in the variables but own disjoint graphs.

CasADi builds an SX Jacobian by forward or reverse sweeps over the *whole* expression graph, one
sweep per colour of the sparsity pattern. A set of circulation equations ``sum_j a_ij G_kj`` has
``N`` colours either way (every row holds ``N`` circulations, every circulation sits in ``N``
rows), so the cost is ``N`` times the ``N^2 K`` graph: ``N^3 K``.

Rows that share no variable can share one reverse sweep, and a sweep over just those rows touches
just their part of the graph. :func:`structured_jacobian` therefore colours the *rows* (greedily,
rows sharing a column get different colours), differentiates each colour group separately by one
reverse sweep, and stacks the groups back in order: the cost becomes about one traversal of the
graph. Columns present in most rows (a span variable every equation depends on) would put every
row in its own group; they are split off and differentiated in forward mode, one sweep each.
When CasADi's own colouring is already small, its Jacobian is used unchanged.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# Below this many colours CasADi's whole-graph sweeps are cheap enough.
_MAX_GLOBAL_COLOURS = 8
# A column in more than this fraction of the rows is "dense".
_DENSE_COLUMN_FRACTION = 0.5
# More row groups than this costs more in Python overhead than it saves.
_MAX_GROUPS = 2000


def _row_groups(rows: np.ndarray, cols: np.ndarray, n_rows: int, n_cols: int) -> np.ndarray:
    """Greedy colouring of rows so that rows of one colour share no column (CasADi's colouring
    of the transposed pattern's columns, in C++)."""
    transposed = ca.Sparsity.triplet(n_cols, n_rows, cols.tolist(), rows.tolist())
    members, colours = transposed.uni_coloring().get_triplet()
    colour = np.zeros(n_rows, dtype=np.int64)
    colour[np.asarray(members, dtype=np.int64)] = colours
    return colour


def structured_jacobian(expr: ca.SX, wrt: ca.SX) -> ca.SX:
    """Jacobian of the column ``expr`` with respect to the column ``wrt`` (same result as
    ``casadi.jacobian``), built by row groups where that is cheaper (see module docstring)."""
    n_rows, n_cols = expr.numel(), wrt.numel()
    if n_rows == 0 or n_cols == 0:
        return ca.jacobian(expr, wrt)
    sparsity = ca.jacobian_sparsity(expr, wrt)
    colours = min(sparsity.uni_coloring().size2(), sparsity.T.uni_coloring().size2())
    if colours <= _MAX_GLOBAL_COLOURS:
        return ca.jacobian(expr, wrt)
    rows, cols = (np.asarray(a, dtype=np.int64) for a in sparsity.get_triplet())
    degree = np.bincount(cols, minlength=n_cols)
    dense = degree > max(_DENSE_COLUMN_FRACTION * n_rows, _MAX_GLOBAL_COLOURS)
    sparse_entries = ~dense[cols]
    groups = _row_groups(rows[sparse_entries], cols[sparse_entries], n_rows, n_cols)
    n_groups = int(groups.max()) + 1
    # Each row sits in one group, so the groups together traverse the graph about once,
    # against ``colours`` full traversals: only very many groups (Python overhead) lose.
    if n_groups > _MAX_GROUPS:
        return ca.jacobian(expr, wrt)

    wrt_entries = ca.vertsplit(wrt)
    # Each group is differentiated with respect to the columns in use only: a sweep's set-up
    # costs the number of columns, and with most rows templated (row templates) few are in use.
    sparse_columns = np.flatnonzero(~dense & (degree > 0))
    dense_columns = np.flatnonzero(dense)
    unused_columns = np.flatnonzero(degree == 0)
    sparse_wrt = ca.vertcat(*[wrt_entries[j] for j in sparse_columns])
    expr_rows = ca.vertsplit(expr)
    order = np.concatenate([np.flatnonzero(groups == g) for g in range(n_groups)])
    blocks = [
        ca.jacobian(ca.vertcat(*[expr_rows[i] for i in np.flatnonzero(groups == g)]), sparse_wrt)
        for g in range(n_groups)
    ]
    stacked = ca.vertcat(*blocks)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    sparse_part = stacked[inverse.tolist(), :]
    if not dense_columns.size and not unused_columns.size:
        return sparse_part
    # Put the sparse columns back among the dense and unused ones by one column permutation
    # (slicing column by column costs the whole matrix per column).
    dense_part = (ca.jacobian(expr, ca.vertcat(*[wrt_entries[j] for j in dense_columns]))
                  if dense_columns.size else ca.SX(n_rows, 0))
    position = np.empty(n_cols, dtype=np.int64)
    position[np.concatenate([sparse_columns, dense_columns, unused_columns])] = np.arange(n_cols)
    return ca.horzcat(sparse_part, dense_part,
                      ca.SX(n_rows, unused_columns.size))[:, position.tolist()]


def _smaller_graph(candidates) -> ca.SX:
    """The candidate expression with the fewest SX nodes."""
    return min(candidates, key=ca.n_nodes)


def lagrangian_hessian(x: ca.SX, sigma: ca.SX, f: ca.SX, lam: ca.SX, g: ca.SX, row_groups,
                       jacobian: ca.SX | None = None) -> ca.SX:
    """Lower triangle of the Hessian of ``sigma f + lam' g`` with respect to ``x``, summed over
    groups of constraint rows.

    A Hessian is one symmetric Jacobian of the Lagrangian's gradient, costing its number of
    colours times the size of the gradient's graph. Over the whole model both are large: a few
    design variables couple every flight condition, so the colouring needs about a hundred
    colours, and every sweep walks the whole graph. Differentiated group by group (one group per
    constraint component, whose rows share one shape), each sweep walks only the group's
    sub-graph and each group needs few colours (measured in benchmarks/TUNING_solver.md).

    For every group the gradient is the smaller of two graphs: one reverse sweep of its
    Lagrangian, or ``J_b' lam_b`` from the Jacobian rows already built (smaller for dense
    vortex-lattice rows, whose Jacobian rows own disjoint graphs).

    Parameters
    ----------
    x : casadi.SX
        Column of variables.
    sigma, f : casadi.SX
        Objective factor and objective (scalars).
    lam, g : casadi.SX
        Constraint multipliers and constraints (columns of equal length).
    row_groups : sequence of numpy.ndarray
        Row indices of ``g``; every row in exactly one group.
    jacobian : casadi.SX, optional
        ``d g / d x`` if already built: offers the ``J_b' lam_b`` candidate, and a group whose
        Jacobian rows do not depend on ``x`` (affine rows) is skipped before any gradient is built.

    Returns
    -------
    casadi.SX
        Sparse lower triangle, ``n x n``.
    """
    n = x.numel()
    gradients = [ca.gradient(sigma * f, x)]
    g_rows, lam_rows = ca.vertsplit(g), ca.vertsplit(lam)
    for rows in row_groups:
        rows = [int(i) for i in rows]
        lam_b = ca.vertcat(*[lam_rows[i] for i in rows])
        block = None
        if jacobian is not None:
            block = jacobian[rows, :]
            if not ca.depends_on(block, x):
                continue  # affine rows (circulation systems of a fixed geometry): no curvature
        candidates = [ca.gradient(ca.dot(lam_b, ca.vertcat(*[g_rows[i] for i in rows])), x)]
        if block is not None:
            candidates.append(ca.mtimes(block.T, lam_b))
        gradients.append(_smaller_graph(candidates))
    hessian = ca.SX(n, n)
    for gradient in gradients:
        if ca.depends_on(gradient, x):
            # symmetric Jacobians need a dense expression (structural zeros stay zeros)
            hessian += ca.tril(ca.jacobian(ca.densify(gradient), x, {"symmetric": True}))
    return hessian
