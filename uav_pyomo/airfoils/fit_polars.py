"""Fit smooth section polars to NeuralFoil, for use inside the NLP with exact derivatives.

Usage::

    python -m uav_pyomo.airfoils.fit_polars --airfoil sd7037 --out data/airfoils/sd7037.toml

The airfoil is a name that AeroSandbox resolves (the UIUC coordinate database it ships, or a
NACA 4-digit designation) or a Selig-format coordinate file (``--coordinates``). NeuralFoil
(PyPI ``neuralfoil``, the optional ``airfoils`` extra) evaluates cl, cd and cm on a grid of angle of
attack and Reynolds number spanning the aircraft's Reynolds-number envelope; the tool imports it only
when it runs.

Fitted forms, with ``x = log10(Re) - log10_reynolds_reference`` (O(1) over the envelope)::

    cl_max(Re)     = sum_k a_k x^k                 (stall: the lift maximum)
    cl_min(Re)     = sum_k b_k x^k                 (lower end of the attached branch)
    cd(cl, Re)     = sum_i sum_j c_ij cl^i x^j     (profile drag on the attached branch)

plus zero-lift angle, lift-curve slope and the quarter-chord moment at zero lift, each a quadratic in
``x``, fitted on the middle half of the attached branch (the VLM sees a flat mean surface: these are
what camber adds). Polynomials are smooth everywhere, so the NLP sees no table or switch.

The attached branch at each Reynolds number runs from the drag minimum up the lift curve to the lift
maximum (``cl_max``) and down the lift curve to the lift minimum. A thin cambered section separates
gradually from the lower-surface leading edge at negative angles, so its lift minimum comes long
after the drag has risen; there the branch ends where cd first exceeds ``negative_drag_rise_factor``
times the minimum drag. A symmetric section keeps the lift minimum, so its limits mirror each other.
The drag fit covers the whole branch, the drag rise approaching the lift maximum included, by least
squares on the relative error; the errors are reported over the whole branch and over the working
band ``cl_min + b <= cl <= cl_max - b`` (``b = working_band_inside_limits``), where the optimizer
flies with a stall margin.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.block_tools import require_in_range, require_ordered

__all__ = ["ReynoldsEnvelope", "FitOptions", "PolarSweep", "SectionPolarFit", "AirfoilGeometry",
           "round_outward", "load_airfoil", "airfoil_geometry", "evaluate_neuralfoil", "sweep_polars",
           "attached_branch", "drag_polynomial", "fit_section_polar", "write_fit_toml",
           "write_samples", "main"]

NEURALFOIL_MODEL_SIZES = ("xxsmall", "xsmall", "small", "medium", "large", "xlarge", "xxlarge",
                          "xxxlarge")
# Below this maximum camber (fraction of chord) a section is treated as symmetric.
_SYMMETRIC_CAMBER_TOLERANCE = 1e-3
_SPAR_CHORD_FRACTION = 0.30


def _require_interval(field_name: str, interval, low: float, high: float) -> None:
    if len(interval) != 2:
        raise ValueError(f"{field_name} = {interval!r} must be a (low, high) pair")
    require_in_range(f"{field_name}[0]", interval[0], low, high)
    require_in_range(f"{field_name}[1]", interval[1], low, high)
    require_ordered(f"{field_name}[0]", interval[0], f"{field_name}[1]", interval[1])


@dataclass(frozen=True)
class ReynoldsEnvelope:
    """Flight envelope whose chord Reynolds numbers the fit must cover.

    Attributes
    ----------
    chord_m : (float, float)
        Smallest and largest strip chord (m), in [0.001, 5].
    airspeed_m_per_s : (float, float)
        Slowest and fastest true airspeed (m/s), in [0.1, 100].
    altitude_m : (float, float)
        Lowest and highest altitude (m), ISA troposphere [-500, 11000].
    """

    chord_m: tuple[float, float] = (0.1, 0.4)
    airspeed_m_per_s: tuple[float, float] = (8.0, 30.0)
    altitude_m: tuple[float, float] = (0.0, 3000.0)

    def __post_init__(self):
        _require_interval("chord_m", self.chord_m, 1e-3, 5.0)
        _require_interval("airspeed_m_per_s", self.airspeed_m_per_s, 0.1, 100.0)
        _require_interval("altitude_m", self.altitude_m, -500.0, 11000.0)

    def reynolds_range(self) -> tuple[float, float]:
        """Smallest and largest chord Reynolds number ``V c / nu`` (ISA kinematic viscosity, which
        grows monotonically with altitude in the troposphere, so the altitude limits bound it)."""
        atmosphere = isa_troposphere(np.array(self.altitude_m, dtype=float))
        kinematic_viscosity = atmosphere.dynamic_viscosity_Pa_s / atmosphere.density_kg_m3
        lowest = self.chord_m[0] * self.airspeed_m_per_s[0] / kinematic_viscosity.max()
        highest = self.chord_m[1] * self.airspeed_m_per_s[1] / kinematic_viscosity.min()
        return float(lowest), float(highest)


def round_outward(low: float, high: float) -> tuple[float, float]:
    """``low`` rounded down and ``high`` rounded up to one significant digit."""
    low_scale = 10.0 ** math.floor(math.log10(low))
    high_scale = 10.0 ** math.floor(math.log10(high))
    return math.floor(low / low_scale) * low_scale, math.ceil(high / high_scale) * high_scale


@dataclass(frozen=True)
class FitOptions:
    """How the NeuralFoil grid is laid out and what the fits look like.

    Attributes
    ----------
    n_crit : float
        e^N transition criterion, in (0, 20]; 9 is the usual clean wind tunnel / still air.
    model_size : str
        NeuralFoil network, one of ``NEURALFOIL_MODEL_SIZES``.
    alpha_range_deg : (float, float)
        Angle-of-attack sweep (deg), within [-30, 30]; must bracket both ends of the attached branch.
    alpha_step_deg : float
        Sweep step (deg), in (0, 2].
    reynolds_count : int
        Log-spaced Reynolds numbers over the envelope, in [5, 200].
    log10_reynolds_reference : float
        Centre of the scaled variable ``x = log10(Re) - reference``, in [3, 8].
    cl_max_degree : int
        Polynomial degree in x of cl_max and cl_min, in [1, 4].
    drag_cl_degree : int
        Degree in cl of the drag polynomial, in [2, 8].
    drag_log_reynolds_degree : int
        Degree in x of the drag polynomial, in [0, 4].
    negative_drag_rise_factor : float
        A cambered section's attached branch ends at negative lift where cd exceeds this multiple of
        the minimum cd, in (1, 20].
    working_band_inside_limits : float
        The working band for the reported errors ends this far inside cl_min and cl_max, in [0, 0.5].
    """

    n_crit: float = 9.0
    model_size: str = "xxxlarge"
    alpha_range_deg: tuple[float, float] = (-16.0, 22.0)
    alpha_step_deg: float = 0.25
    reynolds_count: int = 25
    log10_reynolds_reference: float = 5.5
    cl_max_degree: int = 3
    drag_cl_degree: int = 6
    drag_log_reynolds_degree: int = 3
    negative_drag_rise_factor: float = 3.0
    working_band_inside_limits: float = 0.1

    def __post_init__(self):
        require_in_range("n_crit", self.n_crit, 0.0, 20.0, low_open=True)
        if self.model_size not in NEURALFOIL_MODEL_SIZES:
            raise ValueError(f"model_size = {self.model_size!r} must be one of {NEURALFOIL_MODEL_SIZES}")
        _require_interval("alpha_range_deg", self.alpha_range_deg, -30.0, 30.0)
        require_in_range("alpha_step_deg", self.alpha_step_deg, 0.0, 2.0, low_open=True)
        require_in_range("reynolds_count", self.reynolds_count, 5, 200)
        require_in_range("log10_reynolds_reference", self.log10_reynolds_reference, 3.0, 8.0)
        require_in_range("cl_max_degree", self.cl_max_degree, 1, 4)
        require_in_range("drag_cl_degree", self.drag_cl_degree, 2, 8)
        require_in_range("drag_log_reynolds_degree", self.drag_log_reynolds_degree, 0, 4)
        require_in_range("negative_drag_rise_factor", self.negative_drag_rise_factor, 1.0, 20.0,
                         low_open=True)
        require_in_range("working_band_inside_limits", self.working_band_inside_limits, 0.0, 0.5)

    def alpha_grid_deg(self) -> np.ndarray:
        low, high = self.alpha_range_deg
        return np.arange(low, high + 0.5 * self.alpha_step_deg, self.alpha_step_deg)


@dataclass(frozen=True)
class AirfoilGeometry:
    """What the structure and the designer need to know of the section's shape.

    Attributes
    ----------
    name : str
        Airfoil name.
    thickness_to_chord, max_thickness_chord_fraction : float
        Maximum thickness / chord and its chordwise station / chord.
    thickness_to_chord_at_spar : float
        Thickness / chord at 30 % chord, the baseline spar station.
    max_camber_to_chord : float
        Maximum camber / chord (below 0.1 % the section counts as symmetric).
    """

    name: str
    thickness_to_chord: float
    max_thickness_chord_fraction: float
    thickness_to_chord_at_spar: float
    max_camber_to_chord: float

    @property
    def symmetric(self) -> bool:
        return self.max_camber_to_chord < _SYMMETRIC_CAMBER_TOLERANCE


@dataclass(frozen=True)
class PolarSweep:
    """NeuralFoil results on a grid: arrays of shape (len(reynolds), len(alpha_deg))."""

    alpha_deg: np.ndarray
    reynolds: np.ndarray
    cl: np.ndarray
    cd: np.ndarray
    cm: np.ndarray
    confidence: np.ndarray


@dataclass(frozen=True)
class SectionPolarFit:
    """Fitted coefficients and their errors against NeuralFoil.

    Coefficient arrays are in ascending powers of ``x = log10(Re) - log10_reynolds_reference``;
    ``profile_drag[i, j]`` multiplies cl^i x^j. ``errors`` holds max/RMS, absolute/relative errors
    per fitted quantity (see ``write_fit_toml``); ``cl_range`` the extremes of the attached branch.
    """

    log10_reynolds_reference: float
    reynolds_range: tuple[float, float]
    cl_max: np.ndarray
    cl_min: np.ndarray
    profile_drag: np.ndarray
    zero_lift_angle_deg: np.ndarray
    lift_curve_slope_per_rad: np.ndarray
    zero_lift_moment: np.ndarray
    errors: dict
    cl_range: tuple[float, float]


def load_airfoil(name: str, coordinates: Path | None = None):
    """AeroSandbox airfoil from a database name or a coordinate file (imports AeroSandbox)."""
    import aerosandbox as asb

    airfoil = asb.Airfoil(name=name, coordinates=None if coordinates is None else str(coordinates))
    if airfoil.coordinates is None:
        raise ValueError(f"airfoil {name!r}: no coordinates (not in AeroSandbox's database; "
                         "pass --coordinates FILE)")
    return airfoil


def airfoil_geometry(airfoil) -> AirfoilGeometry:
    """Thickness and camber of an AeroSandbox airfoil."""
    stations = np.linspace(0.005, 0.995, 991)
    thickness = np.asarray(airfoil.local_thickness(stations))
    return AirfoilGeometry(
        name=airfoil.name,
        thickness_to_chord=float(thickness.max()),
        max_thickness_chord_fraction=float(stations[thickness.argmax()]),
        thickness_to_chord_at_spar=float(airfoil.local_thickness(_SPAR_CHORD_FRACTION)),
        max_camber_to_chord=float(abs(airfoil.max_camber())),
    )


def evaluate_neuralfoil(airfoil, alpha_deg, reynolds, options: FitOptions) -> dict:
    """NeuralFoil cl, cd, cm and analysis confidence at matching arrays of alpha (deg) and Re."""
    import neuralfoil

    result = neuralfoil.get_aero_from_airfoil(
        airfoil, alpha=np.asarray(alpha_deg, dtype=float), Re=np.asarray(reynolds, dtype=float),
        n_crit=options.n_crit, model_size=options.model_size)
    return {"cl": np.asarray(result["CL"]), "cd": np.asarray(result["CD"]),
            "cm": np.asarray(result["CM"]), "confidence": np.asarray(result["analysis_confidence"])}


def sweep_polars(airfoil, reynolds_range: tuple[float, float], options: FitOptions) -> PolarSweep:
    """NeuralFoil on the full alpha x log-spaced Re grid."""
    alpha = options.alpha_grid_deg()
    reynolds = np.geomspace(*reynolds_range, options.reynolds_count)
    alpha_grid, reynolds_grid = np.meshgrid(alpha, reynolds)
    result = evaluate_neuralfoil(airfoil.to_kulfan_airfoil(), alpha_grid.ravel(),
                                 reynolds_grid.ravel(), options)
    shape = alpha_grid.shape
    return PolarSweep(alpha, reynolds, *(result[k].reshape(shape) for k in ("cl", "cd", "cm", "confidence")))


def _parabola_vertex(values: np.ndarray, k: int) -> float:
    """Extremum of the parabola through values[k-1:k+2] (equal spacing); values[k] at an end."""
    if k == 0 or k == len(values) - 1:
        return float(values[k])
    before, at, after = values[k - 1], values[k], values[k + 1]
    curvature = before - 2.0 * at + after
    if curvature == 0.0:
        return float(at)
    return float(at - 0.125 * (after - before) ** 2 / curvature)


def attached_branch(cl: np.ndarray, cd: np.ndarray, symmetric: bool,
                    negative_drag_rise_factor: float) -> tuple[int, int, float, float]:
    """Attached branch of one polar (alpha ascending): (first index, last index, cl_min, cl_max).

    Raises ``ValueError`` when an end of the branch is the end of the sweep (widen the sweep).
    """
    start = int(np.argmin(cd))
    top = start
    while top + 1 < len(cl) and cl[top + 1] > cl[top]:
        top += 1
    bottom = start
    drag_limit = math.inf if symmetric else negative_drag_rise_factor * cd[start]
    while bottom > 0 and cl[bottom - 1] < cl[bottom] and cd[bottom - 1] <= drag_limit:
        bottom -= 1
    if top == len(cl) - 1 or bottom == 0:
        raise ValueError("the attached branch reaches the end of the alpha sweep; widen alpha_range_deg")
    at_lift_minimum = cl[bottom - 1] >= cl[bottom]
    cl_min = -_parabola_vertex(-cl, bottom) if at_lift_minimum else float(cl[bottom])
    return bottom, top, cl_min, _parabola_vertex(cl, top)


def _error_summary(error: np.ndarray, reference: np.ndarray) -> dict:
    relative = error / reference
    return {"max_abs": float(np.abs(error).max()), "rms_abs": float(np.sqrt(np.mean(error**2))),
            "max_rel": float(np.abs(relative).max()), "rms_rel": float(np.sqrt(np.mean(relative**2)))}


def _polyfit_ascending(x: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    return np.polynomial.polynomial.polyfit(x, y, degree)


def _polyval_ascending(coefficients: np.ndarray, x):
    return np.polynomial.polynomial.polyval(x, coefficients)


def drag_polynomial(coefficients: np.ndarray, cl, x):
    """cd = sum_ij c_ij cl^i x^j (numpy; ``coefficients`` of shape (cl degree + 1, x degree + 1))."""
    return np.polynomial.polynomial.polyval2d(cl, x, coefficients)


def fit_section_polar(sweep: PolarSweep, options: FitOptions, symmetric: bool) -> SectionPolarFit:
    """Fit cl_max, cl_min, cd(cl, Re) and the linear lift and moment of the attached branch."""
    x_per_reynolds = np.log10(sweep.reynolds) - options.log10_reynolds_reference
    cl_max, cl_min, zero_lift_angle, slope, moment = [], [], [], [], []
    points = []  # x, cl, cd, confidence, and cl_min, cl_max at that Re
    for row, x in enumerate(x_per_reynolds):
        cl, cd, cm = sweep.cl[row], sweep.cd[row], sweep.cm[row]
        first, last, low, high = attached_branch(cl, cd, symmetric, options.negative_drag_rise_factor)
        if symmetric:
            low = -high
        cl_min.append(low)
        cl_max.append(high)
        branch = slice(first, last + 1)
        points.extend((x, c, d, q, low, high) for c, d, q in
                      zip(cl[branch], cd[branch], sweep.confidence[row, branch]))
        span = high - low
        middle = (cl[branch] >= low + 0.25 * span) & (cl[branch] <= high - 0.25 * span)
        lift_slope_per_deg, lift_at_zero_alpha = np.polyfit(sweep.alpha_deg[branch][middle],
                                                            cl[branch][middle], 1)
        zero_lift_angle.append(0.0 if symmetric else -lift_at_zero_alpha / lift_slope_per_deg)
        slope.append(lift_slope_per_deg * 180.0 / math.pi)
        moment.append(0.0 if symmetric else np.interp(0.0, cl[branch], cm[branch]))
    cl_max, cl_min = np.array(cl_max), np.array(cl_min)

    x, cl, cd, confidence, cl_min_here, cl_max_here = np.array(points).T
    # A symmetric section's drag is even in cl: its odd terms are left out, so they are exactly zero.
    drag_terms = [(i, j) for i in range(0, options.drag_cl_degree + 1, 2 if symmetric else 1)
                  for j in range(options.drag_log_reynolds_degree + 1)]
    design = np.column_stack([cl**i * x**j for i, j in drag_terms])
    weight = 1.0 / cd  # least squares on the relative error
    solution, *_ = np.linalg.lstsq(design * weight[:, None], cd * weight, rcond=None)
    drag = np.zeros((options.drag_cl_degree + 1, options.drag_log_reynolds_degree + 1))
    for (i, j), value in zip(drag_terms, solution):
        drag[i, j] = value

    cl_max_fit = _polyfit_ascending(x_per_reynolds, cl_max, options.cl_max_degree)
    cl_min_fit = _polyfit_ascending(x_per_reynolds, cl_min, options.cl_max_degree)
    drag_error = drag_polynomial(drag, cl, x) - cd
    band = options.working_band_inside_limits
    working = (cl >= cl_min_here + band) & (cl <= cl_max_here - band)
    errors = {
        "cl_max": _error_summary(_polyval_ascending(cl_max_fit, x_per_reynolds) - cl_max, cl_max),
        "cl_min": _error_summary(_polyval_ascending(cl_min_fit, x_per_reynolds) - cl_min, cl_min),
        "profile_drag": _error_summary(drag_error, cd),
        "profile_drag_working_band": _error_summary(drag_error[working], cd[working]),
        "points": int(len(cd)),
        "working_band_points": int(working.sum()),
        "min_confidence": float(confidence.min()),
        "design_matrix_condition": float(np.linalg.cond(design)),
    }
    return SectionPolarFit(
        log10_reynolds_reference=options.log10_reynolds_reference,
        reynolds_range=(float(sweep.reynolds[0]), float(sweep.reynolds[-1])),
        cl_max=cl_max_fit, cl_min=cl_min_fit, profile_drag=drag,
        zero_lift_angle_deg=_polyfit_ascending(x_per_reynolds, np.array(zero_lift_angle), 2),
        lift_curve_slope_per_rad=_polyfit_ascending(x_per_reynolds, np.array(slope), 2),
        zero_lift_moment=_polyfit_ascending(x_per_reynolds, np.array(moment), 2),
        errors=errors, cl_range=(float(cl_min.min()), float(cl_max.max())))


def _toml_number(value: float) -> str:
    text = f"{float(value):.10g}"
    return text if any(mark in text for mark in ".eEn") else text + ".0"


def _toml_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_list(values) -> str:
    return "[" + ", ".join(_toml_number(v) for v in values) + "]"


def write_fit_toml(path: Path, fit: SectionPolarFit, geometry: AirfoilGeometry, source: str,
                   choice: str, envelope: ReynoldsEnvelope, options: FitOptions, command: str,
                   versions: dict) -> None:
    """Write the fit, its provenance and its errors as TOML (format read by ``load_section_polar``)."""
    computed_low, computed_high = envelope.reynolds_range()
    e = fit.errors
    lines = [
        f"# Section polar of {geometry.name}: smooth fits to NeuralFoil for the NLP (uav_pyomo.blocks.section_polar).",
        "# Generated file; regenerate with the command below (needs the optional extra: pip install -e \".[airfoils]\").",
        f"# command: {command}",
        "# x = log10(Re) - fit.log10_reynolds_reference; coefficient lists are in ascending powers of x;",
        "# profile_drag_coefficients[i][j] multiplies cl^i x^j. Every coefficient is dimensionless.",
        "",
        "[airfoil]",
        f"name = {_toml_string(geometry.name)}",
        f"source = {_toml_string(source)}",
        f"choice = {_toml_string(choice)}",
        f"thickness_to_chord = {_toml_number(geometry.thickness_to_chord)}",
        f"max_thickness_chord_fraction = {_toml_number(geometry.max_thickness_chord_fraction)}",
        f"# Thickness at the baseline spar station, 30 % chord: the spar radius is at most this * chord / 2.",
        f"thickness_to_chord_at_30_percent_chord = {_toml_number(geometry.thickness_to_chord_at_spar)}",
        f"max_camber_to_chord = {_toml_number(geometry.max_camber_to_chord)}",
        f"symmetric = {str(geometry.symmetric).lower()}",
        "",
        "[generation]",
        'tool = "uav_pyomo.airfoils.fit_polars"',
        f"command = {_toml_string(command)}",
        *(f"{package}_version = {_toml_string(version)}" for package, version in versions.items()),
        f"neuralfoil_model_size = {_toml_string(options.model_size)}",
        f"n_crit = {_toml_number(options.n_crit)}",
        f"alpha_range_deg = {_toml_list(options.alpha_range_deg)}",
        f"alpha_step_deg = {_toml_number(options.alpha_step_deg)}",
        f"reynolds_count = {options.reynolds_count}",
        f"negative_drag_rise_factor = {_toml_number(options.negative_drag_rise_factor)}",
        "",
        "[envelope]",
        "# Chord Reynolds numbers V c / nu (ISA) of this envelope; the fit range rounds them outward.",
        f"chord_range_m = {_toml_list(envelope.chord_m)}",
        f"airspeed_range_m_per_s = {_toml_list(envelope.airspeed_m_per_s)}",
        f"altitude_range_m = {_toml_list(envelope.altitude_m)}",
        f"reynolds_computed = {_toml_list((computed_low, computed_high))}",
        "",
        "[fit]",
        f"log10_reynolds_reference = {_toml_number(fit.log10_reynolds_reference)}",
        f"reynolds_min = {_toml_number(fit.reynolds_range[0])}",
        f"reynolds_max = {_toml_number(fit.reynolds_range[1])}",
        "# Extremes of the attached branch over the Re range (the drag fit's cl range).",
        f"cl_range = {_toml_list(fit.cl_range)}",
        f"cl_max_coefficients = {_toml_list(fit.cl_max)}",
        f"cl_min_coefficients = {_toml_list(fit.cl_min)}",
        "profile_drag_coefficients = [",
        *(f"    {_toml_list(row)}," for row in fit.profile_drag),
        "]",
        "# Linear lift and moment on the middle half of the attached branch (angles in deg, slope per rad).",
        f"zero_lift_angle_deg_coefficients = {_toml_list(fit.zero_lift_angle_deg)}",
        f"lift_curve_slope_per_rad_coefficients = {_toml_list(fit.lift_curve_slope_per_rad)}",
        f"quarter_chord_moment_at_zero_lift_coefficients = {_toml_list(fit.zero_lift_moment)}",
        "",
        "[fit_error]",
        "# fit - NeuralFoil on the grid's attached-branch points; rel = (fit - NeuralFoil) / NeuralFoil.",
        f"# The working band is cl_min(Re) + b <= cl <= cl_max(Re) - b, b = {_toml_number(options.working_band_inside_limits)}.",
        f"points = {e['points']}",
        f"working_band_points = {e['working_band_points']}",
        f"min_neuralfoil_confidence = {_toml_number(e['min_confidence'])}",
        f"drag_design_matrix_condition = {_toml_number(e['design_matrix_condition'])}",
    ]
    for group in ("cl_max", "cl_min", "profile_drag", "profile_drag_working_band"):
        lines.extend(f"{group}_{kind} = {_toml_number(value)}" for kind, value in e[group].items())
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def write_samples(path: Path, airfoil, geometry: AirfoilGeometry, reynolds_range, options: FitOptions,
                  count: int, seed: int, command: str) -> None:
    """NeuralFoil points at random (log-uniform) Re and random alpha on the attached branch, as JSON.

    Each Re gets its own sweep (so the points are off the fit grid) to find the branch.
    """
    rng = np.random.default_rng(seed)
    kulfan = airfoil.to_kulfan_airfoil()
    alpha = options.alpha_grid_deg()
    samples = []
    for reynolds in np.exp(rng.uniform(*np.log(reynolds_range), count)):
        sweep = evaluate_neuralfoil(kulfan, alpha, np.full_like(alpha, reynolds), options)
        first, last, _, _ = attached_branch(sweep["cl"], sweep["cd"], geometry.symmetric,
                                            options.negative_drag_rise_factor)
        sample_alpha = rng.uniform(alpha[first], alpha[last])
        point = evaluate_neuralfoil(kulfan, [sample_alpha], [reynolds], options)
        samples.append({"alpha_deg": float(sample_alpha), "reynolds": float(reynolds),
                        "cl": float(point["cl"][0]), "cd": float(point["cd"][0])})
    document = {"airfoil": geometry.name, "command": command, "n_crit": options.n_crit,
                "neuralfoil_model_size": options.model_size, "samples": samples}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1) + "\n")


def _parser() -> argparse.ArgumentParser:
    defaults, envelope = FitOptions(), ReynoldsEnvelope()
    parser = argparse.ArgumentParser(prog="python -m uav_pyomo.airfoils.fit_polars",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--airfoil", required=True, help="airfoil name (AeroSandbox database or NACA 4-digit)")
    parser.add_argument("--coordinates", type=Path, help="Selig-format coordinate file (optional)")
    parser.add_argument("--source", help="text for the TOML's airfoil.source (default: where the coordinates came from)")
    parser.add_argument("--choice", default="", help="why this section was chosen (TOML airfoil.choice)")
    parser.add_argument("--out", type=Path, required=True, help="TOML file to write")
    parser.add_argument("--chord-m", type=float, nargs=2, default=envelope.chord_m)
    parser.add_argument("--airspeed-m-per-s", type=float, nargs=2, default=envelope.airspeed_m_per_s)
    parser.add_argument("--altitude-m", type=float, nargs=2, default=envelope.altitude_m)
    parser.add_argument("--n-crit", type=float, default=defaults.n_crit)
    parser.add_argument("--model-size", default=defaults.model_size, choices=NEURALFOIL_MODEL_SIZES)
    parser.add_argument("--reynolds-count", type=int, default=defaults.reynolds_count)
    parser.add_argument("--cl-max-degree", type=int, default=defaults.cl_max_degree)
    parser.add_argument("--drag-cl-degree", type=int, default=defaults.drag_cl_degree)
    parser.add_argument("--drag-log-reynolds-degree", type=int, default=defaults.drag_log_reynolds_degree)
    parser.add_argument("--samples-out", type=Path, help="also write random NeuralFoil test points (JSON)")
    parser.add_argument("--samples", type=int, default=30, help="number of test points")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the test points")
    return parser


def _coordinate_source(name: str, coordinates: Path | None, aerosandbox_version: str) -> str:
    if coordinates is not None:
        return f"coordinates from {coordinates.name}"
    if re.fullmatch(r"naca\d{4}", name.lower()):
        return f"NACA 4-digit thickness formula, as generated by AeroSandbox {aerosandbox_version}"
    return (f"coordinates of {name} from the UIUC Airfoil Coordinates Database, as shipped with "
            f"AeroSandbox {aerosandbox_version}")


def _command(argv: list[str], drop: tuple[str, ...]) -> str:
    """The command line without the options in ``drop`` (and their values)."""
    kept, skip = [], False
    for word in argv:
        if skip:
            skip = False
            continue
        if word in drop:
            skip = True
            continue
        kept.append(word)
    return shlex.join(["python", "-m", "uav_pyomo.airfoils.fit_polars", *kept])


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    try:
        import neuralfoil  # noqa: F401
    except ImportError:
        print("fit_polars needs NeuralFoil: pip install -e \".[airfoils]\"", file=sys.stderr)
        return 2
    import aerosandbox

    envelope = ReynoldsEnvelope(tuple(args.chord_m), tuple(args.airspeed_m_per_s), tuple(args.altitude_m))
    options = FitOptions(n_crit=args.n_crit, model_size=args.model_size,
                         reynolds_count=args.reynolds_count, cl_max_degree=args.cl_max_degree,
                         drag_cl_degree=args.drag_cl_degree,
                         drag_log_reynolds_degree=args.drag_log_reynolds_degree)
    airfoil = load_airfoil(args.airfoil, args.coordinates)
    geometry = airfoil_geometry(airfoil)
    reynolds_range = round_outward(*envelope.reynolds_range())
    source = args.source or _coordinate_source(args.airfoil, args.coordinates, aerosandbox.__version__)
    versions = {"neuralfoil": neuralfoil.__version__, "aerosandbox": aerosandbox.__version__}
    fit = fit_section_polar(sweep_polars(airfoil, reynolds_range, options), options, geometry.symmetric)
    write_fit_toml(args.out, fit, geometry, source, args.choice, envelope, options,
                   _command(argv, ("--samples-out", "--samples", "--seed")), versions)
    print(f"{args.out}: Re {reynolds_range[0]:.3g}-{reynolds_range[1]:.3g}, cd max rel error "
          f"{fit.errors['profile_drag']['max_rel']:.3f} (working band "
          f"{fit.errors['profile_drag_working_band']['max_rel']:.3f}), cl_max max error "
          f"{fit.errors['cl_max']['max_abs']:.4f}")
    scaled_reynolds = np.linspace(*np.log10(reynolds_range), 200) - options.log10_reynolds_reference
    if np.any(np.diff(_polyval_ascending(fit.cl_max, scaled_reynolds)) <= 0.0):
        print("warning: the fitted cl_max does not increase with Re over the whole range; "
              "try another --cl-max-degree", file=sys.stderr)
    if args.samples_out is not None:
        write_samples(args.samples_out, airfoil, geometry, reynolds_range, options, args.samples,
                      args.seed, _command(argv, ()))
        print(f"{args.samples_out}: {args.samples} NeuralFoil points")
    return 0


if __name__ == "__main__":
    sys.exit(main())
