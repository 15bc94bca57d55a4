"""Small helpers shared by discipline blocks: option domains and block inputs.

A block input is a documented component indexed by the block's flight conditions. Built alone, a block
declares the input as a ``Var`` (the user or scenario fixes it). Built inside a larger model, the
caller may supply an existing indexed component (a state ``Var`` of a trajectory phase, an atmosphere
``Expression``); the block then declares a named ``Expression`` of the same name equal to it, so no
coupling variables or equations are added and the block never reaches into its neighbour.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from dataclasses import dataclass

import pyomo.environ as pyo


class OutOfDomainError(ValueError):
    """An input outside the range where a model's equations hold.

    Raised by the numpy twins of the blocks (an altitude outside the troposphere, a non-positive
    airspeed) instead of returning numbers the equations do not define. A ``ValueError``, so
    callers that treat bad input alike need not know it; the re-simulation tells it apart to
    reject an integrator's trial step that leaves the domain (see :mod:`uav_pyomo.dae.simulate`).
    """


class DomainError(ValueError):
    """A value outside its documented domain: names the field, the value and what is allowed.

    The configuration's :class:`ConfigError` is one of these with a dotted path as the field, so
    a block option and the configuration value that feeds it fail alike.
    """

    def __init__(self, field_name: str, value: object, allowed: str):
        self.field = field_name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field_name} = {value!r}: {allowed}")


class ConfigError(DomainError):
    """Invalid configuration value: names the field (dotted path), the value and what is allowed.

    Raised by :mod:`uav_pyomo.config` (which exports it) and by the data files the blocks read
    themselves (section polars). Defined here, below every block, so that the configuration can
    take its domains from the blocks it feeds: sections that are block options (the spar
    materials) fail with the block's own domains, re-raised as this with the dotted path.
    """

    def __init__(self, field_path: str, value: object, allowed: str):
        super().__init__(field_path, value, allowed)

    def prefixed(self, prefix: str) -> "ConfigError":
        """The same error with ``prefix.`` in front of the field path."""
        if not prefix:
            return self
        return ConfigError(f"{prefix}.{self.field}", self.value, self.allowed)


@dataclass(frozen=True)
class Domain:
    """Allowed range of a numeric option or configuration value.

    Attributes
    ----------
    low, high : float
        Limits (``-inf`` / ``inf`` for none).
    low_open, high_open : bool
        Exclude the limit itself (strictly positive quantities: ``Domain(0.0, low_open=True)``).
    unit : str
        Unit shown in messages ('' or '-' for dimensionless).
    integer : bool
        Only integers (not booleans) are allowed.
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    unit: str = ""
    integer: bool = False

    def describe(self) -> str:
        """``'allowed range (0, 1] m'``: the text every rejection carries."""
        left = "(" if self.low_open or self.low == -math.inf else "["
        right = ")" if self.high_open or self.high == math.inf else "]"
        unit = f" {self.unit}" if self.unit not in ("", "-") else ""
        return f"allowed range {left}{self.low:g}, {self.high:g}{right}{unit}"

    def contains(self, value: float) -> bool:
        """True when the number ``value`` lies in the domain (NaN never does)."""
        below = value <= self.low if self.low_open else value < self.low
        above = value >= self.high if self.high_open else value > self.high
        return not (math.isnan(value) or below or above)

    def check(self, field_name: str, value) -> None:
        """Raise :class:`DomainError` naming ``field_name`` unless ``value`` is a number in the domain."""
        kind = "an integer" if self.integer else "a number"
        if isinstance(value, bool) or not isinstance(value, numbers.Integral if self.integer else numbers.Real):
            raise DomainError(field_name, value, f"must be {kind}; {self.describe()}")
        if not math.isfinite(value):
            raise DomainError(field_name, value, f"must be finite; {self.describe()}")
        if not self.contains(value):
            raise DomainError(field_name, value, f"out of range; {self.describe()}")


@dataclass(frozen=True)
class Choice:
    """Allowed values of a categorical option (names, flags): exact type and value."""

    allowed: tuple

    def describe(self) -> str:
        """``"allowed values 'a', 'b'"``."""
        return "allowed values " + ", ".join(map(repr, self.allowed))

    def check(self, field_name: str, value) -> None:
        """Raise :class:`DomainError` naming ``field_name`` unless ``value`` is one of the allowed values."""
        if not any(type(value) is type(option) and value == option for option in self.allowed):
            raise DomainError(field_name, value, f"not allowed; {self.describe()}")


FLAG = Choice((True, False))


@dataclass(frozen=True)
class Text:
    """A non-empty string (a name or designation)."""

    def describe(self) -> str:
        """``'a non-empty string'``."""
        return "a non-empty string"

    def check(self, field_name: str, value) -> None:
        """Raise :class:`DomainError` naming ``field_name`` unless ``value`` is a non-empty string."""
        if not isinstance(value, str) or not value:
            raise DomainError(field_name, value, "must be a non-empty string")


TEXT = Text()


def ranged(default=dataclasses.MISSING, *, domain: Domain | Choice | Text, doc: str = "", min_len: int = 1,
           unit: str | None = None):
    """A dataclass field whose value must lie in ``domain`` (checked by :func:`check_domains`).

    A field annotated ``tuple[float, ...]`` holds at least ``min_len`` numbers, each in ``domain``.
    ``unit`` (documentation) defaults to the domain's.
    """
    unit = getattr(domain, "unit", "") if unit is None else unit
    return dataclasses.field(default=default, metadata={"domain": domain, "doc": doc, "min_len": min_len,
                                                        "unit": unit})


def number(unit: str, doc: str, *, default=dataclasses.MISSING, domain: Domain | None = None, gt=None, ge=None,
           lt=None, le=None, min_len: int = 1):
    """A number (or ``tuple[float, ...]``) field with its unit, documentation and allowed range.

    ``domain``: a :class:`Domain` shared with another field (one source for both); otherwise the
    range from gt / ge (lower limit, open / closed) and lt / le (upper limit), at most one a side.
    """
    if domain is None:
        domain = Domain(low=-math.inf if gt is None and ge is None else (gt if gt is not None else ge),
                        high=math.inf if lt is None and le is None else (lt if lt is not None else le),
                        low_open=gt is not None, high_open=lt is not None, unit=unit)
    return ranged(default, domain=domain, doc=doc, min_len=min_len, unit=unit)


def field_domain(cls, name: str) -> Domain | Choice:
    """The :class:`Domain` or :class:`Choice` of field ``name`` of dataclass ``cls`` (declared with :func:`ranged`)."""
    return next(f for f in dataclasses.fields(cls) if f.name == name).metadata["domain"]


def check_domains(options) -> None:
    """Check every field of the dataclass instance ``options`` that carries a domain.

    Fields declared with :func:`ranged` or :func:`number`; a field annotated ``int`` takes
    integers only, one annotated ``float`` is stored as a float, one annotated ``tuple[float,
    ...]`` as a tuple of floats, each checked (``field[i]``). A ``None`` value is accepted where the
    field's default is ``None`` (an option that is off). Raises :class:`DomainError` naming the field.
    """
    hints = typing.get_type_hints(type(options))
    for f in dataclasses.fields(options):
        domain = f.metadata.get("domain")
        value = getattr(options, f.name)
        if domain is None or (value is None and f.default is None):
            continue
        hint = hints[f.name]
        if typing.get_origin(hint) is tuple:
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
                raise DomainError(f.name, value, f"must be a list of numbers; {domain.describe()}")
            if len(value) < f.metadata["min_len"]:
                raise DomainError(f.name, value, f"needs at least {f.metadata['min_len']} values")
            for i, item in enumerate(value):
                domain.check(f"{f.name}[{i}]", item)
            object.__setattr__(options, f.name, tuple(float(item) for item in value))
        elif isinstance(domain, Domain):
            if hint is int and not domain.integer:
                domain = dataclasses.replace(domain, integer=True)
            domain.check(f.name, value)
            if hint is float:
                object.__setattr__(options, f.name, float(value))
        else:
            domain.check(f.name, value)


def require_in_range(field: str, value: float, low: float = -math.inf, high: float = math.inf,
                     *, low_open: bool = False, high_open: bool = False) -> None:
    """Raise :class:`DomainError` naming ``field`` when ``value`` lies outside [low, high].

    ``low_open`` / ``high_open`` exclude the bound itself (for strictly positive quantities).
    """
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise DomainError(field, value, "must be a number") from None
    domain = Domain(low, high, low_open, high_open)
    if not domain.contains(number):
        raise DomainError(field, value, f"out of range; {domain.describe()}")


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
