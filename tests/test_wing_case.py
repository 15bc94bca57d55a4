"""Users' own wings: surfaces from data, OpenAeroStruct-style cases, the analysis path, tables.

Expected values are OpenAeroStruct 2.12's (``tests/data``), closed forms, and, for the analysis
path, the NLP of the same case (two independent solution methods of the same equations).
"""

import json
import math
import time
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.blocks.geometry import (LiftingSurfaceConfig, MeshSurfaceConfig, PlanformSection, build_lifting_surface,
                                      mesh_values, planform_mesh, spanwise_fractions, twist_mesh)
from uav_pyomo.scenarios.wing_case import FlightPoint, WingSurface, analyze, wing_case
from uav_pyomo.solver import degrees_of_freedom

DATA = Path(__file__).parent / "data"
AERO = json.loads((DATA / "oas_aero.json").read_text())
AEROSTRUCT = json.loads((DATA / "oas_aerostruct_cases.json").read_text())
FLIGHT = AEROSTRUCT["flight_condition"]
AIRFOIL = AEROSTRUCT["airfoil"]


def oas_wing_a(**changes):
    """OpenAeroStruct's wing (a) with the aerostruct reference's tube spar, KS and no radius limit."""
    options = dict(num_x=3, num_y=11, span=2.0, root_chord=0.25, t_over_c=AIRFOIL["t_over_c"],
                   c_max_t=AIRFOIL["c_max_t"], k_lam=AIRFOIL["k_lam"], cd0=AIRFOIL["CD0"], fem_origin=0.35,
                   radius_cp_m=(AEROSTRUCT["spar_radius_m"],) * 2, thickness_cp_m=(AEROSTRUCT["spar_wall_m"],) * 2,
                   failure="ks", spar_within_airfoil=False)
    return WingSurface(**(options | changes))


def point(alpha_deg=4.0, load_factor=1.0, cg=(0.0, 0.0, 0.0)):
    return FlightPoint(alpha_deg, FLIGHT["V_m_s"], FLIGHT["rho_kg_m3"], FLIGHT["Re_per_m"], FLIGHT["Mach"],
                       load_factor, cg)


# ------------------------------------------------------------------------------ surfaces from data

def test_planform_sections_reproduce_the_oas_mesh_of_wing_b():
    """Wing (b): taper 0.5, 10 deg quarter-chord sweep, 3 deg dihedral, twist -2 deg at the tip, as
    root and tip sections (leading edge placed so that the quarter-chord line is swept 10 deg)."""
    case, g = AERO["cases"]["wing_b_nx2_ny7"], AERO["geometry"]["b"]
    half, root = g["span_m"] / 2, g["root_chord_m"]
    tip = root * g["taper"]
    sections = [PlanformSection(0.0, root, 0.0, 0.0, g["twist_cp_deg"][1]),
                PlanformSection(half, tip, root / 4 + half * math.tan(math.radians(g["sweep_deg"])) - tip / 4,
                                half * math.tan(math.radians(g["dihedral_deg"])), g["twist_cp_deg"][0])]
    np.testing.assert_allclose(planform_mesh(sections, 2, 7), np.array(case["mesh_nodes_xyz"]), rtol=0, atol=1e-12)


def test_kinked_planform_puts_a_node_on_the_kink_and_is_piecewise_linear():
    """A CRM-like kink at 37 % of the half span: a node on it, chords and leading edge linear on each side."""
    sections = [PlanformSection(0.0, 1.0), PlanformSection(1.1, 0.6, 0.5), PlanformSection(3.0, 0.25, 1.6, 0.2)]
    for spacing in ("uniform", "cosine"):
        mesh = planform_mesh(sections, 3, 21, spacing)
        y, le_x, chord = -mesh[0, :, 1], mesh[0, :, 0], mesh[-1, :, 0] - mesh[0, :, 0]
        kink = int(np.argmin(np.abs(y - 1.1)))
        assert y[kink] == pytest.approx(1.1, abs=1e-14)
        np.testing.assert_allclose(chord, np.interp(y, [0.0, 1.1, 3.0], [1.0, 0.6, 0.25]), atol=1e-14)
        np.testing.assert_allclose(le_x, np.interp(y, [0.0, 1.1, 3.0], [0.0, 0.5, 1.6]), atol=1e-14)
        assert mesh[0, 0, 2] == pytest.approx(0.2)


def test_cosine_spacing_is_the_full_span_cosine_distribution():
    ny = 9
    np.testing.assert_allclose(spanwise_fractions(ny, "cosine"), np.cos(0.5 * np.pi * np.arange(ny) / (ny - 1)),
                               atol=1e-15)
    with pytest.raises(DomainError, match="spacing"):
        spanwise_fractions(ny, "sine")
    with pytest.raises(ValueError, match="num_y"):
        spanwise_fractions(5, "uniform", [0.5, 0.52])


def test_twist_on_a_given_mesh_equals_the_parametric_twist():
    """A flat trapezoid with dihedral as a given mesh, twisted by control points in Pyomo, equals
    the parametric block with the same control points; zero twist leaves any mesh unchanged."""
    m = pyo.ConcreteModel()
    m.parametric, m.given = pyo.Block(), pyo.Block()
    build_lifting_surface(m.parametric, LiftingSurfaceConfig(3, 9, num_twist_cp=3))
    for var, value in ((m.parametric.span, 2.0), (m.parametric.root_chord, 0.3), (m.parametric.taper, 0.5),
                       (m.parametric.sweep, 0.17), (m.parametric.dihedral, 0.05), (m.parametric.x_offset, 0.0),
                       (m.parametric.z_offset, 0.0), (m.parametric.t_over_c, 0.12), (m.parametric.spar_position, 0.3)):
        var.fix(value)
    m.parametric.twist_cp.fix(0.0)
    flat = mesh_values(m.parametric)
    build_lifting_surface(m.given, MeshSurfaceConfig(flat, num_twist_cp=3))
    m.given.t_over_c.fix(0.12)
    m.given.spar_position.fix(0.3)
    for k, value in enumerate((-0.05, 0.02, 0.04)):
        m.parametric.twist_cp[k].fix(value)
        m.given.twist_cp[k].fix(value)
    assert_units_consistent(m)
    np.testing.assert_allclose(mesh_values(m.given), mesh_values(m.parametric), rtol=0, atol=1e-14)
    for name in ("reference_area", "mean_aerodynamic_chord"):
        assert pyo.value(getattr(m.given, name)) == pytest.approx(pyo.value(getattr(m.parametric, name)), rel=1e-14)
    twisted = twist_mesh(flat, np.full(flat.shape[1], 0.1))
    np.testing.assert_allclose(twist_mesh(twisted, np.zeros(flat.shape[1])), twisted, atol=1e-15)


# ------------------------------------------------------------------------- OAS cases, the analysis path

def test_rigid_analysis_reproduces_oas_and_the_tables_add_up():
    """CL, CD, CDi, CDv, CM and sectional Cl of OAS wing (a), nx = 3, ny = 31, alpha = 4 deg."""
    reference = AERO["cases"]["wing_a_nx3_ny31"]
    surface = oas_wing_a(num_y=31, structure=False)
    result = analyze(surface, point())
    a = result.arrays["point0"]
    for key in ("CL", "CD", "CDi", "CDv"):
        assert a[key] == pytest.approx(reference["viscous"][key], rel=1e-9), key
    assert a["CM"] == pytest.approx(reference["viscous"]["CM_pitch"], rel=1e-9)
    np.testing.assert_allclose(a["sectional_cl"], reference["Cl_sectional"], rtol=1e-9)
    tables = result.tables()
    assert {"alpha_deg", "CL", "CDi", "lift_N", "drag_N", "reference_area_m2"} <= set(tables["surface"].columns)
    strips = tables["strips"]
    assert {"y_m", "width_m", "chord_m", "lift_N", "drag_induced_N", "cl"} <= set(strips.columns)
    q = 0.5 * FLIGHT["rho_kg_m3"] * FLIGHT["V_m_s"] ** 2
    assert 2 * strips["lift_N"].sum() == pytest.approx(a["lift_N"], rel=1e-12)
    assert 2 * strips["drag_induced_N"].sum() == pytest.approx(a["CDi"] * q * reference["S_ref"], rel=1e-9)


@pytest.mark.parametrize("name", sorted(AEROSTRUCT["cases"]))
def test_aerostructural_analysis_reproduces_oas(name):
    """The three OAS aerostructural cases (alpha 4 deg; trimmed to L = W and L = 3 W) within 1e-6."""
    case = AEROSTRUCT["cases"][name]
    trim = "trim" in name
    result = analyze(oas_wing_a(), point(case["alpha_deg"] if not trim else 5.0, case["load_factor"],
                                         tuple(case["cg_used_for_CM"])),
                     empty_mass_kg=AEROSTRUCT["W0_kg"] if trim else None)
    a = result.arrays["point0"]
    assert math.degrees(a["alpha_rad"]) == pytest.approx(case["alpha_deg"], rel=1e-6)
    for key, reference in (("CL", "CL"), ("CD", "CD"), ("CM", "CM_pitch"), ("spar_mass_kg", "structural_mass_kg")):
        assert a[key] == pytest.approx(case[reference], rel=1e-6), key
    assert a["von_mises_Pa"].max() == pytest.approx(case["max_vonmises_Pa"], rel=1e-6)
    np.testing.assert_allclose(a["displacement_m"][0], case["tip_disp_xyz_m"], rtol=0,
                               atol=1e-6 * max(map(abs, case["tip_disp_xyz_m"])))
    np.testing.assert_allclose(a["rotation_rad"][0], case["tip_rot_xyz_rad"], rtol=0,
                               atol=1e-6 * max(map(abs, case["tip_rot_xyz_rad"])))


def test_analysis_path_is_fast_at_3_by_31():
    """One trimmed aerostructural point at (3, 31): well under a second (0.14 s measured at a load
    of 7 on 2 cores; the NLP path takes 30-40 s there)."""
    surface, flight = oas_wing_a(num_y=31), point(5.0, 3.0)
    analyze(surface, flight, empty_mass_kg=2.5)  # imports and caches warm
    start = time.perf_counter()
    analyze(surface, flight, empty_mass_kg=2.5)
    assert time.perf_counter() - start < 1.0


def test_rigid_analysis_of_many_points_equals_the_nlp():
    """Three conditions of a cosine-spaced, twisted, swept rigid wing: numpy path = NLP to 1e-10."""
    surface = oas_wing_a(num_x=2, num_y=9, structure=False, spacing="cosine", sweep_deg=15.0, taper=0.6,
                         twist_cp_deg=(-3.0, 0.0, 1.0))
    points = [point(a) for a in (-2.0, 3.0, 7.5)]
    case = wing_case(surface, points)
    assert_units_consistent(case.wing)  # the whole model's check re-walks the symbolic Biot-Savart terms (20 s)
    assert degrees_of_freedom(case.model) == 0
    case.solve(tol=1e-12)
    fast = analyze(surface, points).arrays
    for c, nlp in case.arrays().items():
        for key, value in nlp.items():
            np.testing.assert_allclose(fast[c][key], value, rtol=1e-10, atol=1e-10 * np.max(np.abs(value)) + 1e-300,
                                       err_msg=f"{c} {key}")


def test_trimmed_aerostructural_analysis_equals_the_nlp():
    """L = 3 W trimmed, with twist and a three-point wall: numpy path = NLP to 1e-8 (found: 1e-12)."""
    surface = oas_wing_a(num_x=2, twist_cp_deg=(-2.0, 0.0, 1.0), thickness_cp_m=(0.0006, 0.0008, 0.0012),
                         radius_cp_m=(0.008,))
    case = wing_case(surface, point(5.0, 3.0)).require_lift(2.5)
    assert degrees_of_freedom(case.model) == 0
    case.solve(tol=1e-12)
    nlp, fast = case.arrays()["point0"], analyze(case.current_surface(), point(5.0, 3.0), empty_mass_kg=2.5).arrays["point0"]
    for key, value in nlp.items():
        np.testing.assert_allclose(fast[key], value, rtol=1e-8, atol=1e-8 * np.max(np.abs(value)) + 1e-300, err_msg=key)
    tables = case.tables()
    nodes, elements = tables["spar_nodes"], tables["spar_elements"]
    assert {"displacement_z_m", "rotation_y_rad", "force_z_N", "moment_x_N_m"} <= set(nodes.columns)
    assert {"radius_m", "thickness_m", "von_mises_max_Pa", "stress_over_allowable"} <= set(elements.columns)
    # the spar carries the lift: the nodal vertical forces of the half wing sum to half the z force
    assert 2 * nodes["force_z_N"].sum() == pytest.approx(nlp["lift_N"], rel=0.02)


def test_descriptions_are_validated_with_the_field_name():
    with pytest.raises(DomainError, match="num_y"):
        WingSurface(num_y=10)
    with pytest.raises(DomainError, match="sweep_deg"):
        WingSurface(sweep_deg=85.0)
    with pytest.raises(DomainError, match="failure"):
        WingSurface(failure="max")
    with pytest.raises(DomainError, match="density_kg_m3"):
        FlightPoint(density_kg_m3=-1.0)
    with pytest.raises(DomainError, match="points"):
        wing_case(WingSurface(), [FlightPoint(), FlightPoint()])


def test_aerostructural_analysis_of_several_points_is_point_by_point():
    """Several points in one call give each point's own converged analysis (exact OAS coupling per point)."""
    surface, points = oas_wing_a(), [point(2.0), point(4.0, 2.0), point(6.0)]
    together = analyze(surface, points).arrays
    for k, flight in enumerate(points):
        alone = analyze(surface, flight).arrays["point0"]
        for key in ("CL", "CD", "CM", "displacement_m", "von_mises_Pa"):
            np.testing.assert_allclose(together[f"point{k}"][key], alone[key], rtol=1e-13, err_msg=key)
    assert together["point2"]["CL"] > together["point1"]["CL"] > together["point0"]["CL"]
