"""Command line: exit codes 0/1/2, result files with their documented columns, no overwrite.

The problems are toy ones registered in a registry of this module (the package's scenarios are
tested elsewhere): a "climb" of N steps, h_{k+1} = h_k + u_k dt, h_N >= H (the target altitude
of the configuration), minimising sum u_k^2 dt + (w - w_0)^2 / t_ref with a design variable
w in [0, 3] m whose unconstrained optimum w_0 = 5 m lies above its bound. Closed form for free
u: u_k = H / (N dt), f* = H^2 / (N dt) + (3 - 5)^2 / t_ref, d f*/d H = 2 H / (N dt).
"""

import json

import numpy as np
import pandas as pd
import pyomo.environ as pyo
import pytest
from matplotlib.figure import Figure

from uav_pyomo.cli import main
from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.results.files import config_hash
from uav_pyomo.results.tables import design_table, time_series_table
from uav_pyomo.scenarios.registry import FIXED_TIME_MESSAGE, ProblemRegistry, RunOptions
from uav_pyomo.solver import solve

u = pyo.units
STEP_S = 1.0
DESIGN_OPTIMUM_M = 5.0
DESIGN_UPPER_M = 3.0
DEFAULT_STEPS = 4


class ToyClimb:
    """The toy problem; ``free_design``/``free_trajectory`` select DTP, TP (design fixed at its
    baseline 1 m) or DP (climb rates fixed to a baseline ramp); ``infeasible`` adds h_N <= H - 1."""

    def __init__(self, config, options, free_design=True, free_trajectory=True, infeasible=False):
        steps = options.nfe or DEFAULT_STEPS
        target = config.mission.climb.target_altitude_m
        m = pyo.ConcreteModel()
        m.k = pyo.RangeSet(0, steps - 1)
        m.node = pyo.RangeSet(0, steps)
        m.dt = pyo.Param(initialize=STEP_S, units=u.s)
        m.t_ref = pyo.Param(initialize=1.0, units=u.s)
        m.target = pyo.Param(initialize=target, mutable=True, units=u.m)
        m.h = pyo.Var(m.node, initialize=0.0, units=u.m)
        m.climb_rate = pyo.Var(m.k, initialize=1.0, units=u.m / u.s)
        m.w = pyo.Var(initialize=1.0, bounds=(0.0, DESIGN_UPPER_M), units=u.m)
        m.h[0].fix(0.0)
        m.step = pyo.Constraint(
            m.k, rule=lambda m, k: m.h[k + 1] == m.h[k] + m.climb_rate[k] * m.dt,
            doc="altitude update over one step")
        m.reach = pyo.Constraint(expr=m.h[steps] >= m.target, doc="target altitude reached")
        if infeasible:
            m.cap = pyo.Constraint(expr=m.h[steps] <= m.target - 1 * u.m, doc="contradicts reach")
        m.energy = pyo.Objective(expr=sum(m.climb_rate[k] ** 2 * m.dt for k in m.k)
                                 + (m.w - DESIGN_OPTIMUM_M * u.m) ** 2 / m.t_ref)
        if not free_design:
            m.w.fix(1.0)
        if not free_trajectory:
            ramp = np.arange(1, steps + 1, dtype=float)
            for k in m.k:
                m.climb_rate[k].fix(target / STEP_S * ramp[k] / ramp.sum())
        self.model = m
        self.results = None

    def solve(self, progress=None):
        self.results = solve(self.model, options={"tol": 1e-10}, progress=progress)
        return self.results

    def tables(self):
        m = self.model
        keys = list(m.k)
        return {
            "design": design_table([m.w], baseline={"w": 1.0}),
            "trajectory": time_series_table(
                {"time": lambda k: k * m.dt, "altitude": m.h, "climb_rate": m.climb_rate}, keys,
                index_names=("node",)),
        }

    def requirements(self):
        return [self.model.target]

    def summary(self):
        return {"steps": len(self.model.k)}


@pytest.fixture
def registry():
    reg = ProblemRegistry()
    reg.register("DTP", "min_energy")(ToyClimb)
    reg.register("TP", "min_energy")(lambda c, o: ToyClimb(c, o, free_design=False))
    reg.register("DP", "min_energy")(lambda c, o: ToyClimb(c, o, free_trajectory=False))
    reg.register("DTP", "min_time")(lambda c, o: ToyClimb(c, o, infeasible=True))
    return reg


def run(registry, out, *extra):
    return main(["run", "--problem", "dtp", "--objective", "min-energy", "--out", str(out), *extra],
                registry=registry)


def expected_objective(target_m, steps):
    return target_m**2 / (steps * STEP_S) + (DESIGN_UPPER_M - DESIGN_OPTIMUM_M) ** 2


def test_optimal_run_exit_0_with_documented_files(registry, tmp_path, capsys):
    out = tmp_path / "dtp"
    assert run(registry, out, "--set", "mission.climb.target_altitude_m=60", "--nfe", "3") == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"]["optimal"] and summary["kkt"]["passed"]
    assert summary["objective"]["units"] == "m**2/s"
    assert summary["objective"]["value"] == pytest.approx(expected_objective(60.0, 3), rel=1e-7)
    assert summary["details"] == {"steps": 3}
    assert summary["run_options"] == {"nfe": 3, "start": "auto"}  # as given: a toy problem
    config = load_config(overrides={"mission.climb.target_altitude_m": 60,
                                    "mission.problem": "DTP", "mission.objective": "min_energy"})
    assert summary["configuration_hash"] == config_hash(config.to_dict())
    assert json.loads((out / "configuration.json").read_text()) == json.loads(
        json.dumps(config.to_dict()))
    assert {"pyomo", "casadi", "cyipopt", "numpy"} <= set(summary["package_versions"])
    assert {"build", "total", "solver_ipopt", "solver_conversion"} <= set(summary["timings_s"])

    trajectory = pd.read_csv(out / "trajectory.csv")
    assert list(trajectory.columns) == ["node", "time_s", "altitude_m", "climb_rate_m_per_s"]
    assert list(trajectory["node"]) == [0, 1, 2]
    assert np.allclose(trajectory["climb_rate_m_per_s"], 60.0 / 3, rtol=1e-7)
    design = pd.read_csv(out / "design.csv")
    assert design.loc[0, "name"] == "w" and bool(design.loc[0, "at_bound"])
    assert design.loc[0, "active_bound"] == "upper" and design.loc[0, "units"] == "m"
    sens = pd.read_csv(out / "sensitivities.csv")
    target_row = sens[sens["name"] == "target"].iloc[0]
    assert target_row["d_objective_d_parameter"] == pytest.approx(2 * 60.0 / 3, rel=1e-6)
    assert target_row["sensitivity_units"] == "m/s"
    w_row = sens[(sens["name"] == "w") & (sens["kind"] == "upper bound")].iloc[0]
    assert w_row["d_objective_d_parameter"] == pytest.approx(2 * (3.0 - 5.0), rel=1e-6)

    history = pd.read_csv(out / "ipopt_history.csv")
    assert {"iteration", "objective_m2_per_s", "primal_infeasibility",
            "dual_infeasibility"} <= set(history.columns)
    kkt = pd.read_csv(out / "kkt_certificate.csv")
    assert list(kkt.columns) == ["residual", "value"] and "stationarity" in set(kkt["residual"])
    assert (out / "convergence.png").stat().st_size > 0
    assert not (out / "constraint_violations.csv").exists()
    assert list(sens.columns) == ["configuration_key", "name", "kind", "value", "units",
                                  "d_objective_d_parameter", "sensitivity_units",
                                  "objective_change_for_1_percent", "objective_units", "component"]
    # One progress line per IPOPT iteration, and the closing summary.
    iteration_lines = [line for line in printed.splitlines()
                       if line.strip().split(" ")[0].rstrip("r").isdigit()]
    assert len(iteration_lines) == len(history)
    assert "optimal" in printed and str(out) in printed
    assert "d objective / d target" in printed


def test_quiet_prints_no_iteration_lines(registry, tmp_path, capsys):
    assert run(registry, tmp_path / "q", "--quiet") == 0
    printed = capsys.readouterr().out
    assert "inf_pr" not in printed and "status" in printed


def test_infeasible_run_exit_1_files_written_and_flagged(registry, tmp_path):
    out = tmp_path / "infeasible"
    code = main(["run", "--problem", "dtp", "--objective", "min-time", "--out", str(out),
                 "--quiet"], registry=registry)
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["status"]["optimal"] and not summary["status"]["solution_loaded"]
    assert summary["status"]["termination_condition"] == "infeasible"
    violations = pd.read_csv(out / "constraint_violations.csv")
    assert set(violations["component"]) & {"reach", "cap"}
    assert (out / "trajectory.csv").exists() and (out / "ipopt_history.csv").exists()
    assert not (out / "sensitivities.csv").exists()  # meaningless away from an optimum


@pytest.mark.parametrize("extra, field", [
    (["--set", "battery.mass_kg=-1"], "battery.mass_kg"),
    (["--set", "battery.no_such_key=1"], "battery.no_such_key"),
    (["--set", "mission.problem=TP"], "--problem"),
    (["--set", "novalue"], "override"),
    (["--nfe", "0"], "--nfe"),
    (["--mesh", "3", "4"], "mesh.num_y"),
    (["--config", "/nonexistent/data"], "/nonexistent/data"),
    # values the blocks fed by the configuration reject (issue 26, item 3)
    (["--set", "materials.aluminium.yield_stress_Pa=1e11"],
     "materials.aluminium.yield_stress_Pa = 100000000000.0: out of range; allowed range (100000, 1e+11) Pa"),
    (["--set", "mass.mtow_kg=2000"], "mass.mtow_kg = 2000: out of range; allowed range (0, 1000) kg"),
    (["--set", "wing.twist_cp_deg=[1.0]"], "wing.twist_cp_deg"),
    (["--set", "tail.airfoil=naca9999"], "tail.airfoil"),
    (["--free-design", "wing_twist", "spar_thickness_cp"],
     "--free-design: free_design = 'wing_twist': unknown design variable; allowed names: wing_span"),
])
def test_bad_input_exit_2_names_the_field_and_writes_nothing(registry, tmp_path, capsys, extra,
                                                             field):
    out = tmp_path / "bad"
    assert run(registry, out, *extra) == 2
    err = capsys.readouterr().err
    assert field in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_unregistered_pair_lists_the_available_ones(registry, tmp_path, capsys):
    out = tmp_path / "none"
    code = main(["run", "--problem", "tp", "--objective", "max-range", "--out", str(out)],
                registry=registry)
    assert code == 2
    err = capsys.readouterr().err
    assert "TP max_range" in err
    assert "available: DP min_energy, TP min_energy, DTP min_energy, DTP min_time" in err
    assert not out.exists()


def test_dp_minimum_time_is_rejected_because_its_time_is_fixed(registry, tmp_path, capsys):
    code = main(["run", "--problem", "dp", "--objective", "min-time", "--out", str(tmp_path / "x")],
                registry=registry)
    assert code == 2
    assert FIXED_TIME_MESSAGE in capsys.readouterr().err
    with pytest.raises(ValueError, match="flight time is fixed"):
        registry.register("DP", "min_time")(ToyClimb)


def test_argparse_errors_exit_2(registry, tmp_path, capsys):
    assert main(["run", "--problem", "xyz", "--objective", "min-energy", "--out", str(tmp_path)],
                registry=registry) == 2
    assert "--problem" in capsys.readouterr().err
    assert main([], registry=registry) == 2


def test_existing_folder_is_kept_without_overwrite_and_replaced_with_it(registry, tmp_path, capsys):
    out = tmp_path / "res"
    assert run(registry, out, "--quiet") == 0
    first = (out / "summary.json").read_text()
    assert run(registry, out, "--quiet", "--set", "mission.climb.target_altitude_m=50") == 2
    assert "already exists" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == first
    assert run(registry, out, "--quiet", "--overwrite", "--set",
               "mission.climb.target_altitude_m=50") == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["objective"]["value"] == pytest.approx(
        expected_objective(50.0, DEFAULT_STEPS), rel=1e-7)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # no staging folders left


def test_compare_solves_dp_tp_dtp_and_dtp_is_no_worse(registry, tmp_path):
    out = tmp_path / "cmp"
    assert run(registry, out, "--compare", "--quiet") == 0
    table = pd.read_csv(out / "comparison.csv")
    assert list(table["problem"]) == ["DP", "TP", "DTP"]
    value = table.set_index("problem")["objective_m2_per_s"]
    assert value["DTP"] == pytest.approx(expected_objective(100.0, DEFAULT_STEPS), rel=1e-7)
    # TP: design fixed at 1 m -> (1 - 5)^2 instead of (3 - 5)^2;
    # DP: climb rates on the ramp r_k, sum u^2 dt = H^2 (sum r^2) / (sum r)^2 with dt = 1 s.
    assert value["TP"] == pytest.approx(100.0**2 / DEFAULT_STEPS + 16.0, rel=1e-7)
    ramp = np.arange(1, DEFAULT_STEPS + 1)
    assert value["DP"] == pytest.approx(
        100.0**2 * (ramp**2).sum() / ramp.sum() ** 2 + 4.0, rel=1e-7)
    assert table.set_index("problem").loc["DTP", "difference_to_dtp_percent"] == 0.0
    assert (table["difference_to_dtp_percent"] >= 0).all()
    assert "| DTP |" in (out / "comparison.md").read_text()
    for sub in ("dp", "tp", "dtp"):
        assert json.loads((out / sub / "summary.json").read_text())["status"]["optimal"]


def test_compare_for_minimum_time_leaves_out_dp(registry, tmp_path):
    out = tmp_path / "cmp_time"
    code = main(["run", "--problem", "dtp", "--objective", "min-time", "--out", str(out),
                 "--compare", "--quiet"], registry=registry)
    assert code == 2  # TP min_time is not registered in this registry: nothing solved or written
    assert not out.exists()


def test_run_options_validation_names_the_field():
    assert RunOptions(nfe=5, mesh=[3, 7]).mesh == (3, 7)
    for kwargs, field in (({"nfe": 0}, "nfe"), ({"nfe": 2.5}, "nfe"),
                          ({"mesh": (1, 7)}, "mesh.num_x"), ({"mesh": (3, 6)}, "mesh.num_y"),
                          ({"mesh": (3,)}, "mesh"), ({"start": "warm"}, "start")):
        with pytest.raises(ValueError, match=field):
            RunOptions(**kwargs)


@pytest.mark.parametrize("kwargs, message", [
    ({"free_design": ("wing_twist",)}, "free_design = 'wing_twist': unknown design variable; allowed names: "
                                       "wing_span, wing_root_chord, wing_taper, wing_sweep, wing_twist_cp, "
                                       "wing_twist_root, spar_radius_cp"),
    ({"free_design": "wing_span"}, "free_design = 'wing_span': must be a list of design-variable names"),
    ({"free_design": ("wing_span", "wing_span")}, "names a design variable twice"),
    ({"free_design": ("wing_span",), "free_design_bounds": {"tail_span": (0.3, 0.5)}},
     "free_design_bounds.tail_span = (0.3, 0.5): bounds of a design variable that is not free; free: wing_span"),
    ({"free_design": ("wing_span",), "free_design_bounds": {"wing_span": (2.0, 1.0)}},
     "free_design_bounds.wing_span = (2.0, 1.0): must be finite with lower < upper"),
])
def test_free_design_options_name_the_field_and_the_allowed_names(kwargs, message):
    """Issue 26 (item 1): the free design variables are a checked subset of the families."""
    from uav_pyomo.scenarios.airframe import AirframeOptions

    for options in (RunOptions, AirframeOptions):
        with pytest.raises(ConfigError) as caught:
            options(**kwargs)
        assert message in str(caught.value)
    chosen = RunOptions(free_design=["spar_thickness_cp", "wing_twist_root"],
                        free_design_bounds={"wing_twist_root": (-5, 8)})
    assert chosen.free_design == ("spar_thickness_cp", "wing_twist_root")
    assert chosen.free_design_bounds == (("wing_twist_root", -5.0, 8.0),)
    airframe = AirframeOptions(free_design=chosen.free_design, design_battery=True)
    assert airframe.free_families == ("wing_twist_root", "spar_thickness_cp", "battery_mass")
    assert AirframeOptions().free_families == ("wing_span", "wing_root_chord", "wing_taper", "wing_twist_cp",
                                               "spar_radius_cp", "spar_thickness_cp", "tail_span",
                                               "tail_root_chord", "tail_spar_radius_cp",
                                               "tail_spar_thickness_cp")


def test_registry_refuses_a_second_builder_without_replace(registry):
    with pytest.raises(ValueError, match="already registered"):
        registry.register("dtp", "min-energy")(ToyClimb)
    registry.register("dtp", "min-energy", replace=True)(ToyClimb)
    assert ("DTP", "min_energy") in registry and ("TP", "max_range") not in registry
    assert registry.available() == [("DP", "min_energy"), ("TP", "min_energy"),
                                    ("DTP", "min_energy"), ("DTP", "min_time")]


def test_problem_tables_may_not_replace_the_generic_files(registry, tmp_path):
    class Clashing(ToyClimb):
        def tables(self):
            return {"ipopt_history": pd.DataFrame({"a": [1]})}

    registry.register("TP", "max_range")(Clashing)
    with pytest.raises(ValueError, match="ipopt_history.csv"):
        main(["run", "--problem", "tp", "--objective", "max-range", "--out", str(tmp_path / "c"),
              "--quiet"], registry=registry)
    assert list(tmp_path.iterdir()) == []


class FailingFigure(Figure):
    """A figure whose PNG cannot be written, like a full disk in the middle of the folder."""

    def savefig(self, *args, **kwargs):
        raise OSError("injected: no space left on device")


class ToyWithBrokenFigure(ToyClimb):
    def figures(self):
        return {"zz_broken": FailingFigure()}


def test_failure_while_writing_leaves_no_folder_and_keeps_an_old_one(registry, tmp_path):
    registry.register("TP", "max_range")(ToyWithBrokenFigure)
    argv = ["run", "--problem", "tp", "--objective", "max-range", "--quiet", "--out"]
    with pytest.raises(OSError, match="injected"):
        main([*argv, str(tmp_path / "new")], registry=registry)
    assert list(tmp_path.iterdir()) == []
    old = tmp_path / "old"
    assert run(registry, old, "--quiet") == 0
    before = {p.name: p.read_bytes() for p in old.iterdir()}
    with pytest.raises(OSError, match="injected"):
        main([*argv, str(old), "--overwrite"], registry=registry)
    assert {p.name: p.read_bytes() for p in old.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old"]


def test_compare_for_minimum_time_solves_tp_and_dtp_only(tmp_path):
    reg = ProblemRegistry()
    reg.register("TP", "min_time")(lambda c, o: ToyClimb(c, o, free_design=False))
    reg.register("DTP", "min_time")(ToyClimb)
    out = tmp_path / "cmp"
    code = main(["run", "--problem", "tp", "--objective", "min-time", "--out", str(out),
                 "--compare", "--quiet"], registry=reg)
    assert code == 0
    assert list(pd.read_csv(out / "comparison.csv")["problem"]) == ["TP", "DTP"]
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["dtp", "tp"]


def test_builder_rejecting_its_options_is_bad_input(registry, tmp_path, capsys):
    def picky(config, options):
        raise ConfigError("mesh.num_x", options.mesh[0], "this problem needs at least 3")

    registry.register("TP", "max_range")(picky)
    code = main(["run", "--problem", "tp", "--objective", "max-range", "--mesh", "2", "5",
                 "--out", str(tmp_path / "p")], registry=registry)
    assert code == 2
    assert "TP max_range: mesh.num_x = 2: this problem needs at least 3" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_start_option_reaches_the_builder(registry, tmp_path, capsys):
    seen = []

    def recording(config, options):
        seen.append(options)
        return ToyClimb(config, options)

    registry.register("TP", "max_range")(recording)
    for extra, start in (((), "auto"), (("--start", "polar"), "polar")):
        out = tmp_path / start
        assert main(["run", "--problem", "tp", "--objective", "max-range", "--quiet", "--out",
                     str(out), *extra], registry=registry) == 0
        assert seen[-1].start == start
    assert main(["run", "--problem", "tp", "--objective", "max-range", "--start", "warm",
                 "--out", str(tmp_path / "bad")], registry=registry) == 2
    assert "--start" in capsys.readouterr().err


# --- the user's files, the output path and the inputs are checked before anything is built ------


class BuildRecorder:
    """A registry builder that records whether it was called (a build must not start on bad
    input)."""

    def __init__(self):
        self.calls = 0

    def __call__(self, config, options):
        self.calls += 1
        return ToyClimb(config, options)


@pytest.fixture
def recorder(registry):
    builder = BuildRecorder()
    registry.register("TP", "max_range")(builder)
    return builder


def run_recorded(registry, out, *extra):
    return main(["run", "--problem", "tp", "--objective", "max-range", "--quiet", "--out",
                 str(out), *extra], registry=registry)


def test_overwrite_never_deletes_a_users_files(registry, recorder, tmp_path, capsys, monkeypatch):
    thesis = tmp_path / "thesis"
    (thesis / "src").mkdir(parents=True)
    (thesis / "draft.tex").write_text("chapter 1")
    (thesis / "src" / "main.py").write_text("print(1)")
    before = sorted(p.relative_to(thesis).as_posix() for p in thesis.rglob("*"))
    monkeypatch.chdir(thesis)
    assert run_recorded(registry, ".", "--overwrite") == 2
    assert "current directory" in capsys.readouterr().err
    monkeypatch.chdir(tmp_path)
    assert run_recorded(registry, thesis, "--overwrite") == 2
    err = capsys.readouterr().err
    assert "did not write" in err and "draft.tex" in err
    assert sorted(p.relative_to(thesis).as_posix() for p in thesis.rglob("*")) == before
    # a results folder of this tool that a user added a file to keeps it too
    results = tmp_path / "results"
    assert run_recorded(registry, results) == 0
    (results / "my_notes.txt").write_text("keep me")
    assert run_recorded(registry, results, "--overwrite") == 2
    assert (results / "my_notes.txt").read_text() == "keep me"
    assert recorder.calls == 1
    # an empty folder, or the tool's own folder alone, is replaced
    (results / "my_notes.txt").unlink()
    assert run_recorded(registry, results, "--overwrite") == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    assert run_recorded(registry, empty, "--overwrite") == 0
    assert json.loads((empty / "uav_pyomo_manifest.json").read_text())["generator"] == "uav-pyomo"


@pytest.mark.parametrize("where, message", [
    ("under_a_file", "is a file"),
    ("read_only", "not writable"),
])
def test_an_output_path_that_cannot_be_written_is_refused_before_the_build(
        registry, recorder, tmp_path, capsys, where, message):
    if where == "under_a_file":
        (tmp_path / "a_file").write_text("x")
        out = tmp_path / "a_file" / "sub" / "out"
    else:
        out = "/proc/uav_pyomo_cannot_write_here/out"  # not writable, even for root
    assert run_recorded(registry, out) == 2
    assert message in capsys.readouterr().err
    assert recorder.calls == 0


def test_a_second_run_into_the_same_folder_is_refused_at_once(registry, recorder, tmp_path,
                                                              capsys):
    from uav_pyomo.results.files import ResultsLock

    out = tmp_path / "shared"
    with ResultsLock(out):  # another run holding the folder
        assert run_recorded(registry, out) == 2
        assert "being written by another run" in capsys.readouterr().err
    assert recorder.calls == 0
    assert run_recorded(registry, out) == 0  # released: the next run goes ahead
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shared"]  # no lock file left


def test_a_killed_runs_staging_folder_is_removed_by_the_next_run(registry, recorder, tmp_path):
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stale = tmp_path / f".old_run.partial-{dead.stdout.strip()}-abcd"
    (stale / "sub").mkdir(parents=True)
    (stale / "sub" / "design.csv").write_text("a\n1\n")
    import os

    live = tmp_path / f".other.partial-{os.getpid()}-efgh"  # a run still writing: kept
    live.mkdir()
    assert run_recorded(registry, tmp_path / "new") == 0
    assert not stale.exists() and live.exists()


@pytest.mark.parametrize("extra, field, allowed", [
    (["--nfe", "500"], "--nfe", "[2, 80]"),
    (["--nfe", "100000"], "--nfe", "[2, 80]"),
    (["--mesh", "101", "101"], "mesh.num_x", "[2, 11]"),
    (["--mesh", "9", "99"], "mesh.num_y", "[5, 61]"),
])
def test_resolutions_outside_their_domain_are_bad_input(registry, recorder, tmp_path, capsys,
                                                        extra, field, allowed):
    assert run_recorded(registry, tmp_path / "r", *extra) == 2
    err = capsys.readouterr().err
    assert field in err and allowed in err
    assert recorder.calls == 0 and list(tmp_path.iterdir()) == []


def test_a_run_larger_than_the_memory_is_refused_with_its_estimate(registry, recorder, tmp_path,
                                                                   capsys):
    from uav_pyomo.scenarios.resolution import available_memory_GB

    # wing 11 x 61 with 80 elements: 330 panels at 241 conditions, some 200 GB
    extra = ("--mesh", "11", "61", "--nfe", "80")
    assert available_memory_GB() < 150
    assert run_recorded(registry, tmp_path / "big", *extra) == 2
    err = capsys.readouterr().err
    assert "estimated peak memory" in err and "--force" in err
    assert recorder.calls == 0
    # --force runs it (the toy problem is small whatever the mesh)
    assert run_recorded(registry, tmp_path / "big", *extra, "--force") == 0
    assert recorder.calls == 1


class FailingInitialization(ToyClimb):
    def initialize(self):
        from uav_pyomo.scenarios.initialization import InitializationError

        raise InitializationError("trimmed flight", "the drive chain cannot fly this")


def test_a_failed_initialization_writes_a_flagged_record(registry, tmp_path):
    registry.register("TP", "max_range")(FailingInitialization)
    out = tmp_path / "failed"
    assert run_recorded(registry, out) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"]["outcome"] == "failed" and not summary["status"]["optimal"]
    assert summary["status"]["stage"] == "trimmed flight"
    assert "cannot fly this" in summary["status"]["message"]
    assert summary["timings_s"]["build"] > 0 and "total" in summary["timings_s"]
    assert (out / "configuration.json").exists()


def test_stage_lines_version_and_quiet(registry, tmp_path, capsys):
    assert run(registry, tmp_path / "v") == 0
    printed = capsys.readouterr().out
    assert "estimated peak memory" in printed
    assert any(line.startswith("DTP min_energy: build") for line in printed.splitlines())
    assert any(line.startswith("DTP min_energy: solve") for line in printed.splitlines())
    with pytest.raises(SystemExit) as version:
        from uav_pyomo.cli import build_parser

        build_parser().parse_args(["--version"])
    assert version.value.code == 0
    import uav_pyomo

    assert f"uav-pyomo {uav_pyomo.__version__}" in capsys.readouterr().out


def test_config_lists_every_key_with_units_value_and_range(capsys):
    assert main(["config", "--set", "battery.mass_kg=1.25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line for line in lines[1:]}
    assert "1.25" in rows["battery.mass_kg"] and "kg" in rows["battery.mass_kg"]
    assert "(0, inf)" in rows["battery.mass_kg"]
    assert "mission.climb.target_altitude_m" in rows
    assert main(["config", "--set", "battery.mass_kg=-1"]) == 2


def test_objective_scripts_accept_every_option_form(registry, tmp_path, monkeypatch):
    from uav_pyomo.cli import objective_script

    monkeypatch.chdir(tmp_path)
    assert objective_script("min-energy", ["--out=mine", "--problem=tp", "--quiet"],
                            registry=registry) == 0
    summary = json.loads((tmp_path / "mine" / "summary.json").read_text())
    assert summary["details"] == {"steps": DEFAULT_STEPS} and not (tmp_path / "results").exists()
    assert objective_script("min-energy", ["--quiet"], registry=registry) == 0  # the comparison
    assert (tmp_path / "results" / "min_energy" / "comparison.csv").exists()


class InterruptedWhileWriting(Figure):
    """A figure whose writing is interrupted by SIGTERM (the run's signal handler raises
    ``RunInterrupted`` wherever the main thread is when the signal arrives)."""

    def savefig(self, *args, **kwargs):
        import signal

        from uav_pyomo.scenarios.run import RunInterrupted

        raise RunInterrupted(signal.SIGTERM)


class ToyInterruptedWhileWriting(ToyClimb):
    def figures(self):
        return {"zz_interrupted": InterruptedWhileWriting()}


def test_a_signal_while_writing_leaves_no_partial_folder(registry, tmp_path, capsys):
    registry.register("TP", "max_range")(ToyInterruptedWhileWriting)
    assert run_recorded(registry, tmp_path / "out") == 143
    assert "no results folder written" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no staging folder, no lock file, no folder


def test_spar_control_points_the_mesh_cannot_hold_are_bad_input(tmp_path, capsys):
    """More spar control points than the wing mesh's spar elements: exit 2 naming the
    configuration key and the spar block's range, raised by the real builder before it builds."""
    out = tmp_path / "spar"
    code = main(["run", "--problem", "dtp", "--objective", "min-energy", "--out", str(out),
                 "--set", "wing.spar.radius_cp_m=[0.004, 0.006, 0.008, 0.01, 0.011, 0.012]",
                 "--set", "wing.spar.thickness_cp_m=[0.001, 0.001, 0.001, 0.001, 0.001, 0.001]"])
    assert code == 2
    err = capsys.readouterr().err
    assert "wing.spar.radius_cp_m" in err and "6 control points on the 3 x 11 wing mesh" in err
    assert "allowed range [1, 5]" in err and "Traceback" not in err
    assert not out.exists()
