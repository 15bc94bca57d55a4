"""Small helpers shared by discipline blocks: validated options and block inputs.

A block input is a documented component indexed by the block's flight conditions. Built alone, a block
declares the input as a ``Var`` (the user or scenario fixes it). Built inside a larger model, the
caller may supply an existing indexed component (a state ``Var`` of a trajectory phase, an atmosphere
``Expression``); the block then declares a named ``Expression`` of the same name equal to it, so no
coupling variables or equations are added and the block never reaches into its neighbour.
"""

from __future__ import annotations

import math

import pyomo.environ as pyo


class OutOfDomainError(ValueError):
    """An input outside the range where a model's equations hold.

    Raised by the numpy twins of the blocks (an altitude outside the troposphere, a non-positive
    airspeed) instead of returning numbers the equations do not define. A ``ValueError``, so
    callers that treat bad input alike need not know it; the re-simulation tells it apart to
    reject an integrator's trial step that leaves the domain (see :mod:`uav_pyomo.dae.simulate`).
    """


def require_in_range(field: str, value: float, low: float = -math.inf, high: float = math.inf,
                     *, low_open: bool = False, high_open: bool = False) -> None:
    """Raise ``ValueError`` naming ``field`` when ``value`` lies outside [low, high].

    ``low_open`` / ``high_open`` exclude the bound itself (for strictly positive quantities).
    """
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number, got {value!r}") from None
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if math.isnan(number) or below or above:
        left = "(" if low_open else "["
        right = ")" if high_open else "]"
        raise ValueError(f"{field} = {value!r} is outside the allowed range {left}{low}, {high}{right}")


def entries(component) -> dict:
    """The data objects of an indexed component by index, in one pass (see :func:`current_values`)."""
    return dict(component.items())


def current_values(component) -> dict:
    """Current values of every entry of an indexed component: ``{index: value}``.

    One pass over the component. Indexing a ``Reference`` entry by entry builds a slice per
    lookup (tens of microseconds), which initializations reading thousands of entries multiply.
    """
    return {index: pyo.value(data) for index, data in component.items()}


def require_ordered(low_field: str, low: float, high_field: str, high: float) -> None:
    """Raise ``ValueError`` when a lower limit is not below its upper limit (inverted bounds)."""
    if not float(low) < float(high):
        raise ValueError(f"{low_field} = {low!r} must be smaller than {high_field} = {high!r} "
                         "(inverted or empty bounds)")


def declare_input(block: pyo.Block, name: str, conditions: pyo.Set, source, units, doc: str,
                  initialize: float = 0.0, bounds: tuple | None = None) -> None:
    """Declare block input ``name`` indexed by ``conditions``.

    Parameters
    ----------
    block, name, conditions
        Where to declare it and its index set.
    source : indexed Pyomo component or None
        None declares a Var (value ``initialize``, ``bounds``); otherwise an Expression equal to
        ``source[c]`` for each condition c (``source`` must carry ``units``).
    units : pyomo units
        Units of the input.
    doc : str
        Documentation of the input.
    """
    if source is None:
        component = pyo.Var(conditions, units=units, initialize=initialize, bounds=bounds, doc=doc)
    else:
        component = pyo.Expression(conditions, rule=lambda _, c: source[c], doc=doc)
    block.add_component(name, component)
