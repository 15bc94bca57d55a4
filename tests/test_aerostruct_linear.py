"""Linear aeroelastic mode of the coupled aerostructure against OpenAeroStruct's (nonlinear,
freestream-wake) cases of ``aerostruct.json``, and the builder's structure.

Linear mode: jig-mesh influence matrix with a body-fixed wake, panel normals and bound vectors
turned by the mean nodal rotation of their strip, load-transfer arms on the jig. Two differences
from OpenAeroStruct, both physically expected: (1) the linearisation (panel translations and
second-order rotation terms ignored), second order in the deformation; (2) the wake along the
body axis instead of the freestream, second order in alpha. Re-trimmed to OAS's lift both are
small (measured: CL 2e-4, CD 2.5e-3, tip deflection 4.5e-4, max von Mises 4.6e-4 at L = 3 W);
at OAS's own alpha the wake direction dominates (CL -0.58 %, CD -1.1 % at 10.3 deg) and turning
the body-fixed wake to that alpha (``wake_angle``) removes most of it.
"""

import dataclasses
import math

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.aerostructure import AerostructureConfig, build_aerostructure, initialize_aerostructure
from uav_pyomo.blocks.geometry import LiftingSurfaceConfig
from uav_pyomo.blocks.structures import TubeSparConfig, spar_results
from uav_pyomo.solver import degrees_of_freedom

u = pyo.units


@pytest.fixture
def linear_model(wing_aerostructure, oas_aerostruct_cases):
    """Builder of an OpenAeroStruct case in linear mode.

    ``build(case, same_lift, wake_angle=0.0, num_x, num_y)``: alpha free with lift = OAS's lift
    (``same_lift``) or fixed at OAS's; the body-fixed wake turned by ``wake_angle`` (rad); the
    reference's mesh unless ``num_x``, ``num_y`` are given.
    """
    data = oas_aerostruct_cases

    def build(case, same_lift, wake_angle=0.0, num_x=data["num_x"], num_y=data["num_y"]):
        point = wing_aerostructure.point
        config = dataclasses.replace(wing_aerostructure.config(num_x, num_y, data, coupling="linear"),
                                     wake_angle=wake_angle)
        m = wing_aerostructure.build(num_x, num_y, data, config=config)
        a = m.aero
        a.spar.radius_cp.fix(data["spar_radius_m"])
        a.spar.thickness_cp.fix(data["spar_wall_m"])
        for k, value in enumerate(case["cg_used_for_CM"]):
            a.vlm.moment_reference[k].fix(value)
        a.load_factor[point].fix(case["load_factor"])
        m.lift_balance.deactivate()
        a.vlm.alpha[point].set_value(math.radians(case["alpha_deg"]))
        if same_lift:
            m.same_lift = pyo.Constraint(expr=a.vlm.lift[point] == case["L_N"] * u.N,
                                         doc="lift of the OAS case")
            a.vlm.alpha[point].unfix()
        else:
            a.vlm.alpha[point].fix(math.radians(case["alpha_deg"]))
        initialize_aerostructure(a, lift_target={point: case["L_N"]} if same_lift else None)
        return m

    return build


def differences(m, case):
    """Relative differences from OAS: CL, CD, CM, tip deflection (z), max von Mises."""
    point, v = m.aero.conditions.first(), m.aero.vlm
    r = spar_results(m.aero.spar, point)
    out = {key: pyo.value(value) / case[reference] - 1 for key, value, reference in (
        ("CL", v.CL[point], "CL"), ("CD", v.CD[point], "CD"), ("CM", v.CM[point], "CM_pitch"),
        ("max_von_mises", r.von_mises_Pa.max(), "max_vonmises_Pa"))}
    out["tip_z"] = r.displacement_m[0, 2] / case["tip_disp_xyz_m"][2] - 1
    return out


#: IPOPT's options of the analyses: tight, so that the comparisons with OpenAeroStruct read the model.
ANALYSIS_OPTIONS = {"tol": 1e-10}


@pytest.mark.parametrize("mesh", [(2, 7), pytest.param((3, 11), marks=pytest.mark.slow)],
                         ids=["2x7", "reference 3x11"])
def test_linear_mode_structure_units_and_zero_dof(mesh, linear_model, wing_aerostructure,
                                                  oas_aerostruct_cases):
    """Linear mode: jig mesh in the VLM, rotated wing panels (collocation velocities), jig
    load-transfer arms; square analysis; units consistent; the default coupling follows the
    number of conditions."""
    num_x, num_y = mesh
    case = oas_aerostruct_cases["cases"]["wing_a_nx3_ny11_al_oas_trim_n3"]
    m = linear_model(case, same_lift=False, num_x=num_x, num_y=num_y)
    a, point = m.aero, wing_aerostructure.point
    assert a.coupling == "linear" and a.vlm.wake == "body_fixed"
    assert a.transfer.config.moment_arms == "jig"
    panels = (num_x - 1) * (num_y - 1) // 2
    assert len(a.wing_panel_rotation) == 3 * panels
    assert len(a.vlm.surface["wing"].collocation_velocity) == 3 * panels
    index = (point, num_x - 2, 2, 0)
    assert a.vlm.surface["wing"].panel_rotation[index] is a.wing_panel_rotation[index]
    assert degrees_of_freedom(m) == 0
    # every non-VLM component in full; the VLM's symbolic-geometry constraints by one of each kind
    # (Pyomo re-walks the named influence Expressions per constraint: the full check takes ~4 min;
    # the rotated VLM equations are checked in full on a fixed mesh in test_vlm_rotation.py)
    for component in (a.spar, a.transfer, a.wing_panel_rotation, a.jig_mesh_link, a.spar_node_link,
                      a.panel_force_link, a.t_over_c_link):
        assert_units_consistent(component)
    wing = a.vlm.surface["wing"]
    for con in (wing.collocation_velocity_definition, wing.circulation_balance, wing.induced_velocity_definition,
                wing.kutta_joukowski_force):
        assert_units_consistent(next(iter(con.values())))
    for con in (a.vlm.lift_definition, a.vlm.drag_definition, a.vlm.pitching_moment_definition):
        assert_units_consistent(con)
    config = wing_aerostructure.config(num_x, num_y, oas_aerostruct_cases, coupling=None)
    assert config.coupling_mode(1) == "nonlinear" and config.coupling_mode(4) == "linear"
    assert config.wake_mode(1) == "freestream" and config.wake_mode(4) == "body_fixed"


@pytest.mark.slow
def test_linear_mode_retrimmed_to_oas_lift_is_within_half_a_percent(
        linear_model, oas_aerostruct_case, solve_and_certify):
    """Re-trimmed to OpenAeroStruct's lift: CL, CD, tip deflection and max von Mises within 0.5 %
    (the issue), and alpha within 0.1 deg."""
    _, case = oas_aerostruct_case
    m = linear_model(case, same_lift=True)
    solve_and_certify(m, ANALYSIS_OPTIONS)
    d = differences(m, case)
    for key in ("CL", "CD", "tip_z", "max_von_mises"):
        assert abs(d[key]) < 5e-3, (key, d[key])
    alpha = m.aero.vlm.alpha[m.aero.conditions.first()]
    assert math.degrees(pyo.value(alpha)) == pytest.approx(case["alpha_deg"], abs=0.1)


@pytest.mark.slow
def test_linear_mode_at_oas_alpha_differs_by_the_wake_direction(
        linear_model, oas_aerostruct_cases, solve_and_certify):
    """At OpenAeroStruct's alpha the body-fixed wake lowers the lift by a relative amount that grows
    like alpha^2 (ratio of the 10.3 deg to the 4 deg case within 25 % of (10.3/4)^2) and stays
    below 0.7 % in CL, 1.2 % in CD; a body-fixed wake turned to that alpha (wake_angle) leaves
    the linearisation alone: every difference below 0.15 %, the CD difference at 10.3 deg cut by
    more than 5x."""
    cases = oas_aerostruct_cases["cases"]
    low, high = cases["wing_a_nx3_ny11_al_oas_alpha4_n1"], cases["wing_a_nx3_ny11_al_oas_trim_n3"]
    body = {}
    for key, case in (("low", low), ("high", high)):
        m = linear_model(case, same_lift=False)
        solve_and_certify(m, ANALYSIS_OPTIONS)
        body[key] = differences(m, case)
        assert -7e-3 < body[key]["CL"] < 0 and -1.2e-2 < body[key]["CD"] < 0
    ratio = body["high"]["CL"] / body["low"]["CL"]
    assert ratio == pytest.approx((high["alpha_deg"] / low["alpha_deg"]) ** 2, rel=0.25)
    m = linear_model(high, same_lift=False, wake_angle=math.radians(high["alpha_deg"]))
    solve_and_certify(m, ANALYSIS_OPTIONS)
    turned = differences(m, high)
    assert all(abs(value) < 1.5e-3 for value in turned.values()), turned
    assert abs(turned["CD"]) < abs(body["high"]["CD"]) / 5


@pytest.mark.slow
def test_coupled_linear_state_conserves_virtual_work(linear_model, oas_aerostruct_cases, solve_and_certify):
    """At the solved linear-mode state the spar's nodal loads and the VLM panel forces do the same
    virtual work (1e-10) on any virtual spar motion carried to the force points by rigid links
    (half by each spar node of the strip): the transfer is conservative. (On the bilinearly
    interpolated mesh displacement OAS's mid-strip arms leave an O(dy^2) gap, exactly zero with
    ``moment_arm_points = 'station'``: see tests/test_transfer.py.)"""
    data = oas_aerostruct_cases
    m = linear_model(data["cases"]["wing_a_nx3_ny11_al_oas_trim_n3"], same_lift=True)
    solve_and_certify(m, ANALYSIS_OPTIONS)
    a = m.aero
    t, s, point = a.transfer, a.spar, a.conditions.first()
    nx, ny = data["num_x"], (data["num_y"] + 1) // 2

    def values(component, shape, prefix=()):
        return np.array([pyo.value(component[prefix + index]) for index in np.ndindex(*shape)]).reshape(shape)

    forces = values(a.vlm.surface["wing"].panel_force, (nx - 1, ny - 1, 3), (point,))
    points = values(t.force_point, (nx - 1, ny - 1, 3), (point,))
    r = spar_results(s, point)
    spar, nodal_f, nodal_m = r.node_position_m, r.nodal_force_N, r.nodal_moment_N_m
    rng = np.random.default_rng(4)
    du, dtheta = rng.normal(size=(ny, 3)), rng.normal(size=(ny, 3))
    work_spar = np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)
    work_aero = 0.0
    for j in range(ny - 1):
        for node in (j, j + 1):
            moved = du[node] + np.cross(dtheta[node], points[:, j] - spar[node])
            work_aero += 0.5 * np.sum(forces[:, j] * moved)
    assert work_aero == pytest.approx(work_spar, rel=1e-10)


def test_builder_with_a_tail_and_several_conditions(
        wing_aerostructure, oas_aerostruct_cases, solve_and_certify):
    """Wing + rigid tail at two conditions (linear mode by default): tail incidence per condition,
    square analysis, and a positive tail incidence raises the lift and lowers the pitching
    moment (tail aft of the reference point)."""
    config = AerostructureConfig(
        wing=LiftingSurfaceConfig(2, 7, num_twist_cp=2), tail=LiftingSurfaceConfig(2, 5, num_twist_cp=2),
        spar=TubeSparConfig(num_nodes=4, material=wing_aerostructure.material(oas_aerostruct_cases),
                            num_radius_cp=1, num_thickness_cp=1, weight_relief=True))
    m = pyo.ConcreteModel()
    m.aero = pyo.Block()
    a = build_aerostructure(m.aero, ["climb", "cruise"], config)
    assert a.coupling == "linear" and a.vlm.wake == "body_fixed"
    for surface, (span, chord, x) in ((a.wing, (2.0, 0.25, 0.0)), (a.tail, (0.6, 0.15, 0.9))):
        for var, value in ((surface.span, span), (surface.root_chord, chord), (surface.taper, 1.0),
                           (surface.sweep, 0.0), (surface.dihedral, 0.0), (surface.t_over_c, 0.12),
                           (surface.spar_position, 0.35), (surface.x_offset, x), (surface.z_offset, 0.0)):
            var.fix(value)
        surface.twist_cp.fix(0.0)
    a.spar.radius_cp.fix(0.01)
    a.spar.thickness_cp.fix(0.001)
    for c, incidence in (("climb", 0.0), ("cruise", math.radians(2.0))):
        for var, value in ((a.vlm.alpha, math.radians(4.0)), (a.vlm.airspeed, 18.0), (a.vlm.density, 1.225),
                           (a.vlm.reynolds_per_length, 1.23e6), (a.vlm.mach, 0.053), (a.load_factor, 1.0),
                           (a.tail_incidence, incidence)):
            var[c].fix(value)
    a.vlm.moment_reference.fix(0.0)
    a.vlm.moment_reference[0].fix(0.1)
    a.vlm.cd0.fix(0.01)
    assert degrees_of_freedom(m) == 0
    initialize_aerostructure(a, passes=2)
    solve_and_certify(m, ANALYSIS_OPTIONS)
    assert pyo.value(a.vlm.lift["cruise"]) > pyo.value(a.vlm.lift["climb"])
    assert pyo.value(a.vlm.pitching_moment["cruise"]) < pyo.value(a.vlm.pitching_moment["climb"])
    assert pyo.value(a.spar.displacement["climb", 0, 2]) > 0.0


@pytest.mark.parametrize("changes, field", [
    (dict(coupling="quadratic"), "coupling"), (dict(wake="downwash"), "wake"), (dict(wake_angle=1.0), "wake_angle"),
    (dict(moment_arm_points="nodes"), "moment_arm_points"), (dict(spar_within_airfoil=1), "spar_within_airfoil"),
    (dict(k_lam=1.5), "k_lam"),
])
def test_config_rejects_bad_values(changes, field, wing_aerostructure, oas_aerostruct_cases):
    base = wing_aerostructure.config(3, 11, oas_aerostruct_cases)
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(base, **changes)


def test_config_rejects_a_spar_that_does_not_match_the_wing(wing_aerostructure, oas_aerostruct_cases):
    base = wing_aerostructure.config(3, 11, oas_aerostruct_cases)
    with pytest.raises(ValueError, match="spar.num_nodes"):
        dataclasses.replace(base, wing=LiftingSurfaceConfig(3, 9, num_twist_cp=3))


def test_nonlinear_coupling_needs_one_condition(wing_aerostructure, oas_aerostruct_cases):
    m = pyo.ConcreteModel()
    m.aero = pyo.Block()
    config = wing_aerostructure.config(3, 11, oas_aerostruct_cases, coupling="nonlinear")
    with pytest.raises(ValueError, match="nonlinear"):
        build_aerostructure(m.aero, ["a", "b"], config)
