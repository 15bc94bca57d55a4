"""The command line's airframe components (``--no-tail``, ``--no-trim``, ``--no-sizing``,
``--propulsion``, ``--thrust-range``, ``--thrust-efficiency``, ``--fixed-mass``) and objective
choice (``--minimize``, ``--maximize``): each reaches the model the package's scenarios build,
bad values and combinations exit 2 naming the option before anything is built, configuration
values the blocks reject are refused by the configuration first, and a wing-only thrust-control
climb run from the command line is a certified optimum that flies at its fixed weight."""

from __future__ import annotations

import dataclasses
import json
import math

import pandas as pd
import pyomo.environ as pyo
import pytest

import uav_pyomo.scenarios.run as run_module
from uav_pyomo.blocks.block_tools import field_domain
from uav_pyomo.blocks.propulsion import BatteryConfig, EscConfig, MotorConfig, PropellerConfig
from uav_pyomo.blocks.structures import SparMaterial
from uav_pyomo.cli import main
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.results.files import config_hash
from uav_pyomo.dae.performance import ThrustControlPropulsion
from uav_pyomo.scenarios.airframe import SIZING
from uav_pyomo.scenarios.objectives import ObjectiveSpec
from uav_pyomo.scenarios.registry import RunOptions
from uav_pyomo.scenarios.studies import point_hash
from uav_pyomo.scenarios.study_description import Components

#: The cheapest resolution a package scenario builds at (nothing is solved by the build tests).
BUILD_ONLY = ("--nfe", "2", "--mesh", "2", "7", "--quiet")
TP_CLIMB = ("run", "--problem", "tp", "--objective", "min-energy")


class Built(Exception):
    """Raised instead of the run with the problem the command line's builder built."""


@pytest.fixture
def build(monkeypatch, tmp_path):
    """``build(*options)``: the problem ``uav-pyomo run <options>`` builds (nothing solved), by
    replacing the run pipeline with the build alone."""

    def build_only(builder, config, options, **_):
        raise Built(builder(config, options))

    monkeypatch.setattr(run_module, "run_problem", build_only)

    def built(*options):
        with pytest.raises(Built) as caught:
            main([*options, *BUILD_ONLY, "--out", str(tmp_path / "never")])
        return caught.value.args[0]

    return built


def test_the_default_airframe_is_built_without_component_options(build):
    scenario = build(*TP_CLIMB)
    block = scenario.airframe.block
    assert block.aero.component("tail") is not None and block.component("trim") is not None
    assert SIZING in block.conditions
    assert scenario.phase.block.aircraft.component("battery_current") is not None
    assert pyo.value(block.flight_mass) == pytest.approx(pyo.value(block.mass.total_mass), rel=1e-15)
    assert scenario.options.objective_spec is None


def test_no_tail_builds_a_wing_only_aircraft(build):
    scenario = build(*TP_CLIMB, "--no-tail")
    block = scenario.airframe.block
    assert scenario.airframe.options.surfaces == ("wing",)
    assert block.aero.component("tail") is None and block.aero.component("tail_incidence") is None
    assert block.component("trim") is None and block.component("static_margin") is None


def test_no_trim_flies_the_tail_at_its_configured_incidence(build):
    scenario = build(*TP_CLIMB, "--no-trim")
    airframe = scenario.airframe
    assert airframe.block.aero.component("tail") is not None and airframe.block.component("trim") is None
    incidence = airframe.block.aero.tail_incidence
    assert all(incidence[c].fixed and incidence[c].value == 0.0 for c in airframe.flown_conditions)


def test_no_sizing_builds_no_pull_up(build):
    scenario = build(*TP_CLIMB, "--no-sizing")
    assert SIZING not in scenario.airframe.block.conditions
    assert SIZING in build(*TP_CLIMB).airframe.block.conditions


def test_thrust_control_builds_the_thrust_model_with_the_given_bounds_and_efficiency(build):
    scenario = build(*TP_CLIMB, "--propulsion", "thrust-control", "--thrust-range", "-5", "30",
                     "--thrust-efficiency", "0.5")
    assert scenario.airframe.options.thrust_control == ThrustControlPropulsion(-5.0, 30.0, 0.5)
    aircraft = scenario.phase.block.aircraft
    assert aircraft.component("battery_current") is None and aircraft.component("battery_energy_capacity") is None
    # the thrust is the control between the bounds: T = T_min + s (T_max - T_min)
    node = list(scenario.phase.block.tau)[-1]
    scenario.phase.control("throttle")[node].set_value(0.5)
    assert pyo.value(aircraft.thrust[node]) == pytest.approx(-5.0 + 0.5 * 35.0, rel=1e-12)


def test_fixed_mass_is_the_mass_the_dynamics_fly(build):
    scenario = build(*TP_CLIMB, "--fixed-mass", "4.2")
    assert pyo.value(scenario.airframe.block.flight_mass) == pytest.approx(4.2, rel=1e-15)
    assert pyo.value(scenario.phase.block.aircraft.mass) == pytest.approx(4.2, rel=1e-15)


def test_minimize_weights_become_the_weighted_objective(build):
    scenario = build(*TP_CLIMB, "--minimize", "energy=0.25,time=0.75,time_ref_s=30")
    assert scenario.options.objective_spec == ObjectiveSpec(kind="weighted", energy_weight=0.25,
                                                            time_weight=0.75, time_ref_s=30.0)
    phase = scenario.phase
    phase.final("battery_energy_used").set_value(8000.0)
    phase.block.duration.set_value(15.0)
    assert pyo.value(scenario.model.objective_physical) == pytest.approx(0.25 * 8000 / 1e4 + 0.75 * 15 / 30)
    assert scenario.objective_units == ""


def test_maximize_a_final_quantity(build):
    scenario = build(*TP_CLIMB, "--maximize", "airspeed")
    assert scenario.options.objective_spec == ObjectiveSpec(kind="final", quantity="airspeed", sense="maximize")
    assert scenario.model.objective.sense == pyo.maximize
    assert scenario.objective_units == "m/s"


def test_component_options_override_a_study_description(build):
    scenario = build("run", "--study", "tp_min_energy", "--no-tail", "--maximize", "distance")
    assert (scenario.problem, scenario.objective) == ("TP", "min_energy")
    assert scenario.airframe.block.aero.component("tail") is None
    assert scenario.options.objective_spec.quantity == "distance"
    # the level-flight study's own components stay where no option is given
    level = build("run", "--study", "level_flight_min_energy", "--thrust-efficiency", "0.5")
    options = level.airframe.options
    assert (options.tail, options.sizing, options.propulsion) == (False, False, "thrust_control")
    assert options.thrust_control.efficiency == 0.5 and options.thrust_control.thrust_max_N == 30.0


@pytest.fixture
def trimmed_study(tmp_path):
    path = tmp_path / "trimmed.toml"
    path.write_text('problem = "TP"\nobjective = "min_energy"\n[components]\ntrim = true\n')
    return str(path)


@pytest.mark.parametrize("options, message", [
    (("--thrust-range", "0", "30"), "--thrust-range: only with --propulsion thrust-control"),
    (("--propulsion", "electric", "--thrust-efficiency", "0.5"),
     "--thrust-efficiency: only with --propulsion thrust-control"),
    (("--propulsion", "thrust-control", "--thrust-range", "30", "10"),
     "--thrust-range: thrust_max_N = 10.0: must be positive and above thrust_min_N = 30 N"),
    (("--propulsion", "thrust-control", "--thrust-efficiency", "1.5"),
     "--thrust-efficiency: efficiency = 1.5: out of range; allowed range (0, 1]"),
    (("--fixed-mass", "0"), "--fixed-mass: components.fixed_mass_kg = 0.0: None or a number; out of range; "
                            "allowed range (0, 1000) kg"),
    (("--no-tail", "--free-design", "wing_twist_cp", "tail_span"),
     "--free-design, --no-tail: free_design = ['wing_twist_cp', 'tail_span']: names tail_span, but the "
     "aircraft has no tail"),
    (("--propulsion", "jet"), "--propulsion: invalid choice: 'jet' (choose from 'electric', 'thrust-control')"),
    (("--minimize", "speed"), "--minimize: objective.quantity = 'speed': required with kind 'final'; "
                              "allowed: battery_energy_used, distance"),
    (("--minimize", "energy=1,power=2"), "--minimize: objective.power = 'power=2': unknown term of a weighted "
                                         "sum; allowed: energy, time, energy_ref_J, time_ref_s"),
    (("--minimize", "energy=1,energy=2"), "--minimize: objective.energy_weight = 'energy=1,energy=2': energy "
                                          "given twice"),
    (("--minimize", "energy=0,time=0"), "energy_weight and time_weight may not both be 0"),
    (("--minimize", "time=-1"), "--minimize: objective.time_weight = -1.0: required with kind 'weighted': a "
                                "finite number >= 0"),
    (("--maximize", "energy=1"), "--maximize: objective.sense = 'maximize': a weighted sum of energy and time "
                                 "is minimised"),
    (("--minimize", "duration", "--maximize", "distance"), "not allowed with argument"),
])
def test_bad_component_and_objective_options_exit_2_naming_the_option(build, tmp_path, capsys, options,
                                                                       message):
    out = tmp_path / "bad"
    assert main([*TP_CLIMB, *options, *BUILD_ONLY, "--out", str(out)]) == 2  # `build`: no run
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error
    assert not out.exists()


def test_an_option_clashing_with_the_description_names_both(build, tmp_path, capsys, trimmed_study):
    out = tmp_path / "bad"
    assert main(["run", "--study", trimmed_study, "--no-tail", *BUILD_ONLY, "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "--no-tail: components.trim = True: True needs the tail" in error
    assert not out.exists()


#: Configuration values a block rejects, by the block's own domain (issue 26, item 3): the
#: command line refuses each with exit 2, before a build, naming the key and the block's range.
BLOCK_DOMAIN_VALUES = [
    ("materials.aluminium.yield_stress_Pa", "1e11", SparMaterial, "yield_stress_Pa"),
    ("materials.aluminium.density_kg_per_m3", "1e6", SparMaterial, "density_kg_per_m3"),
    ("materials.carbon_fibre.youngs_modulus_Pa", "1e13", SparMaterial, "youngs_modulus_Pa"),
    ("materials.carbon_fibre.shear_modulus_Pa", "0", SparMaterial, "shear_modulus_Pa"),
    ("materials.carbon_fibre.safety_factor", "0.9", SparMaterial, "safety_factor"),
    ("battery.cells_in_series", "0", BatteryConfig, "cells_in_series"),
    ("battery.min_state_of_charge", "1", BatteryConfig, "min_state_of_charge"),
    ("battery.specific_energy_Wh_per_kg", "1001", BatteryConfig, "specific_energy_Wh_per_kg"),
    ("esc.efficiency", "0", EscConfig, "efficiency"),
    ("motor.resistance_ohm", "0", MotorConfig, "resistance_ohm"),
    ("propeller.diameter_m", "0", PropellerConfig, "diameter_m"),
    ("propeller.induced_power_factor", "0.5", PropellerConfig, "induced_power_factor"),
]


@pytest.mark.parametrize("key, value, block, field", BLOCK_DOMAIN_VALUES,
                         ids=[f"{key}={value}" for key, value, _, _ in BLOCK_DOMAIN_VALUES])
def test_a_value_the_block_rejects_exits_2_with_the_blocks_range(build, tmp_path, capsys, key, value, block,
                                                                  field):
    domain = field_domain(block, field)
    out = tmp_path / "bad"
    assert main([*TP_CLIMB, "--set", f"{key}={value}", *BUILD_ONLY, "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert f"error: {key} = " in error and domain.describe() in error and "Traceback" not in error
    assert not out.exists()


@pytest.mark.parametrize("override, message", [
    ("battery.ocv_exp_rate=35", "battery.ocv_polynomial_V = [3.685, 0.2156, -0.1178, 0.3201]: the cell OCV curve "
                                "(this polynomial, ocv_exp_coefficient_V = -1.031 V and ocv_exp_rate = 35)"),
    ("motor.no_load_current_A=1000", "motor.no_load_current_A = 1000.0: must be < max_current_A = 60.0 A"),
    ("propeller.thrust_coefficients=[0,0,0]", "propeller.thrust_coefficients[0] = 0.0: the static thrust "
                                              "coefficient must be > 0"),
    ("wing.spar.thickness_cp_m=[0.02,0.02]", "wing.spar.thickness_cp_m[0] = 0.02: must be <= radius_cp_m[0]"),
])
def test_a_combination_the_block_rejects_exits_2_naming_the_values(build, tmp_path, capsys, override, message):
    """The blocks' checks across fields (a curve, a current, a coefficient, a wall in its tube) are
    the configuration's too: exit 2 naming the key and the values involved, no traceback."""
    out = tmp_path / "bad"
    assert main([*TP_CLIMB, "--set", override, *BUILD_ONLY, "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error and not out.exists()


@pytest.mark.parametrize("mesh, message", [(("1", "7"), "mesh.num_x"), (("3", "63"), "mesh.num_y"),
                                           (("3", "8"), "mesh.num_y")])
def test_a_mesh_the_blocks_cannot_build_exits_2(build, tmp_path, capsys, mesh, message):
    out = tmp_path / "bad"
    assert main([*TP_CLIMB, "--mesh", *mesh, "--quiet", "--out", str(out)]) == 2
    assert f"--mesh: {message}" in capsys.readouterr().err and not out.exists()


def test_the_components_and_the_spec_key_a_sweep_point():
    """A sweep point's key follows its components and objective spec; without them it is the key
    the study table already holds (studies run before resume)."""
    configuration = {"mission": {"problem": "TP"}}
    plain = RunOptions(nfe=4)
    keys = {point_hash(configuration, "TP", "min_energy", options) for options in (
        plain, RunOptions(nfe=4, components=Components(tail=False)),
        RunOptions(nfe=4, components=Components(sizing=False)),
        RunOptions(nfe=4, objective_spec=ObjectiveSpec(kind="final", quantity="distance", sense="maximize")))}
    assert len(keys) == 4
    # without components or spec: the key of the studies recorded before them
    assert point_hash(configuration, "TP", "min_energy", plain) == config_hash(
        {"configuration": configuration, "problem": "TP", "objective": "min_energy", "duration_max_s": None,
         "run_options": {"nfe": 4, "mesh": None, "start": "auto"}})


def test_a_wing_only_thrust_control_climb_from_the_command_line_is_certified_and_flies_its_weight(tmp_path):
    """TP climb, wing 2 x 7, 4 elements, wing only, no sizing, thrust as the control, fixed 4.2 kg,
    minimising energy / 10 kJ + time / 60 s: optimal, certified, the spec and the components in
    summary.json, the objective their weighted sum, no tail rows, and at the steady level start
    lift + T sin(alpha) = the fixed weight."""
    out = tmp_path / "wing_only"
    code = main([*TP_CLIMB, "--nfe", "4", "--mesh", "2", "7", "--no-tail", "--no-sizing",
                 "--propulsion", "thrust-control", "--thrust-range", "0", "30", "--fixed-mass", "4.2",
                 "--minimize", "energy=1,time=1", "--quiet", "--out", str(out)])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"]["optimal"] and summary["status"]["termination_condition"] == "optimal"
    assert summary["kkt"]["passed"] and summary["kkt"]["stationarity_relative"] < 1e-6
    details = summary["details"]
    assert details["objective_spec"] == {"kind": "weighted", "sense": "minimize", "energy_weight": 1.0,
                                         "time_weight": 1.0, "energy_ref_J": 1e4, "time_ref_s": 60.0}
    assert details["components"] == {"tail": False, "trim": False, "sizing": False, "propulsion": "thrust_control",
                                     "fixed_mass_kg": 4.2, "thrust_control": {"thrust_min_N": 0.0,
                                                                              "thrust_max_N": 30.0,
                                                                              "efficiency": 0.6}}
    energy_J = details["battery_energy_used_Wh"] * 3600.0
    assert summary["objective"]["units"] == ""
    assert summary["objective"]["value"] == pytest.approx(energy_J / 1e4 + details["duration_s"] / 60.0, rel=1e-9)
    assert set(pd.read_csv(out / "spanwise.csv")["surface"]) == {"wing"}
    trajectory = pd.read_csv(out / "trajectory.csv")
    assert trajectory["tail_incidence_deg"].isna().all()
    start = trajectory.iloc[0]
    assert start["flight_path_angle_deg"] == 0.0
    weight = 4.2 * STANDARD_GRAVITY_M_PER_S2
    lift = start["lift_N"] + start["thrust_N"] * math.sin(math.radians(start["alpha_deg"]))
    assert lift == pytest.approx(weight, rel=1e-6)
    # thrust within the given bounds, power T V / eta (no battery model)
    assert trajectory["thrust_N"].between(-1e-6, 30.0 + 1e-6).all()
    assert trajectory["battery_power_W"].to_numpy() == pytest.approx(
        (trajectory["thrust_N"] * trajectory["airspeed_m_per_s"] / 0.6).to_numpy(), rel=1e-8)


def test_a_swept_study_carries_its_components_and_the_options_over_them(monkeypatch, tmp_path):
    """``sweep --study``: every point poses the description's problem and resolution with the
    component and objective options given over its own (nothing run)."""
    import uav_pyomo.scenarios.studies as studies

    def no_run(study_dir, points, **_):
        raise Built(points)

    monkeypatch.setattr(studies, "sweep", no_run)
    with pytest.raises(Built) as caught:
        main(["sweep", "--study", "tp_min_energy", "--no-sizing", "--maximize", "distance", "--nfe", "4",
              "--vary", "battery.mass_kg=1.2,1.4", "--workers", "0", "--out", str(tmp_path / "s")])
    points = caught.value.args[0]
    assert [(p.problem, p.objective, p.values["battery.mass_kg"]) for p in points] == [
        ("TP", "min_energy", 1.2), ("TP", "min_energy", 1.4)]
    options = points[0].options
    assert options.nfe == 4 and options.components == Components(sizing=False)
    assert options.objective_spec == ObjectiveSpec(kind="final", quantity="distance", sense="maximize")
    assert len({p.key for p in points}) == 2


@pytest.mark.slow
def test_a_sweep_with_components_and_a_weighted_objective_records_them(tmp_path):
    """A wing-only thrust-control climb swept over the target altitude, minimising energy / 10 kJ
    + time / 60 s: every point optimal and certified, its spec and components in study.csv and
    in its summary.json, and the higher climb costs more of both."""
    out = tmp_path / "sweep"
    code = main(["sweep", "--problem", "tp", "--objective", "min-energy", "--nfe", "4", "--mesh", "2", "7",
                 "--no-tail", "--no-sizing", "--propulsion", "thrust-control", "--fixed-mass", "4.2",
                 "--minimize", "energy=1,time=1", "--vary", "mission.climb.target_altitude_m=80,100",
                 "--workers", "0", "--quiet", "--out", str(out)])
    assert code == 0
    table = pd.read_csv(out / "study.csv").sort_values("mission.climb.target_altitude_m")
    assert table["optimal"].all() and table["kkt_passed"].all()
    assert set(table["objective_spec"]) == {"minimize 1 E / 10000 J + 1 t / 60 s"}
    assert json.loads(table["components"].iloc[0]) == dataclasses.asdict(
        Components(tail=False, sizing=False, propulsion="thrust_control", fixed_mass_kg=4.2))
    for folder in table["folder"]:
        details = json.loads((out / folder / "summary.json").read_text())["details"]
        assert details["objective_spec"]["kind"] == "weighted" and details["components"]["tail"] is False
    low, high = table.to_dict("records")
    assert high["objective_value"] > low["objective_value"]
    assert high["battery_energy_used_Wh"] > low["battery_energy_used_Wh"] and high["duration_s"] > low["duration_s"]


def test_a_fronts_points_are_built_with_the_component_options(monkeypatch, tmp_path):
    """``pareto --no-tail --fixed-mass 4.2``: the front's options carry the components, and its
    interior points (minimum energy under a duration bound) build the wing-only aircraft."""
    import uav_pyomo.scenarios.studies as studies

    def no_run(study_dir, base, problem, count, options, **_):
        raise Built(base, problem, options)

    monkeypatch.setattr(studies, "pareto_study", no_run)
    with pytest.raises(Built) as caught:
        main(["pareto", "--objectives", "min-energy", "min-time", "--problem", "tp", "--no-tail",
              "--fixed-mass", "4.2", "--nfe", "2", "--mesh", "2", "7", "--workers", "0",
              "--out", str(tmp_path / "front")])
    base, problem, options = caught.value.args
    assert options.components == Components(tail=False, fixed_mass_kg=4.2) and options.objective_spec is None
    bounded = studies.bounded_duration_builder(20.0)(base.with_overrides({"mission.problem": "TP"}), options)
    assert bounded.airframe.block.aero.component("tail") is None
    assert pyo.value(bounded.airframe.block.flight_mass) == pytest.approx(4.2, rel=1e-15)


def test_a_front_refuses_an_objective_spec(tmp_path, capsys):
    """The front poses its own two objectives: ``--minimize`` is not one of its options."""
    out = tmp_path / "front"
    assert main(["pareto", "--objectives", "min-energy", "min-time", "--minimize", "energy=1",
                 "--workers", "0", "--out", str(out)]) == 2
    assert "unrecognized arguments: --minimize energy=1" in capsys.readouterr().err and not out.exists()
