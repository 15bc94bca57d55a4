"""Reverse-mode differentiation of many Pyomo expressions, evaluated in numpy by shape family.

The KKT certificate must not reuse the CasADi functions the solver evaluated, and a model with
a dense vortex lattice has millions of expression nodes, most of them in thousands of copies of
the same formulas (an influence coefficient per point and ring, a circulation balance per panel
and flight condition). :class:`FamilyTape` walks every distinct node of the Pyomo graph once in
Python, but only to read its shape and its leaves; the arithmetic is numpy:

1. **Walk.** Every root (an objective or a constraint body) and every named Expression it
   reaches is an *instance*. Its walk stops at leaves: free variables, constants (numbers,
   Params, fixed variables, sub-trees without variables), named Expressions (instances of their
   own, recorded once however many expressions use them) and nodes that an earlier walk met
   (Python objects shared by several expressions: that walk exports the node's value). The
   walk gives the instance's signature (operator kinds and arities in preorder, a node met
   twice in one walk as a reference to its first position) and its leaves. A long sum of
   products of two variables or named Expressions (a row of a circulation system) is read
   in bulk (``map`` over its factors), not node by node.
2. **Families.** Instances with the same signature and the same *depth* (one more than the
   deepest instance among their leaves; 0 without any) form a family: one kernel (the
   operations of the signature, parsed once) applied to an input table (one column per
   instance, one row per leaf).
3. **Evaluation.** Families are evaluated in order of depth, each kernel operation once over
   all the family's instances (numpy arrays); the instances' and exported nodes' values feed
   the families that use them as leaves.
4. **Reverse sweep.** ``sum_r w_r grad root_r`` by the kernels' reverse operations in
   descending depth; leaf adjoints are accumulated into the slots of the named Expressions,
   exported nodes and variables they came from.

Results equal :class:`uav_pyomo.solver.pyomo_ad.ReverseTape`'s to rounding (tested): the
same derivative formulas, applied to arrays. Floating-point exceptions give ``nan`` or ``inf``
values (``ReverseTape`` raises instead). The garbage collector is paused while the walk
allocates its millions of small objects (it would otherwise traverse them again and again).
"""

from __future__ import annotations

import gc
from dataclasses import dataclass
from itertools import chain
from operator import attrgetter

import numpy as np
from pyomo.common.numeric_types import native_numeric_types, value
from pyomo.core.expr import numeric_expr as ne
from pyomo.core.expr import relational_expr as rel

from uav_pyomo.solver.pyomo_ad import (
    _ABS, _CONSTANT, _DIVISION, _IF, _MAX, _MIN, _NAMED, _NEGATION, _NUMBER, _POWER, _PRODUCT,
    _KIND_OF_TYPE, _RELATION, _SUM, _UNARY, _UNARY_DERIVATIVE, _VARIABLE, _kind_of_type,
)

_UNARY_VALUE = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
    "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "asinh": np.arcsinh,
    "acosh": np.arccosh, "atanh": np.arctanh, "exp": np.exp, "log": np.log, "log10": np.log10,
    "sqrt": np.sqrt, "ceil": np.ceil, "floor": np.floor,
}
_LEAF = -1  # signature token of a leaf
_PRODUCT_OF_LEAVES = [_PRODUCT, _LEAF, _LEAF]
_PRODUCT_TYPES = frozenset((ne.ProductExpression, ne.MonomialTermExpression))
_ARGUMENTS = attrgetter("args")
#: Terms from which a sum of products is recorded in bulk (:meth:`FamilyTape._bilinear`).
_BILINEAR_TERMS = 8
_SHARED = -2  # (_SHARED, position): a node met before in the same walk
# Relations of the signature: (kind, relation, strict lower, strict upper).
_EQUAL, _LESS, _RANGED = range(3)


def _operation_token(node, kind):
    """The signature token of an operation node: its kind, and what else fixes its shape (the
    arity of n-ary operations, the function of a unary one, the relation and its strictness)."""
    if kind in (_SUM, _MAX, _MIN):
        return kind, node.nargs()
    if kind == _UNARY:
        return kind, node.getname()
    if kind == _RELATION:
        if isinstance(node, rel.RangedExpression):
            return (kind, _RANGED) + tuple(node.strict)
        if isinstance(node, rel.EqualityExpression):
            return kind, _EQUAL
        return kind, _LESS, node.strict
    return kind


_FIXED_ARITY = {_PRODUCT: 2, _DIVISION: 2, _POWER: 2, _NEGATION: 1, _ABS: 1, _IF: 3}


def _arity(token) -> int:
    if isinstance(token, tuple):
        kind = token[0]
        if kind == _UNARY:
            return 1
        if kind == _RELATION:
            return 3 if token[1] == _RANGED else 2
        return token[1]
    return _FIXED_ARITY[token]


@dataclass
class _Kernel:
    """The operations of one signature, in an order where children come before parents.

    Rows ``0 .. n_leaves-1`` of a family's value table are its leaves; operation ``k`` writes
    row ``n_leaves + k``; ``output`` is the root's row and ``rows[p]`` the row of the node at
    preorder position ``p``.
    """

    n_leaves: int
    operations: list  # (token, kind, children rows as a numpy array, children repeat)
    output: int
    rows: np.ndarray

    @classmethod
    def from_signature(cls, signature) -> "_Kernel":
        """Parse a preorder signature (children left to right) into the kernel."""
        n_leaves = signature.count(_LEAF)
        operations = []
        rows = np.full(len(signature), -1, dtype=np.int64)
        pending = []  # [token, arity, children rows so far, preorder position]
        output = None
        leaf = 0
        for position, token in enumerate(signature):
            if token == _LEAF:
                row = rows[position] = leaf
                leaf += 1
            elif isinstance(token, tuple) and token[0] == _SHARED:
                row = rows[token[1]]
            else:
                pending.append([token, _arity(token), [], position])
                continue
            while pending:  # the row completes the operations waiting for it
                frame = pending[-1]
                frame[2].append(row)
                if len(frame[2]) < frame[1]:
                    break
                pending.pop()
                token, _, children, at = frame
                operations.append((token, token[0] if isinstance(token, tuple) else token,
                                   np.array(children, dtype=np.int64),
                                   len(set(children)) < len(children)))
                row = rows[at] = n_leaves + len(operations) - 1
            else:
                output = row
        return cls(n_leaves, operations, output, rows)

    def forward(self, table: np.ndarray) -> None:
        """Fill the operation rows of ``table`` (rows: leaves then operations; columns:
        instances) from its leaf rows."""
        row = self.n_leaves
        for token, kind, children, _ in self.operations:
            args = table[children]
            if kind == _SUM:
                table[row] = args.sum(axis=0)
            elif kind == _PRODUCT:
                table[row] = args[0] * args[1]
            elif kind == _DIVISION:
                table[row] = args[0] / args[1]
            elif kind == _POWER:
                table[row] = args[0] ** args[1]
            elif kind == _NEGATION:
                table[row] = -args[0]
            elif kind == _ABS:
                table[row] = np.abs(args[0])
            elif kind == _UNARY:
                table[row] = _UNARY_VALUE[token[1]](args[0])
            elif kind == _IF:
                table[row] = np.where(args[0] != 0.0, args[1], args[2])
            elif kind == _MAX:
                table[row] = args.max(axis=0)
            elif kind == _MIN:
                table[row] = args.min(axis=0)
            else:  # _RELATION
                table[row] = _relation_values(token, args)
            row += 1

    def reverse(self, table: np.ndarray, adjoint: np.ndarray) -> np.ndarray:
        """Adjoints of the leaf rows from ``adjoint`` (the table's shape, seeded with the
        adjoints of the rows that leave the kernel; accumulated in place)."""
        row = self.n_leaves + len(self.operations) - 1
        for token, kind, children, repeated in reversed(self.operations):
            bar = adjoint[row]
            row -= 1
            if kind == _RELATION or not bar.any():
                continue
            if kind == _SUM:
                if repeated:
                    np.add.at(adjoint, children, bar)
                else:
                    adjoint[children] += bar
            elif kind == _NEGATION:
                adjoint[children[0]] -= bar
            else:
                for child, partial in zip(children, _partials(token, kind, table[children],
                                                                table[row + 1])):
                    adjoint[child] += np.where((bar != 0.0) & (partial != 0.0), bar * partial, 0.0)
        return adjoint[:self.n_leaves]


def _relation_values(token, args) -> np.ndarray:
    if token[1] == _RANGED:
        low, middle, high = args
        lower = low < middle if token[2] else low <= middle
        upper = middle < high if token[3] else middle <= high
        return (lower & upper).astype(float)
    if token[1] == _EQUAL:
        return (args[0] == args[1]).astype(float)
    return (args[0] < args[1] if token[2] else args[0] <= args[1]).astype(float)


def _partials(token, kind, args, result) -> list:
    """d result / d argument of one kernel operation, per argument (arrays over instances)."""
    if kind == _PRODUCT:
        return [args[1], args[0]]
    if kind == _DIVISION:
        return [1.0 / args[1], -args[0] / (args[1] * args[1])]
    if kind == _POWER:
        base, exponent = args
        positive = base > 0.0
        return [np.where(exponent != 0.0, exponent * base ** (exponent - 1.0), 0.0),
                np.where(positive, result * np.log(np.where(positive, base, 1.0)), 0.0)]
    if kind == _ABS:
        return [np.sign(args[0])]
    if kind == _UNARY:
        return [_UNARY_DERIVATIVE[token[1]](args[0], result)]
    if kind == _IF:
        condition = args[0] != 0.0
        return [np.zeros_like(result), condition.astype(float), (~condition).astype(float)]
    # _MAX, _MIN: the first argument equal to the result
    first = np.argmax(args == result, axis=0)
    return [(first == k).astype(float) for k in range(len(args))]


class _Family:
    """Instances of one kernel at one depth: their input table (global slots), their outputs
    and the inner nodes other expressions share (exports: kernel row, instance, slot)."""

    def __init__(self, kernel: _Kernel, depth: int) -> None:
        self.kernel = kernel
        self.depth = depth
        self.inputs: list = []   # per instance, the global slot of every leaf
        self.outputs: list = []  # per instance, its global slot
        self.exports: list = []  # (preorder position, instance, slot)
        self.table = None        # values, rows as in _Kernel, once evaluated

    def evaluate(self, slot_values: np.ndarray) -> None:
        """Compute the table and write the outputs' and exports' values into ``slot_values``."""
        kernel = self.kernel
        self.inputs = np.array(self.inputs, dtype=np.int64).reshape(len(self.outputs), -1).T
        self.outputs = np.array(self.outputs, dtype=np.int64)
        exports = np.array(self.exports, dtype=np.int64).reshape(-1, 3).T
        self.exports = (kernel.rows[exports[0]], exports[1], exports[2])
        self.table = np.empty((kernel.n_leaves + len(kernel.operations), len(self.outputs)))
        self.table[:kernel.n_leaves] = slot_values[self.inputs]
        kernel.forward(self.table)
        slot_values[self.outputs] = self.table[kernel.output]
        slot_values[self.exports[2]] = self.table[self.exports[0], self.exports[1]]

    def reverse(self, adjoint: np.ndarray) -> None:
        """Add the leaves' adjoints to ``adjoint`` (global slots) from the outputs' and the
        exports'."""
        output_adjoint = adjoint[self.outputs]
        rows, columns, slots = self.exports
        export_adjoint = adjoint[slots]
        if not (output_adjoint.any() or export_adjoint.any()):
            return
        seed = np.zeros_like(self.table)
        seed[self.kernel.output] = output_adjoint
        np.add.at(seed, (rows, columns), export_adjoint)
        leaf_adjoints = self.kernel.reverse(self.table, seed)
        np.add.at(adjoint, self.inputs.ravel(), leaf_adjoints.ravel())


class _Walk:
    """The state of one expression's walk (see :meth:`FamilyTape._record`).

    Attributes
    ----------
    stack : list
        Nodes still to visit.
    signature : list
        Tokens in preorder: :data:`_LEAF`, ``(_SHARED, position)`` for a node met before in
        this walk (its first token's position), or an operation token.
    leaves : list of int
        Global slot of every leaf token.
    depth : int
    named : NamedExpressionData or None
        The named Expression whose expression this is.
    family, instance, slot : _Family, int and int, once finished (its value's slot).
    exported : dict
        Preorder position -> slot of its nodes other expressions use, once finished.
    """

    __slots__ = ("stack", "signature", "leaves", "depth", "named", "family", "instance",
                 "slot", "exported")

    def __init__(self, expr, named) -> None:
        self.stack = [expr]
        self.signature: list = []
        self.leaves: list[int] = []
        self.depth = 0
        self.named = named
        self.family = None
        self.instance = None
        self.slot = None
        self.exported: dict[int, int] = {}


class FamilyTape:
    """Values and weighted gradients of Pyomo expressions (the roots) at the current point.

    Parameters
    ----------
    roots : iterable of Pyomo expressions

    Attributes
    ----------
    variables : list of VarData
        Free variables met, in order of first appearance (gradient columns).
    root_values : numpy.ndarray
        Value of every root.
    """

    def __init__(self, roots) -> None:
        self.variables: list = []
        self._variable_slots: list[int] = []
        self._slot_values: list[float] = []  # of the leaves; instances' slots get NaN
        self._families: dict[tuple, _Family] = {}
        self._named: dict[int, tuple] = {}  # id of a recorded named Expression -> (slot, depth)
        self._named_nodes: list = []        # kept alive: their ids stay unique
        self._variable_slot: dict[int, int] = {}
        # id of an operation node -> (walk, position); ``roots`` keeps the nodes alive
        self._seen: dict[int, tuple] = {}
        roots = list(roots)
        collecting = gc.isenabled()
        gc.disable()  # the walk allocates millions of small objects and frees none
        try:
            self._roots = np.array([self._record(root) for root in roots], dtype=np.int64)
        finally:
            if collecting:
                gc.enable()
        del self._seen
        self._evaluate()
        self.root_values = self._values[self._roots]

    # ------------------------------------------------------------------ recording
    def _record(self, root) -> int:
        """Walk ``root`` and every named Expression below it not yet recorded; its slot.

        The walk of an expression is suspended at a named Expression not yet recorded, which
        is walked first (a stack of walks: no recursion, however deep named Expressions nest).
        """
        walks = [_Walk(root, None)]
        while walks:
            walk = walks[-1]
            inner = self._advance(walk)
            if inner is not None:
                walks.append(_Walk(inner.expr, inner))
                continue
            walks.pop()
            slot = self._finish(walk)
            if walk.named is not None:
                self._named[id(walk.named)] = (slot, walk.depth)
                self._named_nodes.append(walk.named)
        return slot

    def _shared_slot(self, walk: _Walk, position: int) -> int:
        """The slot of the node at ``position`` of the finished ``walk`` (exported once)."""
        slot = walk.exported.get(position)
        if slot is None:
            slot = walk.exported[position] = len(self._slot_values)
            self._slot_values.append(np.nan)
            walk.family.exports.append((position, walk.instance, slot))
        return slot

    def _advance(self, walk: _Walk):
        """Continue ``walk``; return the named Expression it waits for, or None when done.

        An operation node met before is a leaf (the slot of a finished walk's node), a
        ``_SHARED`` token (a node of this walk), or walked again (a node of a walk still open:
        using its value would make that walk depend on this one).
        """
        stack, signature, leaves = walk.stack, walk.signature, walk.leaves
        kinds, seen, named = _KIND_OF_TYPE, self._seen, self._named
        slot_values, variable_slot = self._slot_values, self._variable_slot
        depth = walk.depth
        while stack:
            node = stack.pop()
            kind = kinds.get(type(node))
            if kind is None:
                kind = _kind_of_type(node)
            if kind > _NAMED:  # an operation
                key = id(node)
                first = seen.get(key)
                if first is None:
                    seen[key] = (walk, len(signature))
                elif first[0] is walk:
                    signature.append((_SHARED, first[1]))
                    continue
                elif first[0].family is not None:
                    signature.append(_LEAF)
                    leaves.append(self._shared_slot(*first))
                    if first[0].depth >= depth:
                        depth = first[0].depth + 1
                    continue
                if kind in _FIXED_ARITY:
                    signature.append(kind)
                elif kind == _SUM and node.nargs() >= _BILINEAR_TERMS:
                    walk.depth = depth
                    if self._bilinear(walk, node):
                        depth = walk.depth
                        continue
                    signature.append(_operation_token(node, kind))
                else:
                    signature.append(_operation_token(node, kind))
                stack.extend(reversed(node.args))
                continue
            signature.append(_LEAF)
            if kind == _VARIABLE:
                slot = variable_slot.get(id(node))  # free variables only
                if slot is None:
                    slot = len(slot_values)
                    slot_values.append(node.value)
                    if not node.fixed:
                        variable_slot[id(node)] = slot
                        self.variables.append(node)
                        self._variable_slots.append(slot)
                leaves.append(slot)
            elif kind == _NAMED:
                recorded = named.get(id(node))
                if recorded is None:
                    signature.pop()
                    stack.append(node)
                    walk.depth = depth
                    return node
                leaves.append(recorded[0])
                if recorded[1] >= depth:
                    depth = recorded[1] + 1
            else:  # a number, a Param or a sub-tree without variables
                leaves.append(len(slot_values))
                slot_values.append(node if kind == _NUMBER else value(node))
        walk.depth = depth
        return None

    def _bilinear(self, walk: _Walk, node) -> bool:
        """Record a sum of products of two factors, each a number, a variable or a recorded
        named Expression (a circulation system's ``sum_k a_ik Gamma_k``, a linear
        expression's ``sum_k c_k x_k``) in bulk, as the walk would; whether it was one.

        The lookups run in ``map`` over all the factors at once; any other sum is left to the
        walk (False, nothing recorded).
        """
        terms = node.args
        if not _PRODUCT_TYPES.issuperset(map(type, terms)):
            return False
        factors = list(chain.from_iterable(map(_ARGUMENTS, terms)))
        keys = list(map(id, factors))
        slots = list(map(self._variable_slot.get, keys))
        if None in slots:
            named = list(map(self._named.get, keys))
            depths = [n[1] for n in named if n is not None]
            slots = [v if v is not None else n and n[0] for v, n in zip(slots, named)]
            missing = [k for k, slot in enumerate(slots) if slot is None]
            if not all(type(factors[k]) in native_numeric_types for k in missing):
                return False  # a new variable, a Param, an expression: the walk's
            values = self._slot_values
            for k in missing:
                slots[k] = len(values)
                values.append(factors[k])
            if depths:
                walk.depth = max(walk.depth, 1 + max(depths))
        walk.signature.append(_operation_token(node, _SUM))
        walk.signature.extend(_PRODUCT_OF_LEAVES * len(terms))
        walk.leaves.extend(slots)
        return True

    def _finish(self, walk: _Walk) -> int:
        """Put the walk's instance in the family of its signature and depth; its slot."""
        if walk.signature == [_LEAF]:  # a leaf itself: its value is the leaf's slot
            walk.slot = walk.leaves[0]
            return walk.slot
        key = (walk.depth, tuple(walk.signature))
        family = self._families.get(key)
        if family is None:
            family = self._families[key] = _Family(_Kernel.from_signature(key[1]), walk.depth)
        walk.family, walk.instance = family, len(family.outputs)
        slot = len(self._slot_values)
        self._slot_values.append(np.nan)
        family.inputs.append(walk.leaves)
        family.outputs.append(slot)
        walk.slot = slot
        walk.signature = walk.leaves = walk.stack = None  # no longer needed
        return slot

    # ------------------------------------------------------------------ evaluation
    def _evaluate(self) -> None:
        """Evaluate the families in order of depth (every instance after its leaves)."""
        self._values = np.array(self._slot_values, dtype=float)
        del self._slot_values
        self._order = sorted(self._families.values(), key=lambda family: family.depth)
        with np.errstate(all="ignore"):
            for family in self._order:
                family.evaluate(self._values)

    def gradient(self, weights) -> np.ndarray:
        """``sum_r weights[r] * d root_r / d variables`` (dense, over :attr:`variables`)."""
        adjoint = np.zeros(len(self._values))
        np.add.at(adjoint, self._roots, np.asarray(weights, dtype=float))
        with np.errstate(all="ignore"):
            for family in reversed(self._order):
                family.reverse(adjoint)
        return adjoint[np.array(self._variable_slots, dtype=np.int64)]
