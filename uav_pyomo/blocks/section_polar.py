"""Sectional stall limit and lift-dependent profile drag from fitted airfoil polars.

Per entry ``k`` of an index set (typically ``(condition, strip)`` pairs), with sectional lift
coefficient ``cl[k]`` and chord Reynolds number ``Re[k]`` (both dimensionless, block inputs)::

    x[k]      = log10(Re[k]) - log10_reynolds_reference        (O(1) over the fit's Re range)
    cl_max[k] = sum_n a_n x^n                                  (stall: the section's lift maximum)
    cl_min[k] = sum_n b_n x^n                                  (lower end of the attached branch)
    cd[k]     = sum_i sum_j c_ij cl^i x^j                      (profile drag on the attached branch)

    stall_margin[k]:           cl[k] <= cl_max[k] - margin
    negative_stall_margin[k]:  cl[k] >= cl_min[k] + margin     (optional, on by default)

The coefficients come from ``data/airfoils/<airfoil>.toml``, fitted to NeuralFoil by
``python -m uav_pyomo.airfoils.fit_polars`` (its module docstring defines the attached branch and the
fit); ``load_section_polar`` reads and validates them. The fit holds for ``Re`` in the file's
``[reynolds_min, reynolds_max]`` and ``cl`` in ``[cl_min(Re), cl_max(Re)]``, which the two stall
constraints keep; outside it the polynomials extrapolate, so a scenario should keep chords and
airspeeds inside the envelope the file states. Every expression is a polynomial in cl and log10(Re),
smooth everywhere, so IPOPT sees exact derivatives and no switch.

The block declares no variables of its own when the inputs are given (its outputs are named
Expressions and its constraints are O(1) in cl), so it needs no initialization or scaling; the numpy
twins ``section_cl_max_numpy``, ``section_cl_min_numpy`` and ``section_cd_numpy`` give its values for
a scenario's initialization.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import ConfigError, Domain, DomainError

__all__ = ["STALL_MARGIN_DOMAIN", "PolarFitError", "SectionPolarConfig", "load_section_polar", "build_section_polar",
           "section_cl_max_numpy", "section_cl_min_numpy", "section_cd_numpy"]

u = pyo.units

_MAX_POLYNOMIAL_TERMS = 10
#: Lift-coefficient margin a user keeps from cl_max (and cl_min); also the domain of the
#: configuration's ``mission.flight_worthiness.section_stall_cl_margin``.
STALL_MARGIN_DOMAIN = Domain(0.0, 0.5, unit="-")
_THICKNESS_TO_CHORD_DOMAIN = Domain(0.0, 0.5, True, True, unit="-")
_LOG10_REYNOLDS_DOMAIN = Domain(3.0, 8.0, unit="-")


@dataclass(frozen=True)
class PolarFitError:
    """Error of the fits against NeuralFoil on the grid they were fitted to (fit - NeuralFoil).

    Attributes
    ----------
    cl_max_max_abs, cl_min_max_abs : float
        Largest |error| of the stall limits, >= 0.
    profile_drag_max_abs, profile_drag_rms_abs : float
        Largest and RMS |error| of cd on the attached branch, >= 0.
    profile_drag_max_rel, profile_drag_rms_rel : float
        Largest and RMS |error| / cd, >= 0.
    """

    cl_max_max_abs: float
    cl_min_max_abs: float
    profile_drag_max_abs: float
    profile_drag_rms_abs: float
    profile_drag_max_rel: float
    profile_drag_rms_rel: float

    def __post_init__(self):
        for item in fields(self):
            value = getattr(self, item.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ConfigError(item.name, value, "must be a finite number >= 0")


def _check_coefficients(name: str, values) -> tuple[float, ...]:
    try:
        numbers = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ConfigError(name, values, "must be a list of numbers") from None
    if not 1 <= len(numbers) <= _MAX_POLYNOMIAL_TERMS or not all(map(math.isfinite, numbers)):
        raise ConfigError(name, values, f"must hold 1 to {_MAX_POLYNOMIAL_TERMS} finite numbers")
    return numbers


@dataclass(frozen=True)
class SectionPolarConfig:
    """Fitted section polar of one airfoil and the stall margin to keep.

    Attributes
    ----------
    airfoil : str
        Airfoil name (non-empty).
    thickness_to_chord : float
        Maximum thickness / chord of the section, in (0, 0.5) (bounds the spar radius).
    log10_reynolds_reference : float
        ``x = log10(Re) - log10_reynolds_reference``, in [3, 8].
    reynolds_range : (float, float)
        Reynolds numbers the fit covers, 0 < low < high <= 1e8.
    cl_max_coefficients : tuple of float
        cl_max in ascending powers of x (1 to 10 terms).
    cl_min_coefficients : tuple of float
        cl_min in ascending powers of x (1 to 10 terms); cl_min < cl_max over the Re range.
    profile_drag_coefficients : tuple of tuple of float
        ``[i][j]`` multiplies cl^i x^j (rectangular, 1 to 10 rows and columns); cd > 0 on the fit range.
    stall_margin : float
        Lift-coefficient margin kept from cl_max (and cl_min), in [0, 0.5]; default 0.
    enforce_negative_stall : bool
        Declare ``negative_stall_margin`` (cl >= cl_min + margin) too; default True.
    fit_error : PolarFitError or None
        The fit's error against NeuralFoil, as stored with the coefficients.
    """

    airfoil: str
    thickness_to_chord: float
    log10_reynolds_reference: float
    reynolds_range: tuple[float, float]
    cl_max_coefficients: tuple[float, ...]
    cl_min_coefficients: tuple[float, ...]
    profile_drag_coefficients: tuple[tuple[float, ...], ...]
    stall_margin: float = 0.0
    enforce_negative_stall: bool = True
    fit_error: PolarFitError | None = None

    def __post_init__(self):
        if not isinstance(self.airfoil, str) or not self.airfoil:
            raise ConfigError("airfoil", self.airfoil, "must be a non-empty string")
        self._require_in("thickness_to_chord", _THICKNESS_TO_CHORD_DOMAIN)
        self._require_in("log10_reynolds_reference", _LOG10_REYNOLDS_DOMAIN)
        self._require_in("stall_margin", STALL_MARGIN_DOMAIN)
        if not isinstance(self.enforce_negative_stall, bool):
            raise ConfigError("enforce_negative_stall", self.enforce_negative_stall, "must be True or False")
        try:
            low, high = (float(v) for v in self.reynolds_range)
        except (TypeError, ValueError):
            raise ConfigError("reynolds_range", self.reynolds_range, "must be a (low, high) pair") from None
        if not 0.0 < low < high <= 1e8:
            raise ConfigError("reynolds_range", self.reynolds_range, "must satisfy 0 < low < high <= 1e8")
        object.__setattr__(self, "reynolds_range", (low, high))
        object.__setattr__(self, "cl_max_coefficients",
                           _check_coefficients("cl_max_coefficients", self.cl_max_coefficients))
        object.__setattr__(self, "cl_min_coefficients",
                           _check_coefficients("cl_min_coefficients", self.cl_min_coefficients))
        rows = tuple(_check_coefficients(f"profile_drag_coefficients[{i}]", row)
                     for i, row in enumerate(self.profile_drag_coefficients))
        if not 1 <= len(rows) <= _MAX_POLYNOMIAL_TERMS or len({len(row) for row in rows}) != 1:
            raise ConfigError("profile_drag_coefficients", self.profile_drag_coefficients,
                              f"must be a rectangular table of 1 to {_MAX_POLYNOMIAL_TERMS} rows")
        object.__setattr__(self, "profile_drag_coefficients", rows)
        self._check_fit_range()

    def _require_in(self, name: str, domain: Domain) -> None:
        """Raise :class:`ConfigError` naming ``name`` unless its value lies in ``domain``."""
        try:
            domain.check(name, getattr(self, name))
        except DomainError as err:
            raise ConfigError(err.field, err.value, err.allowed) from None

    def _check_fit_range(self) -> None:
        """The limits are ordered and cd is positive on a grid over the fit range."""
        reynolds = np.geomspace(*self.reynolds_range, 21)
        cl_max, cl_min = section_cl_max_numpy(self, reynolds), section_cl_min_numpy(self, reynolds)
        if np.any(cl_min + 2.0 * self.stall_margin >= cl_max):
            worst = int(np.argmin(cl_max - cl_min))
            raise ConfigError("cl_min_coefficients", self.cl_min_coefficients,
                              f"cl_min + 2 stall_margin must stay below cl_max; at Re = {reynolds[worst]:.3g} "
                              f"cl_min = {cl_min[worst]:.3f}, cl_max = {cl_max[worst]:.3f}")
        fraction = np.linspace(0.0, 1.0, 21)[:, None]
        cl = cl_min + fraction * (cl_max - cl_min)
        cd = section_cd_numpy(self, cl, reynolds[None, :])
        if np.any(cd <= 0.0):
            i, j = np.unravel_index(np.argmin(cd), cd.shape)
            raise ConfigError("profile_drag_coefficients", "(table)",
                              f"cd must be > 0 on the fit range; cd = {cd[i, j]:.3g} at cl = "
                              f"{cl[i, j]:.3f}, Re = {reynolds[j]:.3g}")


def load_section_polar(path, *, stall_margin: float = 0.0,
                       enforce_negative_stall: bool = True) -> SectionPolarConfig:
    """Read a section-polar TOML written by ``uav_pyomo.airfoils.fit_polars``.

    Parameters
    ----------
    path : str or Path
        The TOML file (e.g. ``data/airfoils/sd7037.toml``).
    stall_margin, enforce_negative_stall
        See :class:`SectionPolarConfig` (not stored in the file: they belong to the user).

    Raises
    ------
    ConfigError
        A missing or invalid entry, named by its TOML table and key and the file.
    """
    path = Path(path)
    with path.open("rb") as stream:
        document = tomllib.load(stream)
    keys = {  # config field -> (table, key)
        "airfoil": ("airfoil", "name"),
        "thickness_to_chord": ("airfoil", "thickness_to_chord"),
        "log10_reynolds_reference": ("fit", "log10_reynolds_reference"),
        "cl_max_coefficients": ("fit", "cl_max_coefficients"),
        "cl_min_coefficients": ("fit", "cl_min_coefficients"),
        "profile_drag_coefficients": ("fit", "profile_drag_coefficients"),
    }

    def entry(table: str, key: str):
        try:
            return document[table][key]
        except KeyError:
            raise ConfigError(f"{path.name}: {table}.{key}", None, "missing") from None

    values = {name: entry(*where) for name, where in keys.items()}
    values["reynolds_range"] = (entry("fit", "reynolds_min"), entry("fit", "reynolds_max"))
    keys["reynolds_range"] = ("fit", "reynolds_min, reynolds_max")
    keys.update({item.name: ("fit_error", item.name) for item in fields(PolarFitError)})
    try:
        fit_error = PolarFitError(**{item.name: entry("fit_error", item.name)
                                     for item in fields(PolarFitError)})
        return SectionPolarConfig(**values, stall_margin=stall_margin,
                                  enforce_negative_stall=enforce_negative_stall, fit_error=fit_error)
    except ConfigError as error:
        name, bracket, position = error.field.partition("[")
        if name not in keys:  # the caller's stall_margin: its own name is the right one
            raise
        table, key = keys[name]
        raise ConfigError(f"{path.name}: {table}.{key}{bracket}{position}", error.value,
                          error.allowed) from None


def _scaled_log_reynolds(config: SectionPolarConfig, reynolds):
    return np.log10(np.asarray(reynolds, dtype=float)) - config.log10_reynolds_reference


def section_cl_max_numpy(config: SectionPolarConfig, reynolds):
    """Numpy twin of ``cl_max``: the section's stall lift coefficient at chord Reynolds number(s)."""
    return np.polynomial.polynomial.polyval(_scaled_log_reynolds(config, reynolds),
                                            config.cl_max_coefficients)


def section_cl_min_numpy(config: SectionPolarConfig, reynolds):
    """Numpy twin of ``cl_min``: the lower end of the attached branch at chord Reynolds number(s)."""
    return np.polynomial.polynomial.polyval(_scaled_log_reynolds(config, reynolds),
                                            config.cl_min_coefficients)


def section_cd_numpy(config: SectionPolarConfig, cl, reynolds):
    """Numpy twin of ``profile_drag_coefficient`` (cl and Re broadcast against each other)."""
    cl, x = np.broadcast_arrays(np.asarray(cl, dtype=float), _scaled_log_reynolds(config, reynolds))
    return np.polynomial.polynomial.polyval2d(cl, x, np.array(config.profile_drag_coefficients))


def _power_series(coefficients, variable):
    """sum_n c_n v^n as a Pyomo expression (exactly-zero terms, e.g. a symmetric section's odd
    powers of cl, are left out)."""
    return sum(c * variable**n if n else c for n, c in enumerate(coefficients) if c != 0.0)


def _declare_input(block: pyo.Block, name: str, index_set, source, doc: str, initialize: float,
                   bounds: tuple) -> None:
    """A dimensionless input indexed by ``index_set``: a Var when ``source`` is None, else an
    Expression equal to ``source[index]`` (the index set may be multi-dimensional)."""
    if source is None:
        component = pyo.Var(index_set, units=u.dimensionless, initialize=initialize, bounds=bounds,
                            doc=doc)
    else:
        component = pyo.Expression(
            index_set, rule=lambda _, *index: source[index[0] if len(index) == 1 else index], doc=doc)
    block.add_component(name, component)


def build_section_polar(block: pyo.Block, index_set: pyo.Set, config: SectionPolarConfig, *,
                        sectional_cl=None, reynolds_number=None) -> None:
    """Populate ``block`` with the stall limits and profile drag of the section at every index.

    Parameters
    ----------
    block : pyo.Block
        Empty block to populate.
    index_set : pyo.Set
        Where the section is evaluated, typically ``(condition, strip)`` pairs.
    config : SectionPolarConfig
        The fitted polar (``load_section_polar``) and the stall margin.
    sectional_cl : indexed component or None
        Sectional lift coefficient per index (dimensionless; e.g. the VLM's strip cl). None
        declares the input Var ``block.sectional_cl``.
    reynolds_number : indexed component or None
        Chord Reynolds number per index (dimensionless; e.g. Re per metre times the strip chord).
        None declares the input Var ``block.reynolds_number`` (bounded below by 1).

    Outputs (named Expressions, dimensionless)
    -------------------------------------------
    log10_reynolds_offset[k] : x = log10(Re) - log10_reynolds_reference
    cl_max[k], cl_min[k] : stall limits of the section at its Reynolds number
    profile_drag_coefficient[k] : cd(cl, Re)

    Constraints
    -----------
    stall_margin[k] : cl <= cl_max - margin
    negative_stall_margin[k] : cl >= cl_min + margin (when ``config.enforce_negative_stall``)
    """
    if not isinstance(config, SectionPolarConfig):
        raise TypeError(f"expected a SectionPolarConfig, got {type(config).__name__}")
    _declare_input(block, "sectional_cl", index_set, sectional_cl,
                   "Sectional lift coefficient (dimensionless)", initialize=0.5, bounds=(None, None))
    _declare_input(block, "reynolds_number", index_set, reynolds_number,
                   "Chord Reynolds number (dimensionless)",
                   initialize=10.0**config.log10_reynolds_reference, bounds=(1.0, None))
    block.log10_reynolds_offset = pyo.Expression(
        index_set,
        rule=lambda b, *k: pyo.log10(b.reynolds_number[k]) - config.log10_reynolds_reference,
        doc="Scaled Reynolds number x = log10(Re) - log10_reynolds_reference")
    block.cl_max = pyo.Expression(
        index_set, rule=lambda b, *k: _power_series(config.cl_max_coefficients, b.log10_reynolds_offset[k]),
        doc=f"Stall lift coefficient of the {config.airfoil} section at its Reynolds number")
    block.cl_min = pyo.Expression(
        index_set, rule=lambda b, *k: _power_series(config.cl_min_coefficients, b.log10_reynolds_offset[k]),
        doc=f"Lower end of the attached branch of the {config.airfoil} section")

    def profile_drag(b, *k):
        x = b.log10_reynolds_offset[k]
        return sum((b.sectional_cl[k] ** i if i else 1.0) * _power_series(row, x)
                   for i, row in enumerate(config.profile_drag_coefficients) if any(row))

    block.profile_drag_coefficient = pyo.Expression(
        index_set, rule=profile_drag,
        doc=f"Profile drag coefficient cd(cl, Re) of the {config.airfoil} section (attached flow)")
    margin = config.stall_margin
    block.stall_margin = pyo.Constraint(
        index_set, rule=lambda b, *k: b.sectional_cl[k] <= b.cl_max[k] - margin,
        doc=f"Sectional stall: cl <= cl_max(Re) - {margin:g}")
    if config.enforce_negative_stall:
        block.negative_stall_margin = pyo.Constraint(
            index_set, rule=lambda b, *k: b.sectional_cl[k] >= b.cl_min[k] + margin,
            doc=f"Negative stall (end of the attached branch): cl >= cl_min(Re) + {margin:g}")
