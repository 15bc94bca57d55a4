"""Mass and balance block: totals, CG, MTOW limit."""

import pyomo.environ as pyo
import pytest
from pyomo.core.expr.visitor import identify_variables
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.mass_balance import build_mass_balance, initialize_mass_balance
from uav_pyomo.config import load_config
from uav_pyomo.solver import solve

SPAR_MASS_KG = 0.171  # carbon tube r ~ 9 mm, t = 1 mm, 2 m: 1600 * pi (r^2 - (r-t)^2) * 2
SPAR_CG_X_M = 0.17


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _model(mass_config, fix_battery=True):
    m = pyo.ConcreteModel()
    m.mass = pyo.Block()
    build_mass_balance(m.mass, mass_config)
    b = m.mass
    b.battery_mass.fix(1.5)
    b.battery_mass.fixed = fix_battery
    b.spar_mass.fix(SPAR_MASS_KG)
    b.spar_cg_x.fix(SPAR_CG_X_M)
    b.wing_root_trailing_edge_x.fix(0.3)
    if hasattr(b, "wing_area"):
        b.wing_area.fix(0.45)
    return m


def _hand_totals(cfg, battery_kg=1.5, skin_kg=0.0):
    parts = [
        (1.2, 0.3 - 0.2),  # empty: 0.2 m ahead of the root trailing edge
        (battery_kg, cfg.mass.battery_cg_x_m),
        (1.0, cfg.mass.payload_cg_x_m),
        (SPAR_MASS_KG + skin_kg, SPAR_CG_X_M),
    ]
    total = sum(m for m, _ in parts)
    return total, sum(m * x for m, x in parts) / total


def test_units_counts_and_square(cfg):
    m = _model(cfg.mass)
    assert_units_consistent(m)
    assert sum(1 for _ in m.mass.component_data_objects(pyo.Var)) == 6
    assert sum(1 for _ in m.mass.component_data_objects(pyo.Constraint)) == 3
    assert all(c.doc for c in m.mass.component_objects(pyo.Constraint))
    constraints = list(m.component_data_objects(pyo.Constraint, active=True))
    free = {id(v) for c in constraints for v in identify_variables(c.body) if not v.fixed}
    assert len(free) == sum(1 for c in constraints if c.equality) == 2


def test_baseline_totals_and_cg_match_hand_calculation(cfg, solve_and_certify):
    m = _model(cfg.mass)
    initialize_mass_balance(m.mass)
    total, cg = _hand_totals(cfg)
    assert pyo.value(m.mass.total_mass) == pytest.approx(total, rel=1e-12)
    assert pyo.value(m.mass.cg_x) == pytest.approx(cg, rel=1e-12)
    # start away from the answer; the square solve must recover it
    m.mass.total_mass.set_value(4.0)
    m.mass.cg_x.set_value(0.0)
    solve_and_certify(m, {"tol": 1e-12})
    assert pyo.value(m.mass.total_mass) == pytest.approx(total, rel=1e-10)
    assert pyo.value(m.mass.cg_x) == pytest.approx(cg, rel=1e-10)
    assert pyo.value(m.mass.weight) == pytest.approx(9.80665 * total, rel=1e-10)
    # physical sense: below MTOW, CG at 15-30 % of the MAC (LE of the MAC at x = 0.095 m)
    assert total < cfg.mass.mtow_kg
    mac = cfg.wing.mean_aerodynamic_chord_m
    assert 0.15 < (pyo.value(m.mass.cg_x) - 0.095) / mac < 0.30


def test_largest_battery_fills_the_mtow(cfg, solve_and_certify):
    """Optimization: the heaviest battery that fits is MTOW - empty - payload - spar."""
    m = _model(cfg.mass, fix_battery=False)
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    m.obj = pyo.Objective(expr=m.mass.battery_mass, sense=pyo.maximize)
    initialize_mass_balance(m.mass)
    solve_and_certify(m, {"tol": 1e-10})
    assert pyo.value(m.mass.battery_mass) == pytest.approx(4.0 - 1.2 - 1.0 - SPAR_MASS_KG, rel=1e-6)
    assert pyo.value(m.mass.total_mass) == pytest.approx(4.0, rel=1e-6)  # IPOPT relaxes bounds by 1e-8
    # d(max battery mass)/d(MTOW) = 1 (Pyomo sign: maximisation, active upper bound -> >= 0)
    assert m.dual[m.mass.mtow_limit] == pytest.approx(1.0, rel=1e-6)


def test_too_heavy_is_infeasible(cfg):
    m = _model(cfg.mass)
    m.mass.spar_mass.fix(0.5)  # 1.2 + 1.5 + 1.0 + 0.5 = 4.2 kg > 4 kg
    results = solve(m, options={"tol": 1e-10, "max_iter": 200})
    assert not pyo.check_optimal_termination(results)


def test_skin_mass_model(cfg):
    areal = 0.8  # kg/m^2
    config = cfg.with_overrides({"mass.skin_areal_mass_kg_per_m2": areal, "mass.payload_mass_kg": 0.5})
    m = _model(config.mass)
    assert_units_consistent(m)
    initialize_mass_balance(m.mass)
    skin = areal * 0.45
    parts = [(1.2, 0.1), (1.5, config.mass.battery_cg_x_m), (0.5, config.mass.payload_cg_x_m),
             (SPAR_MASS_KG + skin, SPAR_CG_X_M)]
    total = sum(p for p, _ in parts)
    assert pyo.value(m.mass.total_mass) == pytest.approx(total, rel=1e-12)
    assert pyo.value(m.mass.cg_x) == pytest.approx(sum(p * x for p, x in parts) / total, rel=1e-12)


def test_builder_rejects_untyped_options():
    m = pyo.ConcreteModel()
    m.mass = pyo.Block()
    with pytest.raises(TypeError, match="MassConfig"):
        build_mass_balance(m.mass, {"mtow_kg": 4.0})
