"""Stopping IPOPT from outside, cleanly: at the end of an iteration, never inside one.

An exception raised inside one of cyipopt's callbacks (a ``KeyboardInterrupt`` from Ctrl-C, say)
fails that evaluation, and IPOPT treats a failed evaluation as a step to cut back: the iterate
goes on from a corrupted step. A caller that wants to stop a solve instead registers a predicate
with :func:`stop_when`; every solve of :mod:`uav_pyomo.solver` asks it after each iteration and,
when it is true, asks IPOPT to stop (``User_Requested_Stop``: termination condition
``userInterrupt``, the last iterate in ``results.final_point``). :func:`ipopt_running` tells a
signal handler whether IPOPT is running (then it must only set its flag) or not (then it may
raise).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

_stop_predicates: list[Callable[[], bool]] = []
_running_solves = 0


@contextmanager
def stop_when(predicate: Callable[[], bool]) -> Iterator[None]:
    """Within the block, every IPOPT solve stops at the end of an iteration once ``predicate()``
    is true."""
    _stop_predicates.append(predicate)
    try:
        yield
    finally:
        _stop_predicates.remove(predicate)


def stop_requested() -> bool:
    """Whether a registered predicate asks the running solves to stop."""
    return any(predicate() for predicate in _stop_predicates)


@contextmanager
def running_ipopt() -> Iterator[None]:
    """Marks the block as IPOPT running (used by the solve itself)."""
    global _running_solves
    _running_solves += 1
    try:
        yield
    finally:
        _running_solves -= 1


def ipopt_running() -> bool:
    """Whether an IPOPT solve is in progress (its callbacks may be on the stack)."""
    return _running_solves > 0
