"""Tests of the lifting-surface geometry block: OpenAeroStruct meshes, closed forms, units."""

import json
from pathlib import Path

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.util.check_units import assert_units_consistent

from uav_pyomo.blocks.geometry import (
    LiftingSurfaceConfig,
    bspline_matrix,
    build_lifting_surface,
    initialize_lifting_surface,
    mesh_values,
)

OAS = json.loads((Path(__file__).parent / "data" / "oas_aero.json").read_text())


def surface(num_x=3, num_y=11, num_twist_cp=2, span=2.0, root_chord=0.25, taper=1.0, sweep_deg=0.0,
            dihedral_deg=0.0, twist_cp_deg=None, t_over_c=0.12, spar_position=0.3, s_ref_type="wetted"):
    m = pyo.ConcreteModel()
    m.wing = pyo.Block()
    build_lifting_surface(m.wing, LiftingSurfaceConfig(num_x, num_y, num_twist_cp, s_ref_type))
    w = m.wing
    for var, val in ((w.span, span), (w.root_chord, root_chord), (w.taper, taper),
                     (w.sweep, np.radians(sweep_deg)), (w.dihedral, np.radians(dihedral_deg)),
                     (w.t_over_c, t_over_c), (w.spar_position, spar_position), (w.x_offset, 0.0),
                     (w.z_offset, 0.0)):
        var.fix(val)
    twist = np.zeros(num_twist_cp) if twist_cp_deg is None else np.asarray(twist_cp_deg)
    for k, val in enumerate(np.radians(twist)):
        w.twist_cp[k].fix(val)
    return m


def oas_surface(case):
    g = OAS["geometry"][case["wing"]]
    return surface(case["num_x"], case["num_y"], len(g["twist_cp_deg"]), g["span_m"], g["root_chord_m"],
                   g["taper"], g["sweep_deg"], g["dihedral_deg"], g["twist_cp_deg"])


def test_config_defaults():
    config = LiftingSurfaceConfig()
    assert (config.num_x, config.num_y, config.num_twist_cp, config.s_ref_type) == (3, 11, 2, "wetted")
    assert config.ny == 6


@pytest.mark.parametrize("field, value", [("num_x", 1), ("num_y", 10), ("num_y", 1), ("num_twist_cp", 1),
                                          ("s_ref_type", "planform")])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field):
        LiftingSurfaceConfig(**{field: value})


@pytest.mark.parametrize("name", sorted(OAS["cases"]))
def test_mesh_matches_openaerostruct(name):
    case = OAS["cases"][name]
    m = oas_surface(case)
    np.testing.assert_allclose(mesh_values(m.wing), case["mesh_nodes_xyz"], rtol=0, atol=1e-14)
    assert pyo.value(m.wing.wetted_area) == pytest.approx(case["S_ref"], rel=1e-13)


def test_units_consistent_and_counts():
    m = surface(num_x=3, num_y=11, num_twist_cp=3)
    assert_units_consistent(m)
    assert len(m.wing.mesh) == 3 * 6 * 3
    assert len(m.wing.strip_width) == 5 and len(m.wing.spar_node) == 6 * 3
    assert sum(1 for _ in m.component_data_objects(pyo.Var)) == 9 + 3


def test_rectangular_wing_closed_forms():
    m = surface(span=2.0, root_chord=0.25, spar_position=0.3, t_over_c=0.12)
    w = m.wing
    assert pyo.value(w.wetted_area) == pytest.approx(0.5, rel=1e-14)
    assert pyo.value(w.projected_area) == pytest.approx(0.5, rel=1e-14)
    assert pyo.value(w.mean_aerodynamic_chord) == pytest.approx(0.25, rel=1e-14)
    assert pyo.value(w.spar_node[2, 0]) == pytest.approx(0.3 * 0.25, rel=1e-14)
    assert pyo.value(w.max_spar_radius[0]) == pytest.approx(0.12 * 0.25 / 2, rel=1e-14)
    assert all(pyo.value(w.strip_cos_sweep[j]) == pytest.approx(1.0) for j in w.strips)


def test_tapered_swept_dihedral_closed_forms():
    taper, chord, span, sweep, dihedral = 0.5, 0.3, 2.0, 10.0, 3.0
    w = surface(num_y=21, span=span, root_chord=chord, taper=taper, sweep_deg=sweep, dihedral_deg=dihedral).wing
    planform = span * chord * (1 + taper) / 2
    assert pyo.value(w.projected_area) == pytest.approx(planform, rel=1e-13)
    assert pyo.value(w.wetted_area) == pytest.approx(planform / np.cos(np.radians(dihedral)), rel=1e-13)
    mesh = mesh_values(w)
    quarter_chord = 0.75 * mesh[0] + 0.25 * mesh[-1]
    slope = (quarter_chord[0, 0] - quarter_chord[-1, 0]) / (quarter_chord[-1, 1] - quarter_chord[0, 1])
    assert np.degrees(np.arctan(slope)) == pytest.approx(sweep, rel=1e-13)
    assert quarter_chord[0, 1] == pytest.approx(-span / 2, rel=1e-14)
    tip_chord = np.linalg.norm(mesh[0, 0] - mesh[-1, 0])
    assert tip_chord == pytest.approx(taper * chord, rel=1e-13)
    mac = 2 / 3 * chord * (1 + taper + taper**2) / (1 + taper)
    # strips use their mean chord squared: short of the integral of c^2 by dc^2 / 12 per strip width
    n_strips = 10
    dc = chord * (1 - taper) / n_strips
    discrete = mac - span / planform * dc**2 / 12  # dihedral scales widths and area alike
    assert pyo.value(w.mean_aerodynamic_chord) == pytest.approx(discrete, rel=1e-12)
    assert all(np.degrees(pyo.value(w.strip_sweep[j])) == pytest.approx(sweep, rel=1e-12) for j in w.strips)
    expected_cos = 1 / np.sqrt(1 + (np.tan(np.radians(sweep)) * np.cos(np.radians(dihedral))) ** 2)
    assert pyo.value(w.strip_cos_sweep[0]) == pytest.approx(expected_cos, rel=1e-12)


def test_twist_bspline_interpolates_ends_and_reproduces_linear():
    for n_cp in (2, 3, 4, 5):
        basis = bspline_matrix(n_cp, 11)
        np.testing.assert_allclose(basis.sum(axis=1), 1.0, atol=1e-14)
        degree = min(n_cp, 4) - 1
        knots = np.r_[np.zeros(degree), np.linspace(0, 1, n_cp - degree + 1), np.ones(degree)]
        greville = np.array([knots[k + 1:k + degree + 1].mean() for k in range(n_cp)])
        # a B-spline reproduces a linear function from control points at the Greville abscissae
        np.testing.assert_allclose(basis @ (2.0 - 3.0 * greville), 2.0 - 3.0 * np.linspace(0, 1, 11), atol=1e-13)
    with pytest.raises(ValueError, match="sampling"):
        bspline_matrix(2, 5, sampling="panels")
    with pytest.raises(ValueError, match="num_nodes"):
        bspline_matrix(2, 1)


def test_bspline_matrix_is_evaluated_at_element_midpoints():
    """Partition of unity; a linear spline (2 control points) is linear in the element-midpoint
    coordinate (e + 1/2)/n (OpenAeroStruct 2.12 ``mid_panel=True``), so no element attains an end
    control point; a quadratic spline reproduces a quadratic exactly."""
    for num_cp in (1, 2, 3, 4, 6):
        B = bspline_matrix(num_cp, 11, sampling="element_midpoints")
        assert B.shape == (10, num_cp)
        np.testing.assert_allclose(B.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    eta = (np.arange(5) + 0.5) / 5
    np.testing.assert_allclose(bspline_matrix(2, 6, sampling="element_midpoints")[:, 1], eta, atol=1e-14)
    # control points of x^2 on a clamped quadratic B-spline with knots (0,0,0,1,1,1): (0, 0, 1)
    np.testing.assert_allclose(bspline_matrix(3, 6, sampling="element_midpoints") @ np.array([0.0, 0.0, 1.0]),
                               eta**2, atol=1e-14)


def test_twist_rotates_about_quarter_chord_nose_up():
    w = surface(twist_cp_deg=[5.0, 5.0]).wing
    mesh = mesh_values(w)
    le, te = mesh[0, 2], mesh[-1, 2]
    assert np.degrees(np.arctan2(le[2] - te[2], te[0] - le[0])) == pytest.approx(5.0, rel=1e-12)
    quarter = 0.75 * le + 0.25 * te
    assert quarter[0] == pytest.approx(0.25 * 0.25, rel=1e-13) and quarter[2] == pytest.approx(0.0, abs=1e-15)


def test_initialize_sets_scaling_and_keeps_fixed_set():
    m = surface()
    fixed_before = {id(v) for v in m.component_data_objects(pyo.Var) if v.fixed}
    initialize_lifting_surface(m.wing)
    assert {id(v) for v in m.component_data_objects(pyo.Var) if v.fixed} == fixed_before
    assert m.wing.scaling_factor[m.wing.span] == pytest.approx(0.5)
