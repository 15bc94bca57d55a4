"""Tests of the vortex-lattice block: OpenAeroStruct agreement, wake modes, physics, design."""

import json
from pathlib import Path

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.geometry import (
    LiftingSurfaceConfig,
    bspline_matrix,
    build_lifting_surface,
    mesh_values,
    panel_geometry,
    surface_mesh,
)
from uav_pyomo.blocks.vlm import (
    VLMConfig,
    VLMSurface,
    build_vlm,
    influence_matrix,
    initialize_vlm,
    mirrored_vortex_mesh,
    solve_vlm_numpy,
)
from uav_pyomo.solver import degrees_of_freedom, solve

OAS = json.loads((Path(__file__).parent / "data" / "oas_aero.json").read_text())
FLIGHT = OAS["flight_condition"]
AIRFOIL = OAS["airfoil"]


def oas_mesh(case):
    g = OAS["geometry"][case["wing"]]
    ny = (case["num_y"] + 1) // 2
    twist = bspline_matrix(len(g["twist_cp_deg"]), ny) @ np.radians(g["twist_cp_deg"])
    return surface_mesh(case["num_x"], ny, g["span_m"], g["root_chord_m"], g["taper"], np.radians(g["sweep_deg"]),
                        np.radians(g["dihedral_deg"]), twist)


def rectangular_mesh(num_x, num_y, span, chord):
    ny = (num_y + 1) // 2
    return surface_mesh(num_x, ny, span, chord, 1.0, 0.0, 0.0, np.zeros(ny))


def fix_conditions(aero, alphas_deg, t_over_c=AIRFOIL["t_over_c"], cd0=0.0):
    for c, alpha in zip(aero.conditions, alphas_deg):
        aero.alpha[c].fix(np.radians(alpha))
        aero.airspeed[c].fix(FLIGHT["V_m_s"])
        aero.density[c].fix(FLIGHT["rho_kg_m3"])
        aero.reynolds_per_length[c].fix(FLIGHT["Re_per_m"])
        aero.mach[c].fix(FLIGHT["Mach"])
    for k in aero.axes:
        aero.moment_reference[k].fix(0.0)
    aero.cd0.fix(cd0)
    for sb in aero.surface.values():
        sb.t_over_c.fix(t_over_c)


def analysis_model(surfaces, alphas_deg, wake=None, with_viscous=True):
    m = pyo.ConcreteModel()
    m.aero = pyo.Block()
    config = VLMConfig(surfaces=tuple(surfaces), wake=wake, with_viscous=with_viscous,
                       k_lam=AIRFOIL["k_lam"], c_max_t=AIRFOIL["c_max_t"])
    build_vlm(m.aero, range(len(alphas_deg)), config)
    fix_conditions(m.aero, alphas_deg)
    return m


def relative(actual, expected):
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    return float(np.max(np.abs(actual - expected)) / np.max(np.abs(expected)))


STATES = {"circulation", "induced_velocity", "panel_force", "freestream", "lift", "drag_induced", "drag",
          "pitching_moment"}


def cold_solve(m):
    """Solve from zero aerodynamic states (the geometry keeps its values)."""
    for v in m.component_data_objects(pyo.Var):
        if not v.fixed and v.parent_component().local_name in STATES:
            v.set_value(0.0)
    results = solve(m, options={"tol": 1e-12})
    assert pyo.check_optimal_termination(results)
    return results


# ------------------------------------------------------------------------------------ config

@pytest.mark.parametrize("kwargs, field", [
    (dict(name="1wing", num_x=2, num_y=7), "name"),
    (dict(name="wing", num_x=1, num_y=7), "num_x"),
    (dict(name="wing", num_x=2, num_y=8), "num_y"),
    (dict(name="wing", num_x=2, num_y=7, mesh=np.zeros((2, 3, 3))), "mesh"),
])
def test_surface_rejects_bad_values(kwargs, field):
    with pytest.raises(ValueError, match=field):
        VLMSurface(**kwargs)


@pytest.mark.parametrize("kwargs, field", [
    (dict(wake="downwash"), "wake"), (dict(k_lam=1.0), "k_lam"), (dict(c_max_t=0.0), "c_max_t"),
    (dict(s_ref_type="planform"), "s_ref_type"), (dict(surfaces=()), "surfaces"),
])
def test_config_rejects_bad_values(kwargs, field):
    base = dict(surfaces=(VLMSurface("wing", 2, 7),))
    base.update(kwargs)
    with pytest.raises(ValueError, match=field):
        VLMConfig(**base)


def test_config_defaults_and_wake_choice():
    config = VLMConfig(surfaces=(VLMSurface("wing", 2, 7),))
    assert config.with_viscous and config.k_lam == 0.05 and config.c_max_t == 0.30 and config.s_ref_type == "wetted"
    assert config.wake_mode(1) == "freestream" and config.wake_mode(20) == "body_fixed"
    assert not config.fixed_geometry


# ----------------------------------------------------------------------- OpenAeroStruct agreement

@pytest.mark.parametrize("name", [pytest.param(name, marks=pytest.mark.slow) if name.endswith("nx7_ny31")
                                  else name for name in sorted(OAS["cases"])])
def test_openaerostruct_agreement_fixed_geometry(name):
    """Every OpenAeroStruct case of wing (a) and (b); the 7 x 31 mesh is slow."""
    case = OAS["cases"][name]
    m = analysis_model([VLMSurface("wing", case["num_x"], case["num_y"], oas_mesh(case))], [FLIGHT["alpha_deg"]],
                       wake="freestream")
    assert degrees_of_freedom(m) == 0
    cold_solve(m)
    a, wing = m.aero, m.aero.surface["wing"]
    ref = case["viscous"]
    assert relative(pyo.value(a.CL[0]), ref["CL"]) < 1e-6
    assert relative(pyo.value(a.CDi[0]), ref["CDi"]) < 1e-6
    assert relative(pyo.value(a.CDv[0]), ref["CDv"]) < 1e-6
    assert relative(pyo.value(a.CD[0]), ref["CD"]) < 1e-6
    assert relative(pyo.value(a.CM[0]), ref["CM_pitch"]) < 1e-6
    assert relative(pyo.value(a.CDi[0]), case["inviscid"]["CDi"]) < 1e-6
    gamma = [[pyo.value(wing.circulation[0, i, j]) for j in wing.strips] for i in wing.chordwise_panels]
    assert relative(gamma, case["ring_circulation_m2_per_s"]) < 1e-6
    cl = [pyo.value(wing.sectional_cl[0, j]) for j in wing.strips]
    assert relative(cl, case["Cl_sectional"]) < 1e-6


def test_openaerostruct_agreement_free_geometry_chain():
    """Geometry block -> mesh link -> symbolic influence coefficients reproduce OAS (wing b)."""
    case = OAS["cases"]["wing_b_nx2_ny7"]
    g = OAS["geometry"]["b"]
    m = pyo.ConcreteModel()
    m.wing = pyo.Block()
    build_lifting_surface(m.wing, LiftingSurfaceConfig(case["num_x"], case["num_y"], 2))
    m.aero = pyo.Block()
    build_vlm(m.aero, [0], VLMConfig(surfaces=(VLMSurface("wing", case["num_x"], case["num_y"]),)))
    fix_conditions(m.aero, [FLIGHT["alpha_deg"]])
    w = m.wing
    for var, val in ((w.span, g["span_m"]), (w.root_chord, g["root_chord_m"]), (w.taper, g["taper"]),
                     (w.sweep, np.radians(g["sweep_deg"])), (w.dihedral, np.radians(g["dihedral_deg"])),
                     (w.t_over_c, AIRFOIL["t_over_c"]), (w.spar_position, 0.3), (w.x_offset, 0.0), (w.z_offset, 0.0)):
        var.fix(val)
    for k, val in enumerate(np.radians(g["twist_cp_deg"])):
        w.twist_cp[k].fix(val)
    vlm_mesh = m.aero.surface["wing"].mesh
    m.mesh_link = pyo.Constraint(vlm_mesh.index_set(), rule=lambda m, i, j, k: vlm_mesh[i, j, k] == w.mesh[i, j, k])
    assert_units_consistent(m)
    assert degrees_of_freedom(m) == 0
    for (i, j, k), value in np.ndenumerate(mesh_values(w)):
        vlm_mesh[i, j, k].set_value(value)
    cold_solve(m)
    ref = case["viscous"]
    for key, expr in (("CL", m.aero.CL), ("CD", m.aero.CD), ("CDi", m.aero.CDi), ("CDv", m.aero.CDv),
                      ("CM_pitch", m.aero.CM)):
        assert relative(pyo.value(expr[0]), ref[key]) < 1e-6, key


def test_span_refinement_matches_openaerostruct():
    for key, cl in OAS["span_refinement_nx3_CL"].items():
        mesh = rectangular_mesh(3, int(key[2:]), 2.0, 0.25)
        result = solve_vlm_numpy([mesh], np.radians(FLIGHT["alpha_deg"]), FLIGHT["V_m_s"], FLIGHT["rho_kg_m3"])
        assert relative(result["CL"], cl) < 1e-6, key


# ------------------------------------------------------------------------------ wake modes

def test_body_fixed_wake_difference_from_freestream():
    """Body-fixed legs equal freestream legs at alpha = 0; the difference grows as alpha^2.

    Statement (wing (a), nx = 3, ny = 11; measured -0.074 % / -0.30 % in CL and -0.21 % / -0.85 %
    in CDi at 4 / 8 deg): no difference at 0 deg; the body-fixed wake lowers CL by less than 0.1 %
    at 4 deg and 0.35 % at 8 deg, CDi by less than 0.25 % and 1 %.
    """
    mesh = rectangular_mesh(3, 11, 2.0, 0.25)
    alphas = [0.0, 4.0, 8.0]
    results = {}
    for wake in ("freestream", "body_fixed"):
        m = analysis_model([VLMSurface("wing", 3, 11, mesh)], alphas, wake=wake)
        assert m.aero.wake == wake
        assert degrees_of_freedom(m) == 0
        cold_solve(m)
        results[wake] = np.array([[pyo.value(m.aero.CL[c]), pyo.value(m.aero.CDi[c])] for c in m.aero.conditions])
    free, body = results["freestream"], results["body_fixed"]
    assert abs(free[0, 0]) < 1e-14 and abs(body[0, 0]) < 1e-14
    d_cl = body[1:, 0] / free[1:, 0] - 1
    d_cdi = body[1:, 1] / free[1:, 1] - 1
    assert -1e-3 < d_cl[0] < 0 and -3.5e-3 < d_cl[1] < 0
    assert -2.5e-3 < d_cdi[0] < 0 and -1e-2 < d_cdi[1] < 0
    assert 3.5 < d_cl[1] / d_cl[0] < 4.5  # quadratic in alpha: ratio (8/4)^2 = 4


def test_default_wake_is_body_fixed_for_several_conditions():
    mesh = rectangular_mesh(2, 7, 2.0, 0.25)
    m = analysis_model([VLMSurface("wing", 2, 7, mesh)], [2.0, 4.0])
    assert m.aero.wake == "body_fixed"
    initialize_vlm(m.aero)
    reference = [solve_vlm_numpy([mesh], np.radians(a), FLIGHT["V_m_s"], FLIGHT["rho_kg_m3"], wake="body_fixed")["CL"]
                 for a in (2.0, 4.0)]
    assert [pyo.value(m.aero.CL[c]) for c in m.aero.conditions] == pytest.approx(reference, rel=1e-12)


# ------------------------------------------------------------------------- analytic checks

def test_zero_lift_at_zero_alpha_untwisted_symmetric_wing():
    mesh = rectangular_mesh(3, 11, 2.0, 0.25)
    m = analysis_model([VLMSurface("wing", 3, 11, mesh)], [0.0])
    initialize_vlm(m.aero)
    assert abs(pyo.value(m.aero.CL[0])) < 1e-14 and abs(pyo.value(m.aero.CM[0])) < 1e-14
    assert abs(pyo.value(m.aero.CDi[0])) < 1e-16


def lifting_line_slope(aspect_ratio, n_terms=80):
    """Prandtl lifting-line lift slope of a rectangular wing (Glauert series, a0 = 2 pi)."""
    n = np.arange(1, 2 * n_terms, 2)
    theta = np.linspace(np.pi / 2, 0.0, n_terms + 1)[:-1]
    mu = 2 * np.pi / (4 * aspect_ratio)
    matrix = np.sin(np.outer(theta, n)) * (np.sin(theta)[:, None] + n[None, :] * mu)
    coefficients = np.linalg.solve(matrix, mu * np.sin(theta))
    return np.pi * aspect_ratio * coefficients[0]


def test_lift_slope_converges_towards_lifting_line_at_high_aspect_ratio():
    """AR 20 rectangular wing: within 2 % of lifting line, spanwise refinement changes shrink.

    The converged vortex lattice is a lifting-surface result, slightly below the lifting line.
    """
    aspect_ratio, span = 20.0, 2.0
    alpha = np.radians(1.0)
    expected = lifting_line_slope(aspect_ratio)
    slopes = []
    for num_y in (11, 21, 41, 81):
        mesh = rectangular_mesh(2, num_y, span, span / aspect_ratio)
        slopes.append(solve_vlm_numpy([mesh], alpha, 18.0, 1.225)["CL"] / alpha)
    slopes = np.array(slopes)
    assert np.all(np.abs(slopes / expected - 1) < 0.02)
    changes = np.abs(np.diff(slopes))
    assert np.all(changes[1:] < 0.8 * changes[:-1])


def test_kutta_joukowski_lift_equals_rho_v_sum_gamma_dy_for_planar_wing():
    """Planar wing: L = rho V sum(Gamma dy) up to the w sin(alpha) term of the near-field force."""
    mesh = rectangular_mesh(3, 21, 2.0, 0.25)
    m = analysis_model([VLMSurface("wing", 3, 21, mesh)], [4.0], with_viscous=False)
    initialize_vlm(m.aero)
    wing = m.aero.surface["wing"]
    last = max(wing.chordwise_panels)
    dy = np.diff(mesh[0, :, 1])
    gamma_te = np.array([pyo.value(wing.circulation[0, last, j]) for j in wing.strips])
    far_field = -2 * FLIGHT["rho_kg_m3"] * FLIGHT["V_m_s"] * np.sum(gamma_te * dy)
    w_max = max(abs(pyo.value(wing.induced_velocity[0, i, j, 2])) for i in wing.chordwise_panels for j in wing.strips)
    bound = w_max / FLIGHT["V_m_s"] * np.sin(np.radians(4.0))
    assert abs(pyo.value(m.aero.lift[0]) / far_field - 1) <= bound


@pytest.mark.parametrize("num_y", [31, 61])
def test_induced_drag_factor_span_efficiency(num_y):
    span, chord = 2.0, 0.25
    result = solve_vlm_numpy([rectangular_mesh(2, num_y, span, chord)], np.radians(4.0), 18.0, 1.225)
    efficiency = result["CL"] ** 2 / (np.pi * span / chord * result["CDi"])
    assert 0.95 <= efficiency <= 1.01


def test_mirror_images_make_the_induced_field_symmetric():
    """Velocity at a point's mirror image is the mirrored velocity (x, -y, z)."""
    case = OAS["cases"]["wing_b_nx2_ny7"]
    mesh = oas_mesh(case)
    points = panel_geometry(mesh)["collocation_points"].reshape(-1, 3) + np.array([0.05, 0.0, 0.02])
    mirrored = points * np.array([1.0, -1.0, 1.0])
    vortex_mesh = mirrored_vortex_mesh(mesh)
    direction = np.array([np.cos(0.1), 0.0, np.sin(0.1)])
    v = influence_matrix(points, vortex_mesh, direction)
    v_mirror = influence_matrix(mirrored, vortex_mesh, direction)
    np.testing.assert_allclose(v_mirror, v * np.array([1.0, -1.0, 1.0]), rtol=0, atol=1e-12 * np.abs(v).max())


def test_units_counts_and_degrees_of_freedom():
    meshes = [rectangular_mesh(3, 11, 2.0, 0.25), rectangular_mesh(2, 5, 0.6, 0.15) + np.array([1.0, 0.0, 0.1])]
    surfaces = [VLMSurface("wing", 3, 11, meshes[0]), VLMSurface("tail", 2, 5, meshes[1])]
    m = analysis_model(surfaces, [2.0, 5.0])
    assert_units_consistent(m)
    panels = 2 * 5 + 1 * 2
    n_conditions = 2
    counts = {name: sum(len(getattr(sb, name)) for sb in m.aero.surface.values())
              for name in ("circulation", "induced_velocity", "panel_force", "circulation_balance",
                           "induced_velocity_definition", "kutta_joukowski_force")}
    assert counts == {"circulation": n_conditions * panels, "induced_velocity": 3 * n_conditions * panels,
                      "panel_force": 3 * n_conditions * panels, "circulation_balance": n_conditions * panels,
                      "induced_velocity_definition": 3 * n_conditions * panels,
                      "kutta_joukowski_force": 3 * n_conditions * panels}
    assert degrees_of_freedom(m) == 0
    fixed_before = {id(v) for v in m.component_data_objects(pyo.Var) if v.fixed}
    initialize_vlm(m.aero)
    assert {id(v) for v in m.component_data_objects(pyo.Var) if v.fixed} == fixed_before
    residual = max(abs(pyo.value(c.body) - pyo.value(c.upper)) * m.aero.scaling_factor.get(c, 1.0)
                   for c in m.component_data_objects(pyo.Constraint, active=True))
    assert residual < 1e-10
    # the flight-condition inputs are O(1) when scaled (a Reynolds number per length is 1e6 / m)
    for c in m.aero.conditions:
        for var in (m.aero.reynolds_per_length[c], m.aero.mach[c]):
            assert pyo.value(var) * m.aero.scaling_factor[var] == pytest.approx(1.0, rel=1e-14)


def test_wing_and_tail_interfere():
    """The tail's downwash on the wing and the wing's on the tail change both lifts."""
    wing = rectangular_mesh(2, 11, 2.0, 0.25)
    tail = rectangular_mesh(2, 5, 0.6, 0.15) + np.array([0.8, 0.0, 0.05])
    alone = [solve_vlm_numpy([mesh], np.radians(4.0), 18.0, 1.225)["lift"] for mesh in (wing, tail)]
    together = solve_vlm_numpy([wing, tail], np.radians(4.0), 18.0, 1.225)
    q = 0.5 * 1.225 * 18.0**2
    wing_lift = 2 * np.sum(together["forces"][0][..., 2] * np.cos(np.radians(4.0))
                           - together["forces"][0][..., 0] * np.sin(np.radians(4.0)))
    tail_lift = together["lift"] - wing_lift
    assert tail_lift < 0.9 * alone[1]  # the wing's downwash unloads the tail
    assert abs(wing_lift / alone[0] - 1) < 0.05  # a small tail barely changes the wing
    assert together["lift"] / (q * together["s_ref"]) > 0


# ------------------------------------------------------------------------------ design

def design_model(num_y, num_twist_cp):
    """Rectangular wing (span 2 m): geometry block referred to by a one-condition VLM block."""
    m = pyo.ConcreteModel()
    m.wing = pyo.Block()
    build_lifting_surface(m.wing, LiftingSurfaceConfig(2, num_y, num_twist_cp))
    w = m.wing
    for var, val in ((w.span, 2.0), (w.root_chord, 0.25), (w.taper, 1.0), (w.sweep, 0.0), (w.dihedral, 0.0),
                     (w.t_over_c, AIRFOIL["t_over_c"]), (w.spar_position, 0.3), (w.x_offset, 0.0), (w.z_offset, 0.0)):
        var.fix(val)
    for k in w.twist_points:
        w.twist_cp[k].fix(0.0)
    m.aero = pyo.Block()
    build_vlm(m.aero, [0], VLMConfig(surfaces=(VLMSurface("wing", 2, num_y, w.mesh),), wake="freestream",
                                     k_lam=AIRFOIL["k_lam"], c_max_t=AIRFOIL["c_max_t"]))
    fix_conditions(m.aero, [5.0])
    wing_aero = m.aero.surface["wing"]
    wing_aero.t_over_c.unfix()
    wing_aero.t_over_c.set_value(pyo.value(w.t_over_c))
    m.thickness_link = pyo.Constraint(expr=wing_aero.t_over_c == w.t_over_c, doc="airfoil of the geometry")
    m.lift_requirement = pyo.Constraint(expr=m.aero.lift[0] == DESIGN_LIFT * pyo.units.N, doc="lift = weight")
    m.aero.alpha[0].unfix()
    m.aero.alpha[0].setlb(np.radians(-10.0))
    m.aero.alpha[0].setub(np.radians(15.0))
    return m


DESIGN_LIFT = 30.0  # N, about a 3 kg aircraft


def span_efficiency(m):
    aspect_ratio = pyo.value(m.wing.span**2 / m.wing.reference_area)
    return pyo.value(m.aero.CL[0]) ** 2 / (np.pi * aspect_ratio * pyo.value(m.aero.CDi[0]))


@pytest.mark.slow
def test_minimum_drag_design_twist_gives_elliptic_lift(solve_and_certify):
    """Min total drag at L = 30 N; twist (root fixed), alpha and chord in [0.2, 0.4] m free.

    Viscous drag grows with the chord and induced drag does not depend on it at fixed lift and
    span, so the chord goes to its lower bound; the twist makes the loading elliptic.
    """
    m = design_model(num_y=21, num_twist_cp=5)
    w = m.wing
    for k in list(w.twist_points)[:-1]:
        w.twist_cp[k].unfix()
        w.twist_cp[k].setlb(np.radians(-10.0))
        w.twist_cp[k].setub(np.radians(10.0))
    w.root_chord.unfix()
    w.root_chord.setlb(0.2)
    w.root_chord.setub(0.4)
    m.drag_objective = pyo.Objective(expr=m.aero.drag[0] / pyo.units.N)
    assert degrees_of_freedom(m) == 1 + 4 + 1 - 1  # chord, 4 twist points, alpha; lift requirement
    initialize_vlm(m.aero)
    solve_and_certify(m, {"tol": 1e-10})
    assert pyo.value(w.root_chord) == pytest.approx(0.2, abs=1e-6)
    assert pyo.value(m.aero.lift[0]) == pytest.approx(DESIGN_LIFT, rel=1e-8)
    twist = [pyo.value(w.twist_cp[k]) for k in w.twist_points]
    assert twist[0] < twist[1] < 0.0  # washout towards the tip

    untwisted = design_model(num_y=21, num_twist_cp=5)
    untwisted.wing.root_chord.fix(pyo.value(w.root_chord))
    initialize_vlm(untwisted.aero)
    reference = solve(untwisted, options={"tol": 1e-10})
    assert pyo.check_optimal_termination(reference)
    assert span_efficiency(m) > span_efficiency(untwisted)
    assert pyo.value(m.aero.drag[0]) < pyo.value(untwisted.aero.drag[0])

    sb = m.aero.surface["wing"]
    mesh = mesh_values(w)
    y_mid = 0.5 * (mesh[0, 1:, 1] + mesh[0, :-1, 1])
    lift_per_span = np.array([pyo.value(sb.sectional_cl[0, j] * m.aero.dynamic_pressure[0]
                                        * 0.5 * (w.chord[j] + w.chord[j + 1])) for j in sb.strips])
    span = pyo.value(w.span)
    elliptic = 4 * DESIGN_LIFT / (np.pi * span) * np.sqrt(1 - (2 * y_mid / span) ** 2)
    deviation = (lift_per_span - elliptic) / elliptic[-1]
    assert np.all(np.abs(deviation[1:]) < 0.03)


def test_surface_rejects_mesh_component_of_wrong_shape():
    m = pyo.ConcreteModel()
    m.wing = pyo.Block()
    build_lifting_surface(m.wing, LiftingSurfaceConfig(2, 7, 2))
    assert VLMSurface("wing", 2, 7, m.wing.mesh).linked
    with pytest.raises(ValueError, match="mesh of wing"):
        VLMSurface("wing", 3, 7, m.wing.mesh)
