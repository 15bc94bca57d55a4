"""Post-optimal sensitivities: analytic answers and finite differences of re-solves."""

import math

import pyomo.environ as pyo
import pytest

from uav_pyomo.results.sensitivity import (
    COLUMNS,
    Requirement,
    finite_difference_sensitivity,
    requirement_gradient,
    sensitivity_table,
)

u = pyo.units
OPTIONS = {"tol": 1e-10}


@pytest.fixture(scope="module")
def certified_resolve(solve_and_certify):
    """The re-solve of the finite differences, ``model -> results``: optimal and certified."""
    return lambda model: solve_and_certify(model, OPTIONS).results


def shifted_paraboloid(a=1.0, b=3.0, constraint_form="bound"):
    """min (x - a)^2 + y^2 s.t. x + y >= b; for b > a: x = (a + b)/2, f* = (b - a)^2 / 2.

    ``a`` is a fixed Var (m), ``b`` a mutable Param (m) that sits in the constraint's lower bound
    (``bound``) or inside its body (``body``: a fixed Var in x + y - b >= 0).
    """
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0, units=u.m)
    m.y = pyo.Var(initialize=0.0, units=u.m)
    m.a = pyo.Var(initialize=a, units=u.m)
    m.a.fix()
    if constraint_form == "bound":
        m.b = pyo.Param(initialize=b, mutable=True, units=u.m)
        m.demand = pyo.Constraint(expr=m.x + m.y >= m.b, doc="sum at least b")
    else:
        m.b = pyo.Var(initialize=b, units=u.m)
        m.b.fix()
        m.demand = pyo.Constraint(expr=m.x + m.y - m.b >= 0.0, doc="sum at least b")
    m.cost = pyo.Objective(expr=(m.x - m.a) ** 2 + m.y**2)
    return m


@pytest.mark.parametrize("form", ["bound", "body"])
def test_requirement_gradient_matches_closed_form(form, solve_and_certify):
    a, b = 1.0, 3.0
    m = shifted_paraboloid(a, b, form)
    results = solve_and_certify(m, OPTIONS).results
    # IPOPT relaxes bounds by bound_relax_factor = 1e-8 (relative): f* within 1e-7.
    assert pyo.value(m.cost) == pytest.approx((b - a) ** 2 / 2, rel=1e-7)
    gradient = requirement_gradient(m, results, [m.a, m.b])
    assert gradient["b"] == pytest.approx(b - a, rel=1e-7)  # d/db (b - a)^2 / 2
    assert gradient["a"] == pytest.approx(-(b - a), rel=1e-7)


def test_requirement_gradient_matches_finite_differences_of_resolves(solve_and_certify, certified_resolve):
    m = shifted_paraboloid(1.0, 3.0)
    results = solve_and_certify(m, OPTIONS).results
    gradient = requirement_gradient(m, results, [m.a, m.b])
    x_opt = m.x.value
    for name, component in (("a", m.a), ("b", m.b)):
        fd = finite_difference_sensitivity(m, component, certified_resolve, relative_step=1e-4)
        assert fd == pytest.approx(gradient[name], rel=1e-6)
    assert m.b.value == 3.0 and m.a.value == 1.0 and m.x.value == x_opt  # everything restored


def test_inactive_constraint_gives_only_the_explicit_derivative(solve_and_certify):
    # b < a: the constraint is inactive, x = a, f* = 0, d f*/d a = 0, d f*/d b = 0.
    m = shifted_paraboloid(a=2.0, b=-1.0)
    results = solve_and_certify(m, OPTIONS).results
    gradient = requirement_gradient(m, results, [m.a, m.b])
    assert abs(gradient["a"]) < 1e-7 and abs(gradient["b"]) < 1e-7


def test_maximisation_sign_refers_to_the_stated_objective(solve_and_certify, certified_resolve):
    # max -(x - a)^2 - y^2 s.t. x + y >= b: f* = -(b - a)^2 / 2, d f*/d b = -(b - a).
    m = shifted_paraboloid(1.0, 3.0)
    m.cost.deactivate()
    m.utility = pyo.Objective(expr=-((m.x - m.a) ** 2) - m.y**2, sense=pyo.maximize)
    results = solve_and_certify(m, OPTIONS).results
    gradient = requirement_gradient(m, results, [m.b])
    assert gradient["b"] == pytest.approx(-2.0, rel=1e-7)
    assert finite_difference_sensitivity(m, m.b, certified_resolve) == pytest.approx(gradient["b"], rel=1e-6)


def test_equality_constraint_with_parameter_in_both_body_and_objective(solve_and_certify):
    # min x^2 + p x s.t. x = 2 p (x in m, p in m): f* = 4 p^2 + 2 p^2 = 6 p^2, d f*/d p = 12 p.
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=1.0, units=u.m)
    m.p = pyo.Param(initialize=0.5, mutable=True, units=u.m)
    m.link = pyo.Constraint(expr=m.x == 2 * m.p, doc="x tied to the requirement")
    m.cost = pyo.Objective(expr=m.x**2 + m.p * m.x)
    results = solve_and_certify(m, OPTIONS).results
    assert requirement_gradient(m, results, [m.p])["p"] == pytest.approx(12 * 0.5, rel=1e-8)


def test_bound_multiplier_is_the_sensitivity_to_the_bound(solve_and_certify):
    # min (x - a)^2 + y^2, x + y >= b, plus x >= lb > (a + b)/2: x = lb, y = b - lb.
    # f* = (lb - a)^2 + (b - lb)^2, d f*/d lb = 2 (lb - a) - 2 (b - lb).
    a, b, lb = 1.0, 3.0, 2.5
    m = shifted_paraboloid(a, b)
    m.x.setlb(lb)
    results = solve_and_certify(m, OPTIONS).results
    table = sensitivity_table(m, results, [m.a, m.b])
    assert list(table.columns) == COLUMNS
    row = table[(table["name"] == "x") & (table["kind"] == "lower bound")].iloc[0]
    assert row["value"] == lb
    assert row["d_objective_d_parameter"] == pytest.approx(2 * (lb - a) - 2 * (b - lb), rel=1e-7)
    # d f*/d b = 2 (b - lb): the bound holds x, y takes the rest.
    b_row = table[table["name"] == "b"].iloc[0]
    assert b_row["d_objective_d_parameter"] == pytest.approx(2 * (b - lb), rel=1e-7)
    assert row["sensitivity_units"] == "m"  # m**2 per m, simplified
    assert b_row["objective_units"] == "m**2"
    # Finite differences of re-solves with the bound moved agree.
    objective = []
    for bound in (lb + 1e-4, lb - 1e-4):
        m.x.setlb(bound)
        solve_and_certify(m, OPTIONS)
        objective.append(pyo.value(m.cost))
    assert (objective[0] - objective[1]) / 2e-4 == pytest.approx(
        row["d_objective_d_parameter"], rel=1e-6)


def test_table_sorted_by_the_effect_of_a_1_percent_change_with_units(solve_and_certify):
    # f* = (b - a)^2 / 2 with a = 1 m, b = 3 m: d f*/d a = -2, d f*/d b = 2 (m);
    # 1 % of a moves f* by -2 * 0.01, 1 % of b by 2 * 0.03.
    m = shifted_paraboloid(1.0, 3.0)
    results = solve_and_certify(m, OPTIONS).results
    table = sensitivity_table(m, results, [m.a, m.b])
    assert list(table.columns) == COLUMNS
    assert list(table["name"]) == ["b", "a"]
    assert list(table["objective_change_for_1_percent"]) == pytest.approx([0.06, -0.02], rel=1e-7)
    assert set(table["units"]) == {"m"} and set(table["configuration_key"]) == {""}
    assert set(table["kind"]) == {"requirement"} and list(table["component"]) == ["b", "a"]


def test_angle_requirement_shown_per_degree(solve_and_certify):
    # min (x - sin(theta))^2 + y^2 s.t. x + y >= b:
    # d f*/d theta = -(b - sin theta) cos theta per radian.
    theta, b = 0.3, 3.0
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0)
    m.y = pyo.Var(initialize=0.0)
    m.theta = pyo.Param(initialize=theta, mutable=True, units=u.rad)
    m.b = pyo.Param(initialize=b, mutable=True)
    m.demand = pyo.Constraint(expr=m.x + m.y >= m.b, doc="sum at least b")
    m.cost = pyo.Objective(expr=(m.x - pyo.sin(m.theta)) ** 2 + m.y**2)
    results = solve_and_certify(m, OPTIONS).results
    table = sensitivity_table(m, results, [m.theta])
    row = table.iloc[0]
    per_rad = -(b - math.sin(theta)) * math.cos(theta)
    assert row["units"] == "deg" and row["sensitivity_units"] == "1/deg"
    assert row["value"] == pytest.approx(math.degrees(theta), rel=1e-12)
    assert row["d_objective_d_parameter"] == pytest.approx(per_rad * math.pi / 180, rel=1e-7)
    assert row["objective_change_for_1_percent"] == pytest.approx(0.01 * per_rad * theta, rel=1e-7)


def test_rejects_free_variables_and_immutable_params(solve_and_certify, certified_resolve):
    m = shifted_paraboloid()
    results = solve_and_certify(m, OPTIONS).results
    with pytest.raises(ValueError, match="x is a free variable"):
        requirement_gradient(m, results, [m.x])
    m.fixed_number = pyo.Param(initialize=2.0, mutable=False)
    with pytest.raises(ValueError, match="mutable=True"):
        requirement_gradient(m, results, [m.fixed_number])
    with pytest.raises(ValueError, match="relative_step"):
        finite_difference_sensitivity(m, m.b, certified_resolve, relative_step=0.0)


def test_indexed_requirements_one_row_per_entry(solve_and_certify):
    # min sum_i (x_i - a_i)^2 s.t. x_i >= b_i: f* = sum over b_i > a_i of (b_i - a_i)^2.
    a, b = [0.0, 1.0, 2.0], [1.0, 3.0, 1.0]
    m = pyo.ConcreteModel()
    m.i = pyo.RangeSet(0, 2)
    m.x = pyo.Var(m.i, initialize=0.0)
    m.a = pyo.Var(m.i, initialize=dict(enumerate(a)))
    m.a.fix()
    m.b = pyo.Param(m.i, initialize=dict(enumerate(b)), mutable=True)
    m.floor = pyo.Constraint(m.i, rule=lambda m, i: m.x[i] >= m.b[i], doc="x at least b")
    m.cost = pyo.Objective(expr=sum((m.x[i] - m.a[i]) ** 2 for i in m.i))
    results = solve_and_certify(m, OPTIONS).results
    gradient = requirement_gradient(m, results, [m.b, m.a])
    assert list(gradient.index) == ["b[0]", "b[1]", "b[2]", "a[0]", "a[1]", "a[2]"]
    expected_b = [2 * max(bi - ai, 0.0) for ai, bi in zip(a, b)]
    assert list(gradient.iloc[:3]) == pytest.approx(expected_b, rel=1e-6, abs=1e-7)
    assert list(gradient.iloc[3:]) == pytest.approx([-g for g in expected_b], rel=1e-6, abs=1e-7)


def test_requirement_in_user_units_setting_two_components(solve_and_certify, certified_resolve):
    # min (x - a1)^2 + (y - a2)^2 s.t. x + y >= b, a1 = a2 = a set by one key "a_km" (model m):
    # x = y = b / 2 for b > 2 a, f* = 2 (b/2 - a)^2, d f*/d a = -2 (b - 2 a) per m.
    a, b = 1.0, 5.0
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0, units=u.m)
    m.y = pyo.Var(initialize=0.0, units=u.m)
    m.a1 = pyo.Var(initialize=a, units=u.m)
    m.a2 = pyo.Var(initialize=a, units=u.m)
    m.a1.fix()
    m.a2.fix()
    m.demand = pyo.Constraint(expr=m.x + m.y >= b * u.m, doc="sum at least b")
    m.cost = pyo.Objective(expr=(m.x - m.a1) ** 2 + (m.y - m.a2) ** 2)
    results = solve_and_certify(m, OPTIONS).results
    offset = Requirement((m.a1, m.a2), "geometry.offset_km", "offset of both targets", u.km)
    row = sensitivity_table(m, results, [offset], include_bounds=False).iloc[0]
    per_km = -2 * (b - 2 * a) * 1000.0  # m**2 per km
    assert (row["configuration_key"], row["name"], row["kind"]) == (
        "geometry.offset_km", "offset of both targets", "requirement")
    assert row["value"] == pytest.approx(a / 1000.0) and row["units"] == "km"
    assert row["d_objective_d_parameter"] == pytest.approx(per_km, rel=1e-7)
    assert row["sensitivity_units"] == "m**2/km"
    assert row["objective_change_for_1_percent"] == pytest.approx(0.01 * a / 1000.0 * per_km,
                                                                  rel=1e-7)
    assert row["component"] == "a1, a2"
    # Moving the key moves both components: the finite difference agrees, per km.
    assert finite_difference_sensitivity(m, offset, certified_resolve, relative_step=1e-4) == pytest.approx(
        per_km, rel=1e-6)
    assert m.a1.value == a and m.a2.value == a


@pytest.mark.parametrize("sense", [pyo.minimize, pyo.maximize])
def test_bound_requirement_is_its_multiplier_in_user_units(sense, solve_and_certify, certified_resolve):
    # min (x - 5)^2, x <= ub (or max -(x - 5)^2) with ub = 2 m stated in cm:
    # f* = +-(ub - 5)^2, d f*/d ub = +-2 (ub - 5) per m.
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0, bounds=(None, 2.0), units=u.m)
    sign = 1.0 if sense == pyo.minimize else -1.0
    m.cost = pyo.Objective(expr=sign * (m.x - 5.0 * u.m) ** 2, sense=sense)
    results = solve_and_certify(m, OPTIONS).results
    cap = Requirement((m.x,), "limits.x_max_cm", "largest x", u.cm, bound="upper")
    table = sensitivity_table(m, results, [cap])
    assert len(table) == 1  # the bound is the requirement, not listed twice
    row = table.iloc[0]
    per_cm = sign * 2 * (2.0 - 5.0) / 100.0
    assert row["kind"] == "upper bound" and row["value"] == pytest.approx(200.0)
    assert row["d_objective_d_parameter"] == pytest.approx(per_cm, rel=1e-6)
    assert finite_difference_sensitivity(m, cap, certified_resolve) == pytest.approx(per_cm, rel=1e-6)
    assert m.x.ub == 2.0


def test_requirement_validation_names_the_field():
    m = shifted_paraboloid()
    with pytest.raises(ValueError, match="Requirement.bound = 'upper bound'"):
        Requirement((m.a,), "k", "a", u.m, bound="upper bound")
    with pytest.raises(ValueError, match="Requirement.units .* not convertible"):
        Requirement((m.a,), "k", "a", u.s)
    with pytest.raises(ValueError, match="Requirement.name"):
        Requirement((m.a,), "k", " ", u.m)
    with pytest.raises(ValueError, match="Requirement.components .* empty"):
        Requirement((), "k", "a", u.m)
    with pytest.raises(ValueError, match="a bound of free variables"):
        Requirement((m.a,), "k", "a", u.m, bound="lower")
    m.x.setlb(0.0)
    m.y.setlb(1.0)
    with pytest.raises(ValueError, match="bounds .* differ"):
        Requirement((m.x, m.y), "k", "floor", u.m, bound="lower")
    with pytest.raises(ValueError, match="x is a free variable"):
        Requirement((m.x,), "k", "x", u.m)


@pytest.mark.slow
def test_scenario_sensitivities_match_finite_difference_resolves():
    """DTP minimum climb energy (coarse wing and grid): d E*/d target altitude, d E*/d battery
    mass and d E*/d the lower limit of the tail root chord (active at the optimum; the wing's
    root chord left its bound once the launch stall margin came in, issue 18) from the
    multipliers against central differences of re-solves (steps of 1e-4 max(1, |p|))."""
    from uav_pyomo.config import load_config
    from uav_pyomo.scenarios.airframe import AirframeOptions
    from uav_pyomo.scenarios.problems import ScenarioOptions
    from uav_pyomo.scenarios.run import prepare

    scenario = prepare(load_config(), "DTP", "min_energy",
                       ScenarioOptions(nfe=4, airframe=AirframeOptions(wing_mesh=(2, 7))))
    results = scenario.solve()
    assert pyo.check_optimal_termination(results)
    requirements = {r.config_key: r for r in scenario.requirements()}
    table = sensitivity_table(scenario.model, results, requirements.values()).set_index(
        "configuration_key")

    def resolve(model):
        # from the optimum, a small barrier parameter keeps IPOPT near it
        return scenario.solve(options={"mu_init": 1e-6})

    assert table.loc["design_bounds.tail_root_chord_m.lower", "d_objective_d_parameter"] > 1.0
    for key in ("mission.climb.target_altitude_m", "battery.mass_kg",
                "design_bounds.tail_root_chord_m.lower"):
        fd = finite_difference_sensitivity(scenario.model, requirements[key], resolve,
                                           relative_step=1e-4)
        # IPOPT's tolerance 1e-8 on the re-solves; the step's O(h^2) error is smaller
        assert table.loc[key, "d_objective_d_parameter"] == pytest.approx(fd, rel=1e-5), key


def test_bound_shared_by_several_variables_moves_them_all(solve_and_certify, certified_resolve):
    # min (x - 5)^2 + (y - 4)^2, x <= c and y <= c with one limit c = 2 m:
    # f* = (c - 5)^2 + (c - 4)^2, d f*/d c = 2 (c - 5) + 2 (c - 4) = -10.
    m = pyo.ConcreteModel()
    m.x = pyo.Var(initialize=0.0, bounds=(None, 2.0), units=u.m)
    m.y = pyo.Var(initialize=0.0, bounds=(None, 2.0), units=u.m)
    m.cost = pyo.Objective(expr=(m.x - 5.0 * u.m) ** 2 + (m.y - 4.0 * u.m) ** 2)
    results = solve_and_certify(m, OPTIONS).results
    ceiling = Requirement((m.x, m.y), "limits.ceiling_m", "ceiling", u.m, bound="upper")
    table = sensitivity_table(m, results, [ceiling])
    assert list(table["name"]) == ["ceiling"]  # neither bound listed again on its own
    assert table.loc[0, "d_objective_d_parameter"] == pytest.approx(-10.0, rel=1e-6)
    assert finite_difference_sensitivity(m, ceiling, certified_resolve) == pytest.approx(-10.0, rel=1e-6)
    assert (m.x.ub, m.y.ub) == (2.0, 2.0)
