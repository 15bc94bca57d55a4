"""Tests of the tube-spar FEM block: config, closed forms, OpenAeroStruct agreement, sizing optimum."""

import dataclasses
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.core.expr.visitor import identify_variables
from pyomo.util.check_units import assert_units_consistent
from scipy.optimize import brentq

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.blocks.structures import (
    ClampedSpar,
    SparMaterial,
    TubeSparConfig,
    build_tube_spar,
    global_stiffness,
    initialize_tube_spar,
    ks_aggregate,
    solve_clamped_spar,
    spar_results,
    tube_section_properties,
    von_mises_stress,
)
from uav_pyomo.solver import solve

OAS = json.loads((Path(__file__).parent / "data" / "oas_aerostruct_structure.json").read_text())
_M = OAS["material_al_oas"]
ALUMINIUM = SparMaterial(youngs_modulus_Pa=_M["E"], shear_modulus_Pa=_M["G"], density_kg_per_m3=_M["mrho"],
                         yield_stress_Pa=_M["yield"], safety_factor=_M["safety_factor"])
RADIUS, WALL = OAS["spar_radius_m"], OAS["spar_wall_m"]
SOLVE_OPTIONS = {"tol": 1e-12}


def degrees_of_freedom(model):
    """Free variables in the active equality constraints minus their number."""
    equalities = [c for c in model.component_data_objects(pyo.Constraint, active=True) if c.equality]
    free = {id(v) for c in equalities for v in identify_variables(c.body, include_fixed=False)}
    return len(free) - len(equalities)


def max_equality_residual(model):
    return max(abs(pyo.value(c.body) - pyo.value(c.upper))
               for c in model.component_data_objects(pyo.Constraint, active=True) if c.equality)


def spar_model(nodes, conditions=("c0",), radius=RADIUS, wall=WALL, **options):
    """A model with one spar block whose geometry and sizing inputs are fixed; loads zero, fixed."""
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=list(conditions))
    m.spar = pyo.Block()
    config = TubeSparConfig(num_nodes=len(nodes), material=options.pop("material", ALUMINIUM), **options)
    build_tube_spar(m.spar, m.conditions, config)
    s = m.spar
    for (j, k), value in np.ndenumerate(np.asarray(nodes, dtype=float)):
        s.node_position[j, k].fix(value)
    s.radius_cp.fix(radius)
    s.thickness_cp.fix(wall)
    s.max_radius.fix(2 * radius)
    s.nodal_force.fix(0.0)
    s.nodal_moment.fix(0.0)
    if config.weight_relief:
        s.load_factor.fix(1.0)
    return m


def solve_square(m):
    fixed = {id(v) for v in m.component_data_objects(pyo.Var) if v.fixed}
    initialize_tube_spar(m.spar)
    assert {id(v) for v in m.component_data_objects(pyo.Var) if v.fixed} == fixed
    assert max_equality_residual(m) < 1e-8
    assert all(value > 0 for value in m.spar.scaling_factor.values())
    results = solve(m, options=SOLVE_OPTIONS)
    assert pyo.check_optimal_termination(results)
    return results


def nodal(m, name, c="c0"):
    var = getattr(m.spar, name)
    n = m.spar.config.num_nodes
    return np.array([[pyo.value(var[c, j, k]) for k in range(3)] for j in range(n)])


def straight_beam(length, direction, num_nodes=5):
    """Nodes tip -> root along -direction from the root at the origin."""
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    s = np.linspace(length, 0.0, num_nodes)
    return -s[:, None] * direction[None, :]


# ---------------------------------------------------------------------------------------------
# configuration and helpers
# ---------------------------------------------------------------------------------------------

def test_config_defaults():
    config = TubeSparConfig(num_nodes=6, material=ALUMINIUM)
    assert config.failure == "element" and config.ks_rho == 100.0 and not config.weight_relief
    assert config.num_elements == 5 and config.mirror_symmetric
    assert ALUMINIUM.allowable_stress_Pa == pytest.approx(200e6, rel=1e-15)


@pytest.mark.parametrize("field, value, message", [
    ("num_nodes", 1, "num_nodes"),
    ("num_radius_cp", 6, "num_radius_cp"),
    ("num_thickness_cp", 0, "num_thickness_cp"),
    ("failure", "max", "failure"),
    ("ks_rho", 0.5, "ks_rho"),
    ("mass_multiplier", 0.0, "mass_multiplier"),
    ("bending_rotation_floor_rad", 1.0, "bending_rotation_floor_rad"),
    ("weight_relief", "yes", "weight_relief"),
])
def test_config_rejects_bad_values(field, value, message):
    with pytest.raises(ValueError, match=message):
        TubeSparConfig(**{"num_nodes": 6, "material": ALUMINIUM, field: value})


def test_config_errors_state_the_allowed_range():
    """Block options fail with the field, the value and the allowed range (DomainError)."""
    with pytest.raises(DomainError, match=re.escape("num_radius_cp = 6: out of range; allowed range [1, 5]")):
        TubeSparConfig(num_nodes=6, material=ALUMINIUM, num_radius_cp=6)
    with pytest.raises(DomainError, match=re.escape("failure = 'max': not allowed; allowed values 'element', 'ks'")):
        TubeSparConfig(num_nodes=6, material=ALUMINIUM, failure="max")
    with pytest.raises(DomainError, match=re.escape("safety_factor = 0.5: out of range; allowed range [1, 10]")):
        dataclasses.replace(ALUMINIUM, safety_factor=0.5)


@pytest.mark.parametrize("field, value", [("youngs_modulus_Pa", -1.0), ("safety_factor", 0.5),
                                          ("density_kg_per_m3", 0.0), ("yield_stress_Pa", float("nan"))])
def test_material_rejects_bad_values(field, value):
    values = dict(youngs_modulus_Pa=70e9, shear_modulus_Pa=30e9, density_kg_per_m3=3000.0,
                  yield_stress_Pa=500e6, safety_factor=2.5)
    values[field] = value
    with pytest.raises(ValueError, match=field):
        SparMaterial(**values)


def test_section_properties_match_oas():
    area, inertia, polar = tube_section_properties(RADIUS, WALL)
    reference = OAS["cases"]["wing_a_nx3_ny11_al_oas_alpha4_n1"]["A_Iy_Iz_J_element0"]
    np.testing.assert_allclose([area, inertia, inertia, polar], reference, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# model structure
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("failure", ["element", "ks"])
def test_counts_units_and_zero_degrees_of_freedom(failure):
    conditions = ("cruise", "pullup")
    m = spar_model(straight_beam(1.0, [0, 1, 0], 6), conditions, failure=failure, weight_relief=True)
    assert_units_consistent(spar_model(straight_beam(1.0, [0, 1, 0], 3), failure=failure,
                                       weight_relief=True))   # small: the check walks every tree
    n, ne, nc = 6, 5, len(conditions)
    s = m.spar
    assert len(s.displacement) == len(s.rotation) == nc * n * 3
    assert len(s.nodal_force_equilibrium) == len(s.nodal_moment_equilibrium) == nc * n * 3
    assert len(s.root_clamped_displacement) == len(s.root_clamped_rotation) == nc * 3
    if failure == "element":
        assert len(s.stress_within_allowable) == nc * ne * 2 and not hasattr(s, "ks_failure_within_limit")
    else:
        assert len(s.ks_failure_within_limit) == nc and not hasattr(s, "stress_within_allowable")
    assert len(s.thickness_within_radius) == len(s.radius_within_max) == ne
    assert degrees_of_freedom(m) == 0
    for con in m.component_objects(pyo.Constraint):
        assert con.doc


# ---------------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------------

LENGTH, TIP_LOAD, TIP_TORQUE = 1.2, 25.0, 3.0
_AREA, _INERTIA, _POLAR = tube_section_properties(RADIUS, WALL)
_E, _G = ALUMINIUM.youngs_modulus_Pa, ALUMINIUM.shear_modulus_Pa


def test_cantilever_closed_forms_along_y():
    """Beam along y (tip at y = -L): bending in z and x, torsion and tension at the tip."""
    m = spar_model(straight_beam(LENGTH, [0, 1, 0]), conditions=("bend_z", "bend_x", "torsion", "tension"))
    s = m.spar
    s.nodal_force["bend_z", 0, 2].fix(TIP_LOAD)
    s.nodal_force["bend_x", 0, 0].fix(TIP_LOAD)
    s.nodal_moment["torsion", 0, 1].fix(TIP_TORQUE)
    s.nodal_force["tension", 0, 1].fix(-TIP_LOAD)
    solve_square(m)
    w = TIP_LOAD * LENGTH**3 / (3 * _E * _INERTIA)
    slope = TIP_LOAD * LENGTH**2 / (2 * _E * _INERTIA)
    # upward tip load on the left half: tip rises, theta_x = dw/dy = -dw/ds < 0
    assert nodal(m, "displacement", "bend_z")[0, 2] == pytest.approx(w, rel=1e-8)
    assert nodal(m, "rotation", "bend_z")[0, 0] == pytest.approx(-slope, rel=1e-8)
    # aftward tip load: tip moves aft, theta_z = -du/dy > 0
    assert nodal(m, "displacement", "bend_x")[0, 0] == pytest.approx(w, rel=1e-8)
    assert nodal(m, "rotation", "bend_x")[0, 2] == pytest.approx(slope, rel=1e-8)
    twist = TIP_TORQUE * LENGTH / (_G * _POLAR)
    stretch = -TIP_LOAD * LENGTH / (_E * _AREA)
    assert nodal(m, "rotation", "torsion")[0, 1] == pytest.approx(twist, rel=1e-8)
    assert nodal(m, "displacement", "tension")[0, 1] == pytest.approx(stretch, rel=1e-8)
    # reactions balance the applied loads; the clamp moment balances P L
    assert pyo.value(s.root_reaction_force["bend_z", 2]) == pytest.approx(-TIP_LOAD, rel=1e-10)
    assert pyo.value(s.root_reaction_moment["bend_z", 0]) == pytest.approx(TIP_LOAD * LENGTH, rel=1e-10)
    # OpenAeroStruct's stress uses the rotation change over the element, E r dtheta / h, which for a
    # tip load is the bending stress M r / I at the element's midpoint, M = P (L - h / 2)
    h = LENGTH / 4
    for end in (0, 1):
        assert pyo.value(s.von_mises_stress["bend_z", 3, end]) == pytest.approx(
            TIP_LOAD * (LENGTH - h / 2) * RADIUS / _INERTIA, rel=1e-8)


def test_spar_results_are_the_block_values_as_arrays():
    """spar_results at one condition: the block's values, tip -> root, in SI units; the clamp
    balances the applied loads, forces and moments about the root (at the origin)."""
    nodes = straight_beam(LENGTH, [0, 1, 0])
    m = spar_model(nodes, conditions=("bend_z", "torsion"))
    s = m.spar
    s.nodal_force["bend_z", 0, 2].fix(TIP_LOAD)
    s.nodal_moment["torsion", 0, 1].fix(TIP_TORQUE)
    solve_square(m)
    bend, torsion = spar_results(s, "bend_z"), spar_results(s, "torsion")
    np.testing.assert_array_equal(bend.node_position_m, nodes)
    for values, name in ((bend.displacement_m, "displacement"), (bend.rotation_rad, "rotation"),
                         (bend.nodal_force_N, "nodal_force"), (bend.nodal_moment_N_m, "nodal_moment")):
        np.testing.assert_array_equal(values, nodal(m, name, "bend_z"))
    assert bend.displacement_m[0, 2] == pytest.approx(TIP_LOAD * LENGTH**3 / (3 * _E * _INERTIA),
                                                      rel=1e-8)
    assert torsion.rotation_rad[0, 1] == pytest.approx(TIP_TORQUE * LENGTH / (_G * _POLAR),
                                                       rel=1e-8)
    for r in (bend, torsion):
        np.testing.assert_allclose(r.nodal_force_N.sum(axis=0) + r.root_reaction_force_N, 0.0,
                                   atol=1e-9 * TIP_LOAD)
        moment = (np.cross(r.node_position_m, r.nodal_force_N).sum(axis=0)
                  + r.nodal_moment_N_m.sum(axis=0) + r.root_reaction_moment_N_m)
        np.testing.assert_allclose(moment, 0.0, atol=1e-9 * TIP_LOAD * LENGTH)
    np.testing.assert_array_equal(bend.radius_m, np.full(4, RADIUS))
    np.testing.assert_array_equal(bend.thickness_m, np.full(4, WALL))
    assert bend.von_mises_Pa.shape == (4, 2)
    assert bend.von_mises_Pa[3, 0] == pyo.value(s.von_mises_stress["bend_z", 3, 0])
    assert bend.allowable_stress_Pa == ALUMINIUM.allowable_stress_Pa
    assert bend.failure_ks == pytest.approx(
        ks_aggregate(bend.von_mises_Pa / bend.allowable_stress_Pa - 1.0, 100.0), rel=1e-12)
    assert bend.spar_mass_kg == pytest.approx(2 * ALUMINIUM.density_kg_per_m3 * _AREA * LENGTH,
                                              rel=1e-12)


@pytest.mark.parametrize("sweep_deg, dihedral_deg", [(25.0, 0.0), (0.0, 8.0), (25.0, 8.0)])
def test_swept_and_dihedral_beam_respond_along_their_axis(sweep_deg, dihedral_deg):
    """A rotated beam gives the same tip response in beam axes as the straight one."""
    sweep, dihedral = math.radians(sweep_deg), math.radians(dihedral_deg)
    axis = np.array([-math.sin(sweep), math.cos(sweep) * math.cos(dihedral),
                     math.cos(sweep) * math.sin(dihedral)])
    normal = np.cross(axis, [1.0, 0.0, 0.0])
    normal /= np.linalg.norm(normal)        # in the y-z plane, perpendicular to the beam
    binormal = np.cross(axis, normal)
    m = spar_model(straight_beam(LENGTH, axis), conditions=("bend", "torsion", "tension"))
    s = m.spar
    for k in range(3):
        s.nodal_force["bend", 0, k].fix(TIP_LOAD * normal[k])
        s.nodal_moment["torsion", 0, k].fix(TIP_TORQUE * axis[k])
        s.nodal_force["tension", 0, k].fix(-TIP_LOAD * axis[k])
    solve_square(m)
    tip_bend = nodal(m, "displacement", "bend")[0]
    assert tip_bend @ normal == pytest.approx(TIP_LOAD * LENGTH**3 / (3 * _E * _INERTIA), rel=1e-8)
    assert abs(tip_bend @ binormal) < 1e-12 and abs(tip_bend @ axis) < 1e-12
    # the tip section rotates about the binormal by P L^2 / (2 E I); sign: the tip lies at -axis
    assert nodal(m, "rotation", "bend")[0] @ binormal == pytest.approx(
        -TIP_LOAD * LENGTH**2 / (2 * _E * _INERTIA), rel=1e-8)
    assert nodal(m, "rotation", "torsion")[0] @ axis == pytest.approx(
        TIP_TORQUE * LENGTH / (_G * _POLAR), rel=1e-8)
    assert nodal(m, "displacement", "tension")[0] @ axis == pytest.approx(
        -TIP_LOAD * LENGTH / (_E * _AREA), rel=1e-8)


def test_weight_relief_matches_uniform_load_closed_form():
    """Own weight at load factor n: tip deflection n w L^4 / (8 E I), root shear n w L."""
    load_factor = 3.0
    m = spar_model(straight_beam(LENGTH, [0, 1, 0], 7), weight_relief=True, mass_multiplier=1.3)
    m.spar.load_factor["c0"].fix(load_factor)
    solve_square(m)
    weight = 9.80665 * 1.3 * ALUMINIUM.density_kg_per_m3 * _AREA * load_factor
    assert nodal(m, "displacement")[0, 2] == pytest.approx(
        -weight * LENGTH**4 / (8 * _E * _INERTIA), rel=1e-8)
    assert pyo.value(m.spar.root_reaction_force["c0", 2]) == pytest.approx(weight * LENGTH, rel=1e-10)
    assert pyo.value(m.spar.spar_mass) == pytest.approx(
        2 * 1.3 * ALUMINIUM.density_kg_per_m3 * _AREA * LENGTH, rel=1e-12)


def test_spar_mass_and_cg_of_a_tapered_tube():
    """Linearly tapered radius (2 control points): mass and cg by direct integration of rho A."""
    nodes = straight_beam(1.0, [0.3, 1.0, 0.1], 9)
    m = spar_model(nodes, num_radius_cp=2, mirror_symmetric=False)
    m.spar.radius_cp[0].fix(0.006)     # tip
    m.spar.radius_cp[1].fix(0.014)     # root
    ne = 8
    eta = (np.arange(ne) + 0.5) / ne          # element midpoints: a 2-point B-spline is linear in eta
    radius = 0.006 + (0.014 - 0.006) * eta
    area = tube_section_properties(radius, WALL)[0]
    length = np.linalg.norm(nodes[1:] - nodes[:-1], axis=1)
    mass = ALUMINIUM.density_kg_per_m3 * area * length
    midpoints = 0.5 * (nodes[1:] + nodes[:-1])
    assert pyo.value(m.spar.spar_mass) == pytest.approx(mass.sum(), rel=1e-12)
    for k in range(3):
        cg = (mass @ midpoints[:, k]) / mass.sum()
        assert pyo.value(m.spar.spar_cg[k]) == pytest.approx(cg, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# OpenAeroStruct agreement (the FEM with OpenAeroStruct's own nodal loads)
# ---------------------------------------------------------------------------------------------

def test_reproduces_oas_structural_response_from_oas_loads():
    cases = OAS["cases"]
    first = next(iter(cases.values()))
    m = spar_model(first["fem_nodes_xyz"], conditions=list(cases), failure="ks")
    s = m.spar
    for name, case in cases.items():
        loads = np.array(case["loads_nodes_tip_to_root"])
        for (j, k), value in np.ndenumerate(loads[:, :3]):
            s.nodal_force[name, j, k].fix(value)
            s.nodal_moment[name, j, k].fix(loads[j, 3 + k])
    assert degrees_of_freedom(m) == 0
    solve_square(m)
    for name, case in cases.items():
        reference = np.array(case["disp_nodes_tip_to_root"])
        translation, rotation = nodal(m, "displacement", name), nodal(m, "rotation", name)
        scale_t, scale_r = np.abs(reference[:, :3]).max(), np.abs(reference[:, 3:]).max()
        assert np.abs(translation - reference[:, :3]).max() / scale_t < 1e-5, name
        assert np.abs(rotation - reference[:, 3:]).max() / scale_r < 1e-5, name
        np.testing.assert_allclose(translation[0], case["tip_disp_xyz_m"], rtol=1e-5, atol=1e-5 * scale_t)
        np.testing.assert_allclose(rotation[0], case["tip_rot_xyz_rad"], rtol=1e-5, atol=1e-5 * scale_r)
        von_mises = np.array([[pyo.value(s.von_mises_stress[name, e, end]) for end in (0, 1)]
                              for e in range(5)])
        np.testing.assert_allclose(von_mises, case["vonmises_elements_Pa"], rtol=1e-5)
        assert von_mises.max() == pytest.approx(case["max_vonmises_Pa"], rel=1e-5)
        assert pyo.value(s.failure_ks[name]) == pytest.approx(case["failure_KS"], rel=1e-5)
        assert von_mises.max() / ALUMINIUM.allowable_stress_Pa - 1 == pytest.approx(
            case["failure_exact_max"], rel=1e-5)
        assert pyo.value(s.spar_mass) == pytest.approx(case["structural_mass_kg"], rel=1e-5)


def test_numpy_twin_matches_oas():
    """The vectorised numpy FEM (used by initialize) alone reproduces OpenAeroStruct."""
    for case in OAS["cases"].values():
        nodes = np.array(case["fem_nodes_xyz"])
        loads = np.array(case["loads_nodes_tip_to_root"])
        radius, wall = np.full(5, RADIUS), np.full(5, WALL)
        disp, rot, reaction_f, reaction_m = solve_clamped_spar(nodes, radius, wall, ALUMINIUM,
                                                               loads[:, :3], loads[:, 3:])
        reference = np.array(case["disp_nodes_tip_to_root"])
        assert np.abs(disp - reference[:, :3]).max() / np.abs(reference[:, :3]).max() < 1e-5
        assert np.abs(rot - reference[:, 3:]).max() / np.abs(reference[:, 3:]).max() < 1e-5
        np.testing.assert_allclose(reaction_f, -loads[:, :3].sum(axis=0), rtol=1e-10)
        von_mises = von_mises_stress(nodes, radius, disp, rot, ALUMINIUM)
        np.testing.assert_allclose(von_mises, case["vonmises_elements_Pa"], rtol=1e-5)
        assert ks_aggregate(von_mises / ALUMINIUM.allowable_stress_Pa - 1, OAS["ks_rho"]) == pytest.approx(
            case["failure_KS"], rel=1e-5)


# ---------------------------------------------------------------------------------------------
# a sizing optimization
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("failure", ["element", "ks"])
def test_minimum_mass_wall_is_fully_stressed(failure, solve_and_certify):
    """Minimise spar mass over a uniform wall under OpenAeroStruct's 3 g loads. With per-element
    stress constraints the optimum puts the root von Mises stress exactly at the allowable; with KS
    the aggregate is exactly 0 and the wall slightly thicker (KS >= max). The walls that do so are
    found independently by root bracketing on the numpy twin."""
    case = OAS["cases"]["wing_a_nx3_ny11_al_oas_trim_n3"]
    nodes = np.array(case["fem_nodes_xyz"])
    loads = np.array(case["loads_nodes_tip_to_root"])
    m = spar_model(nodes, num_thickness_cp=1, failure=failure)
    s = m.spar
    for (j, k), value in np.ndenumerate(loads[:, :3]):
        s.nodal_force["c0", j, k].fix(value)
        s.nodal_moment["c0", j, k].fix(loads[j, 3 + k])
    s.thickness_cp.unfix()
    s.thickness_cp[0].setlb(1e-5)
    s.thickness_cp[0].set_value(WALL)
    m.objective = pyo.Objective(expr=s.spar_mass / pyo.units.kg)
    initialize_tube_spar(s)
    solve_and_certify(m, {"tol": 1e-10})

    def stress_ratio(wall):
        radius, walls = np.full(5, RADIUS), np.full(5, wall)
        disp, rot, _, _ = solve_clamped_spar(nodes, radius, walls, ALUMINIUM, loads[:, :3], loads[:, 3:])
        return von_mises_stress(nodes, radius, disp, rot, ALUMINIUM, 1e-9) / ALUMINIUM.allowable_stress_Pa

    wall_max = brentq(lambda wall: stress_ratio(wall).max() - 1.0, 1e-5, WALL, xtol=1e-16, rtol=1e-14)
    wall_ks = brentq(lambda wall: ks_aggregate(stress_ratio(wall) - 1.0, 100.0), 1e-5, WALL,
                     xtol=1e-16, rtol=1e-14)
    assert wall_ks > wall_max
    wall = pyo.value(s.thickness_cp[0])
    root_stress = max(pyo.value(s.von_mises_stress["c0", 4, end]) for end in (0, 1))
    assert pyo.value(s.spar_mass) < case["structural_mass_kg"]          # lighter than the 1 mm wall
    if failure == "element":
        assert wall == pytest.approx(wall_max, rel=1e-6)
        assert root_stress == pytest.approx(ALUMINIUM.allowable_stress_Pa, rel=1e-6)
    else:
        assert wall == pytest.approx(wall_ks, rel=1e-6)
        assert pyo.value(s.failure_ks["c0"]) == pytest.approx(0.0, abs=1e-8)
        assert root_stress < ALUMINIUM.allowable_stress_Pa


def test_material_params_changed_after_build_are_used():
    """The material Params are mutable: doubling E halves the tip deflection (initialize follows)."""
    m = spar_model(straight_beam(LENGTH, [0, 1, 0]))
    m.spar.nodal_force["c0", 0, 2].fix(TIP_LOAD)
    m.spar.youngs_modulus = 2 * _E
    solve_square(m)
    assert nodal(m, "displacement")[0, 2] == pytest.approx(
        TIP_LOAD * LENGTH**3 / (6 * _E * _INERTIA), rel=1e-8)


def test_materials_of_the_project_data_file_are_valid_spar_materials():
    """Every section of data/materials.toml builds a SparMaterial; aluminium is OpenAeroStruct's."""
    path = Path(__file__).parent.parent / "data" / "materials.toml"
    sections = tomllib.loads(path.read_text())
    materials = {name: SparMaterial(**values) for name, values in sections.items()}
    assert materials["aluminium"] == ALUMINIUM


def test_factorised_spar_solves_many_load_cases_as_the_assembled_system():
    """One factorisation, several load cases: each equals a dense solve of the assembled
    stiffness with the root's six DOFs clamped, and the root reaction balances the loads."""
    nodes = np.column_stack([np.zeros(6), np.linspace(-1.2, 0.0, 6), np.zeros(6)])
    radius, walls = np.linspace(0.01, 0.02, 5), np.full(5, 1e-3)
    spar = ClampedSpar(nodes, radius, walls, ALUMINIUM)
    stiffness = global_stiffness(nodes, radius, walls, ALUMINIUM)
    free = slice(0, 6 * 5)
    rng = np.random.default_rng(7)
    for _ in range(3):
        forces, moments = rng.normal(0.0, 50.0, (6, 3)), rng.normal(0.0, 5.0, (6, 3))
        displacement, rotation, reaction_force, reaction_moment = spar.solve(forces, moments)
        load = np.hstack([forces, moments]).reshape(-1)
        expected = np.linalg.solve(stiffness[free, free], load[free]).reshape(5, 6)
        scale = np.abs(expected).max()
        assert np.abs(displacement[:5] - expected[:, :3]).max() <= 1e-12 * scale
        assert np.abs(rotation[:5] - expected[:, 3:]).max() <= 1e-12 * scale
        assert not displacement[5].any() and not rotation[5].any()
        # the clamp carries the whole load: sum of forces plus the root reaction is zero
        assert np.abs(forces.sum(axis=0) + reaction_force).max() <= 1e-9 * np.abs(forces).sum()
