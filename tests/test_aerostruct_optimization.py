"""OpenAeroStruct agreement of the coupled wing aerostructure (nonlinear mode) and the OAS spar-mass
optimization, as one all-at-once Pyomo NLP.

The model couples, without any fixed-point iteration, the lifting-surface geometry (twist design
variables), the tube spar FEM, the OpenAeroStruct load and displacement transfer and the VLM on the
deformed mesh (freestream wake), with the lift requirement ``L = n W``, ``W = (W0 + m_spar) g``.
Reference numbers are copied from ``../shared/reference/oas/`` into ``tests/data/``.
"""

import math

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.aerostructure import initialize_aerostructure
from uav_pyomo.blocks.structures import spar_results
from uav_pyomo.solver import degrees_of_freedom


def initialize_wing_aerostructure(m, trim=False):
    """:func:`initialize_aerostructure`; ``trim``: towards ``L = n W`` by scaling alpha."""
    point = m.aero.conditions.first()
    target = {point: pyo.value(m.aero.load_factor[point] * m.weight)} if trim else None
    initialize_aerostructure(m.aero, lift_target=target)
    if not hasattr(m, "scaling_factor"):
        m.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    m.scaling_factor[m.lift_balance[point]] = 1.0 / pyo.value(m.aero.load_factor[point] * m.weight)


# ---------------------------------------------------------------------------------------------
# analysis: every case of aerostruct.json
# ---------------------------------------------------------------------------------------------

@pytest.fixture
def analysis_model(wing_aerostructure, oas_aerostruct_cases):
    """Builder of the square coupled analysis of an OpenAeroStruct case.

    ``build(name, num_x, num_y)`` returns the model and whether the case is trimmed: alpha
    free with ``L = n W`` for the ``trim`` cases, alpha fixed at OAS's and no lift balance
    otherwise. The mesh defaults to the reference's.
    """
    data = oas_aerostruct_cases

    def build(name, num_x=data["num_x"], num_y=data["num_y"]):
        case, point = data["cases"][name], wing_aerostructure.point
        m = wing_aerostructure.build(num_x, num_y, data)
        m.aero.spar.radius_cp.fix(data["spar_radius_m"])
        m.aero.spar.thickness_cp.fix(data["spar_wall_m"])
        for k, value in enumerate(case["cg_used_for_CM"]):
            m.aero.vlm.moment_reference[k].fix(value)
        m.aero.load_factor[point].fix(case["load_factor"])
        trim = "trim" in name
        if trim:
            m.aero.vlm.alpha[point].unfix()
        else:
            m.aero.vlm.alpha[point].fix(math.radians(case["alpha_deg"]))
            m.lift_balance.deactivate()
        return m, trim

    return build


@pytest.mark.parametrize("mesh", [(2, 7), pytest.param((3, 11), marks=pytest.mark.slow)],
                         ids=["2x7", "reference 3x11"])
def test_analysis_model_is_square_and_unit_consistent(mesh, analysis_model):
    """The trimmed analysis: zero degrees of freedom, consistent units, the links of every mesh
    node, spar node and panel force, a doc on every Constraint. Quick on the coarse mesh; the
    unit check walks every influence coefficient."""
    num_x, num_y = mesh
    m, _ = analysis_model("wing_a_nx3_ny11_al_oas_trim_n3", num_x=num_x, num_y=num_y)
    assert_units_consistent(m)
    assert degrees_of_freedom(m) == 0
    ny = (num_y + 1) // 2
    assert len(m.aero.jig_mesh_link) == num_x * ny * 3
    assert len(m.aero.spar_node_link) == ny * 3
    assert len(m.aero.panel_force_link) == (num_x - 1) * (ny - 1) * 3
    for con in m.component_objects(pyo.Constraint):
        assert con.doc


@pytest.mark.slow
def test_nonlinear_coupled_analysis_reproduces_oas(analysis_model, oas_aerostruct_case, solve_and_certify):
    """CL, CD, CM, tip displacement and rotations, max von Mises, KS failure and spar mass of each
    OpenAeroStruct case (alpha = 4 deg, trimmed to L = W and to L = 3 W) within 1e-5 relative."""
    name, case = oas_aerostruct_case
    m, trim = analysis_model(name)
    point, v = m.aero.conditions.first(), m.aero.vlm
    initialize_wing_aerostructure(m, trim=trim)
    solve_and_certify(m, {"tol": 1e-10})
    r = spar_results(m.aero.spar, point)
    assert math.degrees(pyo.value(v.alpha[point])) == pytest.approx(case["alpha_deg"], rel=1e-5)
    for reference, value in (("CL", v.CL[point]), ("CD", v.CD[point]), ("CM_pitch", v.CM[point]),
                             ("max_vonmises_Pa", r.von_mises_Pa.max()),
                             ("failure_KS", r.failure_ks), ("structural_mass_kg", r.spar_mass_kg)):
        assert pyo.value(value) == pytest.approx(case[reference], rel=1e-5), reference
    for value, reference in ((r.displacement_m[0], "tip_disp_xyz_m"),
                             (r.rotation_rad[0], "tip_rot_xyz_rad")):
        expected = np.array(case[reference])
        np.testing.assert_allclose(value, expected, rtol=0, atol=1e-5 * np.abs(expected).max(),
                                   err_msg=reference)
    lift = pyo.value(v.lift[point])
    if trim:
        assert lift == pytest.approx(case["total_weight_N"], rel=1e-5)
    # physics: lift and the tip deflect upwards, the tip twists nose down (about -y... OAS ry > 0 is
    # nose up about +y; the aft-of-spar lift of an unswept wing at 0.35 c rotates the tip nose down)
    assert lift > 0.0 and r.displacement_m[0, 2] > 0.0


# ---------------------------------------------------------------------------------------------
# the OpenAeroStruct spar-mass optimization (optimization.json)
# ---------------------------------------------------------------------------------------------

@pytest.fixture
def spar_mass_problem(wing_aerostructure, oas_optimization):
    """Builder of OpenAeroStruct's minimum-spar-mass problem, initialised.

    ``build(num_x, num_y, failure)``: twist (3 cp, +-5 deg), wall thickness (3 cp, 0.1 mm ..
    0.9 r) and alpha (-10 .. 20 deg) free; KS (or per-element) failure, t <= r, L = 3 W; the
    mesh defaults to the optimum's.
    """
    data = oas_optimization

    def build(num_x=None, num_y=None, failure="ks"):
        optimum, point = data["optimum"], wing_aerostructure.point
        m = wing_aerostructure.build(num_x or optimum["num_x"], num_y or optimum["num_y"], data,
                                     failure=failure)
        w, s, v = m.aero.wing, m.aero.spar, m.aero.vlm
        low, high = (math.radians(x) for x in data["twist_bounds_deg"])
        for var in w.twist_cp.values():
            var.unfix()
            var.setlb(low)
            var.setub(high)
        s.radius_cp.fix(data["spar_radius_m"])
        low, high = data["thickness_bounds_m"]
        for var in s.thickness_cp.values():
            var.setlb(low)
            var.setub(high)
            var.set_value(0.5 * (low + high))
        low, high = (math.radians(x) for x in data["alpha_bounds_deg"])
        v.alpha[point].unfix()
        v.alpha[point].setlb(low)
        v.alpha[point].setub(high)
        m.aero.load_factor[point].fix(data["load_factor"])
        m.spar_mass_objective.activate()
        initialize_wing_aerostructure(m, trim=True)
        return m

    return build


def solve_spar_mass_problem(m, solve_and_certify):
    """Solve the spar-mass problem with its constraint multipliers imported (``m.dual``):
    optimal and certified (the ``solve_and_certify`` fixture); returns IPOPT's results."""
    m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
    return solve_and_certify(m, {"tol": 1e-9}).results


def weight_of(m):
    """The lift requirement's right-hand side, n W (N)."""
    point = m.aero.conditions.first()
    return pyo.value(m.aero.load_factor[point] * m.weight)


@pytest.mark.parametrize("mesh", [(2, 7), pytest.param((None, None), marks=pytest.mark.slow)],
                         ids=["2x7", "reference"])
def test_spar_mass_problem_has_the_oas_degrees_of_freedom(mesh, spar_mass_problem):
    """Quick on the coarse mesh (the unit check walks every influence coefficient); the
    degrees of freedom do not depend on the mesh."""
    m = spar_mass_problem(*mesh)
    assert_units_consistent(m)
    # 3 twist + 3 thickness control points + alpha, less the lift requirement
    assert degrees_of_freedom(m) == 3 + 3 + 1 - 1
    assert len(m.aero.spar.ks_failure_within_limit) == 1


def test_oas_optimum_design_is_reproduced_by_the_analysis(spar_mass_problem, oas_optimization,
                                                          solve_and_certify):
    """At OpenAeroStruct's optimal design (twist, thickness control points; alpha trimmed by
    L = 3 W) the coupled analysis gives OAS's spar mass, alpha, CL, CD and tip deflection, with
    the KS constraint active: the optimization problems are the same. This needs OAS 2.12's
    element B-spline convention (radius and thickness evaluated at the element midpoints'
    normalised span coordinate); at the nodes' coordinate the same control points give 8.6 %
    more mass and a slack KS constraint (-0.135)."""
    optimum = oas_optimization["optimum"]
    m = spar_mass_problem()
    point, v = m.aero.conditions.first(), m.aero.vlm
    for var, value in zip(m.aero.wing.twist_cp.values(), optimum["twist_cp_deg"]):
        var.fix(math.radians(value))
    for var, value in zip(m.aero.spar.thickness_cp.values(), optimum["thickness_cp_m"]):
        var.fix(value)
    m.spar_mass_objective.deactivate()
    assert degrees_of_freedom(m) == 0
    solve_and_certify(m, {"tol": 1e-10})
    r = spar_results(m.aero.spar, point)
    assert r.spar_mass_kg == pytest.approx(optimum["structural_mass_kg"], rel=1e-12)
    assert math.degrees(pyo.value(v.alpha[point])) == pytest.approx(optimum["alpha_deg"], rel=1e-8)
    assert pyo.value(v.CL[point]) == pytest.approx(optimum["CL"], rel=1e-8)
    assert pyo.value(v.CD[point]) == pytest.approx(optimum["CD"], rel=1e-8)
    assert r.displacement_m[0, 2] == pytest.approx(optimum["tip_vertical_disp_m"], rel=1e-8)
    # OAS's SLSQP stopped with KS = -1.9e-11: active within the derivative of KS times that
    assert r.failure_ks == pytest.approx(optimum["failure_KS"], abs=1e-9)


@pytest.mark.slow
def test_spar_mass_optimization_reproduces_oas(spar_mass_problem, oas_optimization, solve_and_certify):
    """Same optimum as OpenAeroStruct/SLSQP: spar mass within 0.5 % (the issue; found within
    2e-5, the gap being IPOPT's 1e-8 m relaxation of the 0.1 mm thickness bounds), the same active
    set (twist -5, -5, +5 deg, tip and middle wall at 0.1 mm), root wall and alpha; optimal
    termination, KKT certificate, L = 3 W and an active KS constraint with a nonzero multiplier."""
    optimum = oas_optimization["optimum"]
    m = spar_mass_problem()
    point, v = m.aero.conditions.first(), m.aero.vlm
    solve_spar_mass_problem(m, solve_and_certify)
    r = spar_results(m.aero.spar, point)
    assert r.spar_mass_kg == pytest.approx(optimum["structural_mass_kg"], rel=5e-3)
    assert r.spar_mass_kg == pytest.approx(optimum["structural_mass_kg"], rel=1e-4)
    assert pyo.value(v.lift[point]) == pytest.approx(weight_of(m), rel=1e-8)
    assert r.failure_ks == pytest.approx(0.0, abs=1e-7)                     # active
    assert m.dual[m.aero.spar.ks_failure_within_limit[point]] != 0.0
    thickness = [pyo.value(x) for x in m.aero.spar.thickness_cp.values()]
    assert all(t <= oas_optimization["spar_radius_m"] for t in thickness)
    # bounds are met within IPOPT's relaxation (1e-8 absolute), the root wall carries the load
    np.testing.assert_allclose(thickness[:2], optimum["thickness_cp_m"][:2], rtol=0, atol=2e-8)
    assert thickness[2] == pytest.approx(optimum["thickness_cp_m"][2], rel=1e-4)
    twist = [math.degrees(pyo.value(x)) for x in m.aero.wing.twist_cp.values()]
    np.testing.assert_allclose(twist, optimum["twist_cp_deg"], atol=1e-4)
    assert math.degrees(pyo.value(v.alpha[point])) == pytest.approx(optimum["alpha_deg"], abs=1e-3)
    assert pyo.value(v.CL[point]) == pytest.approx(optimum["CL"], rel=1e-4)
    assert r.displacement_m[0, 2] == pytest.approx(optimum["tip_vertical_disp_m"], rel=1e-4)


@pytest.mark.slow
def test_per_element_failure_optimum_is_lighter_than_ks(spar_mass_problem, oas_optimization,
                                                        solve_and_certify):
    """Per-element stress constraints (project default) bound the true maximum stress, where KS
    over-estimates it: the optimum is at most the KS optimum and every element end is within the
    allowable, the most loaded exactly at it."""
    m = spar_mass_problem(failure="element")
    point = m.aero.conditions.first()
    solve_spar_mass_problem(m, solve_and_certify)
    r = spar_results(m.aero.spar, point)
    ks_optimum = oas_optimization["optimum"]["structural_mass_kg"]
    assert r.spar_mass_kg <= ks_optimum * (1.0 + 1e-3)
    assert r.spar_mass_kg == pytest.approx(ks_optimum, rel=0.1)
    assert pyo.value(m.aero.vlm.lift[point]) == pytest.approx(weight_of(m), rel=1e-8)
    assert r.von_mises_Pa.max() == pytest.approx(r.allowable_stress_Pa, rel=1e-6)
