"""Flight-worthiness of a scenario's solution (issue 18): the values ``summary.json`` reports and
the per-node and per-strip columns of ``trajectory.csv`` and ``spanwise.csv``.

:func:`flight_worthiness` returns exactly the keys of the issue:

``stall_speed_m_per_s``
    1 g stall speed at the phase start: ``V_s = V_start sqrt(max_j cl_j / cl_max_j(Re_j))`` over
    the strips of wing and tail (negative cl against cl_min), from the VLM's sectional cl at the
    start's lift and the section polars; cl scales with 1 / V^2 at fixed lift, with the spanwise
    shape and the Reynolds numbers of cl_max held (slightly optimistic: at V_s the Reynolds
    numbers are lower, and so is cl_max).
``launch_airspeed_over_stall_speed``
    ``V_start / V_s`` (>= ``launch_stall_speed_factor`` of the data).
``min_static_margin_percent_mac``
    Smallest ``(x_np - x_cg) / MAC`` (percent) over every flown node and the sizing condition,
    from the numpy twin of the aircraft (:class:`~uav_pyomo.scenarios.airframe.AirframeTwin`,
    elastic) at alpha and alpha + the data's step, the NLP's constraint holds at the start and
    sizing conditions (:mod:`uav_pyomo.scenarios.airframe`).
``min_trim_margin_deg``
    Smallest distance of a tail incidence from its design limits over the flown conditions.
``max_cl_over_cl_max``
    Largest ``cl / cl_max(Re)`` (``cl / cl_min(Re)`` for negative cl) over every strip of wing and
    tail and every flown condition (nodes, start, sizing).
``min_load_factor``, ``max_load_factor``
    L / W over the phase's aircraft points (nodes and start; not the sizing manoeuvre).
``min_altitude_m``
    Lowest altitude of the path (every time point).
``endpoint_rate_residual``
    Largest of ``|dV/dt| / g`` and ``|dgamma/dt|`` (1/s) at both phase ends.

:func:`node_table` gives per flown condition ``static_margin_percent_mac``, ``trim_margin_deg``
and ``max_cl_over_cl_max``; :func:`strip_table` per condition, surface and strip
``sectional_cl``, ``reynolds_number``, ``cl_max``, ``cl_min``, ``cl_over_cl_max`` and
``profile_drag_coefficient``. :func:`check_limits` lists the violated limits of the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyomo.environ as pyo

from uav_pyomo.blocks.section_polar import section_cd_numpy, section_cl_max_numpy, section_cl_min_numpy
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.scenarios.airframe import SIZING, AirframeTwin
from uav_pyomo.solver import ReverseTape

KEYS = ("stall_speed_m_per_s", "launch_airspeed_over_stall_speed", "min_static_margin_percent_mac",
        "min_trim_margin_deg", "max_cl_over_cl_max", "min_load_factor", "max_load_factor",
        "min_altitude_m", "endpoint_rate_residual")


def _cl_ratio(cl, cl_max, cl_min):
    """cl / cl_max for positive cl, cl / cl_min for negative: the fraction of the stall limit used."""
    cl = np.asarray(cl, dtype=float)
    return np.where(cl >= 0.0, cl / cl_max, cl / cl_min)


def strip_table(scenario) -> pd.DataFrame:
    """Per flown condition, surface and strip: sectional cl, Reynolds number, the section's
    cl_max and cl_min there, cl over its stall limit and the profile drag coefficient."""
    airframe = scenario.airframe
    b = airframe.block
    vlm = b.aero.vlm
    # one tape for all strips: Pyomo's value() would walk the geometry Expressions every strip's
    # cl and Reynolds number share again for each of them
    tape = ReverseTape([])
    rows = []
    for name in airframe.surfaces:
        polar = airframe.section_polars[name]
        strips = list(vlm.surface[name].strips)
        reynolds_of = b.component(f"{name}_strip_reynolds")
        for c in airframe.flown_conditions:
            cl = np.array([tape.value(vlm.surface[name].sectional_cl[c, j]) for j in strips])
            reynolds = np.array([tape.value(reynolds_of[c, j]) for j in strips])
            cl_max, cl_min = section_cl_max_numpy(polar, reynolds), section_cl_min_numpy(polar, reynolds)
            cd = section_cd_numpy(polar, cl, reynolds)
            ratio = _cl_ratio(cl, cl_max, cl_min)
            for j, values in enumerate(zip(cl, reynolds, cl_max, cl_min, ratio, cd)):
                rows.append(dict(zip(("node", "surface", "strip", "sectional_cl", "reynolds_number", "cl_max",
                                      "cl_min", "cl_over_cl_max", "profile_drag_coefficient"),
                                     (c, name, strips[j]) + tuple(float(v) for v in values))))
    return pd.DataFrame(rows)


def _twin_static_margin(twin: AirframeTwin, altitude, airspeed, alpha, incidence, step) -> float:
    first = twin.solve(altitude, airspeed, alpha, incidence)
    second = twin.solve(altitude, airspeed, alpha + step, incidence)
    return -(second["pitching_moment"] - first["pitching_moment"]) / (
        first["mac"] * (second["lift"] - first["lift"]))


def node_static_margins(scenario) -> dict:
    """(x_np - x_cg) / MAC at every flown condition from the numpy twin (elastic aircraft) by the
    same alpha step as the NLP's twins; NaN for a wing-only aircraft (no pitch model)."""
    airframe = scenario.airframe
    if not airframe.options.tail:
        return {c: math.nan for c in airframe.flown_conditions}
    b = airframe.block
    vlm = b.aero.vlm
    step = math.radians(scenario.config.mission.flight_worthiness.static_margin_alpha_step_deg)
    twin = AirframeTwin(airframe)
    out = {}
    for c in airframe.flown_conditions:
        if c == SIZING:
            altitude = float(airframe.sizing_altitude_m)
        else:
            phase, n = airframe.conditions[c]
            altitude = pyo.value(airframe.phases[phase][0].parent_block().altitude[n])
        out[c] = _twin_static_margin(twin, altitude, pyo.value(vlm.airspeed[c]), pyo.value(vlm.alpha[c]),
                                     pyo.value(b.aero.tail_incidence[c]), step)
    return out


def node_table(scenario, strips: pd.DataFrame | None = None, margins: dict | None = None) -> pd.DataFrame:
    """Per flown condition: static margin (% MAC, numpy twin), trim margin (deg) and the largest
    cl / cl_max over the strips of wing and tail (static and trim margins NaN without a tail)."""
    airframe = scenario.airframe
    b = airframe.block
    strips = strip_table(scenario) if strips is None else strips
    margins = node_static_margins(scenario) if margins is None else margins
    bounds = scenario.config.design_bounds.tail_incidence_deg
    worst = strips.groupby("node")["cl_over_cl_max"].max()
    rows = []
    for c in airframe.flown_conditions:
        incidence = math.degrees(pyo.value(b.aero.tail_incidence[c])) if airframe.options.tail else math.nan
        rows.append({"node": c, "static_margin_percent_mac": 100.0 * margins[c],
                     "trim_margin_deg": min(incidence - bounds.lower, bounds.upper - incidence),
                     "max_cl_over_cl_max": float(worst[c])})
    return pd.DataFrame(rows)


def stall_speed(scenario, strips: pd.DataFrame | None = None) -> float:
    """1 g stall speed (m/s) at the phase start (module docstring)."""
    airframe = scenario.airframe
    strips = strip_table(scenario) if strips is None else strips
    start = airframe.start_conditions[0]
    ratio = strips.loc[strips["node"] == start, "cl_over_cl_max"].max()
    return pyo.value(airframe.block.aero.vlm.airspeed[start]) * math.sqrt(ratio)


def flight_worthiness(scenario, strips: pd.DataFrame | None = None, nodes: pd.DataFrame | None = None) -> dict:
    """The flight-worthiness values of the solution (exactly :data:`KEYS`; module docstring)."""
    airframe = scenario.airframe
    phase = scenario.phase
    b = phase.block
    strips = strip_table(scenario) if strips is None else strips
    nodes = node_table(scenario, strips) if nodes is None else nodes
    start = airframe.start_conditions[0]
    v_stall = stall_speed(scenario, strips)
    weight = pyo.value(airframe.block.flight_weight)
    load = [pyo.value(b.aircraft.lift[n]) / weight for n in b.aircraft_points]
    rates = phase.endpoint_rates()
    residual = max(abs(value) / (STANDARD_GRAVITY_M_PER_S2 if name == "airspeed" else 1.0)
                   for (_, name), value in rates.items() if not math.isnan(value))
    return {
        "stall_speed_m_per_s": v_stall,
        "launch_airspeed_over_stall_speed": pyo.value(airframe.block.aero.vlm.airspeed[start]) / v_stall,
        "min_static_margin_percent_mac": float(nodes["static_margin_percent_mac"].min()),
        "min_trim_margin_deg": float(nodes["trim_margin_deg"].min()),
        "max_cl_over_cl_max": float(strips["cl_over_cl_max"].max()),
        "min_load_factor": float(min(load)),
        "max_load_factor": float(max(load)),
        "min_altitude_m": float(np.nanmin(phase.values("altitude"))),
        "endpoint_rate_residual": float(residual),
    }


def flight_worthiness_tables(scenario) -> tuple[dict, pd.DataFrame, pd.DataFrame]:
    """(:func:`flight_worthiness`, :func:`node_table`, :func:`strip_table`), computed once."""
    strips = strip_table(scenario)
    nodes = node_table(scenario, strips)
    return flight_worthiness(scenario, strips, nodes), nodes, strips


@dataclass(frozen=True)
class FlightWorthinessReport:
    """:func:`flight_worthiness_tables` of one point of a scenario."""

    values: dict
    nodes: pd.DataFrame
    strips: pd.DataFrame


def check_limits(scenario, values: dict, rel: float = 1e-6, rate_tol: float = 1e-6) -> list[str]:
    """The limits of the data that ``values`` (:func:`flight_worthiness`) violate (empty: none).

    ``rel``: relative tolerance on each limit (IPOPT's bound relaxation and tolerance);
    ``rate_tol``: largest endpoint rate residual accepted. The static margin is checked where
    the NLP enforces it (the start and sizing twins) and reported everywhere. A wing-only
    aircraft has neither trim nor static margin to check, an untrimmed one (``trim=False``) no
    trim margin.
    """
    fw = scenario.config.mission.flight_worthiness
    phase_floor = scenario.phase.config.limits.altitude_min_m
    tail = scenario.airframe.options.tail
    checks = [
        ("launch_airspeed_over_stall_speed", values["launch_airspeed_over_stall_speed"]
         >= fw.launch_stall_speed_factor * (1 - rel)),
        # an untrimmed tail (AirframeOptions.trim=False) flies at a fixed incidence: no margin
        ("min_trim_margin_deg", not scenario.airframe.options.trimmed or values["min_trim_margin_deg"] >= fw.tail_incidence_margin_deg - 1e-6),
        ("max_cl_over_cl_max", values["max_cl_over_cl_max"] <= 1.0 + rel),
        ("min_load_factor", values["min_load_factor"] >= fw.load_factor_min * (1 - rel)),
        ("max_load_factor", values["max_load_factor"] <= fw.load_factor_max * (1 + rel)),
        ("min_altitude_m", values["min_altitude_m"] >= phase_floor - 1e-6),
        ("endpoint_rate_residual", values["endpoint_rate_residual"] <= rate_tol),
    ]
    margins = scenario.airframe.static_margins()
    checks.append(("static_margin (start and sizing)",
                   not tail or min(margins.values()) >= fw.static_margin_min_mac - 1e-6))
    return [name for name, ok in checks if not ok]


def span_figure(scenario, strips: pd.DataFrame | None = None, title: str | None = None):
    """cl / cl_max along the span of wing and tail at the most critical condition (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    strips = strip_table(scenario) if strips is None else strips
    critical = strips.loc[strips["cl_over_cl_max"].idxmax(), "node"]
    figure, axis = plt.subplots(figsize=(6, 3.5))
    for name in scenario.airframe.surfaces:
        rows = strips[(strips["node"] == critical) & (strips["surface"] == name)]
        axis.plot(rows["strip"], rows["cl_over_cl_max"], "o-", label=name)
    axis.axhline(1.0, color="k", lw=0.8, ls="--")
    axis.set_xlabel("strip (tip = 0)")
    axis.set_ylabel("cl / cl_max(Re)")
    axis.set_title(f"sectional cl over its stall limit at {critical}")
    if title:
        figure.suptitle(title)
    axis.legend()
    figure.tight_layout()
    return figure


def altitude_figure(scenario, title: str | None = None):
    """Altitude against distance, with the path's altitude floor (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    phase = scenario.phase
    figure, axis = plt.subplots(figsize=(6, 3.5))
    axis.plot(phase.values("distance"), phase.values("altitude"), ".-")
    axis.axhline(scenario.phase.config.limits.altitude_min_m, color="k", lw=0.8, ls="--")
    axis.set_xlabel("distance (m)")
    axis.set_ylabel("altitude (m)")
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return figure
