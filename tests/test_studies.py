"""Trade studies: sweep specifications, study table, resume, warm starts, fronts, Dask.

The pure-logic tests run toy problems in this process (``--workers 0``): a "climb" of N steps,
h_{k+1} = h_k + u_k dt, h_N >= H (the configuration's target altitude), minimising
sum u_k^2 dt, whose optimum is u_k = H / (N dt), f* = H^2 / (N dt) (closed form), so that the
objective along a sweep of H and its central differences are known exactly (a quadratic's
central difference is its derivative). The tests marked slow run the package's DTP scenarios on
a coarse mesh (wing 2 x 7, 4 elements) on a two-worker LocalCluster.
"""

import os
import signal
import time

import numpy as np
import pandas as pd
import pyomo.environ as pyo
import pytest

from uav_pyomo.cli import main
from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.results.tables import design_table
from uav_pyomo.scenarios import studies
from uav_pyomo.scenarios.registry import ProblemRegistry, RunOptions
from uav_pyomo.solver import solve

STEPS = 4


class ToyClimb:
    """The toy problem (module docstring); counts its solves in ``ToyClimb.solves``."""

    solves = 0

    def __init__(self, config, options):
        target = config.mission.climb.target_altitude_m
        m = pyo.ConcreteModel()
        m.k = pyo.RangeSet(0, STEPS - 1)
        m.node = pyo.RangeSet(0, STEPS)
        m.target = pyo.Param(initialize=target, mutable=True)
        m.h = pyo.Var(m.node, initialize=0.0)
        m.u = pyo.Var(m.k, initialize=1.0)
        m.h[0].fix(0.0)
        m.step = pyo.Constraint(m.k, rule=lambda m, k: m.h[k + 1] == m.h[k] + m.u[k],
                                doc="altitude update over one step of 1 s")
        m.reach = pyo.Constraint(expr=m.h[STEPS] >= m.target, doc="target altitude reached")
        m.energy = pyo.Objective(expr=sum(m.u[k] ** 2 for k in m.k))
        self.model = m

    def solve(self, progress=None):
        ToyClimb.solves += 1
        return solve(self.model, options={"tol": 1e-10}, progress=progress)

    def tables(self):
        return {"design": design_table([self.model.u])}

    def requirements(self):
        return [self.model.target]

    def summary(self):
        return {"final_altitude_m": pyo.value(self.model.h[STEPS])}


@pytest.fixture
def registry():
    reg = ProblemRegistry()
    reg.register("DTP", "min_energy")(ToyClimb)
    return reg


def sweep(registry, out, *extra):
    return main(["sweep", "--problem", "dtp", "--objective", "min-energy", "--out", str(out),
                 "--workers", "0", "--quiet", *extra], registry=registry)


def test_specifications_parse_ranges_and_lists():
    axis = studies.SweepAxis.parse("battery.mass_kg=0.8:2.0:7")
    assert axis.key == "battery.mass_kg"
    assert axis.values == pytest.approx([0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0], abs=1e-12)
    assert studies.SweepAxis.parse("mission.climb.target_altitude_m=50, 100,150").values == (
        50.0, 100.0, 150.0)


@pytest.mark.parametrize("text, field", [
    ("battery.mass_kg=1:2:0", "battery.mass_kg"),            # empty range
    ("battery.mass_kg=", "battery.mass_kg"),                  # empty list
    ("battery.mass_kg=1:2", "battery.mass_kg"),               # not A:B:N
    ("battery.mass_kg=1,heavy", "battery.mass_kg"),           # not a number
    ("battery.mass_kg=1:2:2.5", "battery.mass_kg"),           # N not an integer
    ("mass_kg", "--vary"),                                    # no '='
])
def test_bad_specifications_name_their_key(text, field):
    with pytest.raises(ConfigError) as err:
        studies.SweepAxis.parse(text)
    assert err.value.field == field


def test_values_outside_the_domain_and_unknown_keys_are_refused_before_any_run():
    base = load_config()
    with pytest.raises(ConfigError) as err:
        studies.sweep_points(base, "dtp", "min-energy",
                             [studies.SweepAxis.parse("battery.mass_kg=1.0,-1.0")])
    assert err.value.field == "battery.mass_kg" and "out of range" in str(err.value)
    with pytest.raises(ConfigError) as err:
        studies.sweep_points(base, "dtp", "min-energy",
                             [studies.SweepAxis.parse("battery.weight_kg=1.0,2.0")])
    assert err.value.field == "battery.weight_kg" and "unknown" in str(err.value)
    with pytest.raises(ConfigError) as err:  # below the initial airspeed: a cross-field check
        studies.sweep_points(base, "dtp", "min-energy",
                             [studies.SweepAxis.parse("mission.limits.airspeed_max_m_per_s=1")])
    assert err.value.field == "mission.limits.airspeed_max_m_per_s"


@pytest.mark.parametrize("spec", ["battery.mass_kg=1:2:0", "battery.mass_kg=1.0,99",
                                  "wing.nonsense=1,2"])
def test_cli_bad_specification_exits_2_and_runs_nothing(registry, tmp_path, capsys, spec):
    ToyClimb.solves = 0
    assert sweep(registry, tmp_path / "study", "--vary", spec) == 2
    assert ToyClimb.solves == 0
    assert not (tmp_path / "study").exists()
    assert spec.split("=")[0] in capsys.readouterr().err


@pytest.mark.parametrize("extra, named", [
    (["--objectives", "min-energy", "max-range"], "--objectives"),
    (["--objectives", "min-energy", "min-time", "--points", "2"], "--points"),
    (["--objectives", "min-time", "min-energy", "--set", "battery.mass_kg=-1"],
     "battery.mass_kg"),
])
def test_cli_bad_front_exits_2_before_any_solve(tmp_path, capsys, extra, named):
    assert main(["pareto", "--out", str(tmp_path / "front"), "--workers", "0", *extra]) == 2
    assert not (tmp_path / "front").exists()
    assert named in capsys.readouterr().err


def test_grid_zip_and_point_keys():
    base = load_config()
    axes = [studies.SweepAxis.parse("battery.mass_kg=1.0,1.2"),
            studies.SweepAxis.parse("mission.climb.target_altitude_m=80,100,120")]
    grid = studies.sweep_points(base, "dtp", "min-energy", axes)
    assert [tuple(p.values.values()) for p in grid] == [
        (1.0, 80.0), (1.0, 100.0), (1.0, 120.0), (1.2, 80.0), (1.2, 100.0), (1.2, 120.0)]
    assert len({p.key for p in grid}) == 6
    assert grid[4].config().battery.mass_kg == 1.2
    assert grid[4].config().mission.climb.target_altitude_m == 100.0
    with pytest.raises(ConfigError, match="equal lengths"):
        studies.sweep_points(base, "dtp", "min-energy", axes, combine="zip")
    # the key covers the resolution: the same configuration at another grid is another point
    coarse = studies.sweep_points(base, "dtp", "min-energy", axes[:1], RunOptions(nfe=4))
    assert coarse[0].key != studies.sweep_points(base, "dtp", "min-energy", axes[:1])[0].key


def test_warm_start_chains_grow_outward_from_the_middle():
    base = load_config()
    axis = studies.SweepAxis.parse("mission.climb.target_altitude_m=60:140:5")
    points = studies.sweep_points(base, "dtp", "min-energy", [axis], warm_start=True)
    starts = {p.index: p.start_from for p in points}
    assert starts == {2: None, 3: 2, 4: 3, 1: 2, 0: 1}
    order = [p.index for p in points]
    assert all(order.index(p.start_from) < order.index(p.index)
               for p in points if p.start_from is not None)


def test_sweep_writes_folders_and_rows_and_resumes(registry, tmp_path):
    out = tmp_path / "study"
    ToyClimb.solves = 0
    assert sweep(registry, out, "--vary", "mission.climb.target_altitude_m=40,60,80") == 0
    assert ToyClimb.solves == 3
    table = pd.read_csv(out / "study.csv")
    assert list(table["point"]) == [0, 1, 2]
    assert list(table["outcome"]) == ["optimal"] * 3 and table["kkt_passed"].all()
    heights = table["mission.climb.target_altitude_m"].to_numpy()
    assert table["objective_value"].to_numpy() == pytest.approx(heights**2 / STEPS, rel=1e-6)
    for row in table.itertuples():
        assert (out / row.folder / "summary.json").is_file()
    check = pd.read_csv(out / "sensitivity_check.csv")
    middle = check[check["value"] == 60.0]
    assert middle["finite_difference"].iloc[0] == pytest.approx(2 * 60.0 / STEPS, rel=1e-6)
    assert (out / "sweep_mission.climb.target_altitude_m.png").is_file()

    # a rerun skips every finished point
    assert sweep(registry, out, "--vary", "mission.climb.target_altitude_m=40,60,80") == 0
    assert ToyClimb.solves == 3
    # interrupted after two points: the third row lost; the rerun solves only that point
    pd.read_csv(out / "study.csv").iloc[:2].to_csv(out / "study.csv", index=False)
    assert sweep(registry, out, "--vary", "mission.climb.target_altitude_m=40,60,80") == 0
    assert ToyClimb.solves == 4
    table = pd.read_csv(out / "study.csv")
    assert list(table["point"]) == [0, 1, 2] and table["point_hash"].is_unique
    # a grown sweep runs only its new point
    assert sweep(registry, out, "--vary", "mission.climb.target_altitude_m=40,60,80,100") == 0
    assert ToyClimb.solves == 5


def test_concurrent_rows_are_all_kept(tmp_path):
    """Rows written by several processes at once: none lost, the table always readable."""
    import multiprocessing

    context = multiprocessing.get_context("fork")  # Linux; no re-import
    processes = [context.Process(target=_write_rows, args=(str(tmp_path), worker))
                 for worker in range(4)]
    for process in processes:
        process.start()
    for process in processes:
        process.join(60)
    assert all(process.exitcode == 0 for process in processes)
    table = pd.read_csv(tmp_path / "study.csv")
    assert sorted(table["point"]) == list(range(40))


def _write_rows(study_dir, worker):
    for k in range(10):
        point = worker * 10 + k
        studies.record_row(study_dir, {"point": point, "point_hash": f"h{point}",
                                       "outcome": "optimal"})
        studies.read_study(study_dir)  # readable between writes


# ------------------------------------------------------------------ the package's scenarios
COARSE = RunOptions(nfe=4, mesh=(2, 7))
COARSE_CLI = ["--nfe", "4", "--mesh", "2", "7"]


@pytest.fixture(scope="module")
def client():
    """A two-worker LocalCluster (processes, one thread each) shared by the slow tests."""
    cluster, client = studies.local_cluster(2)
    yield client
    client.close()
    cluster.close()


@pytest.mark.slow
def test_workers_import_this_checkout(client):
    import uav_pyomo

    files = client.run(lambda: __import__("uav_pyomo").__file__)
    assert set(files.values()) == {uav_pyomo.__file__}


@pytest.mark.slow
def test_cli_three_point_sweep_on_a_scheduler_with_warm_starts(client, tmp_path, capsys):
    """Battery mass 1.1, 1.2, 1.3 kg through ``uav-pyomo sweep --scheduler``: every point
    certified; the outer points start from the middle one's optimum; the adjoint d energy /
    d battery mass agrees with the central difference of the optima (a smooth, nearly linear
    response: within 5 %); a rerun solves nothing."""
    out = tmp_path / "study"
    argv = ["sweep", "--problem", "dtp", "--objective", "min-energy", "--vary",
            "battery.mass_kg=1.1:1.3:3", "--warm-start", "--out", str(out),
            "--scheduler", client.scheduler.address, *COARSE_CLI]
    assert main(argv) == 0
    assert "3/3 done" in capsys.readouterr().out
    table = pd.read_csv(out / "study.csv")
    assert list(table["outcome"]) == ["optimal"] * 3 and table["kkt_passed"].all()
    assert list(table["started_from"]) == ["point 1", studies.OWN_START, "point 1"]
    # heavier battery, more energy to lift it
    assert np.all(np.diff(table["objective_value"].to_numpy()) > 0)
    check = pd.read_csv(out / "sensitivity_check.csv")
    middle = check[check["point"] == 1].iloc[0]
    assert middle["adjoint"] == pytest.approx(middle["finite_difference"], rel=0.05)
    assert (out / "sweep_battery.mass_kg.png").is_file()
    written = {row.folder: (out / row.folder / "summary.json").stat().st_mtime_ns
               for row in table.itertuples()}
    assert main(argv) == 0
    assert {folder: (out / folder / "summary.json").stat().st_mtime_ns
            for folder in written} == written
    pd.testing.assert_frame_equal(pd.read_csv(out / "study.csv"), table)


@pytest.mark.slow
def test_three_point_front_is_monotone_and_certified(client, tmp_path):
    front = studies.pareto_study(tmp_path, load_config(), "dtp", 3, COARSE, client=client)
    assert list(front["outcome"]) == ["optimal"] * 3 and front["kkt_passed"].all()
    assert list(front["objective"]) == ["min_energy", "min_energy", "min_time"]
    duration = front["duration_s"].to_numpy()
    energy = front["battery_energy_used_Wh"].to_numpy()
    assert np.all(np.diff(duration) < 0) and np.all(np.diff(energy) > 0)
    middle = front.iloc[1]
    # the epsilon bound is active, half-way between the ends
    assert middle["duration_s"] == pytest.approx(middle["duration_max_s"], rel=1e-6)
    assert middle["duration_max_s"] == pytest.approx(duration[[0, 2]].mean(), rel=1e-9)
    assert middle["started_from"] == "point 0"
    # trading time for energy: d energy / d allowed time < 0
    assert middle["d_objective_d.duration_max_s"] < 0


@pytest.mark.slow
def test_a_killed_worker_loses_no_point(client, tmp_path):
    """SIGKILL one worker while both solve: its point is rescheduled, the study completes."""
    base = load_config()
    axis = studies.SweepAxis.parse("battery.mass_kg=1.05,1.25")
    points = studies.sweep_points(base, "dtp", "min-energy", [axis], COARSE)
    futures = [client.submit(studies.run_point, point, str(tmp_path), key=f"kill-{point.key}",
                             pure=False) for point in points]
    deadline = time.monotonic() + 60
    while not client.processing() or not any(client.processing().values()):
        assert time.monotonic() < deadline
        time.sleep(0.2)
    time.sleep(8.0)  # inside a point's build or initialization
    busy = next(address for address, tasks in client.processing().items() if tasks)
    pids = client.run(os.getpid, workers=[busy])
    os.kill(pids[busy], signal.SIGKILL)
    rows = client.gather(futures)
    assert busy not in client.scheduler_info()["workers"]  # the killed worker is gone
    assert [row["outcome"] for row in rows] == ["optimal"] * 2
    table = studies.read_study(tmp_path)
    assert sorted(table["point"]) == [0, 1] and table["point_hash"].is_unique
