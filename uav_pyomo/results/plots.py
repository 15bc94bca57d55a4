"""Figures of result tables (matplotlib, no pyplot state: safe in scripts, tests and servers).

Every function takes DataFrames with unit-carrying column names (see
:mod:`uav_pyomo.results.tables`), returns the :class:`matplotlib.figure.Figure` and, given
``path``, also saves it as PNG. Figures are created without ``pyplot``, so nothing accumulates in a
global figure list and no display backend is needed (rendering uses Agg).

Conventions an engineer can rely on: every figure has a title (the caller says which problem,
objective and flight condition it shows), every axis has its units (``[-]`` for dimensionless
quantities), and legends sit outside the axes, below them, so they never hide data. Several runs
are compared by passing a mapping ``{"baseline": df0, "optimum": df1}`` instead of a single
DataFrame; a table labelled ``baseline`` is drawn dashed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from matplotlib.figure import Figure

CONTROL_COLUMNS = ("alpha_deg", "throttle", "tail_incidence_deg")
POWER_COLUMNS = ("battery_power_W", "battery_energy_used_Wh", "state_of_charge")
#: Label of the table drawn dashed when several are compared.
BASELINE = "baseline"
#: Column name endings (units slugs of :func:`uav_pyomo.results.tables.column_name`) -> units
#: shown on an axis, longest first so that ``_m_per_s`` wins over ``_s``.
UNIT_SLUGS = (("_N_per_m", "N/m"), ("_m_per_s", "m/s"), ("_deg", "deg"), ("_Wh", "Wh"),
              ("_kg", "kg"), ("_W", "W"), ("_J", "J"), ("_N", "N"), ("_A", "A"), ("_m", "m"),
              ("_s", "s"))


def _frames(data) -> dict[str, pd.DataFrame]:
    if isinstance(data, pd.DataFrame):
        return {"": data}
    if isinstance(data, Mapping) and all(isinstance(df, pd.DataFrame) for df in data.values()):
        return dict(data)
    raise TypeError("expected a DataFrame or a mapping of labels to DataFrames")


def _require(df: pd.DataFrame, columns: Sequence[str], label: str) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        where = f" of {label!r}" if label else ""
        raise KeyError(f"columns {missing} missing in the table{where}; it has {list(df.columns)}")


def axis_label(column: str) -> str:
    """Axis label of a unit-carrying column: ``airspeed_m_per_s`` -> ``airspeed [m/s]``;
    a column without a units slug is dimensionless: ``throttle`` -> ``throttle [-]``."""
    for slug, units in UNIT_SLUGS:
        if column.endswith(slug):
            return f"{column[: -len(slug)].replace('_', ' ')} [{units}]"
    return f"{column.replace('_', ' ')} [-]"


def _line_style(label: str) -> dict:
    return {"linestyle": "--"} if label == BASELINE else {}


def _new_figure(rows: int, width: float = 7.5, height: float = 2.4) -> Figure:
    # imported here, where a figure is drawn: matplotlib (with the pyplot import Pyomo's
    # deferred-import hook adds to it) takes seconds, and a run needs it only for its figures
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height * rows + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plain_y_axis(ax) -> None:
    """Tick labels without an offset, and a visible range around constant data (a level
    cruise's altitude would otherwise read "1e-10 + 1e2")."""
    if ax.get_yscale() != "linear":
        return
    ax.ticklabel_format(axis="y", useOffset=False)
    values = np.concatenate([np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]
                            or [np.zeros(0)])
    values = values[np.isfinite(values)]
    if values.size and np.ptp(values) <= 1e-9 * max(1.0, np.abs(values).max()):
        centre = float(values.mean())
        half_range = max(0.01 * abs(centre), 0.05)
        ax.set_ylim(centre - half_range, centre + half_range)


def _finish(fig: Figure, title: str, path: str | Path | None) -> Figure:
    """Title the figure, put one legend of all labelled lines below the axes, save if asked."""
    fig.suptitle(title)
    for ax in fig.axes:
        _plain_y_axis(ax)
    handles = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if handles:
        # as many columns as fit the figure's width (about 14 characters per inch)
        fit = int(14 * fig.get_figwidth()) // (max(map(len, handles)) + 6)
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncols=max(1, min(len(handles), fit, 3)), frameon=False)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def series_figure(data, x: str, columns: Sequence[str], title: str,
                  path: str | Path | None = None) -> Figure:
    """One stacked panel per column against ``x``, one line per table (NaN entries skipped)."""
    frames = _frames(data)
    fig = _new_figure(len(columns))
    axes = fig.subplots(len(columns), 1, sharex=True, squeeze=False)[:, 0]
    for label, df in frames.items():
        _require(df, [x, *columns], label)
        for ax, column in zip(axes, columns):
            rows = df[column].notna().to_numpy()
            ax.plot(df[x].to_numpy()[rows], df[column].to_numpy()[rows], marker=".",
                    label=label or None, **_line_style(label))
    for ax, column in zip(axes, columns):
        ax.set_ylabel(axis_label(column))
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(axis_label(x))
    return _finish(fig, title, path)


def trajectory_figure(data, title: str, path: str | Path | None = None) -> Figure:
    """The flight path as a designer draws it: altitude against distance (equal scales would
    flatten a climb, so they are not), and airspeed and flight-path angle against time."""
    frames = _frames(data)
    fig = _new_figure(3)
    path_ax, speed_ax, angle_ax = fig.subplots(3, 1, squeeze=True)
    angle_ax.sharex(speed_ax)
    for label, df in frames.items():
        _require(df, ["distance_m", "altitude_m", "time_s", "airspeed_m_per_s",
                      "flight_path_angle_deg"], label)
        style = {"marker": ".", "label": label or None, **_line_style(label)}
        (line,) = path_ax.plot(df["distance_m"], df["altitude_m"], **style)
        style["color"] = line.get_color()
        speed_ax.plot(df["time_s"], df["airspeed_m_per_s"], **style)
        angle_ax.plot(df["time_s"], df["flight_path_angle_deg"], **style)
    for ax, x, y in ((path_ax, "distance_m", "altitude_m"), (speed_ax, "time_s", "airspeed_m_per_s"),
                     (angle_ax, "time_s", "flight_path_angle_deg")):
        ax.set_xlabel(axis_label(x))
        ax.set_ylabel(axis_label(y))
        ax.grid(True, alpha=0.3)
    return _finish(fig, title, path)


def controls_figure(data, title: str, x: str = "time_s", columns: Sequence[str] = CONTROL_COLUMNS,
                    path: str | Path | None = None) -> Figure:
    """Angle of attack, throttle and tail incidence against time."""
    return series_figure(data, x, columns, title, path)


def power_energy_figure(data, title: str, x: str = "time_s",
                        columns: Sequence[str] = POWER_COLUMNS,
                        path: str | Path | None = None) -> Figure:
    """Battery power, energy used and state of charge against time."""
    return series_figure(data, x, columns, title, path)


def elliptic_distribution(y: np.ndarray, semi_span: float, total: float) -> np.ndarray:
    """Elliptic load l(y) = l0 sqrt(1 - (y/s)^2) on one half wing whose integral over [0, s] is
    ``total``: l0 = 4 total / (pi s)."""
    eta = np.clip(np.abs(np.asarray(y, dtype=float)) / semi_span, 0.0, 1.0)
    return 4.0 * total / (np.pi * semi_span) * np.sqrt(1.0 - eta**2)


def spanwise_figure(df: pd.DataFrame, semi_span: float, title: str,
                    node_labels: Mapping | None = None, y: str = "y_m",
                    value: str = "lift_per_span_N_per_m", width: str = "strip_width_m",
                    node: str = "node", path: str | Path | None = None) -> Figure:
    """Spanwise distribution at chosen nodes against the elliptic one of the same total.

    Parameters
    ----------
    df
        One row per (node, strip): ``y`` the strip centre (either sign), ``value`` the strip's
        load per unit span, ``width`` its spanwise width.
    semi_span
        Half the wing span (m), from the model: the ellipse reaches zero there, beyond the
        outermost strip centre.
    title
        Says problem and objective.
    node_labels : mapping, optional
        Node -> what an engineer reads for it (``"sizing pull-up, n = 3, 25 m/s"``); only these
        nodes are drawn, in this order. Default: every node, labelled by its name.

    The total is the strips' sum of value times width (the half wing's lift, for a lift per
    span); the ellipse has that integral over [0, ``semi_span``].
    """
    if not semi_span > 0:
        raise ValueError(f"semi_span = {semi_span!r}: must be > 0 (half the wing span, m)")
    _require(df, [y, value, width, node], "")
    groups = dict(list(df.groupby(node, sort=False)))
    labels = dict(node_labels) if node_labels is not None else {key: str(key) for key in groups}
    missing = [key for key in labels if key not in groups]
    if missing:
        raise ValueError(f"nodes {missing} are not in column {node!r}")
    fig = _new_figure(1, height=3.6)
    ax = fig.subplots()
    span_plot = semi_span * np.sin(np.linspace(0.0, 0.5 * np.pi, 201))  # dense near the tip
    for key, label in labels.items():
        group = groups[key]
        order = np.argsort(np.abs(group[y].to_numpy()), kind="stable")
        values = group[value].to_numpy()[order]
        total = float(np.sum(values * group[width].to_numpy()[order]))
        (line,) = ax.plot(np.abs(group[y].to_numpy())[order], values, marker="o", label=label)
        ax.plot(span_plot, elliptic_distribution(span_plot, semi_span, total), linestyle="--",
                color=line.get_color())
    # what the two line styles mean, once for all nodes
    ax.plot([], [], color="k", marker="o", label="solid: computed at the strip centres")
    ax.plot([], [], color="k", linestyle="--", label="dashed: elliptic, same total lift")
    ax.axvline(semi_span, color="0.4", linewidth=0.8)
    ax.annotate("wing tip", (semi_span, 0.0), xytext=(-3, 3), textcoords="offset points",
                ha="right", va="bottom", color="0.3")
    ax.set_xlim(0.0, 1.03 * semi_span)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("spanwise position from the root |y| [m]")
    ax.set_ylabel(axis_label(value))
    ax.grid(True, alpha=0.3)
    return _finish(fig, title, path)


def planform_figure(df: pd.DataFrame, title: str, y: str = "y_m",
                    leading_edge: str = "x_leading_edge_m",
                    trailing_edge: str = "x_trailing_edge_m", design: str = "design",
                    surface: str = "surface", path: str | Path | None = None) -> Figure:
    """Planform outlines seen from above, every surface of every design (baseline dashed).

    ``df`` has one row per spanwise station of a surface of a design, ``y`` over the span drawn
    (the full span for both halves). x points aft, so it is drawn downwards (nose up), y to the
    right, equal axis scales.
    """
    _require(df, [y, leading_edge, trailing_edge, design, surface], "")
    fig = _new_figure(1, height=4.2)
    ax = fig.subplots()
    colours = {}
    for (design_name, surface_name), outline in df.groupby([design, surface], sort=False):
        order = np.argsort(outline[y].to_numpy(), kind="stable")
        span = outline[y].to_numpy()[order]
        le = outline[leading_edge].to_numpy()[order]
        te = outline[trailing_edge].to_numpy()[order]
        kwargs = _line_style(design_name)
        if design_name in colours:
            kwargs["color"] = colours[design_name]
        else:
            kwargs["label"] = design_name
        (line,) = ax.plot(np.concatenate([span, span[::-1], span[:1]]),
                          np.concatenate([le, te[::-1], le[:1]]), **kwargs)
        colours.setdefault(design_name, line.get_color())
    ax.invert_yaxis()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(axis_label(y))
    ax.set_ylabel("x, aft of the wing root leading edge [m]")
    ax.grid(True, alpha=0.3)
    return _finish(fig, title, path)


def convergence_figure(history: pd.DataFrame, title: str = "IPOPT convergence",
                       path: str | Path | None = None) -> Figure:
    """IPOPT's objective (top) and its primal and dual infeasibility (bottom, log scale) per
    iteration, from :func:`uav_pyomo.results.tables.history_table` (the objective column is the
    one whose name starts with ``objective``; the rest of its name is its units slug)."""
    objective = [c for c in history.columns if c.startswith("objective")]
    if len(objective) != 1:
        raise KeyError(f"need one objective column, found {objective} in {list(history.columns)}")
    _require(history, ["iteration", "primal_infeasibility", "dual_infeasibility"], "")
    fig = _new_figure(2, height=2.6)
    objective_ax, infeasibility_ax = fig.subplots(2, 1, sharex=True, squeeze=True)
    iteration = history["iteration"].to_numpy()
    objective_ax.plot(iteration, history[objective[0]].to_numpy(dtype=float), marker=".",
                      color="k")
    slug = objective[0].removeprefix("objective").removeprefix("_")
    objective_ax.set_ylabel(f"objective [{slug.replace('_per_', '/').replace('_', ' ') or '-'}]")
    for column in ("primal_infeasibility", "dual_infeasibility"):
        # Zero infeasibility cannot be drawn on a log axis; show it at the smallest positive value.
        values = history[column].to_numpy(dtype=float)
        positive = values[values > 0]
        floor = positive.min() if positive.size else 1e-16
        infeasibility_ax.semilogy(iteration, np.maximum(values, floor), marker=".",
                                  label=f"{column.replace('_', ' ')} (IPOPT's scaled)")
    infeasibility_ax.set_ylabel("infeasibility [scaled, -]")
    infeasibility_ax.set_xlabel("IPOPT iteration [-]")
    for ax in (objective_ax, infeasibility_ax):
        ax.grid(True, which="both", alpha=0.3)
    return _finish(fig, title, path)
