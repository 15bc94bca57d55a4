"""Objectives beyond the built-in ones (:class:`ObjectiveSpec`): validation, the study
description's ``objective`` table, and the weighted energy-time climb, whose ends are the
built-in minimum-energy and minimum-time optima and whose middle lies between them."""

from __future__ import annotations

import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.results.tables import units_text
from uav_pyomo.scenarios.airframe import AirframeOptions
from uav_pyomo.scenarios.objectives import ObjectiveSpec
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.scenarios.study_description import Study

COARSE = {"nfe": 4, "airframe": AirframeOptions(wing_mesh=(2, 7))}


def weighted(energy: float, time: float) -> ObjectiveSpec:
    return ObjectiveSpec(kind="weighted", energy_weight=energy, time_weight=time)


@pytest.mark.parametrize("fields, path", [
    ({"kind": "pareto"}, "objective.kind"),
    ({"kind": "final", "quantity": "airspeed", "sense": "max"}, "objective.sense"),
    ({"kind": "final"}, "objective.quantity"),
    ({"kind": "final", "quantity": "throttle"}, "objective.quantity"),
    ({"kind": "final", "quantity": "distance", "time_weight": 1.0}, "objective.time_weight"),
    ({"kind": "weighted", "energy_weight": 1.0}, "objective.time_weight"),
    ({"kind": "weighted", "energy_weight": -1.0, "time_weight": 1.0}, "objective.energy_weight"),
    ({"kind": "weighted", "energy_weight": 0.0, "time_weight": 0.0}, "objective.energy_weight"),
    ({"kind": "weighted", "energy_weight": 1.0, "time_weight": 0.0, "sense": "maximize"}, "objective.sense"),
    ({"kind": "weighted", "energy_weight": 1.0, "time_weight": 0.0, "time_ref_s": 0.0}, "objective.time_ref_s"),
    ({"kind": "weighted", "energy_weight": 1.0, "time_weight": 0.0, "quantity": "distance"}, "objective.quantity"),
    ({"kind": "weighted", "energy_weight": False, "time_weight": 1.0}, "objective.energy_weight"),
    ({"kind": "final", "quantity": ["distance"]}, "objective.quantity"),
    ({"kind": "final", "quantity": "distance", "energy_ref_J": 5e3}, "objective.energy_ref_J"),
])
def test_a_bad_spec_names_its_field(fields, path):
    with pytest.raises(ConfigError, match=path.replace(".", r"\.")):
        ObjectiveSpec(**fields)


def test_the_study_objective_table_round_trips_and_names_its_key_paths():
    spec = {"mission": "min_energy", "kind": "final", "quantity": "airspeed", "sense": "maximize"}
    study = Study.from_dict({"problem": "TP", "objective": spec})
    assert study.objective == "min_energy"
    assert study.objective_spec == ObjectiveSpec(kind="final", quantity="airspeed", sense="maximize")
    assert study.scenario_options().objective_spec == study.objective_spec
    assert Study.from_dict(study.to_dict()) == study
    blend = Study.from_dict({"problem": "TP", "objective": {"mission": "min_energy", "kind": "weighted",
                                                            "energy_weight": 1, "time_weight": 2}})
    assert blend.to_dict()["objective"] == {"mission": "min_energy", "kind": "weighted", "sense": "minimize",
                                            "energy_weight": 1, "time_weight": 2, "energy_ref_J": 1e4,
                                            "time_ref_s": 60.0}
    assert Study.from_dict(blend.to_dict()) == blend
    assert Study.from_dict({"problem": "TP", "objective": "min-time"}).objective_spec is None
    for table, path in [({"kind": "final", "quantity": "distance"}, "objective.mission"),
                        ({"mission": "max_speed", "kind": "final", "quantity": "distance"}, "objective.mission"),
                        ({"mission": "min_energy", "quantity": "distance"}, "objective.kind"),
                        ({"mission": "min_energy", "kind": "final", "quantity": "distance", "weight": 1},
                         "objective.weight")]:
        with pytest.raises(ConfigError, match=path.replace(".", r"\.")):
            Study.from_dict({"problem": "TP", "objective": table})


def test_the_objective_table_reads_from_toml(tmp_path):
    path = tmp_path / "blend.toml"
    path.write_text('problem = "TP"\n[objective]\nmission = "min_energy"\nkind = "weighted"\n'
                    'energy_weight = 0.25\ntime_weight = 0.75\ntime_ref_s = 30.0\n')
    study = Study.from_toml(path)
    assert study.objective_spec == ObjectiveSpec(kind="weighted", energy_weight=0.25, time_weight=0.75,
                                                 energy_ref_J=1e4, time_ref_s=30.0)


@pytest.mark.slow  # builds a scenario
def test_a_final_quantity_spec_builds_that_state_at_the_phase_end():
    spec = ObjectiveSpec(kind="final", quantity="airspeed", sense="maximize")
    scenario = Scenario(load_config(), "TP", "max_range", ScenarioOptions(objective_spec=spec, **COARSE))
    model = scenario.model
    assert model.objective.sense == pyo.maximize
    assert model.objective_physical.expr is scenario.phase.final("airspeed")
    assert scenario.objective_units == "m/s" == units_text(model.objective.expr)


@pytest.mark.slow  # builds a scenario
def test_the_weighted_sum_is_dimensionless_and_consistent_in_units():
    scenario = Scenario(load_config(), "TP", "min_energy", ScenarioOptions(objective_spec=weighted(0.5, 0.5), **COARSE))
    assert_units_consistent(scenario.model.objective_physical)
    assert pyo.units.get_units(scenario.model.objective_physical.expr) in (None, pyo.units.dimensionless)
    assert scenario.objective_units == "" == units_text(scenario.model.objective.expr)


def _solved(solve_and_certify, objective: str, spec: ObjectiveSpec | None = None) -> Scenario:
    """The TP climb of ``objective`` (and ``spec``) at :data:`COARSE`, optimal and certified."""
    scenario = Scenario(load_config(), "TP", objective, ScenarioOptions(objective_spec=spec, **COARSE))
    scenario.initialize()
    solve_and_certify(scenario)
    return scenario


def _energy_and_time(scenario: Scenario) -> tuple[float, float]:
    phase = scenario.phase
    return pyo.value(phase.final("battery_energy_used")), pyo.value(phase.block.duration)


@pytest.fixture(scope="module")
def climbs(solve_and_certify):
    def solved(*arguments):
        return _solved(solve_and_certify, *arguments)

    return {"min_energy": solved("min_energy"), "min_time": solved("min_time"),
            "energy_end": solved("min_energy", weighted(1.0, 0.0)),
            "time_end": solved("min_energy", weighted(0.0, 1.0)),
            "middle": solved("min_energy", weighted(0.5, 0.5))}


@pytest.mark.slow
def test_the_weighted_climb_ends_are_the_built_in_optima(climbs):
    ends = {name: _energy_and_time(scenario) for name, scenario in climbs.items()}
    assert ends["energy_end"][0] == pytest.approx(ends["min_energy"][0], rel=1e-6)
    assert ends["time_end"][1] == pytest.approx(ends["min_time"][1], rel=1e-6)


@pytest.mark.slow
def test_a_mid_weight_lies_between_the_ends_in_energy_and_in_time(climbs):
    (e_min, t_at_e_min), (e_at_t_min, t_min) = _energy_and_time(climbs["min_energy"]), \
        _energy_and_time(climbs["min_time"])
    energy, time = _energy_and_time(climbs["middle"])
    # a real trade: the two ends differ by more than the solver's tolerance in both
    assert e_at_t_min > e_min * 1.01 and t_at_e_min > t_min * 1.01
    assert e_min < energy < e_at_t_min
    assert t_min < time < t_at_e_min
    # and it is the weighted sum's value
    assert climbs["middle"].objective_value() == pytest.approx(0.5 * energy / 1e4 + 0.5 * time / 60.0, rel=1e-12)


@pytest.mark.slow
def test_the_summary_states_the_spec(climbs):
    scenario = climbs["middle"]
    summary = scenario.summary()
    assert summary["objective_spec"] == scenario.options.objective_spec.to_dict()
    assert summary["objective_name"] == "min_energy"
    assert "objective_spec" not in climbs["min_energy"].summary()
