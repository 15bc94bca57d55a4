"""Study descriptions (issue 26, item 1): TOML and dict forms, validation naming the key path,
the shipped descriptions posing the same scenarios as the command line's flags, ``--study``."""

import importlib.util
from pathlib import Path

import pytest

from uav_pyomo.cli import _check_run_arguments, _prepare, build_parser, main
from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.dae.performance import ThrustControlPropulsion
from uav_pyomo.scenarios.airframe import AirframeOptions
from uav_pyomo.scenarios.legs import LevelLeg
from uav_pyomo.scenarios.problems import ScenarioOptions
from uav_pyomo.scenarios.run import prepare
from uav_pyomo.scenarios.study_description import Components, Resolution, Study, load_study
from uav_pyomo.studies import shipped_studies

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BUILT_IN = ("dtp_min_energy", "dtp_min_time", "dtp_max_range", "tp_min_energy", "tp_min_time",
            "tp_max_range", "dp_min_energy", "dp_max_range")
COARSE = {"nfe": 4, "wing_mesh": (2, 7)}
BASE = {"problem": "DTP", "objective": "min_energy"}
DROP = object()  # a key left out


def prepared(argv):
    """What ``uav-pyomo run ARGV --out x`` checks before a build (the CLI's own parsing)."""
    parser = build_parser()
    args = parser.parse_args(["run", *argv, "--out", "unused"])
    _check_run_arguments(parser, args)
    args.registry = None
    return _prepare(args)


def custom_study() -> Study:
    return Study(problem="dtp", objective="min-energy-level", name="custom", description="a test",
                 resolution=Resolution(nfe=5, ncp=2, wing_mesh=(3, 9), start="polar"),
                 free_design=("wing_twist_cp", "wing_twist_root", "spar_thickness_cp"),
                 free_design_bounds=(("wing_twist_root", -2.0, 3.0),),
                 components=Components(tail=False, sizing=False, propulsion="thrust_control",
                                       thrust_control=ThrustControlPropulsion(-5.0, 25.0, 0.55),
                                       fixed_mass_kg=6.5),
                 level_leg=LevelLeg(distance_m=800.0, airspeed_min_m_s=20.0),
                 overrides=(("wing.span_m", 2.5), ("wing.twist_cp_deg", [1.0, -1.0])))


def test_a_study_round_trips_through_its_dict_form_and_maps_every_field():
    study = custom_study()
    assert (study.problem, study.objective) == ("DTP", "min_energy_level")
    data = study.to_dict()
    assert data["free_design"] == {"wing_twist_cp": True, "wing_twist_root": [-2.0, 3.0],
                                   "spar_thickness_cp": True}
    assert Study.from_dict(data) == study
    assert Study.from_dict(data).to_dict() == data
    options = study.scenario_options()
    assert options == ScenarioOptions(
        nfe=5, ncp=2, start="polar", level_leg=LevelLeg(distance_m=800.0, airspeed_min_m_s=20.0),
        airframe=AirframeOptions(wing_mesh=(3, 9), tail=False, sizing=False, propulsion="thrust_control",
                                 thrust_control=ThrustControlPropulsion(-5.0, 25.0, 0.55), fixed_mass_kg=6.5,
                                 free_design=("wing_twist_cp", "wing_twist_root", "spar_thickness_cp"),
                                 free_design_bounds=(("wing_twist_root", -2.0, 3.0),)))
    config = study.config()
    assert config.wing.span_m == 2.5 and list(config.wing.twist_cp_deg) == [1.0, -1.0]
    assert (config.mission.problem, config.mission.objective) == ("DTP", "min_energy_level")
    # later overrides (the command line's --set) win over the study's
    assert study.config(overrides={"wing.span_m": 2.7}).wing.span_m == 2.7


def test_a_study_in_toml_with_nested_and_quoted_override_keys(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('problem = "TP"\nobjective = "max_range"\n[overrides]\nwing.span_m = 2.5\n'
                    '"battery.mass_kg" = 1.3\n')
    study = Study.from_toml(path)
    assert study.overrides == (("battery.mass_kg", 1.3), ("wing.span_m", 2.5))
    assert load_study(path) == study
    assert study.scenario_options() == ScenarioOptions()


@pytest.mark.parametrize("name", BUILT_IN)
def test_each_shipped_built_in_poses_what_the_flags_pose(name):
    problem, objective = name.split("_", 1)
    by_flags = prepared(["--problem", problem, "--objective", objective.replace("_", "-")])
    by_study = prepared(["--study", name])
    problems, _, configs, run_options, scenario_options, goal = by_study
    assert (problems, goal) == (by_flags[0], by_flags[5]) == ([problem.upper()], objective)
    assert scenario_options == by_flags[4] == ScenarioOptions.from_run_options(by_flags[3])
    assert scenario_options.airframe == AirframeOptions()
    assert configs == by_flags[2]
    assert ScenarioOptions.from_run_options(run_options) == scenario_options  # the run's record
    assert load_study(name).name == name


def test_explicit_resolution_flags_override_the_studys():
    *_, options, _ = prepared(["--study", "dtp_min_energy", "--nfe", "4", "--mesh", "2", "7",
                               "--start", "polar"])
    assert (options.nfe, options.airframe.wing_mesh, options.start) == (4, (2, 7), "polar")
    _, _, configs, *_ = prepared(["--study", "dtp_min_energy", "--set", "battery.mass_kg=1.3"])
    assert configs["DTP"].battery.mass_kg == 1.3


@pytest.mark.slow  # builds a scenario
def test_the_level_flight_description_poses_the_examples_study():
    spec = importlib.util.spec_from_file_location("level_flight_min_energy",
                                                  EXAMPLES / "level_flight_min_energy.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    study = load_study("level_flight_min_energy")
    assert (study.problem, study.objective) == ("DTP", "min_energy_level")
    assert study.scenario_options() == example.options(**example.STATED)
    overrides = dict(study.overrides)
    assert {key: overrides.pop(key) for key in example.AIRCRAFT} == example.AIRCRAFT
    assert list(overrides) == ["mass.empty_mass_kg"]
    # the example's probe (a build, no solve): the empty mass that makes the baseline 7.2 kg
    assert overrides["mass.empty_mass_kg"] == pytest.approx(example.study_config().mass.empty_mass_kg,
                                                            rel=1e-12)


def test_an_untrimmed_tail_round_trips_and_reaches_the_airframe():
    study = Study.from_dict({**BASE, "components": {"trim": False}})
    assert study.to_dict()["components"]["trim"] is False
    assert Study.from_dict(study.to_dict()) == study
    options = study.scenario_options().airframe
    assert options.tail and not options.trimmed
    assert "trim" not in Study.from_dict(BASE).to_dict()["components"]  # None: as the tail


def test_every_shipped_description_loads_and_round_trips():
    assert set(BUILT_IN) | {"level_flight_min_energy"} <= set(shipped_studies())
    for name in shipped_studies():
        study = load_study(name)
        assert Study.from_dict(study.to_dict()) == study
        assert study.description


@pytest.mark.parametrize("data, key, allowed", [
    ({"problem": DROP}, "problem", "required"),
    ({"problem": "XTP"}, "problem", "allowed: DP, TP, DTP"),
    ({"problem": "DP", "objective": "min_time"}, "objective", "flight time is fixed"),
    ({"colour": "red"}, "colour", "unknown key; allowed: name, description, problem"),
    ({"resolution": {"nfe": 0}}, "resolution.nfe", ""),
    ({"resolution": {"ncp": 9}}, "resolution.ncp", "[1, 5]"),
    ({"resolution": {"wing_mesh": [3, 10]}}, "resolution.wing_mesh", "odd"),
    ({"resolution": {"start": "warm"}}, "resolution.start", "allowed: auto, coarse, polar"),
    ({"resolution": {"grid": 3}}, "resolution.grid", "allowed: nfe, ncp, wing_mesh, start"),
    ({"components": {"propulsion": "jet"}}, "components.propulsion", "'electric', 'thrust_control'"),
    ({"components": {"tail": "no"}}, "components.tail", "True, False"),
    ({"components": {"fixed_mass_kg": -1.0}}, "components.fixed_mass_kg", ""),
    ({"components": {"tail": False, "trim": True}}, "components.trim", "needs the tail"),
    ({"components": {"trim": "on"}}, "components.trim", "allowed: None (as tail), True, False"),
    ({"objective": {"mission": "min_energy", "kind": "final", "quantity": "mass"}}, "objective.quantity",
     "allowed: battery_energy_used, distance"),
    ({"components": {"wings": 2}}, "components.wings", "allowed: tail, sizing, propulsion"),
    ({"components": {"thrust_control": {"efficiency": 1.5}}}, "components.thrust_control.efficiency", ""),
    ({"components": {"thrust_control": {"power_W": 1.0}}}, "components.thrust_control.power_W",
     "allowed: thrust_min_N, thrust_max_N, efficiency"),
    ({"components": {"tail": False}, "free_design": {"tail_span": True}}, "free_design", "no tail"),
    ({"free_design": {"wing_spam": True}}, "free_design", "allowed names: wing_span"),
    ({"free_design": {"wing_span": [2.0]}}, "free_design.wing_span", "[lower, upper]"),
    ({"free_design": {"wing_span": [3.0, 2.0]}}, "free_design.wing_span", "lower < upper"),
    ({"level_leg": {"distance_m": 1000.0}}, "level_leg", "only with objective 'min_energy_level'"),
    ({"objective": "min_energy_level", "level_leg": {"distance_m": -1.0}}, "level_leg.distance_m", ""),
    ({"objective": "min_energy_level", "level_leg": {"length_m": 1.0}}, "level_leg.length_m",
     "allowed: distance_m"),
    ({"overrides": {"wing": {"span_m": -3.0}}}, "overrides.wing.span_m", "out of range"),
    ({"overrides": {"wing.spam_m": 3.0}}, "overrides.wing.spam_m", "unknown override path"),
    ({"overrides": {"mission.problem": "TP"}}, "overrides.mission.problem", "set by the study"),
])
def test_bad_keys_and_values_name_the_key_path_and_what_is_allowed(data, key, allowed):
    with pytest.raises(ConfigError) as caught:
        Study.from_dict({k: v for k, v in {**BASE, **data}.items() if v is not DROP})
    assert caught.value.field == key or caught.value.field.startswith(key + ".")  # e.g. wing_mesh.num_y
    assert allowed in caught.value.allowed


def test_a_bad_description_on_the_command_line_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('problem = "DTP"\nobjective = "min_energy"\n[components]\npropulsion = "jet"\n')
    out = tmp_path / "out"
    assert main(["run", "--study", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "components.propulsion" in err and "'electric', 'thrust_control'" in err
    assert main(["run", "--study", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert "shipped: dp_max_range" in capsys.readouterr().err
    assert main(["run", "--study", "dtp_min_energy", "--objective", "min-time", "--out", str(out)]) == 2
    assert "--objective: not with --study" in capsys.readouterr().err
    assert main(["run", "--out", str(out)]) == 2
    assert "--problem, --objective (or --study)" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_the_shipped_dtp_min_energy_description_gives_the_flags_optimum(solve_and_certify):
    study = load_study("dtp_min_energy").with_resolution(**COARSE)
    by_study = study.prepare()
    solve_and_certify(by_study)
    options = ScenarioOptions(nfe=COARSE["nfe"], airframe=AirframeOptions(wing_mesh=COARSE["wing_mesh"]))
    config = load_config(overrides={"mission.problem": "DTP", "mission.objective": "min_energy"})
    direct = prepare(config, "DTP", "min_energy", options)
    solve_and_certify(direct)
    assert by_study.objective_value() == pytest.approx(direct.objective_value(), rel=1e-9)


def test_the_wheel_ships_the_descriptions():
    import tomllib

    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    setuptools = project["tool"]["setuptools"]
    assert "uav_pyomo.studies" in setuptools["packages"]
    assert setuptools["package-data"]["uav_pyomo.studies"] == ["*.toml"]


@pytest.mark.slow
def test_run_with_a_shipped_study_writes_an_optimal_folder_at_the_flags_resolution(tmp_path):
    import json

    out = tmp_path / "tp"
    assert main(["run", "--study", "tp_min_energy", "--nfe", "4", "--mesh", "2", "7", "--quiet",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"]["optimal"] and summary["kkt"]["passed"]
    configuration = json.loads((out / "configuration.json").read_text())
    assert configuration["mission"]["problem"] == "TP"
    record = load_study("tp_min_energy").with_resolution(**COARSE).run()
    assert record.outcome == "optimal"
    assert summary["run_options"] == record.summary["run_options"]
    assert (summary["run_options"]["nfe"], summary["run_options"]["wing_mesh"]) == ({"climb": 4}, [2, 7])
    assert summary["objective"]["value"] == pytest.approx(record.summary["objective"]["value"], rel=1e-9)
