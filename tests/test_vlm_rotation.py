"""Rotated normals and bound vectors in the VLM block: linear aeroelastic panel rotations and
per-condition control incidence on the shared (jig-mesh, body-fixed-wake) influence matrix."""

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.geometry import panel_geometry, surface_mesh
from uav_pyomo.blocks.vlm import (
    VLMConfig,
    VLMSurface,
    build_vlm,
    influence_matrices,
    initialize_vlm,
    rotate_panel_vectors,
    solve_vlm_numpy,
    wake_leg_direction,
)
from uav_pyomo.solver import degrees_of_freedom

SPEED, DENSITY = 18.0, 1.225
u = pyo.units


def rectangular_mesh(num_x, num_y, span, chord, offset=(0.0, 0.0, 0.0)):
    ny = (num_y + 1) // 2
    return surface_mesh(num_x, ny, span, chord, 1.0, 0.0, 0.0, np.zeros(ny)) + np.asarray(offset)


WING = rectangular_mesh(3, 11, 2.0, 0.25)
TAIL = rectangular_mesh(2, 7, 0.6, 0.15, (0.8, 0.0, 0.05))


def rotated_model(alphas, rotations, incidences, wake="body_fixed"):
    """Wing with panel rotations ``rotations[c]`` (uniform vector, rad) and a tail with incidence
    ``incidences[c]`` (rad), both inputs fixed Vars; one condition per entry."""
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=range(len(alphas)))
    nx, ny = WING.shape[0] - 1, WING.shape[1] - 1
    m.panel_rotation = pyo.Var(m.conditions, range(nx), range(ny), range(3), units=u.rad,
                               doc="wing panel rotation vectors")
    m.tail_incidence = pyo.Var(m.conditions, units=u.rad, doc="tail incidence")
    for c in m.conditions:
        for i in range(nx):
            for j in range(ny):
                for k in range(3):
                    m.panel_rotation[c, i, j, k].fix(rotations[c][k])
        m.tail_incidence[c].fix(incidences[c])
    m.aero = pyo.Block()
    surfaces = (VLMSurface("wing", 3, 11, WING, panel_rotation=m.panel_rotation),
                VLMSurface("tail", 2, 7, TAIL, incidence=m.tail_incidence))
    build_vlm(m.aero, m.conditions, VLMConfig(surfaces=surfaces, wake=wake))
    for c, alpha in zip(m.conditions, alphas):
        for var, value in ((m.aero.alpha, alpha), (m.aero.airspeed, SPEED), (m.aero.density, DENSITY),
                           (m.aero.reynolds_per_length, 1.23e6), (m.aero.mach, 0.053)):
            var[c].fix(value)
    m.aero.moment_reference.fix(0.0)
    m.aero.moment_reference[0].fix(0.3)
    m.aero.cd0.fix(0.0)
    for sb in m.aero.surface.values():
        sb.t_over_c.fix(0.12)
    return m


def solve_cold(m, solve_and_certify):
    """Solve ``m`` from zero in every free variable: optimal and certified."""
    for v in m.component_data_objects(pyo.Var):
        if not v.fixed:
            v.set_value(0.0)
    return solve_and_certify(m, {"tol": 1e-12}).results


def rotated_numpy(meshes, alpha, rotation=None, incidence=None, surface=0, **kwargs):
    """numpy VLM with the normals and bound vectors of ``meshes[surface]`` turned."""
    g = panel_geometry(meshes[surface])
    shape = g["normals"].shape
    turned = [rotate_panel_vectors(g[key].reshape(-1, 3), None if rotation is None else np.tile(rotation, (
        shape[0] * shape[1], 1)), incidence).reshape(shape) for key in ("normals", "bound_vectors")]
    normals, bounds = [None] * len(meshes), [None] * len(meshes)
    normals[surface], bounds[surface] = turned
    return solve_vlm_numpy(meshes, alpha, SPEED, DENSITY, wake="body_fixed", normals=normals,
                           bound_vectors=bounds, **kwargs)


def test_rotation_of_vectors_is_right_handed_about_y_and_linear_part_agrees():
    """R_y(d) turns the chord line (x, aft) trailing edge down (nose up) and leaves y alone; the
    small rotation theta x v is its first-order part (difference O(d^2))."""
    v = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    d = 0.1
    np.testing.assert_allclose(rotate_panel_vectors(v, incidence=d),
                               [[np.cos(d), 0, -np.sin(d)], [0, 1, 0], [np.sin(d), 0, np.cos(d)]], atol=1e-15)
    for d in (1e-2, 1e-3):
        gap = rotate_panel_vectors(v, incidence=d) - rotate_panel_vectors(v, rotation=np.tile([0.0, d, 0.0], (3, 1)))
        assert np.abs(gap).max() == pytest.approx(1 - np.cos(d), rel=1e-6)


def test_uniform_rotation_and_incidence_equal_an_angle_of_attack_exactly(solve_and_certify):
    """Planar wing in the plane of the body-fixed wake: every induced velocity at its collocation
    points is normal to it, so (V + w) . n' = 0 with n' = z + t x (panel rotation t about y) is
    V t + w_z = 0, the equation of alpha = asin(t); with n' = R_y(d) z (incidence d) it is
    V sin d + w_z cos d = 0: the circulations of alpha = d divided by cos d. Exact (1e-10), for
    the Pyomo block (solved cold) and its numpy twin (the initialization's residuals)."""
    t, d = 0.05, np.radians(3.0)
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=[0, 1])
    m.rotation = pyo.Var(m.conditions, range(2), range(5), range(3), units=u.rad, doc="panel rotation")
    m.incidence = pyo.Var(m.conditions, units=u.rad, doc="incidence")
    m.rotation.fix(0.0)
    for i in range(2):
        for j in range(5):
            m.rotation[0, i, j, 1].fix(t)
    m.incidence[0].fix(0.0)
    m.incidence[1].fix(d)
    m.aero = pyo.Block()
    surface = VLMSurface("wing", 3, 11, WING, panel_rotation=m.rotation, incidence=m.incidence)
    build_vlm(m.aero, m.conditions, VLMConfig(surfaces=(surface,), wake="body_fixed", with_viscous=False))
    for c in m.conditions:
        m.aero.alpha[c].fix(0.0)
        m.aero.airspeed[c].fix(SPEED)
        m.aero.density[c].fix(DENSITY)
        m.aero.reynolds_per_length[c].fix(1.23e6)
        m.aero.mach[c].fix(0.053)
    m.aero.moment_reference.fix(0.0)
    m.aero.cd0.fix(0.0)
    m.aero.surface["wing"].t_over_c.fix(0.12)
    reference = [solve_vlm_numpy([WING], np.arcsin(t), SPEED, DENSITY, wake="body_fixed")["gamma"][0],
                 solve_vlm_numpy([WING], d, SPEED, DENSITY, wake="body_fixed")["gamma"][0] / np.cos(d)]
    initialize_vlm(m.aero)
    residual = max(abs(pyo.value(c.body) - pyo.value(c.upper)) * m.aero.scaling_factor.get(c, 1.0)
                   for c in m.component_data_objects(pyo.Constraint, active=True))
    assert residual < 1e-10
    solve_cold(m, solve_and_certify)
    sb = m.aero.surface["wing"]
    for c in m.conditions:
        gamma = np.array([[pyo.value(sb.circulation[c, i, j]) for j in range(5)] for i in range(2)])
        np.testing.assert_allclose(gamma, reference[c], rtol=0, atol=1e-10 * np.abs(reference[c]).max())
        assert pyo.value(m.aero.lift[c]) > 0.0


def rotated_tail_mesh(d):
    """The tail mesh rotated by d (nose up) about its quarter-chord line."""
    quarter = 0.75 * TAIL[0] + 0.25 * TAIL[-1]
    r = TAIL - quarter[None]
    out = TAIL.copy()
    out[..., 0] = quarter[None, :, 0] + r[..., 0] * np.cos(d) + r[..., 2] * np.sin(d)
    out[..., 2] = quarter[None, :, 2] - r[..., 0] * np.sin(d) + r[..., 2] * np.cos(d)
    return out


def test_tail_incidence_against_a_rotated_tail_mesh_is_second_order():
    """Wing + tail at alpha = 0: the lift and pitching-moment increments of a tail incidence d
    (rotated normals, unrotated vortex geometry) against re-meshing the rotated tail. Leaving the
    rings and collocation points in place only changes their angle to the wake, an O(d^2)
    relative effect like the wake direction's: 7.4e-4 at 2 deg, 1.9e-4 at 1 deg (ratio 4)."""
    base = solve_vlm_numpy([WING, TAIL], 0.0, SPEED, DENSITY, wake="body_fixed", moment_reference=(0.3, 0, 0))
    errors = []
    for d in np.radians([2.0, 1.0]):
        model = rotated_numpy([WING, TAIL], 0.0, incidence=d, surface=1, moment_reference=(0.3, 0, 0))
        exact = solve_vlm_numpy([WING, rotated_tail_mesh(d)], 0.0, SPEED, DENSITY, wake="body_fixed",
                                moment_reference=(0.3, 0, 0))
        d_cl = (model["CL"] - base["CL"]) / (exact["CL"] - base["CL"]) - 1
        d_cm = (model["CM"] - base["CM"]) / (exact["CM"] - base["CM"]) - 1
        assert exact["CL"] > base["CL"] and exact["CM"] < base["CM"]   # nose-up tail: lift up, nose down
        assert abs(d_cl) < 0.7 * d**2 and abs(d_cm) < 0.7 * d**2     # O(d^2), coefficient ~0.6
        errors.append(d_cl)
    assert 3.5 < errors[0] / errors[1] < 4.5


def test_rotated_block_matches_its_numpy_twin_with_units_counts_and_zero_dof(solve_and_certify):
    """Two conditions, a non-uniform rotation field on the wing (about x, y and z) and different
    tail incidences: the solved block equals the numpy model with rotated vectors (1e-10); units
    consistent; collocation-velocity Vars only on rotated surfaces; square system."""
    rotations = [(0.01, 0.03, -0.02), (-0.02, 0.01, 0.015)]
    incidences = [np.radians(-2.0), np.radians(3.0)]
    alphas = [np.radians(2.0), np.radians(6.0)]
    m = rotated_model(alphas, rotations, incidences)
    assert_units_consistent(m)
    assert degrees_of_freedom(m) == 0
    wing, tail = m.aero.surface["wing"], m.aero.surface["tail"]
    assert len(wing.collocation_velocity) == 2 * 10 * 3 and len(wing.collocation_velocity_definition) == 60
    assert len(tail.collocation_velocity) == 2 * 3 * 3
    assert wing.panel_rotation[1, 0, 0, 2] is m.panel_rotation[1, 0, 0, 2]
    assert tail.incidence[1] is m.tail_incidence[1]
    solve_cold(m, solve_and_certify)
    for c in m.conditions:
        g_wing, g_tail = panel_geometry(WING), panel_geometry(TAIL)
        shape = g_wing["normals"].shape
        rotation = np.tile(rotations[c], (shape[0] * shape[1], 1))
        normals = [rotate_panel_vectors(g_wing["normals"].reshape(-1, 3), rotation).reshape(shape),
                   rotate_panel_vectors(g_tail["normals"], incidence=incidences[c])]
        bounds = [rotate_panel_vectors(g_wing["bound_vectors"].reshape(-1, 3), rotation).reshape(shape),
                  rotate_panel_vectors(g_tail["bound_vectors"], incidence=incidences[c])]
        reference = solve_vlm_numpy([WING, TAIL], alphas[c], SPEED, DENSITY, wake="body_fixed",
                                    moment_reference=(0.3, 0, 0), normals=normals, bound_vectors=bounds)
        assert pyo.value(m.aero.lift[c]) == pytest.approx(reference["lift"], rel=1e-10)
        assert pyo.value(m.aero.drag_induced[c]) == pytest.approx(reference["drag"], rel=1e-9)
        assert pyo.value(m.aero.CM[c]) == pytest.approx(reference["CM"], rel=1e-10)
        forces = np.array([[[pyo.value(tail.panel_force[c, i, j, k]) for k in range(3)] for j in range(3)]
                           for i in range(1)])
        np.testing.assert_allclose(forces, reference["forces"][1], rtol=0,
                                   atol=1e-10 * np.abs(reference["forces"][1]).max())


def test_body_fixed_wake_at_the_angle_of_attack_is_the_freestream_wake(solve_and_certify):
    alpha = np.radians(6.0)
    free = solve_vlm_numpy([WING, TAIL], alpha, SPEED, DENSITY, wake="freestream")
    body = solve_vlm_numpy([WING, TAIL], alpha, SPEED, DENSITY, wake="body_fixed", wake_angle=alpha)
    assert body["CL"] == pytest.approx(free["CL"], rel=1e-13)
    assert body["CDi"] == pytest.approx(free["CDi"], rel=1e-12)
    m = pyo.ConcreteModel()
    m.aero = pyo.Block()
    build_vlm(m.aero, [0, 1], VLMConfig(surfaces=(VLMSurface("wing", 3, 11, WING), VLMSurface("tail", 2, 7, TAIL)),
                                        wake="body_fixed", wake_angle=alpha, with_viscous=False))
    for c in (0, 1):
        for var, value in ((m.aero.alpha, alpha), (m.aero.airspeed, SPEED), (m.aero.density, DENSITY),
                           (m.aero.reynolds_per_length, 1.23e6), (m.aero.mach, 0.053)):
            var[c].fix(value)
    m.aero.moment_reference.fix(0.0)
    m.aero.cd0.fix(0.0)
    for sb in m.aero.surface.values():
        sb.t_over_c.fix(0.12)
    solve_cold(m, solve_and_certify)
    assert pyo.value(m.aero.CL[1]) == pytest.approx(free["CL"], rel=1e-10)


def test_shared_influence_matrices_give_the_same_numbers_at_every_condition():
    """Conditions of a body-fixed wake share one influence computation (the initialization's
    and the numpy twin's): the result equals the one that computes its own, to the bit."""
    shared = influence_matrices([WING, TAIL], wake_leg_direction("body_fixed", 0.0, 0.05))
    tail = panel_geometry(TAIL)
    for alpha, incidence in ((0.0, 0.0), (0.07, -0.04), (-0.03, 0.02)):
        vectors = {key: [None, rotate_panel_vectors(tail[key], incidence=incidence)]
                   for key in ("normals", "bound_vectors")}
        own, reused = (solve_vlm_numpy([WING, TAIL], alpha, SPEED, DENSITY, wake="body_fixed", wake_angle=0.05,
                                       moment_reference=(0.3, 0, 0), influence=influence, **vectors)
                       for influence in (None, shared))
        for key in ("lift", "drag", "CM"):
            assert reused[key] == own[key]
        for key in ("gamma", "induced_velocity", "forces"):
            for a, b in zip(own[key], reused[key]):
                np.testing.assert_array_equal(a, b)


def test_influence_matrices_of_other_meshes_are_rejected():
    wrong = influence_matrices([WING], wake_leg_direction("body_fixed", 0.0))
    with pytest.raises(ValueError, match="influence: matrices must have shape"):
        solve_vlm_numpy([WING, TAIL], 0.05, SPEED, DENSITY, wake="body_fixed", influence=wrong)


@pytest.mark.parametrize("field", ["panel_rotation", "incidence"])
def test_surface_rejects_rotation_inputs_of_wrong_shape(field):
    m = pyo.ConcreteModel()
    m.scalar = pyo.Var(units=u.rad)
    m.wrong = pyo.Var(range(2), range(3), units=u.rad)
    for bad in (m.scalar, m.wrong, np.zeros((1, 2, 5, 3))):
        with pytest.raises(ValueError, match=field):
            VLMSurface("wing", 3, 11, WING, **{field: bad})


@pytest.mark.parametrize("value", [1.0, "0.1", -0.6])
def test_config_rejects_bad_wake_angle(value):
    with pytest.raises(ValueError, match="wake_angle"):
        VLMConfig(surfaces=(VLMSurface("wing", 2, 7),), wake_angle=value)
