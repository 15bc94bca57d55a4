"""The airframe's components on and off (``AirframeOptions.tail``, ``trim``, ``sizing``,
``propulsion``, ``fixed_mass_kg``): validation, what is built, and a wing-only thrust-control
climb and an untrimmed climb solved to certified optima at a coarse setting (wing 2 x 7, 4
elements)."""

from __future__ import annotations

import math

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.opt import check_optimal_termination

from uav_pyomo.config import ConfigError, load_config
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2
from uav_pyomo.dae.performance import BRAKING_SMOOTHING_N, ThrustControlPropulsion
from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.scenarios.airframe import SIZING, AirframeOptions
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.solver import assert_kkt

WING_ONLY = dict(tail=False, sizing=False, propulsion="thrust_control", fixed_mass_kg=4.2)


@pytest.fixture(scope="module")
def config():
    return load_config()


def coarse(**airframe) -> ScenarioOptions:
    return ScenarioOptions(nfe=4, airframe=AirframeOptions(wing_mesh=(2, 7), **airframe))


@pytest.mark.parametrize("field, value, words", [
    ("tail", "no", "allowed: True, False"),
    ("sizing", 0, "allowed: True, False"),
    ("propulsion", "jet", "'electric', 'thrust_control'"),
    ("fixed_mass_kg", -1.0, "allowed range"),
    ("thrust_control", 3.0, "ThrustControlPropulsion"),
    ("trim", "yes", "allowed: None (as tail), True, False"),
])
def test_each_component_option_is_checked_by_name(field, value, words):
    with pytest.raises(ConfigError, match=field) as err:
        AirframeOptions(**{field: value})
    assert words in str(err.value)


def test_a_wing_only_aircraft_cannot_free_the_tail():
    with pytest.raises(ConfigError, match="free_design.*tail_span.*tail=False"):
        AirframeOptions(tail=False, free_design=("wing_twist_cp", "tail_span"))
    # the default design list drops the tail families
    assert not any(f.startswith("tail") for f in AirframeOptions(tail=False).free_families)


@pytest.mark.parametrize("low, high", [(5.0, 3.0), (-2.0, -1.0)])
def test_thrust_bounds_must_leave_positive_thrust(low, high):
    with pytest.raises(DomainError, match="thrust_max_N"):
        ThrustControlPropulsion(thrust_min_N=low, thrust_max_N=high)
    with pytest.raises(DomainError, match="efficiency"):
        ThrustControlPropulsion(efficiency=1.5)


def test_thrust_control_power_is_thrust_power_over_efficiency_and_braking_is_free():
    model = ThrustControlPropulsion(thrust_min_N=0.0, thrust_max_N=40.0, efficiency=0.5)
    thrust, power = model.numpy_thrust_and_power(np.array([0.0, 0.25, 1.0]), 30.0, 100.0)
    assert thrust == pytest.approx([0.0, 10.0, 40.0])
    assert power == pytest.approx(thrust * 30.0 / 0.5, rel=1e-15)
    braking = ThrustControlPropulsion(thrust_min_N=-10.0, thrust_max_N=40.0, efficiency=0.5)
    thrust, power = braking.numpy_thrust_and_power(np.array([0.0, 0.2, 1.0]), 30.0, 100.0)
    assert thrust == pytest.approx([-10.0, 0.0, 40.0])
    # braking costs nothing, the smoothing at T = 0 is e V / (2 eta)
    assert power[0] == pytest.approx(0.0, abs=1e-3)
    assert power[1] == pytest.approx(BRAKING_SMOOTHING_N * 30.0 / (2 * 0.5), rel=1e-12)
    assert power[2] == pytest.approx(40.0 * 30.0 / 0.5, abs=1e-4)


@pytest.mark.slow  # builds a scenario
def test_a_wing_only_thrust_control_airframe_builds_without_tail_sizing_or_battery(config):
    scenario = Scenario(config, "DTP", "min_energy", coarse(**WING_ONLY))
    b = scenario.airframe.block
    conditions = list(b.conditions)
    # the nodes and the steady start only: no sizing pull-up, no static-margin twins
    assert len(conditions) == 4 * 3 + 1 and SIZING not in conditions
    assert not any(c.endswith("_np") for c in conditions)
    for absent in ("trim", "static_margin", "twin_condition_link", "sizing_lift_balance",
                   "tail_strip_reynolds_range", "tail_spar_mass_link"):
        assert b.component(absent) is None, absent
    assert b.aero.component("tail") is None and b.aero.component("tail_incidence") is None
    aircraft = scenario.phase.block.aircraft
    assert aircraft.component("battery_current") is None
    assert aircraft.component("battery_energy_capacity") is None
    assert pyo.value(aircraft.mass) == pytest.approx(4.2)
    assert not any(name.startswith("tail") for name, _, _ in scenario.airframe.design_variables())
    for con in scenario.model.component_objects(pyo.Constraint, active=True):
        assert con.doc, con.name


@pytest.mark.slow  # builds a scenario
def test_the_default_airframe_keeps_every_component(config):
    scenario = Scenario(config, "TP", "min_energy", coarse())
    b = scenario.airframe.block
    assert SIZING in b.conditions and b.component("trim") is not None
    assert b.component("static_margin") is not None and b.aero.component("tail") is not None
    assert scenario.phase.block.aircraft.component("battery_current") is not None
    # the flight mass is the mass balance's
    assert pyo.value(b.flight_mass) == pytest.approx(pyo.value(b.mass.total_mass), rel=1e-15)


def test_trim_needs_the_tail_and_defaults_to_it():
    with pytest.raises(ConfigError, match="trim.*needs the tail"):
        AirframeOptions(tail=False, trim=True)
    assert AirframeOptions().trimmed and not AirframeOptions(tail=False).trimmed
    assert not AirframeOptions(trim=False).trimmed


@pytest.mark.slow  # builds a scenario
def test_an_untrimmed_tail_is_built_at_a_fixed_incidence_without_trim_rows(config):
    scenario = Scenario(config, "TP", "min_energy", coarse(trim=False))
    airframe = scenario.airframe
    b = airframe.block
    assert b.component("trim") is None
    # the tail is there: surface, spar and static margin (its twins follow their bases)
    assert b.aero.component("tail") is not None and b.component("tail_spar_mass_link") is not None
    assert b.component("static_margin") is not None
    incidence = b.aero.tail_incidence
    for c in airframe.flown_conditions:
        assert incidence[c].fixed and incidence[c].value == 0.0, c
    for twin in airframe.twins.values():
        assert not incidence[twin].fixed
    # no trim margin: the only incidence bounds are on the (free) twins, which have none
    assert all(incidence[c].lb is None and incidence[c].ub is None for c in airframe.twins.values())
    assert not any("tail incidence" in r.name for r in scenario.requirements())


@pytest.mark.slow
def test_an_untrimmed_climb_is_a_certified_optimum_with_an_unbalanced_moment(config):
    scenario = Scenario(config, "TP", "min_energy", coarse(trim=False))
    scenario.initialize()
    results = scenario.solve()
    assert check_optimal_termination(results)
    assert_kkt(scenario.model, results)
    vlm = scenario.airframe.block.aero.vlm
    weight_chord = pyo.value(scenario.airframe.block.flight_mass) * STANDARD_GRAVITY_M_PER_S2 \
        * pyo.value(scenario.airframe.block.aero.wing.root_chord)
    moments = [abs(pyo.value(vlm.pitching_moment[c])) for c in scenario.airframe.flown_conditions]
    # nothing balances it: the moment about the CG is a sizeable fraction of weight x root chord
    # (about 0.44 on the default data)
    assert max(moments) > 0.1 * weight_chord
    assert scenario.flight_worthiness().values["min_trim_margin_deg"] > 0.0


@pytest.fixture(scope="module")
def wing_only_climb(config):
    scenario = Scenario(config, "TP", "min_energy", coarse(**WING_ONLY))
    scenario.initialize()
    results = scenario.solve()
    return scenario, results


@pytest.mark.slow
def test_a_wing_only_thrust_control_climb_is_a_certified_optimum(wing_only_climb):
    scenario, results = wing_only_climb
    assert check_optimal_termination(results)
    assert_kkt(scenario.model, results)
    phase = scenario.phase
    b = phase.block
    aircraft = b.aircraft
    tau = list(b.tau)
    weight = 4.2 * STANDARD_GRAVITY_M_PER_S2
    speed = phase.values("airspeed")
    alpha = phase.values("angle_of_attack")
    thrust = np.array([pyo.value(aircraft.thrust[t]) for t in tau])
    power = np.array([pyo.value(aircraft.battery_power[t]) for t in tau])
    # thrust within its bounds, battery power T V / eta at every node
    tc = scenario.airframe.options.thrust_control
    assert np.all(thrust >= tc.thrust_min_N - 1e-6) and np.all(thrust <= tc.thrust_max_N + 1e-6)
    assert power == pytest.approx(thrust * speed / tc.efficiency, rel=1e-9)
    # the energy is the integral of the power (Radau quadrature of the collocated ODE)
    energy = phase.values("battery_energy_used")
    assert energy[-1] == pytest.approx(scenario.objective_value(), rel=1e-12)
    assert energy[-1] > weight * (scenario.config.mission.climb.target_altitude_m
                                  - scenario.config.mission.initial_state.altitude_m) / tc.efficiency
    # the normal equation of motion at the steady ends carries the fixed weight (lift + T sin a = W)
    lift = np.array([pyo.value(aircraft.lift[t]) for t in tau])
    for k in (0, len(tau) - 1):
        assert lift[k] + thrust[k] * math.sin(alpha[k]) == pytest.approx(weight, rel=1e-6)
    # no stall at any flown condition: the wing's sectional cl below cl_max
    af = scenario.airframe.block
    cl = af.aero.vlm.surface["wing"].sectional_cl
    ratio = max(pyo.value(cl[c, j]) / pyo.value(af.wing_section.cl_max[c, j]) for c, j in cl)
    assert ratio < 1.0


@pytest.mark.slow
def test_the_wing_only_results_are_reported_without_tail_or_battery(wing_only_climb):
    scenario, _ = wing_only_climb
    tables = scenario.tables()
    trajectory, spanwise = tables["trajectory"], tables["spanwise"]
    assert set(spanwise["surface"]) == {"wing"} and set(tables["planform"]["surface"]) == {"wing"}
    assert trajectory["tail_incidence_deg"].isna().all() and trajectory["state_of_charge"].isna().all()
    # the load factor is L / W of the fixed mass: at the steady start L + T sin(alpha) = W
    start = trajectory.iloc[0]
    thrust_share = start["thrust_N"] * math.sin(math.radians(start["alpha_deg"])) / (4.2 * STANDARD_GRAVITY_M_PER_S2)
    assert start["load_factor"] + thrust_share == pytest.approx(1.0, rel=1e-6)
    summary = scenario.summary()
    assert summary["tail_spar_mass_kg"] == 0.0
    assert summary["flight_worthiness_limits_violated"] == []
    assert summary["max_von_mises_over_allowable"] <= 1.0 + 1e-6
    assert set(scenario.figures()) >= {"planform_plot", "spanwise_lift_plot"}
