"""Results layer: atomic folders, JSON summary, unit-carrying tables, figures."""

import hashlib
import json
import math
import os

import numpy as np
import pandas as pd
import pyomo
import pyomo.environ as pyo
import pytest
from matplotlib.figure import Figure
from pyomo.common.collections import ComponentMap

from uav_pyomo.results import files, plots
from uav_pyomo.results.files import (
    canonical_json,
    MANIFEST_NAME,
    check_target,
    foreign_entries,
    config_hash,
    package_versions,
    run_summary,
    write_results,
)
from uav_pyomo.results.tables import (
    column_name,
    comparison_table,
    design_table,
    history_table,
    kkt_tables,
    markdown_table,
    time_series_table,
    units_slug,
)
from uav_pyomo.solver import kkt_certificate, solve

u = pyo.units


def content():
    return {
        "trajectory.csv": pd.DataFrame({"time_s": [0.0, 1.0], "altitude_m": [0.0, 2.5]}),
        "summary.json": {"status": "optimal",
                         "objective": {"value": np.float64(1.5), "units": "J"}},
        "notes.md": "# run\n",
        "sub/design.csv": pd.DataFrame({"name": ["span"], "value": [2.0]}),
    }


def siblings(path):
    return sorted(p.name for p in path.parent.iterdir())


# --- files --------------------------------------------------------------------------------------


def test_write_results_creates_every_file(tmp_path):
    out = write_results(tmp_path / "run", content())
    assert out == (tmp_path / "run").absolute()
    assert pd.read_csv(out / "trajectory.csv").equals(content()["trajectory.csv"])
    assert json.loads((out / "summary.json").read_text())["objective"]["value"] == 1.5
    assert (out / "notes.md").read_text() == "# run\n"
    assert list(pd.read_csv(out / "sub" / "design.csv").columns) == ["name", "value"]
    assert siblings(out) == ["run"]  # no staging folder left
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # not left private like a temp folder


def test_existing_folder_is_never_overwritten_without_the_flag(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    with pytest.raises(FileExistsError, match="already exists"):
        write_results(out, content())
    assert (out / "keep.txt").read_text() == "old" and siblings(out) == ["run"]
    with pytest.raises(FileExistsError, match="already exists"):
        check_target(out)
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="not a folder"):
        write_results(tmp_path / "file", content(), overwrite=True)


def test_overwrite_replaces_the_tools_own_folder_only(tmp_path):
    out = tmp_path / "run"
    write_results(out, {"stale.csv": pd.DataFrame({"a": [1]}), "sub/old.md": "old"})
    write_results(out, content(), overwrite=True)
    assert not (out / "stale.csv").exists() and (out / "trajectory.csv").exists()
    assert siblings(out) == ["run"]
    (out / "users_file.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="did not write.*users_file.txt"):
        write_results(out, content(), overwrite=True)
    assert (out / "users_file.txt").read_text() == "mine"
    assert foreign_entries(out) == ["users_file.txt"]


class Unwritable:
    """Fails when written, like a disk error in the middle of a results folder."""


def test_failure_mid_write_leaves_nothing(tmp_path):
    broken = dict(content())
    broken["zz_last.json"] = {"value": Unwritable()}  # written after the CSV tables
    with pytest.raises(TypeError, match="Unwritable"):
        write_results(tmp_path / "run", broken)
    assert list(tmp_path.iterdir()) == []


def test_failure_mid_overwrite_keeps_the_old_folder(tmp_path):
    out = tmp_path / "run"
    write_results(out, {"old.txt": "old results"})
    broken = dict(content())
    broken["zz_last.json"] = {"value": Unwritable()}
    with pytest.raises(TypeError):
        write_results(out, broken, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["old.txt", MANIFEST_NAME]
    assert siblings(out) == ["run"]


def test_failed_swap_puts_the_old_folder_back(tmp_path, monkeypatch):
    out = tmp_path / "run"
    write_results(out, {"old.txt": "old results"})
    real_replace = os.replace

    def replace(src, dst):
        if str(dst) == str(out) and ".partial-" in str(src):
            raise OSError("injected failure while moving the new folder into place")
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", replace)
    with pytest.raises(OSError, match="injected"):
        write_results(out, content(), overwrite=True)
    assert (out / "old.txt").read_text() == "old results"
    assert siblings(out) == ["run"]


@pytest.mark.parametrize("name, item, message", [
    ("table.csv", {"a": 1}, "DataFrame"),
    ("summary.json", "text", "mapping"),
    ("figure.png", "text", "Figure"),
    ("data.xlsx", "text", "unsupported extension"),
    ("../escape.md", "text", "relative path"),
    ("/abs.md", "text", "relative path"),
])
def test_wrong_content_is_rejected_and_nothing_written(tmp_path, name, item, message):
    with pytest.raises((TypeError, ValueError), match=message):
        write_results(tmp_path / "run", {"ok.md": "fine", name: item})
    assert list(tmp_path.iterdir()) == []


def test_non_default_index_becomes_columns(tmp_path):
    table = pd.DataFrame({"value": [1.0, 2.0]}, index=pd.Index(["a", "b"], name="residual"))
    out = write_results(tmp_path / "run", {"t.csv": table})
    assert list(pd.read_csv(out / "t.csv").columns) == ["residual", "value"]


def test_json_has_no_nan_and_hash_is_of_canonical_json(tmp_path):
    out = write_results(tmp_path / "run", {"s.json": {"x": math.nan, "y": (1, np.int64(2))}})
    assert json.loads((out / "s.json").read_text()) == {"x": None, "y": [1, 2]}
    a = {"b": [1.0, 2.0], "a": {"z": 1, "y": "text"}}
    b = {"a": {"y": "text", "z": 1}, "b": (1.0, 2.0)}
    assert canonical_json(a) == '{"a":{"y":"text","z":1},"b":[1.0,2.0]}'
    expected = hashlib.sha256(canonical_json(a).encode()).hexdigest()
    assert config_hash(a) == config_hash(b) == expected
    assert config_hash(a) != config_hash({**a, "c": 0})


def test_package_versions_lists_the_solver_stack():
    versions = package_versions()
    for name in ("python", "pyomo", "casadi", "cyipopt", "numpy"):
        assert versions[name] and versions[name] != "not installed"
    assert versions["pyomo"] == pyomo.version.version


# --- a small solved model for the table builders -----------------------------------------------


@pytest.fixture(scope="module")
def solved():
    """min (V - 12 m/s)^2 over an unsorted time set, plus a twist angle pushed to its bound."""
    m = pyo.ConcreteModel()
    m.t = pyo.Set(initialize=[0.0, 0.5, 0.25, 1.0], ordered=True)  # insertion order, not sorted
    m.airspeed = pyo.Var(m.t, initialize=10.0, units=u.m / u.s)
    m.twist = pyo.Var([0, 1], initialize=0.0, bounds=(-0.1, 0.1), units=u.rad)
    m.mass = pyo.Param(m.t, initialize=lambda m, t: 2.0 + t, units=u.kg)
    m.kinetic_energy = pyo.Expression(m.t, rule=lambda m, t: 0.5 * m.mass[t] * m.airspeed[t] ** 2)
    m.span = pyo.Var(initialize=2.0, units=u.m)
    m.span.fix()
    m.cost = pyo.Objective(expr=sum((m.airspeed[t] - 12.0 * u.m / u.s) ** 2 for t in m.t)
                           + (m.twist[0] - 0.3 * u.rad) ** 2 * u.m**2 / u.s**2 / u.rad**2
                           + m.twist[1] ** 2 * u.m**2 / u.s**2 / u.rad**2)
    results = solve(m, options={"tol": 1e-10})
    assert pyo.check_optimal_termination(results)
    return m, results


def test_units_slug_and_column_names():
    assert units_slug("m/s") == "m_per_s"
    assert units_slug("kg/m**3") == "kg_per_m3"
    assert units_slug("m*N") == "m_N"
    assert units_slug("1/s") == "per_s"
    assert units_slug("kg/m/s") == "kg_per_m_per_s"
    assert column_name("airspeed", "m/s") == "airspeed_m_per_s"
    assert column_name("state_of_charge", "") == "state_of_charge"
    assert column_name("state_of_charge", "dimensionless") == "state_of_charge"


def test_design_table_bounds_flags_degrees_and_baseline(solved):
    m, _ = solved
    table = design_table([m.span, m.twist], baseline={"span": 1.6, "twist[0]": 0.05})
    assert list(table.columns) == ["name", "value", "units", "lower", "upper", "at_bound",
                                   "active_bound", "fixed", "baseline", "change_percent"]
    assert list(table["name"]) == ["span", "twist[0]", "twist[1]"]
    span, twist0, twist1 = (table.iloc[i] for i in range(3))
    assert span["units"] == "m" and bool(span["fixed"]) and not bool(span["at_bound"])
    assert span["change_percent"] == pytest.approx(25.0)
    assert twist0["units"] == "deg" and twist0["upper"] == pytest.approx(math.degrees(0.1))
    assert twist0["value"] == pytest.approx(math.degrees(0.1), rel=1e-6)
    assert bool(twist0["at_bound"]) and twist0["active_bound"] == "upper"
    assert twist0["baseline"] == pytest.approx(math.degrees(0.05))
    assert not bool(twist1["at_bound"]) and twist1["active_bound"] == "none"
    assert math.isnan(twist1["baseline"]) and math.isnan(twist1["change_percent"])
    # The same baseline keyed by the variables themselves.
    by_component = design_table([m.span], baseline=ComponentMap([(m.span, 1.6)]))
    assert by_component.loc[0, "baseline"] == 1.6
    # A value just inside the bound range tolerance counts as at the bound, farther does not.
    tight = design_table([m.twist[1]], rel_tol=1e-12)
    assert not bool(tight.loc[0, "at_bound"])


def test_time_series_keeps_index_order_units_and_conversions(solved):
    m, _ = solved
    table = time_series_table(
        {"time": lambda t: t * 20.0 * u.s, "airspeed": m.airspeed, "mass": m.mass,
         "kinetic_energy": m.kinetic_energy, "twist": lambda t: m.twist[0]},
        m.t, index_names=("tau",), to_units={"kinetic_energy": u.kJ})
    assert list(table.columns) == ["tau", "time_s", "airspeed_m_per_s", "mass_kg",
                                   "kinetic_energy_kJ", "twist_deg"]
    assert list(table["tau"]) == [0.0, 0.5, 0.25, 1.0]  # the Set's order, never sorted
    assert list(table["time_s"]) == pytest.approx([0.0, 10.0, 5.0, 20.0])
    assert list(table["mass_kg"]) == pytest.approx([2.0, 2.5, 2.25, 3.0])
    speeds = table["airspeed_m_per_s"].to_numpy()
    assert speeds == pytest.approx(12.0, rel=1e-7)
    assert table["kinetic_energy_kJ"].to_numpy() == pytest.approx(
        0.5 * table["mass_kg"].to_numpy() * speeds**2 / 1000.0, rel=1e-12)
    assert table["twist_deg"].to_numpy() == pytest.approx(math.degrees(0.1), rel=1e-6)


def test_time_series_two_dimensional_index_and_errors(solved):
    m, _ = solved
    keys = [(t, j) for t in m.t for j in (0, 1)]
    table = time_series_table({"twist": lambda key: m.twist[key[1]]}, keys,
                              index_names=("tau", "station"))
    assert list(table.columns) == ["tau", "station", "twist_deg"]
    assert list(zip(table["tau"], table["station"])) == keys
    with pytest.raises(ValueError, match="index_names"):
        time_series_table({"airspeed": m.airspeed}, m.t, index_names=("tau", "station"))
    with pytest.raises(KeyError, match="unknown quantities"):
        time_series_table({"airspeed": m.airspeed}, m.t, to_units={"speed": u.km / u.hr})
    with pytest.raises(ValueError, match="two columns"):
        time_series_table({"airspeed": m.airspeed, "airspeed_m_per": lambda t: 1 * u.s}, m.t)


def test_history_and_kkt_tables(solved):
    m, results = solved
    history = history_table(results, "m**2/s**2")
    assert "objective_m2_per_s2" in history.columns
    assert list(history["iteration"]) == list(range(len(history)))
    assert history["objective_m2_per_s2"].iloc[-1] == pytest.approx(pyo.value(m.cost), rel=1e-9)
    residuals, worst = kkt_tables(kkt_certificate(m, results))
    assert list(residuals.columns) == ["residual", "value"]
    assert {"primal_infeasibility", "stationarity", "complementarity"} <= set(residuals["residual"])
    assert list(worst.columns) == ["kind", "component", "value"]


def test_run_summary_fields(solved):
    m, results = solved
    summary = run_summary(m, results, configuration={"a": 1}, timings={"build": 0.5},
                          kkt=kkt_certificate(m, results), details={"nodes": 4},
                          run_options={"nfe": {"climb": 4}, "start": "polar"})
    assert summary["format_version"] == files.SUMMARY_FORMAT_VERSION == 2
    assert summary["generator"] == "uav-pyomo"
    assert summary["run_options"] == {"nfe": {"climb": 4}, "start": "polar"}
    # Each stage once: this solve converted the model itself, so its conversion is a stage;
    # the solver's total (a sum of its stages) is not.
    timings = summary["timings_s"]
    assert set(timings) == {"build", "solver_conversion", "solver_derivatives", "solver_ipopt",
                            "solver_setup_and_loading"}
    assert timings["solver_ipopt"] == results.timing["ipopt"]
    solver_stages = [seconds for name, seconds in timings.items() if name.startswith("solver_")]
    assert sum(solver_stages) == pytest.approx(results.timing["total"], rel=1e-12)
    assert summary["status"]["optimal"] and summary["status"]["termination_condition"] == "optimal"
    assert summary["status"]["description"] == "optimal" and not summary["status"]["acceptable"]
    assert summary["status"]["final_residuals"] == results.final_residuals
    assert set(results.final_residuals) == {"primal_infeasibility", "dual_infeasibility",
                                            "complementarity"}
    assert summary["objective"] == {"name": "cost", "sense": "minimize",
                                    "value": pyo.value(m.cost), "units": "m**2/s**2"}
    assert summary["configuration_hash"] == config_hash({"a": 1})
    assert summary["timings_s"]["build"] == 0.5 and "solver_ipopt" in summary["timings_s"]
    assert summary["kkt"]["passed"] and summary["details"] == {"nodes": 4}
    assert summary["problem_size"]["variables"] == results.problem.number_of_variables
    json.dumps(files.to_jsonable(summary), allow_nan=False)
    with pytest.raises(ValueError, match=r"run_options \['mesh'\] are None"):
        run_summary(m, results, run_options={"nfe": 4, "mesh": None})
    with pytest.raises(ValueError, match="solver's own stages"):
        run_summary(m, results, timings={"solver_ipopt": 1.0})


def summary_of(value, units="J"):
    return {"status": {"termination_condition": "optimal", "optimal": True, "iterations": 3},
            "objective": {"value": value, "units": units}, "timings_s": {"total": 1.0}}


def test_comparison_table_and_markdown():
    table = comparison_table({"DP": summary_of(12.0), "TP": summary_of(11.0),
                              "DTP": summary_of(10.0)})
    assert list(table.columns) == ["problem", "status", "optimal", "objective_J", "iterations",
                                   "wall_time_s", "difference_to_dtp_percent"]
    assert list(table["difference_to_dtp_percent"]) == pytest.approx([20.0, 10.0, 0.0])
    text = markdown_table(table)
    lines = text.splitlines()
    assert lines[0].startswith("| problem | status |") and lines[1] == "|" + "---|" * 7
    assert lines[2] == "| DP | optimal | True | 12 | 3 | 1 | 20 |"
    assert "difference_to_dtp_percent" not in comparison_table({"DP": summary_of(1.0)}).columns
    with pytest.raises(ValueError, match="objective units"):
        comparison_table({"DP": summary_of(1.0), "DTP": summary_of(1.0, "s")})


# --- plots --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trajectory():
    time = np.linspace(0.0, 60.0, 7)
    return pd.DataFrame({
        "time_s": time, "distance_m": 15.0 * time, "altitude_m": 100.0 * time / 60.0,
        "airspeed_m_per_s": 12.0 + 0.05 * time,
        "flight_path_angle_deg": np.full(7, 5.0), "alpha_deg": np.full(7, 4.0),
        "throttle": np.linspace(0.9, 0.7, 7), "tail_incidence_deg": np.full(7, -1.0),
        "battery_power_W": np.full(7, 150.0), "battery_energy_used_Wh": 150.0 * time / 3600.0,
        "state_of_charge": 1.0 - 0.01 * time / 60.0,
    })


def assert_readable(fig, title):
    """Titled, units on every axis (an x axis shared with the panel below shows neither ticks
    nor label), one legend (if any) below every axes: outside the data."""
    assert fig.get_suptitle() == title
    fig.canvas.draw()
    for ax in fig.axes:
        assert ax.get_legend() is None
        labels = [ax.get_ylabel()]
        if any(tick.get_visible() and tick.get_text() for tick in ax.get_xticklabels()):
            labels.append(ax.get_xlabel())
        for label in labels:
            assert label.endswith("]") and "[" in label, label
    renderer = fig.canvas.get_renderer()
    for legend in fig.legends:
        top = legend.get_window_extent(renderer).y1
        assert all(top <= ax.get_window_extent(renderer).y0 for ax in fig.axes)


@pytest.mark.parametrize("function, columns, first_label", [
    (plots.controls_figure, plots.CONTROL_COLUMNS, "alpha [deg]"),
    (plots.power_energy_figure, plots.POWER_COLUMNS, "battery power [W]"),
])
def test_time_figures_hold_the_data_and_write_png(tmp_path, trajectory, function, columns,
                                                  first_label):
    path = tmp_path / "fig.png"
    fig = function({"baseline": trajectory, "optimum": trajectory.assign(
        altitude_m=trajectory["altitude_m"] * 1.1)}, "DTP: what it shows", path=path)
    assert isinstance(fig, Figure) and path.stat().st_size > 1000
    assert_readable(fig, "DTP: what it shows")
    axes = fig.axes
    assert len(axes) == len(columns)
    for ax, column in zip(axes, columns):
        baseline_line, optimum_line = ax.get_lines()
        assert np.array_equal(baseline_line.get_xdata(), trajectory["time_s"].to_numpy())
        assert np.array_equal(baseline_line.get_ydata(), trajectory[column].to_numpy())
        assert baseline_line.get_linestyle() == "--" and optimum_line.get_linestyle() == "-"
    assert axes[0].get_ylabel() == first_label
    assert axes[1].get_ylabel() in ("throttle [-]", "battery energy used [Wh]")
    assert axes[-1].get_xlabel() == "time [s]"
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["baseline", "optimum"]


def test_trajectory_figure_is_the_flight_path(trajectory):
    fig = plots.trajectory_figure(trajectory, "TP: flight path")
    assert_readable(fig, "TP: flight path")
    path_ax, speed_ax, angle_ax = fig.axes
    assert (path_ax.get_xlabel(), path_ax.get_ylabel()) == ("distance [m]", "altitude [m]")
    assert np.array_equal(path_ax.get_lines()[0].get_xdata(), trajectory["distance_m"].to_numpy())
    assert (speed_ax.get_xlabel(), speed_ax.get_ylabel()) == ("time [s]", "airspeed [m/s]")
    assert angle_ax.get_ylabel() == "flight path angle [deg]"
    assert not fig.legends  # one table: nothing to tell apart


def test_figures_name_missing_columns(trajectory):
    with pytest.raises(KeyError, match="altitude_m"):
        plots.trajectory_figure(trajectory.drop(columns=["altitude_m"]), "title")


def test_spanwise_figure_against_an_ellipse_of_the_same_total(tmp_path):
    semi_span = 1.0
    edges = -np.linspace(0.0, semi_span, 41)  # left half wing, as the mesh convention orders it
    y = 0.5 * (edges[1:] + edges[:-1])
    width = np.abs(np.diff(edges))
    elliptic = plots.elliptic_distribution(y, semi_span, total=20.0)
    # The elliptic load integrates to its total (midpoint rule, 0.3 % short at the tip).
    assert np.sum(elliptic * width) == pytest.approx(20.0, rel=5e-3)
    df = pd.DataFrame({
        "node": np.repeat(["climb_000", "sizing"], y.size), "y_m": np.tile(y, 2),
        "strip_width_m": np.tile(width, 2),
        "lift_per_span_N_per_m": np.concatenate([elliptic, np.full(y.size, 15.0)]),
    })
    path = tmp_path / "span.png"
    labels = {"climb_000": "first node", "sizing": "sizing pull-up, n = 3"}
    fig = plots.spanwise_figure(df, semi_span, "DTP: lift", node_labels=labels, path=path)
    assert path.stat().st_size > 1000
    assert_readable(fig, "DTP: lift")
    computed, ellipse, uniform, ellipse1 = fig.axes[0].get_lines()[:4]
    # The ellipse ends at the tip of the wing, beyond the outermost strip centre.
    assert ellipse.get_xdata()[-1] == pytest.approx(semi_span) and ellipse.get_ydata()[-1] == 0.0
    assert computed.get_xdata().max() < semi_span
    # Node 1 is uniform 15 N/m over 1 m: its ellipse has the same 15 N total.
    assert np.trapezoid(ellipse1.get_ydata(), ellipse1.get_xdata()) == pytest.approx(15.0, rel=1e-3)
    # An elliptic load is its own reference.
    assert np.interp(0.5, ellipse.get_xdata(), ellipse.get_ydata()) == pytest.approx(
        np.interp(0.5, computed.get_xdata(), computed.get_ydata()), rel=5e-3)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[:2] == ["first node", "sizing pull-up, n = 3"]
    with pytest.raises(ValueError, match="not in column"):
        plots.spanwise_figure(df, semi_span, "t", node_labels={"climb_007": "x"})
    with pytest.raises(ValueError, match="semi_span"):
        plots.spanwise_figure(df, 0.0, "t")


def test_planform_and_convergence_figures(tmp_path, solved):
    y = np.array([-1.0, 0.0, 1.0])
    baseline = pd.DataFrame({"y_m": y, "x_leading_edge_m": 0.05 * np.abs(y),
                             "x_trailing_edge_m": 0.3 - 0.1 * np.abs(y)})
    tail = pd.DataFrame({"y_m": 0.3 * y, "x_leading_edge_m": np.full(3, 0.8),
                         "x_trailing_edge_m": np.full(3, 0.95)})
    table = pd.concat([baseline.assign(design="baseline", surface="wing"),
                       tail.assign(design="baseline", surface="tail"),
                       baseline.assign(design="optimum", surface="wing", y_m=0.8 * y),
                       tail.assign(design="optimum", surface="tail")])
    path = tmp_path / "planform.png"
    fig = plots.planform_figure(table, "DTP: planform", path=path)
    assert path.stat().st_size > 1000
    assert_readable(fig, "DTP: planform")
    lines = fig.axes[0].get_lines()
    assert len(lines) == 4  # wing and tail of both designs
    outline = lines[0]
    assert outline.get_xdata()[0] == outline.get_xdata()[-1]  # closed
    assert (min(outline.get_xdata()), max(outline.get_xdata())) == (-1.0, 1.0)  # full span
    assert [line.get_linestyle() for line in lines] == ["--", "--", "-", "-"]
    assert lines[0].get_color() == lines[1].get_color() != lines[2].get_color()
    assert fig.axes[0].yaxis_inverted()
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["baseline", "optimum"]

    m, results = solved
    history = history_table(results, "m**2/s**2")
    path = tmp_path / "convergence.png"
    fig = plots.convergence_figure(history, "toy: convergence", path=path)
    assert path.stat().st_size > 1000
    assert_readable(fig, "toy: convergence")
    objective_ax, infeasibility_ax = fig.axes
    assert objective_ax.get_ylabel() == "objective [m2/s2]"
    assert objective_ax.get_lines()[0].get_ydata()[-1] == pytest.approx(pyo.value(m.cost))
    assert infeasibility_ax.get_yscale() == "log"
    primal = infeasibility_ax.get_lines()[0]
    assert np.array_equal(primal.get_xdata(), history["iteration"].to_numpy())
    assert (primal.get_ydata() > 0).all()


def test_figures_are_written_by_write_results(tmp_path, trajectory):
    figure = plots.trajectory_figure(trajectory, "title")
    out = write_results(tmp_path / "run", {"trajectory.png": figure})
    assert (out / "trajectory.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- a solved scenario's results folder, read the way a user reads it --------------------------

PLOTS = ("trajectory_plot", "controls_plot", "power_energy_plot", "spanwise_lift_plot",
         "planform_plot", "stall_margin_plot", "altitude_distance_plot", "convergence")


@pytest.fixture(scope="module")
def results_folder(tmp_path_factory):
    """DTP minimum energy on a coarse wing and grid, written as the run pipeline writes it.

    Returns the folder, the configuration and the figures (the PNGs cannot be read back)."""
    import time

    from uav_pyomo.config import load_config
    from uav_pyomo.results.sensitivity import sensitivity_table
    from uav_pyomo.results.tables import objective_units
    from uav_pyomo.scenarios import reporting
    from uav_pyomo.scenarios.airframe import AirframeOptions
    from uav_pyomo.scenarios.problems import ScenarioOptions
    from uav_pyomo.scenarios.run import prepare

    config = load_config()
    began = time.perf_counter()
    scenario = prepare(config, "DTP", "min_energy",
                       ScenarioOptions(nfe=4, airframe=AirframeOptions(wing_mesh=(2, 7))))
    results = scenario.solve()
    assert pyo.check_optimal_termination(results)
    reporting_began = time.perf_counter()
    figures = {f"{name}.png": figure for name, figure in scenario.figures().items()}
    history = history_table(results, objective_units(scenario.model))
    figures["convergence.png"] = plots.convergence_figure(
        history, reporting.figure_title(scenario, "IPOPT convergence"))
    content = {f"{name}.csv": table for name, table in scenario.tables().items()}
    content.update(figures)
    content["sensitivities.csv"] = sensitivity_table(scenario.model, results,
                                                     scenario.requirements())
    timings = {**reporting.scenario_stage_times(scenario),
               "reporting": time.perf_counter() - reporting_began}
    timings["total"] = time.perf_counter() - began
    content["summary.json"] = run_summary(
        scenario.model, results, configuration=config.to_dict(), timings=timings,
        run_options=reporting.scenario_run_options(scenario), details=scenario.summary())
    return write_results(tmp_path_factory.mktemp("run") / "dtp", content), config, figures


def design_value(folder, name):
    design = pd.read_csv(folder / "design.csv")
    return float(design.loc[design["name"] == name, "value"].iloc[0])


@pytest.mark.slow
def test_trajectory_csv_starts_with_the_launch_state(results_folder):
    folder, config, _ = results_folder
    trajectory = pd.read_csv(folder / "trajectory.csv")
    launch = config.mission.initial_state
    first = trajectory.iloc[0]
    assert first["point"] == "steady start" and first["time_s"] == 0.0
    assert first["node"] == "climb_start"
    assert (first["distance_m"], first["altitude_m"]) == (launch.x_m, launch.altitude_m)
    assert first["airspeed_m_per_s"] == launch.airspeed_m_per_s
    assert first["flight_path_angle_deg"] == pytest.approx(launch.flight_path_angle_deg, abs=1e-12)
    assert first["battery_energy_used_Wh"] == 0.0
    assert first["state_of_charge"] == launch.state_of_charge
    # flown in steady level flight: thrust balances drag, lift (with the thrust's share) the weight
    alpha = math.radians(first["alpha_deg"])
    assert first["thrust_N"] * math.cos(alpha) == pytest.approx(first["drag_N"], rel=1e-6)
    weight = first["lift_N"] / first["load_factor"]
    assert first["lift_N"] + first["thrust_N"] * math.sin(alpha) == pytest.approx(weight, rel=1e-6)
    points = trajectory.iloc[1:]
    assert set(points["point"]) == {"collocation"}
    assert len(points) == 4 * 3  # 4 Radau elements of 3 points, the last one at the final time
    assert points["time_s"].is_monotonic_increasing and points["time_s"].iloc[0] > 0.0
    assert points["altitude_m"].iloc[-1] == pytest.approx(config.mission.climb.target_altitude_m)
    assert not trajectory[["alpha_deg", "throttle", "thrust_N", "static_margin_percent_mac",
                           "trim_margin_deg", "max_cl_over_cl_max"]].isna().any().any()
    for column in ("time_s", "altitude_m", "airspeed_m_per_s", "flight_path_angle_deg",
                   "battery_energy_used_Wh", "battery_power_W", "battery_current_A", "thrust_N"):
        assert column in trajectory.columns, column


@pytest.mark.slow
def test_spanwise_csv_has_both_surfaces_and_their_stall_limits(results_folder):
    folder, _, _ = results_folder
    spanwise = pd.read_csv(folder / "spanwise.csv")
    trajectory = pd.read_csv(folder / "trajectory.csv")
    assert set(spanwise["surface"]) == {"wing", "tail"}
    for column in ("cl_max", "cl_over_cl_max", "profile_drag_coefficient", "reynolds_number"):
        assert spanwise[column].notna().all(), column
    positive = spanwise["sectional_cl"] > 0
    np.testing.assert_allclose(spanwise.loc[positive, "cl_over_cl_max"],
                               spanwise.loc[positive, "sectional_cl"] / spanwise.loc[positive, "cl_max"],
                               rtol=1e-12)
    # the trajectory's per-node stall column is the worst strip of both surfaces at that node
    worst = spanwise.groupby("node")["cl_over_cl_max"].max()
    nodes = trajectory.set_index("node")["max_cl_over_cl_max"]
    np.testing.assert_allclose(nodes.to_numpy(), worst[nodes.index].to_numpy(), rtol=1e-12)
    summary = json.loads((folder / "summary.json").read_text())
    fw = summary["details"]["flight_worthiness"]
    assert fw["max_cl_over_cl_max"] == pytest.approx(spanwise["cl_over_cl_max"].max(), rel=1e-12)


@pytest.mark.slow
def test_elliptic_reference_ends_at_the_wing_tip(results_folder):
    folder, _, figures = results_folder
    semi_span = 0.5 * design_value(folder, "airframe.aero.wing.span")
    outermost_strip = pd.read_csv(folder / "spanwise.csv")["y_m"].abs().max()
    lines = figures["spanwise_lift_plot.png"].axes[0].get_lines()
    ellipses = [line for line in lines if line.get_linestyle() == "--" and len(line.get_xdata())]
    assert len(ellipses) == 3  # first, middle and sizing conditions
    for ellipse in ellipses:
        assert ellipse.get_xdata()[-1] == pytest.approx(semi_span, rel=1e-12)
        assert ellipse.get_ydata()[-1] == 0.0
    assert outermost_strip < 0.95 * semi_span


@pytest.mark.slow
def test_planform_csv_is_the_full_span_of_wing_and_tail(results_folder):
    folder, config, _ = results_folder
    planform = pd.read_csv(folder / "planform.csv")
    spans = {
        ("baseline", "wing"): config.wing.span_m, ("baseline", "tail"): config.tail.span_m,
        ("optimum", "wing"): design_value(folder, "airframe.aero.wing.span"),
        ("optimum", "tail"): design_value(folder, "airframe.aero.tail.span"),
    }
    for (design, surface), span in spans.items():
        outline = planform[(planform["design"] == design) & (planform["surface"] == surface)]
        assert outline["y_m"].min() == pytest.approx(-span / 2, rel=1e-12)
        assert outline["y_m"].max() == pytest.approx(span / 2, rel=1e-12)
        assert (outline["x_trailing_edge_m"] > outline["x_leading_edge_m"]).all()
    root = planform[(planform["design"] == "baseline") & (planform["surface"] == "wing")
                    & (planform["y_m"] == 0.0)].iloc[0]
    assert root["x_trailing_edge_m"] - root["x_leading_edge_m"] == pytest.approx(
        config.wing.root_chord_m)


@pytest.mark.slow
def test_every_plot_is_written_titled_and_not_empty(results_folder):
    folder, _, figures = results_folder
    assert sorted(p.stem for p in folder.glob("*.png")) == sorted(PLOTS)
    for stem in PLOTS:
        data = (folder / f"{stem}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, stem
        assert figures[f"{stem}.png"].get_suptitle().startswith("DTP, minimum climb energy: ")


@pytest.mark.slow
def test_summary_json_reads_as_sentences(results_folder):
    folder, _, _ = results_folder
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["format_version"] == 2 and summary["generator"] == "uav-pyomo"
    options = summary["run_options"]
    assert options["nfe"] == {"climb": 4} and options["ncp"] == {"climb": 3}
    assert options["wing_mesh"] == [2, 7] and options["start"] == "polar"
    assert all(isinstance(n, int) and n >= 2 for n in options["tail_mesh"])
    assert None not in options.values()
    timings = summary["timings_s"]
    stages = {name: seconds for name, seconds in timings.items() if name != "total"}
    # each stage once: the nlp stage by its parts, no sums, no conversion by the solve itself
    assert {"build", "initialization_polar_trajectory", "initialization_nlp_conversion",
            "initialization_nlp_derivatives", "initialization_trimmed_flight", "solver_ipopt",
            "solver_setup_and_loading", "reporting"} <= set(stages)
    assert not {"initialization", "initialization_nlp", "solver_conversion",
                "solver_total"} & set(stages)
    assert sum(stages.values()) <= timings["total"]
    details = summary["details"]
    trajectory = pd.read_csv(folder / "trajectory.csv")
    energy_Wh = trajectory["battery_energy_used_Wh"].iloc[-1]
    assert details["battery_energy_used_Wh"] == pytest.approx(energy_Wh, rel=1e-12)
    assert summary["objective"]["units"] == "J"
    assert summary["objective"]["value"] == pytest.approx(3600.0 * energy_Wh, rel=1e-12)


@pytest.mark.slow
def test_sensitivities_csv_names_requirements_by_configuration_key(results_folder):
    folder, config, _ = results_folder
    sensitivities = pd.read_csv(folder / "sensitivities.csv", keep_default_na=False)
    requirements = sensitivities[sensitivities["kind"] == "requirement"].set_index(
        "configuration_key")
    assert set(requirements.index) == {"mission.climb.target_altitude_m",
                                       "mission.initial_state.airspeed_m_per_s", "battery.mass_kg"}
    target = requirements.loc["mission.climb.target_altitude_m"]
    assert target["name"] == "target altitude" and target["units"] == "m"
    assert target["value"] == config.mission.climb.target_altitude_m
    assert target["sensitivity_units"] == "J/m" and target["objective_units"] == "J"
    # climbing a metre higher costs more battery energy than the potential energy m g gained
    mass_kg = json.loads((folder / "summary.json").read_text())["details"]["total_mass_kg"]
    assert target["d_objective_d_parameter"] > 9.80665 * mass_kg
    assert target["objective_change_for_1_percent"] == pytest.approx(
        0.01 * target["value"] * target["d_objective_d_parameter"], rel=1e-12)
    battery = requirements.loc["battery.mass_kg"]
    assert battery["value"] == config.battery.mass_kg and battery["sensitivity_units"] == "J/kg"
    airspeed = requirements.loc["mission.initial_state.airspeed_m_per_s"]
    assert airspeed["component"] == "climb.airspeed[0.0], climb.airspeed[1.0]"
    changes = sensitivities["objective_change_for_1_percent"].abs().to_numpy()
    assert (np.diff(changes) <= 0).all()  # largest effect first


def test_constant_data_reads_without_an_offset(trajectory):
    level = trajectory.assign(altitude_m=100.0 + 1e-12 * np.arange(len(trajectory)))
    fig = plots.trajectory_figure(level, "DTP: level cruise")
    fig.canvas.draw()
    path_ax = fig.axes[0]
    assert path_ax.yaxis.get_offset_text().get_text() == ""
    low, high = path_ax.get_ylim()
    assert low < 100.0 < high and high - low == pytest.approx(2.0)
