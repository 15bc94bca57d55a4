"""Template-aware conversion and bridge-assembled derivatives for repeated expressions.

Dense vortex-lattice systems have ``N^2`` influence coefficients of one shape: the same formula
applied to different mesh nodes. Converted flat, CasADi differentiates every coefficient's
graph separately, and building the exact derivatives dominates set-up. Here:

1. **Detection.** For every indexed named Expression with at least ``min_size`` entries, a
   structural signature walk (operator types and arities, constant exponents; stopping at free
   Vars and named Expressions, which become *variable arguments*, and at numbers, Params, fixed
   Vars and other constant sub-trees, which become *constant arguments*) groups the entries by
   shape. Each large group becomes a :class:`TemplateBlock`: one CasADi kernel ``K(u, c)``
   converted once, its argument table (``U``: SX expressions of the NLP variables, ``C``: numbers)
   and one placeholder SX symbol ``a_k`` per entry, which is all the rest of the model sees.
   Kernels of fewer than :data:`MIN_KERNEL_INSTRUCTIONS` operations stay flat.
2. **Evaluation.** ``a = K.map(U(x), C)``, then ``f(x, a)``, ``g(x, a)``; the mapped values and
   kernel derivatives are cached per point so f, g, J and H share them.
3. **Derivatives by the chain rule** (``A_x = D U_x`` with ``D = dK/du`` per entry):
   ``J = g_x + g_a A_x``;
   ``H = L_xx + (C + C') + A_x' L_aa A_x + U_x' blockdiag(mu_k d2K_k/du2) U_x + d2(w'U)/dx2``
   with ``C = L_xa A_x``, ``mu = dL/da`` and ``w = D' mu``; every product has a fixed pattern
   planned once (:mod:`uav_pyomo.solver.sparse_plan`). The kernel Hessians enter by their
   lower triangles only: ``d2K_k/du2 = T_k + T_k'`` with ``T_k`` the lower triangle, diagonal
   halved, so the argument-space term is ``Q + Q'`` with ``Q = U_x' blockdiag(mu_k T_k) U_x``.

4. **Bilinear sums.** A circulation system multiplies every influence coefficient by a
   circulation: ``N^2 K`` products that would make the outer graph (and its Jacobian and
   Hessian construction) as large as the flat one. A sum with at least
   :data:`MIN_BILINEAR_TERMS` terms ``a_p * x_v`` (placeholder times free variable) becomes
   one symbol ``s_q`` in the outer graph (:class:`BilinearSums`); the bridge evaluates
   ``s = sum_t a_p(t) x_v(t)`` by ``numpy.bincount`` and treats ``b = (a, s)`` as the outer
   placeholders, with ``B_x = [A_x; S_x]``, ``S_x = s_x + s_a A_x`` (``s_x``: the ``a_p`` at
   ``(q, v)``, ``s_a``: the ``x_v`` at ``(q, p)``). In the formulas above ``A_x`` becomes
   ``B_x``, the placeholder weights become ``mu_a + s_a' mu_s`` and the Hessian gains
   ``E + E'``, ``E = sum_t mu_s,q(t) e_v(t) A_x[p(t), :]``. The cost of a circulation system
   is then ``N^2 K`` numbers per evaluation, not ``N^2 K`` graph nodes to differentiate.

5. **Row templates.** Blocks of constraint rows repeated per flight condition are
   differentiated once in ``(x, b)`` and evaluated over all their copies
   (:mod:`uav_pyomo.solver.row_templates`): ``g_x``, ``g_b``, ``l_b``, ``L_xx``, ``L_xb`` and
   ``L_bb`` are the symbolic rows' part plus the mapped template values.

6. **Declared templates.** The signature walk of item 1 visits every node of every entry. A
   block that knows which entries of an indexed Expression it built share a shape can say so
   with plain data on the component, so that it needs nothing from this package::

       component.template_declaration = {"groups": labels, "arguments": arguments}

   ``labels[k]`` (any hashable) is the group of the component's k-th entry (in the order of
   ``component.values()``): entries of one group have one shape, every number in them included
   (Params and fixed Vars count as numbers). ``arguments[k]`` are the free Vars and named
   Expressions entry ``k`` is built from, each once, in one role order within its group. Per
   group the kernel is converted from the first entry, its inputs matched to the declared roles
   by identity; the argument table is the declared arguments, mapped the same way, and no other
   entry is walked. :data:`DECLARATION_SAMPLES` entries besides the first and the last are
   drawn per group and walked to verify the declaration (same signature, same numbers, the
   declared arguments in the same roles); every entry's root operator and arity are compared
   and every declared Var must be free. A mismatch leaves the component to the automatic walk,
   with a :class:`TemplateDeclarationWarning`; so does a fixed declared Var (its value is a
   number of the shape, and may differ between entries), without a warning. Malformed data
   raise ``ValueError`` naming the field. The verification samples: a declaration wrong only
   on entries it does not draw goes unnoticed, so labels should come from the code that builds
   the entries (as :func:`uav_pyomo.blocks.vlm.ring_template_declaration` does).

Results equal the flat path's to rounding (tested); templates are used when found, and the flat
path is the fallback for everything else.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np
from pyomo.common.numeric_types import native_numeric_types, value
from pyomo.core.base.param import ParamData
from pyomo.core.base.var import VarData
from pyomo.core.expr import numeric_expr as ne

from uav_pyomo.solver.convert import PyomoToCasadi
from uav_pyomo.solver.evaluation import SweepWorkspace, evaluator, mapped_evaluator
from uav_pyomo.solver.jacobian import lagrangian_hessian, structured_jacobian
from uav_pyomo.solver.row_templates import AssembledMatrix, RowTemplates
from uav_pyomo.solver.sparse_plan import (
    Pattern,
    PatternUnion,
    Scatter,
    pattern,
    pattern_of_keys,
    plan_product,
    sparsity_pattern,
)

DEFAULT_MIN_TEMPLATE_SIZE = 32
# A kernel smaller than this (CasADi instructions) is cheaper to differentiate flat
# (benchmarks/TUNING_solver.md).
MIN_KERNEL_INSTRUCTIONS = 40

# A sum with at least this many placeholder-times-variable terms (a row of a circulation system)
# leaves the outer graph as one bilinear-sum symbol (module docstring, item 4).
MIN_BILINEAR_TERMS = 8

#: Attribute of an indexed Expression under which its block declares templates (item 6).
DECLARATION_ATTRIBUTE = "template_declaration"
#: Entries of a declared group walked to verify it, besides its first and its last (item 6).
DECLARATION_SAMPLES = 6

_CONSTANT = "c"


class TemplateDeclarationWarning(UserWarning):
    """A template declaration does not match its entries; the automatic detection replaced it."""


class _DeclarationMismatch(Exception):
    """A template declaration disagrees with its entries; the message says where."""


class _FixedArgument(_DeclarationMismatch):
    """A declared Var is fixed: the conversion reads it as a number, which may differ between
    the entries of a group, so the declaration cannot be used (the model is not at fault)."""


@dataclass
class TemplateBlock:
    """One kernel applied to many argument columns.

    Attributes
    ----------
    kernel : casadi.Function
        ``K(u[n_u], c[n_c]) -> scalar``.
    arguments : list of list of SX
        ``arguments[k]`` are the ``n_u`` variable arguments of entry ``k`` (SX of x).
    constants : numpy.ndarray
        ``(n_c, n_entries)`` constant arguments.
    placeholders : list of SX
        The symbol standing for each entry in the rest of the model.
    name : str
        Name of the Pyomo component the entries belong to.
    """

    kernel: ca.Function
    arguments: list
    constants: np.ndarray
    placeholders: list
    name: str

    @property
    def n_entries(self) -> int:
        return len(self.placeholders)

    @property
    def n_arguments(self) -> int:
        return self.kernel.nnz_in(0)


@dataclass
class BilinearSums:
    """Sums ``s_q = sum_t a[p_t] x[v_t]`` of placeholders times NLP variables, one term per entry.

    Attributes
    ----------
    symbols : list of SX
        The symbol standing for each sum in the outer graph.
    sum_index, placeholder_index, variable_index : numpy.ndarray
        Per term: its sum ``q``, its placeholder ``p`` (over all template blocks) and its
        variable ``v`` (position in the NLP's variables).
    """

    symbols: list
    sum_index: np.ndarray
    placeholder_index: np.ndarray
    variable_index: np.ndarray

    @property
    def n_sums(self) -> int:
        return len(self.symbols)

    @property
    def n_terms(self) -> int:
        return int(self.sum_index.size)


class _KernelBuilder(PyomoToCasadi):
    """Converts one template entry with its leaves replaced by the kernel's argument symbols.

    Operator nodes met again inside the entry are reused, as the signature walk records them
    (:meth:`TemplatingConverter._signature`), so the kernel keeps the entry's shared
    sub-expressions and consumes leaf symbols in the same order as the walk lists them.
    """

    def __init__(self, leaf_symbols) -> None:
        super().__init__()
        self._leaves = iter(leaf_symbols)
        # Coefficients are leaves here too, so linear expressions take the generic path.
        self._dispatch[ne.LinearExpression] = self._sum

    def _node(self, node):
        handler = self._dispatch.get(type(node))
        if handler is None:
            return next(self._leaves)
        cached = self._converted.get(id(node))
        if cached is not None:
            return cached[1]
        if type(node) is ne.PowExpression and type(node.args[1]) in native_numeric_types:
            result = self._constant_power(self._node(node.args[0]), float(node.args[1]))
        else:
            result = handler(node)
        self._converted[id(node)] = (node, result)
        return result


def _declared_groups(component, declaration) -> dict:
    """Entries of ``component`` by declared group: ``{label: [(entry, arguments), ...]}``.

    Entries without an expression are left out. Raises ``ValueError`` naming the field of
    malformed declaration data, :class:`_FixedArgument` for a declared Var that is fixed.
    """
    field = f"{component.name}.{DECLARATION_ATTRIBUTE}"
    if not isinstance(declaration, Mapping) or set(declaration) != {"groups", "arguments"}:
        raise ValueError(f"{field}: must be a mapping with the keys 'groups' and 'arguments' "
                         f"(module docstring of {__name__}), got {type(declaration).__name__}")
    entries = list(component.values())
    for key in ("groups", "arguments"):
        if not hasattr(declaration[key], "__len__") or len(declaration[key]) != len(entries):
            raise ValueError(f"{field}['{key}']: must be a sequence with one item per entry of "
                             f"the component ({len(entries)})")
    groups: dict = {}
    all_arguments = declaration["arguments"]
    for k, (entry, label, arguments) in enumerate(
            zip(entries, declaration["groups"], all_arguments)):
        try:
            members = groups.setdefault(label, [])
        except TypeError:
            raise ValueError(f"{field}['groups'][{k}]: label {label!r} is not hashable") from None
        if not hasattr(arguments, "__len__"):
            raise ValueError(f"{field}['arguments'][{k}]: must be a sequence of Vars and named "
                             "Expressions")
        if members and len(arguments) != len(members[0][1]):
            raise ValueError(f"{field}['arguments'][{k}]: {len(arguments)} arguments, the first "
                             f"entry of group {label!r} has {len(members[0][1])}")
        if entry.expr is not None:
            members.append((entry, arguments))
    # entries share their arguments (mesh nodes), so each distinct object is checked once, in
    # the order of first appearance
    distinct = {id(argument): argument for arguments in all_arguments for argument in arguments}
    accepted: dict[type, bool] = {}  # argument type -> is it a Var
    for argument in distinct.values():
        is_var = accepted.get(type(argument))
        if is_var is None:
            is_var = isinstance(argument, VarData)
            if not (is_var or getattr(argument, "is_named_expression_type", bool)()):
                k, r = next((k, r) for k, arguments in enumerate(all_arguments)
                            for r, other in enumerate(arguments) if other is argument)
                raise ValueError(f"{field}['arguments'][{k}][{r}]: {argument!r} is neither "
                                 "a Var nor a named Expression")
            accepted[type(argument)] = is_var
        if is_var and argument.fixed:
            raise _FixedArgument(f"declared argument {argument.name} is fixed")
    return groups


def sample_positions(size: int) -> list[int]:
    """Positions of the entries of a declared group that are walked: the first, the last and
    :data:`DECLARATION_SAMPLES` others drawn at random (seeded: conversions are repeatable)."""
    inner = np.random.default_rng(size).permutation(np.arange(1, size - 1))[:DECLARATION_SAMPLES]
    return sorted({0, size - 1, *inner.tolist()})


class TemplatingConverter(PyomoToCasadi):
    """:class:`PyomoToCasadi` that turns large groups of same-shaped named Expressions into
    :class:`TemplateBlock` kernels.

    Parameters
    ----------
    min_size : int
        Smallest group of same-shaped entries worth a kernel.
    """

    def __init__(self, min_size: int = DEFAULT_MIN_TEMPLATE_SIZE) -> None:
        super().__init__()
        self.min_size = min_size
        self.template_blocks: list[TemplateBlock] = []
        # (component name, reason) of every template declaration replaced by the automatic walk
        self.declaration_fallbacks: list[tuple[str, str]] = []
        # entries walked by the signature walk, per component name: what a declaration saves
        self.signature_walks: Counter[str] = Counter()
        self._visited_components: set[int] = set()
        self._placeholder_symbols: list[ca.SX] = []
        self._placeholder_hashes: set[int] = set()  # element hashes of the placeholder symbols
        self._entry_position: dict[int, int] = {}  # id of a templated entry -> its placeholder
        self._building_arguments = False
        self._sum_symbols: list[ca.SX] = []
        # per bilinear term: its sum, its placeholder and the id of its variable
        self._term_sums: list[int] = []
        self._term_placeholders: list[int] = []
        self._term_variables: list[int] = []

    def bilinear_sums(self) -> BilinearSums:
        """The bilinear sums met so far, with variables resolved to their NLP positions."""
        position = {id(var): i for i, var in enumerate(self.variables)}
        variable_index = np.fromiter(map(position.__getitem__, self._term_variables),
                                     dtype=np.int64, count=len(self._term_variables))
        return BilinearSums(list(self._sum_symbols), np.array(self._term_sums, dtype=np.int64),
                            np.array(self._term_placeholders, dtype=np.int64), variable_index)

    # ------------------------------------------------------------------ bilinear sums
    def _sum(self, node):
        """A sum with at least :data:`MIN_BILINEAR_TERMS` terms ``placeholder * variable``
        (influence coefficient times circulation) becomes ``s_q + rest``: the bridge evaluates and differentiates the
        ``s_q`` as sparse numbers, so their ``N^2 K`` products never enter the SX graph."""
        args = node.args
        if self._building_arguments or len(args) < MIN_BILINEAR_TERMS:
            return super()._sum(node)
        placeholders, variables = [], []
        rest = 0.0
        entry_position, numbered = self._entry_position, self._var_symbol
        for arg in args:
            # fast path, most of the N^2 K terms: an entry met before times a numbered free
            # variable (the same answer as the general test, without its calls)
            if type(arg) is ne.ProductExpression:
                coefficient, var = arg.args
                if type(var) is VarData and id(var) in numbered and not var.fixed:
                    position = entry_position.get(id(coefficient))
                    if position is not None:
                        placeholders.append(position)
                        variables.append(var)
                        continue
            pair = self._placeholder_times_variable(arg)
            if pair is None:
                rest = self._add(rest, self._node(arg))
            else:
                placeholders.append(pair[0])
                variables.append(pair[1])
        if len(placeholders) < MIN_BILINEAR_TERMS:
            for placeholder, var in zip(placeholders, variables):
                rest = self._add(rest, self._mul(self._placeholder_symbols[placeholder],
                                                 self._node(var)))
            return rest
        q = len(self._sum_symbols)
        symbol = ca.SX.sym(f"s{q}")
        self._sum_symbols.append(symbol)
        self._term_sums.extend([q] * len(placeholders))
        self._term_placeholders.extend(placeholders)
        self._term_variables.extend(map(id, variables))
        return self._add(rest, symbol)

    def _placeholder_times_variable(self, arg):
        """``(placeholder position, VarData)`` if ``arg`` is a template entry times a free
        variable, else ``None``."""
        if type(arg) is not ne.ProductExpression:
            return None
        first, second = arg.args
        if isinstance(second, VarData):
            coefficient, var = first, second
        elif isinstance(first, VarData):
            coefficient, var = second, first
        else:
            return None
        if var.fixed:
            return None
        position = self._entry_position.get(id(coefficient))
        if position is not None:
            # a placeholder holds no variables: numbering the variable where it stands in the
            # product numbers the variables as on the flat path
            if id(var) not in self._var_symbol:
                self._variable(var)
            return position, var
        if not getattr(coefficient, "is_named_expression_type", lambda: False)():
            return None
        # possibly the first entry met of its component, which converting it templatizes;
        # converted in the product's own order, so variables are numbered as on the flat path
        self._node(first)
        self._node(second)
        position = self._entry_position.get(id(coefficient))
        return None if position is None else (position, var)

    def _named_expression(self, node):
        key = id(node)
        if key not in self._named:
            component = node.parent_component()
            if component.is_indexed() and id(component) not in self._visited_components:
                self._visited_components.add(id(component))
                # Arguments of a kernel stay flat, so the outermost repeated shape wins.
                if not self._building_arguments:
                    self._templatize(component)
            if key in self._named:
                return self._named[key][1]
        return super()._named_expression(node)

    # ------------------------------------------------------------------ detection
    def _signature(self, expr):
        """Return ``(signature, (variable arguments, constants))`` of ``expr``.

        The signature holds the operator tokens and, per leaf, either the constant marker or
        the index of the distinct variable argument it is. An operator node met again in the
        same entry (entries built with numpy share sub-expressions, for example a distance used
        by two vortex segments) is one ``ref`` token to its first visit, not walked again, so
        the walk costs the entry's distinct nodes. ``None`` if ``expr`` has a node type the
        converter does not know.
        """
        tokens = []
        leaves = []
        arguments = []
        first_seen: dict[int, int] = {}
        visited: dict[int, int] = {}
        stack = [expr]
        dispatch = self._dispatch
        while stack:
            node = stack.pop()
            node_type = type(node)
            if node_type in native_numeric_types:
                leaves.append((_CONSTANT, float(node)))
                continue
            if node_type in dispatch:
                first_visit = visited.get(id(node))
                if first_visit is not None:
                    tokens.append(("ref", first_visit))
                    continue
                visited[id(node)] = len(visited)
                args = node.args
                if node_type is ne.PowExpression and type(args[1]) in native_numeric_types:
                    tokens.append(("pow", float(args[1])))
                    stack.append(args[0])
                    continue
                tokens.append((node_type, len(args),
                               node.getname() if node_type is ne.UnaryFunctionExpression
                               else None))
                stack.extend(reversed(args))
                continue
            if isinstance(node, VarData) and node.fixed:
                leaves.append((_CONSTANT, float(node.value)))
                continue
            if isinstance(node, VarData) or node.is_named_expression_type():
                # A variable argument met again is the same kernel input: the signature
                # records which earlier argument each occurrence repeats.
                position = first_seen.setdefault(id(node), len(first_seen))
                if position == len(arguments):
                    arguments.append(node)
                leaves.append(("v", position))
                continue
            if isinstance(node, ParamData) or not node.is_potentially_variable():
                leaves.append((_CONSTANT, float(value(node))))
                continue
            return None
        kinds = tuple(kind if kind == _CONSTANT else item for kind, item in leaves)
        constants = [item for kind, item in leaves if kind == _CONSTANT]
        return (tuple(tokens), kinds), (arguments, constants)

    def _templatize(self, component) -> None:
        name = component.name
        declaration = getattr(component, DECLARATION_ATTRIBUTE, None)
        if declaration is not None:
            try:
                verified = [self._verified_group(members, name)
                            for members in _declared_groups(component, declaration).values()
                            if len(members) >= self.min_size]
            except _DeclarationMismatch as mismatch:
                self.declaration_fallbacks.append((component.name, str(mismatch)))
                if not isinstance(mismatch, _FixedArgument):
                    warnings.warn(f"{component.name}: template declaration not used, "
                                  f"{mismatch}; the entries are walked instead",
                                  TemplateDeclarationWarning, stacklevel=2)
            else:
                for kinds, members in verified:
                    if any(kind != _CONSTANT for kind in kinds):
                        self._build_block(component.name, kinds, members)
                return
        groups: dict = {}
        for entry in component.values():
            if entry.expr is None:
                continue
            found = self._signature(entry.expr)
            self.signature_walks[name] += 1
            if found is None:
                return
            signature, leaves = found
            groups.setdefault(signature, []).append((entry, leaves))
        for (_, kinds), members in groups.items():
            has_arguments = any(kind != _CONSTANT for kind in kinds)
            if len(members) >= self.min_size and has_arguments:
                self._build_block(component.name, kinds, members)

    def _verified_group(self, members, name: str):
        """``(kinds, members)`` of a declared group of component ``name`` as
        :meth:`_build_block` takes them.

        The first entry's signature walk gives the kernel's shape, its numbers and the order in
        which the kernel reads its arguments; the declared roles are matched to that order by
        identity, and every entry's argument list is its declared arguments in that order.
        Raises :class:`_DeclarationMismatch` where a verified entry (module docstring, item 6)
        disagrees.
        """
        first, first_arguments = members[0]
        found = self._signature(first.expr)
        self.signature_walks[name] += 1
        if found is None:
            raise _DeclarationMismatch(f"{first.name} has an operator the converter does not know")
        signature, (walked, constants) = found
        role = {id(argument): r for r, argument in enumerate(first_arguments)}
        order = [role.get(id(argument)) for argument in walked]
        if len(walked) != len(first_arguments) or len(role) != len(walked) or None in order:
            raise _DeclarationMismatch(
                f"the arguments declared for {first.name} are not the variables and named "
                "Expressions it is built from, each once")
        root = self._root_shape(first.expr)
        for entry, _ in members:
            if self._root_shape(entry.expr) != root:
                raise _DeclarationMismatch(f"{entry.name} and {first.name} are declared alike "
                                           "but their root operators differ")
        for position in sample_positions(len(members))[1:]:
            entry, arguments = members[position]
            found = self._signature(entry.expr)
            self.signature_walks[name] += 1
            if (found is None or found[0] != signature or found[1][1] != constants
                    or len(found[1][0]) != len(walked)
                    or any(a is not arguments[r] for a, r in zip(found[1][0], order))):
                raise _DeclarationMismatch(f"{entry.name} is declared like {first.name} but its "
                                           "shape, numbers or arguments differ")
        return signature[1], [(entry, ([arguments[r] for r in order], constants))
                              for entry, arguments in members]

    def _root_shape(self, expr):
        """Type and arity of an entry's root node (arity ``None`` for a leaf)."""
        return type(expr), (expr.nargs() if type(expr) in self._dispatch else None)

    def _build_block(self, name, kinds, members) -> None:
        n_u = len(members[0][1][0])
        n_c = sum(1 for kind in kinds if kind == _CONSTANT)
        u = ca.SX.sym("u", n_u)
        c = ca.SX.sym("c", n_c)
        u_symbols = ca.vertsplit(u)
        c_iter = iter(ca.vertsplit(c)) if n_c else iter(())
        leaf_symbols = [next(c_iter) if kind == _CONSTANT else u_symbols[kind] for kind in kinds]
        first_entry = members[0][0]
        body = _KernelBuilder(leaf_symbols)._node(first_entry.expr)
        kernel = ca.Function(f"kernel_{len(self.template_blocks)}", [u, c], [body])
        if kernel.n_instructions() < MIN_KERNEL_INSTRUCTIONS:
            return

        # entries share their argument objects: each converted once, in the order of first
        # appearance (which numbers the variables)
        distinct = {id(obj): obj for _, (variable_arguments, _) in members
                    for obj in variable_arguments}
        self._building_arguments = True
        try:
            converted = {key: self._sx(self._node(obj)) for key, obj in distinct.items()}
        finally:
            self._building_arguments = False
        arguments = [[converted[id(obj)] for obj in variable_arguments]
                     for _, (variable_arguments, _) in members]
        constants = np.array([constant_values for _, (_, constant_values) in members],
                             dtype=float).reshape(len(members), n_c).T
        symbols = ca.symvar(ca.vertcat(*converted.values()))
        if any(symbol.element_hash() in self._placeholder_hashes for symbol in symbols):
            return  # arguments built from another template's entries: stay flat
        offset = len(self._placeholder_symbols)
        placeholders = [ca.SX.sym(f"a{offset + k}") for k in range(len(members))]
        self._placeholder_symbols.extend(placeholders)
        self._placeholder_hashes.update(symbol.element_hash() for symbol in placeholders)
        for k, ((entry, _), symbol) in enumerate(zip(members, placeholders)):
            self._named[id(entry)] = (entry, symbol)
            self._entry_position[id(entry)] = offset + k
        self.template_blocks.append(
            TemplateBlock(kernel, arguments, constants, placeholders, name)
        )


@dataclass(frozen=True)
class _KernelMap:
    """One template block's kernel and its derivatives, mapped over the block's entries.

    Attributes
    ----------
    values : callable
        ``(u, c) -> [a]``: the kernel at every entry (:func:`mapped_evaluator` convention).
    derivatives : callable
        ``(u, c) -> [dK/du, lower triangle of d2K/du2]`` at every entry, entry after entry;
        the second output only with the exact Hessian.
    n_entries, n_arguments : int
        Entries of the block and variable arguments of each.
    constants : numpy.ndarray
        The entries' constant arguments, flat column-major (entry after entry).
    diagonal_factor : numpy.ndarray
        Per lower-triangle Hessian value of an entry, 0.5 on the diagonal and 1 below it: the
        values of ``T_k`` (module docstring, item 3). Empty without the exact Hessian.
    """

    values: Callable
    derivatives: Callable
    n_entries: int
    n_arguments: int
    constants: np.ndarray
    diagonal_factor: np.ndarray

    @property
    def n_slots(self) -> int:
        """Argument slots of the block: its entries times their arguments."""
        return self.n_entries * self.n_arguments

    @property
    def n_hessian_values(self) -> int:
        """Lower-triangle kernel Hessian values of all entries."""
        return self.n_entries * self.diagonal_factor.size


@dataclass(frozen=True)
class _Values:
    """The kernels' inputs and outputs at one point.

    Attributes
    ----------
    slots : numpy.ndarray
        Argument slot values ``U(x)``, block after block, entry after entry.
    a : numpy.ndarray
        Placeholder values.
    b : numpy.ndarray
        Outer placeholders ``(a, s)``: ``a`` followed by the bilinear sums.
    """

    slots: np.ndarray
    a: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class _Point:
    """What every derivative at one point shares (module docstring, items 3 and 4).

    Attributes
    ----------
    a, b : numpy.ndarray
        As in :class:`_Values`.
    d : numpy.ndarray
        Kernel gradients ``D``, one per argument slot.
    kernel_hessians : list of numpy.ndarray
        Per block, the lower-triangle kernel Hessian values of its entries, entry after entry
        (the evaluators' buffers: valid until the next evaluation at another point).
    v_x, a_x, b_x : numpy.ndarray
        Nonzeros of ``v_x``, ``A_x`` and ``B_x`` in the order of their planned patterns.
    """

    a: np.ndarray
    b: np.ndarray
    d: np.ndarray
    kernel_hessians: list
    v_x: np.ndarray
    a_x: np.ndarray
    b_x: np.ndarray


@dataclass(frozen=True)
class _LagrangianPoint:
    """The outer Lagrangian's derivatives at one point, row templates included: the inputs of
    every Hessian term.

    Attributes
    ----------
    x : numpy.ndarray
        The point.
    point : _Point
        The kernels' values and derivatives there.
    l_b, l_xb, l_xx, l_bb : numpy.ndarray
        ``dL/db`` and the nonzeros of ``d2L/dxdb``, ``L_xx`` (lower) and ``L_bb`` in the order
        of their assembled patterns.
    mu : numpy.ndarray
        Total placeholder weights ``mu_a + s_a' mu_s``.
    """

    x: np.ndarray
    point: _Point
    l_b: np.ndarray
    l_xb: np.ndarray
    l_xx: np.ndarray
    l_bb: np.ndarray
    mu: np.ndarray


@dataclass(frozen=True)
class _HessianTerm:
    """One term of the Hessian of the Lagrangian (module docstring, item 3).

    Attributes
    ----------
    name : str
        The term in the module docstring's notation.
    kind : str
        How it enters the lower triangle (:meth:`PatternUnion.add_term`).
    pattern : Pattern
        Its pattern.
    values : callable
        Its nonzeros at a :class:`_LagrangianPoint`, in the order of ``pattern``.
    """

    name: str
    kind: str
    pattern: Pattern
    values: Callable[[_LagrangianPoint], np.ndarray]


class TemplatedDerivatives:
    """Evaluation and bridge-assembled derivatives of an NLP with template blocks.

    The argument table ``U`` (one column of kernel arguments per entry) repeats the same few
    expressions many times (every influence coefficient reads mesh nodes that others read
    too), so it is stored as distinct arguments ``v(x)`` and a selection ``U = P v``. Every
    derivative of the arguments is then taken on ``v`` only.

    Parameters
    ----------
    x, f, g : casadi.SX
        NLP variables, objective and constraints; ``f`` and ``g`` may contain placeholders.
    blocks : list of TemplateBlock
    exact_hessian : bool
        Plan the Hessian too.
    row_groups : sequence of numpy.ndarray, optional
        Groups of constraint rows whose part of ``L_xx`` is differentiated separately
        (:func:`uav_pyomo.solver.jacobian.lagrangian_hessian`); all rows together by default.
    bilinear : BilinearSums, optional
        Bilinear sums of the outer graph.
    row_blocks : sequence of sequence of numpy.ndarray, optional
        Per constraint component, candidate blocks of repeated rows: blocks proven identical
        are differentiated once as row templates in ``(x, b)``
        (:mod:`uav_pyomo.solver.row_templates`), every other row symbolically.
    """

    def __init__(self, x, f, g, blocks, exact_hessian: bool = True, row_groups=None,
                 bilinear: BilinearSums | None = None, row_blocks=None) -> None:
        self.n = x.numel()
        self.m = g.numel()
        self.blocks = blocks
        a = ca.vertcat(*[s for b in blocks for s in b.placeholders])
        self.na = a.numel()
        self.bilinear = bilinear if bilinear is not None and bilinear.n_sums else None
        self.ns = self.bilinear.n_sums if self.bilinear else 0
        # The outer graph's placeholders b = (a, s): kernel entries, then bilinear sums.
        b = ca.vertcat(a, *self.bilinear.symbols) if self.bilinear else a

        v = self._plan_arguments(x, blocks)
        kernel_hessian_keys = self._plan_kernels(blocks, exact_hessian)
        symbolic_g, g_x = self._plan_outer_graph(x, b, f, g, row_blocks or [], exact_hessian)
        self._plan_jacobian()
        self.hessian_pattern = pattern([], [], (self.n, self.n))
        self._hessian_terms: list[tuple[_HessianTerm, Scatter]] = []
        if exact_hessian:
            if row_groups is None:
                row_groups = [np.arange(self.m)]
            self._plan_hessian(x, b, v, f, symbolic_g, g_x, np.concatenate(kernel_hessian_keys),
                               self.row_templates.symbolic_groups(row_groups))
        # the kernel Hessians weighted: reused, not reallocated
        self._weighted_hessians = np.empty(sum(kernel.n_hessian_values for kernel in self._maps))
        self._cache_x = None
        self._values_x = None

    # ------------------------------------------------------------------ planning
    def _plan_arguments(self, x, blocks) -> ca.SX:
        """Number the distinct arguments ``v`` and select every argument slot (``U = P v``);
        return ``v``."""
        slot_arguments = [arg for b in blocks for column in b.arguments for arg in column]
        # slots mostly share their SX objects: by id first (in order of first appearance),
        # then the distinct objects by the (slower) element hash
        objects = {id(argument): argument for argument in slot_arguments}
        distinct: dict[int, int] = {}
        index_of_object: dict[int, int] = {}
        distinct_arguments = []
        for key, argument in objects.items():
            index = distinct.setdefault(argument.element_hash(), len(distinct_arguments))
            if index == len(distinct_arguments):
                distinct_arguments.append(argument)
            index_of_object[key] = index
        self._select = np.fromiter(map(index_of_object.__getitem__, map(id, slot_arguments)),
                                   dtype=np.int64, count=len(slot_arguments))
        self.nu = len(slot_arguments)
        self.nv = len(distinct_arguments)
        v = ca.vertcat(*distinct_arguments) if distinct_arguments else ca.SX(0, 1)
        self._v_fun = evaluator(ca.Function("arguments", [x], [v]))
        v_x = ca.jacobian(v, x)
        self._v_x_pattern = sparsity_pattern(v_x)
        self._v_x_fun = evaluator(ca.Function("arguments_x", [x], [v_x.nz[:]]))
        return v

    def _plan_kernels(self, blocks, exact_hessian: bool) -> list[np.ndarray]:
        """Map every kernel with its gradient (and Hessian) over its entries and plan ``D P``;
        return, per block, the key of each kernel Hessian value in the lower triangle over the
        distinct arguments (empty without the exact Hessian)."""
        # evaluated one at a time, so their sweeps share one workspace
        self._maps: list[_KernelMap] = []
        workspace = SweepWorkspace()
        select = self._select
        d_rows, d_slots, h_keys = [], [], []
        a_offset = u_offset = 0
        for block in blocks:
            kernel = block.kernel
            uk, ck = kernel.sx_in()
            body = kernel(uk, ck)
            gradient = ca.gradient(body, uk)
            outputs = [gradient]
            n_e, n_u = block.n_entries, block.n_arguments
            diagonal_factor = np.zeros(0)
            if exact_hessian:
                # the lower triangle's structural nonzeros as the Jacobian of the gradient:
                # fewer instructions and registers than casadi.hessian (benchmarks/TUNING_solver.md)
                hessian = ca.tril(ca.jacobian(gradient, uk))
                outputs.append(hessian.nz[:])
                lower_r, lower_c = (np.asarray(i, dtype=np.int64)
                                    for i in hessian.sparsity().get_triplet())
                # the entry's H_k = T_k + T_k' with T_k its lower triangle, diagonal halved;
                # mapped, the values come entry after entry (n_h x n_e, column-major). Each
                # value's key in the lower triangle over the distinct arguments (module docstring,
                # item 3: T_k may fall on either side of it once its slots are numbered so).
                diagonal_factor = np.where(lower_r == lower_c, 0.5, 1.0)
                offsets = u_offset + (np.arange(n_e) * n_u)[:, None]
                rows = select[(lower_r[None, :] + offsets).ravel()]
                cols = select[(lower_c[None, :] + offsets).ravel()]
                h_keys.append(np.minimum(rows, cols) * self.nv + np.maximum(rows, cols))
            derivative = ca.Function(f"{kernel.name()}_derivatives", [uk, ck], outputs)
            self._maps.append(_KernelMap(
                values=mapped_evaluator(kernel, n_e, workspace),
                derivatives=mapped_evaluator(derivative, n_e, workspace),
                n_entries=n_e, n_arguments=n_u,
                constants=np.asarray(block.constants).ravel(order="F"),
                diagonal_factor=diagonal_factor))
            d_rows.append(a_offset + np.repeat(np.arange(n_e), n_u))
            d_slots.append(u_offset + np.arange(n_e * n_u))
            a_offset += n_e
            u_offset += n_e * n_u
        self._d_entry = np.concatenate(d_rows)
        # D P: the kernel gradients gathered onto the distinct arguments.
        union = PatternUnion((self.na, self.nv))
        union.add_term(pattern(self._d_entry, select[np.concatenate(d_slots)], (self.na, self.nv)))
        self._dp_pattern, (self._dp_scatter,) = union.finalize()
        return h_keys

    def _plan_outer_graph(self, x, b, f, g, row_blocks, exact_hessian: bool):
        """Compile the outer graph in ``(x, b)``: ``f`` and ``g``, ``grad f`` and the
        constraint Jacobian, repeated row blocks as row templates and the rest symbolically.
        Return the symbolic rows of ``g`` and their ``g_x``."""
        self._fg = evaluator(ca.Function("fg_outer", [x, b], [f, g]))
        f_x, f_b = ca.gradient(f, x), ca.gradient(f, b)
        self._grad_fun = evaluator(ca.Function("grad_outer", [x, b], [f_x, f_b]))
        self.row_templates = RowTemplates(g, ca.vertcat(x, b), row_blocks, exact_hessian)
        symbolic_g = self.row_templates.symbolic_rows(g)
        nb = self.na + self.ns
        g_x, g_b = structured_jacobian(symbolic_g, x), structured_jacobian(symbolic_g, b)
        self._jac_fun = evaluator(ca.Function("jac_outer", [x, b], [g_x.nz[:], g_b.nz[:]]))
        self._g_x = AssembledMatrix(sparsity_pattern(g_x),
                                    *self.row_templates.jacobian_block(0, self.n))
        self._g_b_entries = self.row_templates.jacobian_block(self.n, nb)
        self._g_b = AssembledMatrix(sparsity_pattern(g_b), *self._g_b_entries)
        return symbolic_g, g_x

    def _plan_jacobian(self) -> None:
        """Plan ``B_x = [A_x; S_x]`` with ``A_x = (D P) v_x`` and ``S_x = s_x + s_a A_x``, and
        ``J = g_x + g_b B_x``."""
        self._a_x_plan = plan_product(self._dp_pattern, self._v_x_pattern)
        a_x = self._a_x_plan.result
        b_x = a_x
        if self.bilinear:
            terms = self.bilinear
            self._sa_ax_plan = plan_product(
                pattern(terms.sum_index, terms.placeholder_index, (self.ns, self.na)), a_x)
            union = PatternUnion((self.ns, self.n))
            union.add_term(pattern(terms.sum_index, terms.variable_index, (self.ns, self.n)))
            union.add_term(self._sa_ax_plan.result)
            s_x, self._s_x_scatter = union.finalize()
            b_x = pattern(np.concatenate([a_x.rows, s_x.rows + self.na]),
                          np.concatenate([a_x.cols, s_x.cols]), (self.na + self.ns, self.n))
            self._s_x_nnz = s_x.nnz
        self._b_x_pattern = b_x
        self._gb_bx_plan = plan_product(self._g_b.pattern, b_x)
        union = PatternUnion((self.m, self.n))
        union.add_term(self._g_x.pattern)
        union.add_term(self._gb_bx_plan.result)
        self.jacobian_pattern, self._jac_scatter = union.finalize()

    def _plan_hessian(self, x, b, v, f, g, g_x, kernel_hessian_keys, row_groups) -> None:
        """Compile the outer Lagrangian's derivatives and plan ``H`` as a list of named terms,
        which both the pattern union here and :meth:`hessian_values` walk."""
        sigma = ca.SX.sym("sigma")
        lam = ca.SX.sym("lambda", self.m)
        lagrangian = sigma * f + (ca.dot(lam, g) if self.m else 0)
        l_x, l_b = ca.gradient(lagrangian, x), ca.gradient(lagrangian, b)
        l_xx = lagrangian_hessian(x, sigma, f, lam, g, row_groups, g_x)
        l_xb = structured_jacobian(l_x, b)
        l_bb = structured_jacobian(l_b, b)
        self._lag_fun = evaluator(ca.Function(
            "lagrangian_outer", [x, b, sigma, lam], [l_b, l_xb.nz[:], l_xx.nz[:], l_bb.nz[:]]
        ))
        templates, n, nb = self.row_templates, self.n, self.na + self.ns
        # l_xb holds d2L/dx db: in the lower triangle over (x, b) these sit at (b, x)
        b_rows, x_cols, source = templates.hessian_block(n, nb, 0, n)
        self._l_xb = AssembledMatrix(sparsity_pattern(l_xb), x_cols, b_rows, source)
        self._l_xx = AssembledMatrix(sparsity_pattern(l_xx),
                                     *templates.hessian_block(0, n, 0, n, lower=True))
        self._l_bb = AssembledMatrix(sparsity_pattern(l_bb), *templates.hessian_block(n, nb, n, nb))
        weights = ca.SX.sym("w", self.nv)
        w_v_hessian = ca.tril(ca.hessian(ca.dot(weights, v), x)[0])
        weighted_arguments_xx = evaluator(
            ca.Function("weighted_arguments_xx", [x, weights], [w_v_hessian.nz[:]]))

        b_x, v_x = self._b_x_pattern, self._v_x_pattern
        c_plan = plan_product(self._l_xb.pattern, b_x)
        lbb_bx_plan = plan_product(self._l_bb.pattern, b_x)
        bx_lbb_bx_plan = plan_product(b_x.transpose(), lbb_bx_plan.result)
        # U_x' blockdiag(mu_k T_k) U_x = v_x' Q v_x with Q = P' blockdiag(mu_k T_k) P gathered
        # onto the lower triangle over the distinct arguments
        q_pattern, q_slots = pattern_of_keys(kernel_hessian_keys, (self.nv, self.nv))
        q_vx_plan = plan_product(q_pattern, v_x)
        vx_q_vx_plan = plan_product(v_x.transpose(), q_vx_plan.result)

        def argument_space_term(at: _LagrangianPoint) -> np.ndarray:
            q_values = np.bincount(
                q_slots, weights=self._weighted_kernel_hessians(at.point.kernel_hessians, at.mu),
                minlength=q_pattern.nnz)
            return vx_q_vx_plan(at.point.v_x, q_vx_plan(q_values, at.point.v_x))

        terms = [
            _HessianTerm("L_xx", "lower", self._l_xx.pattern, lambda at: at.l_xx),
            _HessianTerm("C + C'", "plus_transpose", c_plan.result,
                         lambda at: c_plan(at.l_xb, at.point.b_x)),
            _HessianTerm("B_x' L_bb B_x", "symmetric", bx_lbb_bx_plan.result,
                         lambda at: bx_lbb_bx_plan(at.point.b_x,
                                                   lbb_bx_plan(at.l_bb, at.point.b_x))),
            _HessianTerm("Q + Q'", "plus_transpose", vx_q_vx_plan.result, argument_space_term),
            _HessianTerm("d2(w'U)/dx2", "lower", sparsity_pattern(w_v_hessian),
                         lambda at: weighted_arguments_xx(
                             at.x, self._argument_weights(at.point.d, at.mu))[0]),
        ]
        if self.bilinear:
            # sum_q mu_q d2 s_q / dx2 beyond the placeholders' own second derivatives:
            # E + E' with E = sum_t mu_q(t) e_v(t) A_x[p(t), :]
            bilinear, na = self.bilinear, self.na
            e_plan = plan_product(
                pattern(bilinear.variable_index, bilinear.placeholder_index, (self.n, na)),
                self._a_x_plan.result)
            terms.append(_HessianTerm(
                "E + E'", "plus_transpose", e_plan.result,
                lambda at: e_plan(at.l_b[na:][bilinear.sum_index], at.point.a_x)))
        union = PatternUnion((self.n, self.n), lower=True)
        for term in terms:
            union.add_term(term.pattern, term.kind)
        self.hessian_pattern, scatters = union.finalize()
        self._hessian_terms = list(zip(terms, scatters))

    # ------------------------------------------------------------------ evaluation
    def _values(self, x: np.ndarray) -> _Values:
        """Argument slots, placeholder values ``a`` and outer placeholders ``b = (a, s)`` at x
        (cached per point)."""
        if self._values_x is not None and np.array_equal(x, self._values_x):
            return self._values_cache
        slots = self._v_fun(x)[0][self._select] if self.nv else np.zeros(0)
        parts = []
        offset = 0
        for kernel in self._maps:
            parts.append(kernel.values(slots[offset: offset + kernel.n_slots],
                                       kernel.constants)[0])
            offset += kernel.n_slots
        a = np.concatenate(parts)
        b = a
        if self.bilinear:
            terms = self.bilinear
            sums = np.bincount(terms.sum_index,
                               weights=a[terms.placeholder_index] * x[terms.variable_index],
                               minlength=self.ns)
            b = np.concatenate([a, sums])
        self._values_cache = _Values(slots, a, b)
        self._values_x = x.copy()
        return self._values_cache

    def _point(self, x: np.ndarray) -> _Point:
        """Placeholder values, kernel gradients and Hessians, ``v_x`` and ``B_x`` at x (cached)."""
        if self._cache_x is not None and np.array_equal(x, self._cache_x):
            return self._cache
        values = self._values(x)
        gradients, hessians = [], []
        offset = 0
        for kernel in self._maps:
            outputs = kernel.derivatives(values.slots[offset: offset + kernel.n_slots],
                                         kernel.constants)
            # the gradients copied by concatenate below; the Hessians kept in the evaluators'
            # buffers, valid until their next call, which only this method makes
            gradients.append(outputs[0])
            hessians.extend(outputs[1:])
            offset += kernel.n_slots
        d = np.concatenate(gradients)
        dp = np.zeros(self._dp_pattern.nnz)
        self._dp_scatter.add_into(dp, d)
        v_x = self._v_x_fun(x)[0].copy()
        a_x = self._a_x_plan(dp, v_x)
        b_x = a_x
        if self.bilinear:
            terms = self.bilinear
            s_x = np.zeros(self._s_x_nnz)
            self._s_x_scatter[0].add_into(s_x, values.a[terms.placeholder_index])
            self._s_x_scatter[1].add_into(s_x, self._sa_ax_plan(x[terms.variable_index], a_x))
            b_x = np.concatenate([a_x, s_x])
        self._cache = _Point(values.a, values.b, d, hessians, v_x, a_x, b_x)
        self._cache_x = x.copy()
        return self._cache

    def objective_and_constraints(self, x):
        f, g = self._fg(x, self._values(x).b)
        return float(f[0]) if f.size else 0.0, g

    def _argument_weights(self, d, entry_weights):
        """P' D' w: entry weights through the kernel gradients onto the distinct arguments."""
        return np.bincount(self._select, weights=d * entry_weights[self._d_entry],
                           minlength=self.nv)

    def _placeholder_weights(self, x, outer_weights):
        """Total weights of the placeholders ``a``: ``w_a + s_a' w_s`` for outer weights
        ``w = (w_a, w_s)`` (the bilinear sums pass theirs on to the entries they read)."""
        weights = outer_weights[: self.na]
        if not self.bilinear:
            return weights
        terms = self.bilinear
        return weights + np.bincount(
            terms.placeholder_index,
            weights=outer_weights[self.na:][terms.sum_index] * x[terms.variable_index],
            minlength=self.na)

    def objective_gradient(self, x):
        point = self._point(x)
        f_x, f_b = self._grad_fun(x, point.b)
        w = self._argument_weights(point.d, self._placeholder_weights(x, f_b))
        v_x_pattern = self._v_x_pattern
        gradient = f_x + np.bincount(v_x_pattern.cols, weights=point.v_x * w[v_x_pattern.rows],
                                     minlength=self.n)
        if self.bilinear:
            terms = self.bilinear
            gradient += np.bincount(
                terms.variable_index,
                weights=f_b[self.na:][terms.sum_index] * point.a[terms.placeholder_index],
                minlength=self.n)
        return gradient

    def jacobian_values(self, x):
        point = self._point(x)
        g_x, g_b = self._jac_fun(x, point.b)
        templated = self.row_templates.jacobian_values(np.concatenate([x, point.b]))
        g_x, g_b = self._g_x.values(g_x, templated), self._g_b.values(g_b, templated)
        values = np.zeros(self.jacobian_pattern.nnz)
        self._jac_scatter[0].add_into(values, g_x)
        self._jac_scatter[1].add_into(values, self._gb_bx_plan(g_b, point.b_x))
        return values

    def hessian_values(self, x, sigma, lam):
        point = self._point(x)
        l_b, l_xb, l_xx, l_bb = self._lag_fun(x, point.b, sigma, lam)
        y = np.concatenate([x, point.b])
        templated_jacobian = self.row_templates.jacobian_values(y)
        templated_hessian = self.row_templates.hessian_values(y, lam)
        g_rows, b_cols, source = self._g_b_entries
        l_b = l_b + np.bincount(b_cols, weights=templated_jacobian[source] * lam[g_rows],
                                minlength=l_b.size)
        at = _LagrangianPoint(
            x=x, point=point, l_b=l_b,
            l_xb=self._l_xb.values(l_xb, templated_hessian),
            l_xx=self._l_xx.values(l_xx, templated_hessian),
            l_bb=self._l_bb.values(l_bb, templated_hessian),
            mu=self._placeholder_weights(x, l_b))
        values = np.zeros(self.hessian_pattern.nnz)
        for term, scatter in self._hessian_terms:
            scatter.add_into(values, term.values(at))
        return values

    def _weighted_kernel_hessians(self, hessians, mu):
        """The lower-triangle Hessian values of every entry k (``hessians``: one array per
        block) weighted by mu_k and halved on the diagonal (the values of mu_k T_k,
        ``H_k = T_k + T_k'``), in a reused buffer."""
        weighted = self._weighted_hessians
        offset = h_offset = 0
        for kernel, hessian in zip(self._maps, hessians):
            n_e, n_h = kernel.n_entries, kernel.diagonal_factor.size
            block = weighted[h_offset: h_offset + n_e * n_h].reshape(n_e, n_h)
            np.multiply(hessian.reshape(n_e, n_h), mu[offset: offset + n_e, None], out=block)
            block *= kernel.diagonal_factor
            offset += n_e
            h_offset += n_e * n_h
        return weighted
