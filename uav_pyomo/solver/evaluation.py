"""Fast numeric evaluation of CasADi functions from numpy.

- :func:`evaluator`: one call of a CasADi function through zero-copy buffers.
- :func:`mapped_evaluator`: one function over many argument columns, by the column sweep where
  it applies, else by CasADi's map.
- :func:`column_evaluator`: one SX function applied to many argument columns (a template's
  kernel over its entries), run as one numpy operation per instruction over all columns at once.
  CasADi's ``Function.map`` runs its virtual machine once per column instead, several times
  slower over thousands of columns (benchmarks/TUNING_solver.md); the sweep does the same
  correctly rounded IEEE operations in the same order: bitwise equal results.
- :class:`SweepWorkspace`: scratch memory shared by column evaluators that run one at a time.
"""

from __future__ import annotations

from enum import Enum, auto

import casadi as ca
import numpy as np


def evaluator(function: ca.Function, n_out_rows: list[int] | None = None):
    """Return a zero-copy evaluator of a CasADi function on numpy arrays.

    The evaluator copies its arguments (flat, column-major) into preallocated buffers, runs the
    function through ``Function.buffer`` and returns its output buffers (flat, column-major;
    callers copy if they keep the values). ``n_out_rows`` defaults to the outputs' nonzeros.
    """
    buffer, evaluate = function.buffer()
    if n_out_rows is None:
        n_out_rows = [function.nnz_out(i) for i in range(function.n_out())]
    outputs = [np.zeros(rows) for rows in n_out_rows]
    for index, out in enumerate(outputs):
        buffer.set_res(index, memoryview(out))
    n_in = function.n_in()
    inputs = [np.zeros(function.nnz_in(i)) for i in range(n_in)]
    for index, arr in enumerate(inputs):
        buffer.set_arg(index, memoryview(arr))

    def run(*args):
        for arr, arg in zip(inputs, args):
            arr[:] = arg
        evaluate()
        return outputs

    # The buffer does not own the function: keep it (and the buffer) alive with the closure.
    run.keep_alive = (function, buffer, evaluate)

    return run


def _where_nonzero(condition, value, out):
    np.multiply(condition != 0.0, value, out=out)
    out[condition == 0.0] = 0.0  # 0 * inf or 0 * nan is not 0, if_else_zero's result is


def _comparison(compare):
    def run(a, b, out):
        out[:] = compare(a, b)
    return run


def _logical(combine):
    def run(a, b, out):
        out[:] = combine(a != 0.0, b != 0.0)
    return run


def _logical_not(a, out):
    out[:] = a == 0.0


# Only operations IEEE 754 rounds exactly (or that are exact): numpy's and the C library's
# transcendental functions may differ in the last bit, and an NLP solve from a point differing
# in the last bit can take another path. Kernels using other operations stay with CasADi's map.
_BINARY = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax, ca.OP_FMOD: np.fmod, ca.OP_COPYSIGN: np.copysign,
    ca.OP_IF_ELSE_ZERO: _where_nonzero,
    ca.OP_LT: _comparison(np.less), ca.OP_LE: _comparison(np.less_equal),
    ca.OP_EQ: _comparison(np.equal), ca.OP_NE: _comparison(np.not_equal),
    ca.OP_AND: _logical(np.logical_and), ca.OP_OR: _logical(np.logical_or),
}
_UNARY = {
    ca.OP_NEG: np.negative, ca.OP_SQRT: np.sqrt, ca.OP_SQ: np.square, ca.OP_FABS: np.abs,
    ca.OP_SIGN: np.sign, ca.OP_FLOOR: np.floor, ca.OP_CEIL: np.ceil, ca.OP_INV: np.reciprocal,
    ca.OP_NOT: _logical_not,
}


def _twice(a, out):
    np.add(a, a, out=out)


def _assign(a, out):
    out[:] = a


_UNARY[ca.OP_TWICE] = _twice
_UNARY[ca.OP_ASSIGN] = _assign

#: Values of the work array (registers x columns per sweep) of :func:`column_evaluator`: a few
#: tens of megabytes.
WORK_VALUES = 1 << 22


#: Fewest columns for which the column sweep (one numpy call per instruction) beats CasADi's
#: map (a cost per instruction and column): their break-even (benchmarks/TUNING_solver.md).
MIN_SWEEP_COLUMNS = 128


class _Step(Enum):
    """Kinds of the steps of a :func:`column_evaluator` program, one per CasADi instruction.

    A step is ``(kind, first, second, register)``, with ``register`` the work register the
    step writes (``OUTPUT``: reads) and, per kind:

    - ``INPUT``: input index and nonzero copied into the register;
    - ``OUTPUT``: output index and nonzero the register is copied to;
    - ``CONSTANT``: the number, ``None``;
    - ``BINARY``: the numpy operation and its two operand registers;
    - ``UNARY``: the numpy operation and its operand register.
    """

    INPUT = auto()
    OUTPUT = auto()
    CONSTANT = auto()
    BINARY = auto()
    UNARY = auto()


class SweepWorkspace:
    """Scratch memory (registers, staged arguments and results) shared by column evaluators
    that never run at the same time, such as the kernels of one NLP (a fraction of the
    memory of one work array each: benchmarks/TUNING_solver.md).

    Every evaluator reserves its size when it is made; the buffer, of the largest reservation,
    is allocated at the first use, so evaluators made before any of them runs share it (one
    made later and larger gets a buffer of its own, correct but not shared).
    """

    def __init__(self) -> None:
        self._size = 0
        self._buffer = np.empty(0)

    def reserve(self, n_values: int) -> None:
        """Make the buffer hold at least ``n_values`` values."""
        self._size = max(self._size, n_values)

    def buffer(self) -> np.ndarray:
        """The shared buffer, of at least every size reserved so far."""
        if self._buffer.size < self._size:
            self._buffer = np.empty(self._size)
        return self._buffer


def _program(function: ca.Function) -> list[tuple] | None:
    """The steps (:class:`_Step`) of the SX function ``function``, one per instruction, read
    from CasADi's instruction API; ``None`` if an instruction has no exactly rounded numpy
    counterpart."""
    program = []
    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        inputs, outputs = function.instruction_input(k), function.instruction_output(k)
        if op == ca.OP_INPUT:
            program.append((_Step.INPUT, inputs[0], inputs[1], outputs[0]))
        elif op == ca.OP_OUTPUT:
            program.append((_Step.OUTPUT, outputs[0], outputs[1], inputs[0]))
        elif op == ca.OP_CONST:
            program.append((_Step.CONSTANT, function.instruction_constant(k), None, outputs[0]))
        elif op in _BINARY:
            program.append((_Step.BINARY, _BINARY[op], (inputs[0], inputs[1]), outputs[0]))
        elif op in _UNARY:
            program.append((_Step.UNARY, _UNARY[op], inputs[0], outputs[0]))
        else:
            return None
    return program


def column_evaluator(function: ca.Function, n_columns: int,
                     workspace: SweepWorkspace | None = None, work_values: int = WORK_VALUES):
    """Evaluator of ``function`` on ``n_columns`` argument columns at once, or ``None``.

    Same call convention as :func:`evaluator` applied to ``function.map(n_columns)``: every
    argument flat and column-major (input ``i`` is ``nnz_in(i) x n_columns``), every result
    likewise, bitwise equal to CasADi's. ``None`` when the function uses an operation whose
    result is not exactly rounded (transcendental functions, powers) or that this evaluator does
    not implement (calls of other functions); then use CasADi's map. ``workspace``: scratch
    memory shared with other evaluators that never run at the same time (default: its own).
    ``work_values``: the work array's size (registers x columns); ``n_columns`` are swept in
    chunks of ``work_values // registers`` columns (at least 64).
    """
    if not isinstance(function, ca.Function) or not function.is_a("SXFunction"):
        return None
    program = _program(function)
    if program is None:
        return None
    n_registers = function.sz_w()
    in_rows = [function.nnz_in(i) for i in range(function.n_in())]
    out_rows = [function.nnz_out(i) for i in range(function.n_out())]
    chunk = max(64, min(n_columns, work_values // max(n_registers, 1)))
    # registers, and a chunk's arguments and results transposed: every operand a contiguous row
    scratch_rows = [n_registers, *in_rows, *out_rows]
    if workspace is None:
        workspace = SweepWorkspace()
    workspace.reserve(sum(scratch_rows) * chunk)
    results = [np.zeros((n_columns, rows)) for rows in out_rows]
    bound_programs: dict[int, tuple] = {}

    def bind(width):
        """The program as operations and their operands, views of ``width`` columns of the
        workspace (one view per row, shared by the instructions that use it), made once: a
        sweep then costs one call per instruction, no indexing. Also returns the staged
        arguments and results."""
        ends = np.cumsum(scratch_rows) * chunk
        work, *staged = [segment.reshape(rows, chunk)[:, :width] for segment, rows in zip(
            np.split(workspace.buffer()[: ends[-1]], ends[:-1]), scratch_rows)]
        ins, outs = staged[: len(in_rows)], staged[len(in_rows):]
        w, in_views, out_views = list(work), [list(a) for a in ins], [list(r) for r in outs]
        operations, operands = [], []
        for kind, first, second, register in program:
            if kind is _Step.BINARY:
                operations.append(first)
                operands.append((w[second[0]], w[second[1]], w[register]))
            elif kind is _Step.UNARY:
                operations.append(first)
                operands.append((w[second], w[register]))
            elif kind is _Step.INPUT:
                operations.append(np.copyto)
                operands.append((w[register], in_views[first][second]))
            elif kind is _Step.OUTPUT:
                operations.append(np.copyto)
                operands.append((out_views[first][second], w[register]))
            else:
                operations.append(w[register].fill)
                operands.append((first,))
        return operations, operands, ins, outs

    def run(*args):
        # column-major flat arguments are row-major (columns x rows) arrays
        arguments = [np.asarray(arg, dtype=float).reshape(n_columns, rows)
                     for arg, rows in zip(args, in_rows)]
        for start in range(0, n_columns, chunk):
            stop = min(start + chunk, n_columns)
            width = stop - start
            if width not in bound_programs:
                bound_programs[width] = bind(width)
            operations, operands, staged_in, staged_out = bound_programs[width]
            for staged, argument in zip(staged_in, arguments):
                staged[:] = argument[start:stop].T
            for operation, instruction_operands in zip(operations, operands):
                operation(*instruction_operands)
            for staged, result in zip(staged_out, results):
                result[start:stop] = staged.T
        return [result.ravel() for result in results]

    run.keep_alive = function
    return run


def mapped_evaluator(function: ca.Function, n_columns: int,
                     workspace: SweepWorkspace | None = None):
    """``function`` over ``n_columns`` argument columns (call convention of :func:`evaluator`
    on ``function.map(n_columns)``): numpy's column sweep where it applies
    (:func:`column_evaluator`, with ``workspace``) and there are at least
    :data:`MIN_SWEEP_COLUMNS` columns, else CasADi's map."""
    sweep = (column_evaluator(function, n_columns, workspace)
             if n_columns >= MIN_SWEEP_COLUMNS else None)
    return sweep or evaluator(function.map(n_columns))
