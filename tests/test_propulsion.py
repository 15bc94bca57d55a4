"""Electric propulsion blocks: closed forms, momentum-theory bound, operating point, discharge."""

import dataclasses
import math

import numpy as np
import pyomo.dae as dae
import pyomo.environ as pyo
import pytest
from pyomo.core.expr.visitor import identify_variables
from pyomo.util.check_units import assert_units_consistent
from scipy.optimize import brentq

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.propulsion import (
    ChainConstants,
    build_battery,
    build_electric_propulsion,
    build_esc,
    build_motor,
    build_propeller,
    initialize_battery,
    initialize_electric_propulsion,
    initialize_motor,
    initialize_propeller,
    operating_point,
    solve_operating_point,
)
from uav_pyomo.config import load_config

RHO_SEA_LEVEL = 1.225  # kg/m^3, ISA


@pytest.fixture(scope="module")
def cfg():
    return load_config()


#: IPOPT's options of the chain's solves: tight, so that the closed forms compare with the model.
CHAIN_SOLVE_OPTIONS = {"tol": 1e-10}


def _free_vars_and_equalities(model):
    constraints = list(model.component_data_objects(pyo.Constraint, active=True))
    free = {id(v) for c in constraints for v in identify_variables(c.body) if not v.fixed}
    return len(free), sum(1 for c in constraints if c.equality)


def _chain(cfg, points, battery=None):
    """Chain at points = [(throttle, airspeed, soc), ...], inputs fixed, numpy-initialized."""
    m = pyo.ConcreteModel()
    m.prop = pyo.Block()
    build_electric_propulsion(m.prop, range(len(points)), battery or cfg.battery, cfg.esc, cfg.motor,
                              cfg.propeller)
    p = m.prop
    for c, (throttle, airspeed, soc) in enumerate(points):
        p.esc.throttle[c].fix(throttle)
        p.propeller.airspeed[c].fix(airspeed)
        p.propeller.air_density[c].fix(RHO_SEA_LEVEL)
        p.battery.state_of_charge[c].fix(soc)
    p.battery.battery_mass.fix((battery or cfg.battery).mass_kg)
    return m


# --- structure -------------------------------------------------------------------------------


def test_blocks_units_consistent_and_counts(cfg):
    m = pyo.ConcreteModel()
    m.b, m.e, m.mo, m.pr = pyo.Block(), pyo.Block(), pyo.Block(), pyo.Block()
    build_battery(m.b, [0, 1, 2], cfg.battery)
    build_esc(m.e, [0, 1, 2], cfg.esc)
    build_motor(m.mo, [0, 1, 2], cfg.motor)
    build_propeller(m.pr, [0, 1, 2], cfg.propeller)
    for blk in (m.b, m.e, m.mo, m.pr):
        assert_units_consistent(blk)
    count = lambda blk, kind: sum(1 for _ in blk.component_data_objects(kind))  # noqa: E731
    # per condition: battery soc, I, V_t (+ scalar mass); ESC 5; motor 4; propeller 6
    assert [count(b, pyo.Var) for b in (m.b, m.e, m.mo, m.pr)] == [3 * 3 + 1, 15, 12, 18]
    # battery: voltage balance + 2 limits; ESC 2; motor 2 + 2 limits; propeller 3
    assert [count(b, pyo.Constraint) for b in (m.b, m.e, m.mo, m.pr)] == [9, 6, 12, 9]
    for blk in (m.b, m.e, m.mo, m.pr):
        assert all(c.doc for c in blk.component_objects(pyo.Constraint))


def test_chain_is_square_with_its_inputs_fixed(cfg):
    m = _chain(cfg, [(0.5, 15.0, 0.9), (0.8, 10.0, 0.5)])
    assert_units_consistent(m)
    n_free, n_equalities = _free_vars_and_equalities(m)
    assert n_free == n_equalities == 2 * 14


# --- motor -----------------------------------------------------------------------------------


def test_motor_block_matches_closed_form(cfg, solve_and_certify):
    kv = cfg.motor.kv_rpm_per_V * 2 * math.pi / 60  # rad/s/V
    r, i0 = cfg.motor.resistance_ohm, cfg.motor.no_load_current_A
    # within the 60 A and 888 W limits; the last point generates (back-EMF above the voltage)
    points = [(6.0, 400.0), (10.0, 700.0), (14.8, 1060.0), (14.8, 1095.0), (12.0, 860.0), (10.0, 760.0)]
    m = pyo.ConcreteModel()
    m.motor = pyo.Block()
    build_motor(m.motor, range(len(points)), cfg.motor)
    for c, (voltage, omega) in enumerate(points):
        m.motor.voltage[c].fix(voltage)
        m.motor.rotational_speed[c].fix(omega)
    # start far from the answer so the solve, not the initializer, does the work
    initialize_motor(m.motor)
    for c in range(len(points)):
        m.motor.current[c].set_value(1.0)
        m.motor.shaft_torque[c].set_value(0.0)
    solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
    for c, (voltage, omega) in enumerate(points):
        current = (voltage - omega / kv) / r
        assert pyo.value(m.motor.current[c]) == pytest.approx(current, rel=1e-9, abs=1e-9)
        assert pyo.value(m.motor.shaft_torque[c]) == pytest.approx((current - i0) / kv, rel=1e-9,
                                                                   abs=1e-12)
        # power balance: V I = Q Omega + I^2 R + I0 (back-EMF) losses
        shaft = pyo.value(m.motor.shaft_power[c])
        losses = current**2 * r + i0 * omega / kv
        assert voltage * current == pytest.approx(shaft + losses, rel=1e-9)


# --- propeller -------------------------------------------------------------------------------


def _propeller_sweep(cfg, airspeeds, omega, solve_and_certify):
    m = pyo.ConcreteModel()
    m.prop = pyo.Block()
    build_propeller(m.prop, range(len(airspeeds)), cfg.propeller)
    for c, v in enumerate(airspeeds):
        m.prop.airspeed[c].fix(v)
        m.prop.air_density[c].fix(RHO_SEA_LEVEL)
        m.prop.rotational_speed[c].fix(omega)
    initialize_propeller(m.prop)
    for c in range(len(airspeeds)):  # perturb: the solve does the work
        m.prop.thrust[c].set_value(1.1 * m.prop.thrust[c].value)
        m.prop.induced_velocity[c].set_value(1.2 * m.prop.induced_velocity[c].value + 0.1)
    solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
    return m


def test_propeller_efficiency_below_momentum_ideal_over_advance_ratio_sweep(cfg, solve_and_certify):
    d = cfg.propeller.diameter_m
    area = math.pi * d**2 / 4
    omega = 800.0  # rad/s
    n = omega / (2 * math.pi)
    advance_ratios = np.linspace(0.05, 0.78, 25)
    m = _propeller_sweep(cfg, advance_ratios * n * d, omega, solve_and_certify)
    efficiencies = []
    for c, j in enumerate(advance_ratios):
        v = j * n * d
        thrust = pyo.value(m.prop.thrust[c])
        assert thrust > 0.0
        power = pyo.value(m.prop.shaft_power[c])
        eta = thrust * v / power
        # ideal (actuator disk) efficiency for the same T, V, A
        eta_ideal = 2.0 / (1.0 + math.sqrt(1.0 + thrust / (0.5 * RHO_SEA_LEVEL * v**2 * area)))
        assert 0.0 < eta < eta_ideal
        assert pyo.value(m.prop.advance_ratio[c]) == pytest.approx(j, rel=1e-9)
        efficiencies.append(eta)
    # a fixed-pitch 11x7 peaks at 0.55-0.8 near J ~ 0.5-0.7 (UIUC data class)
    assert 0.55 < max(efficiencies) < 0.8
    assert 0.45 < advance_ratios[int(np.argmax(efficiencies))] < 0.75


def test_static_thrust_and_figure_of_merit(cfg, solve_and_certify):
    prop = cfg.propeller
    d, area = prop.diameter_m, math.pi * prop.diameter_m**2 / 4
    omega = 900.0
    m = _propeller_sweep(cfg, [0.0], omega, solve_and_certify)
    n = omega / (2 * math.pi)
    static_thrust = prop.thrust_coefficients[0] * RHO_SEA_LEVEL * n**2 * d**4
    assert pyo.value(m.prop.thrust[0]) == pytest.approx(static_thrust, rel=1e-9)
    induced = math.sqrt(static_thrust / (2 * RHO_SEA_LEVEL * area))  # hover momentum theory
    assert pyo.value(m.prop.induced_velocity[0]) == pytest.approx(induced, rel=1e-9)
    power = pyo.value(m.prop.shaft_power[0])
    figure_of_merit = static_thrust * induced / power
    assert 0.4 < figure_of_merit < 1.0 / prop.induced_power_factor
    # static C_P is the stated 0.05
    assert power / (RHO_SEA_LEVEL * n**3 * d**5) == pytest.approx(0.05, rel=0.01)


# --- operating point -------------------------------------------------------------------------


def _hand_operating_point(cfg, throttle, airspeed, soc):
    """Independent hand calculation: scalar torque balance in Omega solved by brentq."""
    bat, mot, prop, eta = cfg.battery, cfg.motor, cfg.propeller, cfg.esc.efficiency
    s = soc
    v_oc = bat.cells_in_series * (-1.031 * math.exp(-35 * s) + 3.685 + 0.2156 * s - 0.1178 * s**2
                                  + 0.3201 * s**3)
    r_b = bat.cells_in_series * bat.cell_resistance_ohm / bat.cells_in_parallel
    kv = mot.kv_rpm_per_V * math.pi / 30
    r_m, i0 = mot.resistance_ohm, mot.no_load_current_A
    d, area = prop.diameter_m, math.pi * prop.diameter_m**2 / 4
    c0, c1, c2 = prop.thrust_coefficients

    def state(omega):
        def battery_residual(i_b):
            v_t = v_oc - r_b * i_b
            v_m = throttle * v_t
            i_m = (v_m - omega / kv) / r_m
            return eta * v_t * i_b - v_m * i_m
        i_b = brentq(battery_residual, -200.0, 200.0, xtol=1e-14)
        v_t = v_oc - r_b * i_b
        i_m = (throttle * v_t - omega / kv) / r_m
        n = omega / (2 * math.pi)
        j = airspeed / (n * d)
        thrust = (c0 + c1 * j + c2 * j**2) * RHO_SEA_LEVEL * n**2 * d**4
        v_i = (-airspeed + math.sqrt(airspeed**2 + 2 * thrust / (RHO_SEA_LEVEL * area))) / 2
        p_shaft = (thrust * (airspeed + prop.induced_power_factor * v_i)
                   + prop.profile_power_coefficient * RHO_SEA_LEVEL * n**3 * d**5)
        return i_b, thrust, (i_m - i0) / kv - p_shaft / omega

    j_zero_thrust = (-c1 - math.sqrt(c1**2 - 4 * c2 * c0)) / (2 * c2)  # C_T(J) = 0, c2 < 0
    omega_no_load = kv * throttle * v_oc
    omega_low = max(2 * math.pi * airspeed / (j_zero_thrust * d) * (1 + 1e-9), 0.5 * omega_no_load)
    omega = brentq(lambda w: state(w)[2], omega_low, omega_no_load, xtol=1e-13)
    i_b, thrust, _ = state(omega)
    return omega, thrust, i_b


POINTS = [(0.5, 15.0, 0.9), (0.8, 12.0, 0.6), (1.0, 0.0, 0.3), (0.6, 20.0, 1.0)]


def test_operating_point_solve_matches_hand_calculation(cfg, solve_and_certify):
    m = _chain(cfg, POINTS)
    initialize_electric_propulsion(m.prop)
    p = m.prop
    for var in (p.motor.rotational_speed, p.propeller.rotational_speed):  # 15 % off the answer
        for c in var:
            var[c].set_value(0.85 * var[c].value)
    solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
    for c, point in enumerate(POINTS):
        omega, thrust, i_b = _hand_operating_point(cfg, *point)
        assert pyo.value(p.motor.rotational_speed[c]) == pytest.approx(omega, rel=1e-8)
        assert pyo.value(p.propeller.thrust[c]) == pytest.approx(thrust, rel=1e-8)
        assert pyo.value(p.battery.current[c]) == pytest.approx(i_b, rel=1e-8)
        # energy chain: battery power x eta_esc = motor input power
        assert cfg.esc.efficiency * pyo.value(p.battery.power[c]) == pytest.approx(
            pyo.value(p.motor.electrical_power[c]), rel=1e-9)
    # physical sense: static full throttle gives T/W ~ 0.3-0.8 for a 4 kg aircraft
    assert 0.3 < pyo.value(p.propeller.thrust[2]) / (4.0 * 9.80665) < 0.8


def test_numpy_initializer_is_the_operating_point(cfg):
    m = _chain(cfg, POINTS)
    point = initialize_electric_propulsion(m.prop)
    for c, pt in enumerate(POINTS):
        omega, thrust, i_b = _hand_operating_point(cfg, *pt)
        assert point["rotational_speed"][c] == pytest.approx(omega, rel=1e-9)
    residuals = [abs(pyo.value(c.body) - pyo.value(c.upper))
                 for c in m.component_data_objects(pyo.Constraint) if c.equality]
    assert max(residuals) < 1e-9
    assert solve_operating_point(m.prop)["thrust"] == pytest.approx(point["thrust"])
    # the numpy twin from the configs alone (for re-simulation) gives the same point
    v_oc = [4 * float(cfg.battery.cell_ocv_V(soc)) for _, _, soc in POINTS]
    twin = operating_point(ChainConstants.of_configs(cfg.battery, cfg.esc, cfg.motor, cfg.propeller),
                           v_oc, *np.array(POINTS)[:, :2].T, RHO_SEA_LEVEL)
    assert twin["thrust"] == pytest.approx(point["thrust"], rel=1e-12)
    assert twin["battery_power"] == pytest.approx(np.array(v_oc) * point["battery_current"], rel=1e-12)


def test_operating_point_newton_over_the_flight_envelope(cfg):
    """Vectorised over throttle x airspeed x state of charge: the torque balance holds to rounding
    where the motor drives the propeller; where it cannot (low throttle, high airspeed) the
    zero-thrust speed is returned; each point equals its own scalar solve."""
    from uav_pyomo.blocks.propulsion import propeller_performance, zero_thrust_advance_ratio

    constants = ChainConstants.of_configs(cfg.battery, cfg.esc, cfg.motor, cfg.propeller)
    throttle, airspeed, soc = (x.ravel() for x in np.meshgrid(
        np.linspace(0.05, 1.0, 12), np.linspace(0.0, 35.0, 11), np.linspace(0.2, 1.0, 5)))
    v_oc = cfg.battery.cells_in_series * cfg.battery.cell_ocv_V(soc)
    point = operating_point(constants, v_oc, throttle, airspeed, RHO_SEA_LEVEL)
    omega = point["rotational_speed"]
    _, _, shaft_power = propeller_performance(constants.propeller, airspeed, RHO_SEA_LEVEL, omega)
    zero_thrust_speed = np.maximum(2 * math.pi * airspeed / (
        zero_thrust_advance_ratio(constants.propeller) * constants.propeller.diameter_m), 1e-6)
    driven = omega > zero_thrust_speed * (1 + 1e-9)
    assert 0 < driven.sum() < driven.size  # both regimes occur
    np.testing.assert_allclose(point["shaft_torque"][driven], (shaft_power / omega)[driven], rtol=1e-12)
    assert np.all(point["thrust"][driven] > 0.0)
    np.testing.assert_allclose(omega[~driven], zero_thrust_speed[~driven], rtol=1e-15)
    np.testing.assert_allclose(point["thrust"][~driven], 0.0, atol=1e-9)
    for i in range(0, throttle.size, 37):
        single = operating_point(constants, v_oc[i], throttle[i], airspeed[i], RHO_SEA_LEVEL)
        assert float(single["rotational_speed"]) == pytest.approx(omega[i], rel=1e-13)


def test_max_thrust_is_at_full_throttle_or_at_the_battery_current_limit(cfg, solve_and_certify):
    """Optimization: maximise thrust at 15 m/s over the throttle."""
    for c_rate, limit_active in ((2.5, False), (0.9, True)):
        battery = dataclasses.replace(cfg.battery, max_c_rate_per_h=c_rate)
        m = _chain(cfg, [(1.0, 15.0, 0.8)], battery=battery)
        initialize_electric_propulsion(m.prop)
        full_throttle_thrust = pyo.value(m.prop.propeller.thrust[0])
        full_throttle_current = pyo.value(m.prop.battery.current[0])
        m.prop.esc.throttle[0].unfix()
        m.prop.esc.throttle[0].set_value(0.5)
        m.obj = pyo.Objective(expr=m.prop.propeller.thrust[0], sense=pyo.maximize)
        m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
        solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
        current_max = c_rate * battery.capacity_Ah
        if limit_active:
            assert full_throttle_current > current_max
            assert pyo.value(m.prop.battery.current[0]) == pytest.approx(current_max, rel=1e-6)
            assert pyo.value(m.prop.esc.throttle[0]) < 1.0
            # more current would give more thrust: the limit's multiplier is nonzero
            assert abs(m.dual[m.prop.battery.discharge_current_limit[0]]) > 1e-3
        else:
            assert pyo.value(m.prop.esc.throttle[0]) == pytest.approx(1.0, abs=1e-6)
            assert pyo.value(m.prop.propeller.thrust[0]) == pytest.approx(full_throttle_thrust, rel=1e-6)


# --- battery ---------------------------------------------------------------------------------


def test_battery_terminal_voltage_and_capacity(cfg):
    m = pyo.ConcreteModel()
    m.bat = pyo.Block()
    socs = [0.2, 0.5, 0.8, 1.0]
    build_battery(m.bat, range(4), cfg.battery)
    m.bat.battery_mass.fix(1.5)
    for c, s in enumerate(socs):
        m.bat.state_of_charge[c].fix(s)
        m.bat.current[c].fix(10.0 * c)
    initialize_battery(m.bat)
    assert_units_consistent(m)
    capacity_coulomb = 1.5 * 210 * 3600 / (4 * cfg.battery.mean_cell_ocv_V())
    assert pyo.value(m.bat.capacity) == pytest.approx(capacity_coulomb, rel=1e-12)
    assert pyo.value(m.bat.energy) == pytest.approx(315 * 3600, rel=1e-12)
    r_pack = 4 * 0.035 / 6
    for c, s in enumerate(socs):
        v_t = 4 * float(cfg.battery.cell_ocv_V(s)) - r_pack * 10.0 * c
        assert pyo.value(m.bat.terminal_voltage[c]) == pytest.approx(v_t, rel=1e-12)
        assert pyo.value(m.bat.state_of_charge_rate[c]) == pytest.approx(
            -10.0 * c / capacity_coulomb, rel=1e-12)


def _discharge_model(battery_config, power_W, duration_s, nfe):
    """d soc / d tau = t_f soc_rate, constant terminal power, Radau collocation."""
    m = pyo.ConcreteModel()
    m.tau = dae.ContinuousSet(bounds=(0.0, 1.0))
    m.bat = pyo.Block()
    build_battery(m.bat, m.tau, battery_config)
    m.duration = pyo.Param(initialize=duration_s, units=pyo.units.s)
    m.power_demand = pyo.Param(initialize=power_W, units=pyo.units.W)
    m.dsoc = dae.DerivativeVar(m.bat.state_of_charge, wrt=m.tau, units=pyo.units.dimensionless)

    @m.Constraint(m.tau)
    def charge_balance(m, t):
        if t == m.tau.first():
            return pyo.Constraint.Skip
        return m.dsoc[t] == m.duration * m.bat.state_of_charge_rate[t]

    @m.Constraint(m.tau)
    def constant_power(m, t):
        return m.bat.power[t] == m.power_demand

    pyo.TransformationFactory("dae.collocation").apply_to(m, nfe=nfe, ncp=3, scheme="LAGRANGE-RADAU")
    m.bat.battery_mass.fix(battery_config.mass_kg)
    m.bat.state_of_charge[0.0].fix(1.0)
    for t in m.tau:
        m.bat.state_of_charge[t].set_value(1.0)
        m.bat.current[t].set_value(power_W / (4 * 3.9))
    initialize_battery(m.bat)
    return m


def test_constant_power_discharge_matches_analytic_energy(cfg, solve_and_certify):
    """R = 0: P t = Q n_s int_{s_f}^{1} V_oc ds exactly (closed form)."""
    ideal = cfg.with_overrides({"battery.cell_resistance_ohm": 0.0}).battery
    power, s_final = 150.0, 0.3  # above the 0.2 minimum: the limit stays inactive
    energy_J = ideal.capacity_Ah * 3600 * ideal.cells_in_series * (1 - s_final) * (
        ideal.mean_cell_ocv_V(s_final, 1.0))
    duration = energy_J / power
    m = _discharge_model(ideal, power, duration, nfe=8)
    assert_units_consistent(m)
    solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
    assert pyo.value(m.bat.state_of_charge[1.0]) == pytest.approx(s_final, abs=1e-6)
    # the analytic energy, by hand from the Chen & Rincon-Mora polynomial
    a, b = -1.031, -35.0
    c = [3.685, 0.2156, -0.1178, 0.3201]
    cell_Wh_per_Ah = a / b * (math.exp(b) - math.exp(b * s_final)) + sum(
        ck / (k + 1) * (1 - s_final ** (k + 1)) for k, ck in enumerate(c))
    assert energy_J / 3600 == pytest.approx(ideal.capacity_Ah * 4 * cell_Wh_per_Ah, rel=1e-12)
    # the upper 70 % of charge sits at above-mean voltage: more than 70 % of the 315 Wh
    v_full_over_mean = float(ideal.cell_ocv_V(1.0)) / ideal.mean_cell_ocv_V()
    assert 0.7 * 315.0 < energy_J / 3600 < 0.7 * 315.0 * v_full_over_mean


def test_constant_power_discharge_with_resistance_loses_energy(cfg, solve_and_certify):
    """R > 0: the same power for the same time drains more charge (I^2 R losses)."""
    power = 150.0
    ideal = cfg.with_overrides({"battery.cell_resistance_ohm": 0.0}).battery
    duration = ideal.capacity_Ah * 3600 * 4 * 0.7 * ideal.mean_cell_ocv_V(0.3, 1.0) / power
    m = _discharge_model(cfg.battery, power, duration, nfe=8)
    solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
    s_final = pyo.value(m.bat.state_of_charge[1.0])
    # chemical energy drawn = delivered + losses; losses ~ I^2 R t with I ~ P / V_mean
    current = power / (4 * ideal.mean_cell_ocv_V(0.3, 1.0))
    loss_J = current**2 * cfg.battery.pack_resistance_ohm * duration
    extra_soc = loss_J / (ideal.capacity_Ah * 3600 * 4 * float(ideal.cell_ocv_V(0.3)))
    assert s_final < 0.3
    assert 0.3 - s_final == pytest.approx(extra_soc, rel=0.05)


def test_builders_reject_untyped_options(cfg):
    m = pyo.ConcreteModel()
    m.b = pyo.Block()
    with pytest.raises(TypeError, match="BatteryConfig"):
        build_battery(m.b, [0], {"mass_kg": 1.5})


def test_chain_reads_external_inputs_and_names_its_outputs(cfg, solve_and_certify):
    """Inputs supplied by a larger model become Expressions; outputs keep the dynamics' names."""
    m = pyo.ConcreteModel()
    m.nodes = pyo.Set(initialize=[0, 1])
    m.throttle = pyo.Var(m.nodes, units=pyo.units.dimensionless)
    m.airspeed = pyo.Var(m.nodes, units=pyo.units.m / pyo.units.s)
    m.density = pyo.Param(m.nodes, initialize=RHO_SEA_LEVEL, units=pyo.units.kg / pyo.units.m**3)
    m.soc = pyo.Var(m.nodes, units=pyo.units.dimensionless)
    m.prop = pyo.Block()
    build_electric_propulsion(m.prop, m.nodes, cfg.battery, cfg.esc, cfg.motor, cfg.propeller,
                              throttle=m.throttle, airspeed=m.airspeed, air_density=m.density,
                              state_of_charge=m.soc)
    assert isinstance(m.prop.esc.throttle, pyo.Expression)
    assert isinstance(m.prop.propeller.air_density, pyo.Expression)
    assert_units_consistent(m)
    for n, (throttle, airspeed, soc) in zip(m.nodes, POINTS[:2]):
        m.throttle[n].fix(throttle)
        m.airspeed[n].fix(airspeed)
        m.soc[n].fix(soc)
    m.prop.battery.battery_mass.fix(1.5)
    n_free, n_equalities = _free_vars_and_equalities(m)
    assert n_free == n_equalities == 2 * 14
    initialize_electric_propulsion(m.prop)
    solve_and_certify(m, CHAIN_SOLVE_OPTIONS)
    for n, point in zip(m.nodes, POINTS[:2]):
        omega, thrust, i_b = _hand_operating_point(cfg, *point)
        assert pyo.value(m.prop.thrust[n]) == pytest.approx(thrust, rel=1e-8)
        assert pyo.value(m.prop.battery_current[n]) == pytest.approx(i_b, rel=1e-8)
        v_oc = 4 * float(cfg.battery.cell_ocv_V(point[2]))
        assert pyo.value(m.prop.battery_power[n]) == pytest.approx(v_oc * i_b, rel=1e-8)
    assert pyo.value(m.prop.battery_energy_capacity) == pytest.approx(315 * 3600, rel=1e-12)
