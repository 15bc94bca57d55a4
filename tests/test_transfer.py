"""Tests of the load and displacement transfer: consistency, conservation, the Pyomo block."""

import json
from pathlib import Path

import numpy as np
import pytest
import pyomo.environ as pyo
from pyomo.core.expr.visitor import identify_variables
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.transfer import (
    TransferConfig,
    build_transfer,
    displacement_transfer,
    force_points,
    initialize_transfer,
    load_transfer,
    rotation_operator,
)
from uav_pyomo.blocks.structures import (
    SparMaterial,
    TubeSparConfig,
    build_tube_spar,
    initialize_tube_spar,
    solve_clamped_spar,
)
from uav_pyomo.solver import solve

NX, NY, SPAR_FRACTION = 3, 6, 0.35
OAS = json.loads((Path(__file__).parent / "data" / "oas_aerostruct_structure.json").read_text())
_M = OAS["material_al_oas"]
ALUMINIUM = SparMaterial(_M["E"], _M["G"], _M["mrho"], _M["yield"], _M["safety_factor"])


def wing_mesh(nx=NX, ny=NY, seed=0, noise=1e-3):
    """A tapered, swept, dihedral half wing (tip first) with small random node perturbations."""
    rng = np.random.default_rng(seed)
    eta = np.linspace(1.0, 0.0, ny)                  # 1 at the tip
    chord = 0.3 * (1.0 - 0.5 * eta)
    y = -1.0 * eta
    x_le = 0.2 * eta
    z = 0.05 * eta
    xi = np.linspace(0.0, 1.0, nx)
    mesh = np.zeros((nx, ny, 3))
    mesh[:, :, 0] = x_le[None, :] + xi[:, None] * chord[None, :]
    mesh[:, :, 1] = y[None, :]
    mesh[:, :, 2] = z[None, :] - 0.03 * xi[:, None] * eta[None, :]      # some twist
    return mesh + noise * rng.standard_normal(mesh.shape)


def spar_of(mesh):
    return (1.0 - SPAR_FRACTION) * mesh[0] + SPAR_FRACTION * mesh[-1]


def random_loads(seed=1, nx=NX, ny=NY):
    rng = np.random.default_rng(seed)
    forces = rng.standard_normal((nx - 1, ny - 1, 3))
    forces[..., 2] += 5.0                              # mostly lift
    return forces


def relative_gap(a, b):
    return abs(a - b) / max(abs(a), abs(b))


# ---------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("field, value", [("num_chordwise_nodes", 1), ("num_spanwise_nodes", 0),
                                          ("num_spanwise_nodes", 2.5), ("moment_arms", "rigid"),
                                          ("moment_arm_points", "node")])
def test_config_rejects_bad_values(field, value):
    values = {"num_chordwise_nodes": 3, "num_spanwise_nodes": 6, field: value}
    with pytest.raises(ValueError, match=field):
        TransferConfig(**values)


# ---------------------------------------------------------------------------------------------
# numpy twins: displacement transfer
# ---------------------------------------------------------------------------------------------

def test_rotation_operator_is_the_sum_of_single_axis_rotations():
    theta = np.array([0.3, -0.2, 0.1])
    c, s = np.cos(theta), np.sin(theta)
    R_x = np.array([[1, 0, 0], [0, c[0], -s[0]], [0, s[0], c[0]]])
    R_y = np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]])
    R_z = np.array([[c[2], -s[2], 0], [s[2], c[2], 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation_operator(theta), R_x + R_y + R_z - 3 * np.eye(3), atol=1e-15)


def test_displacement_transfer_translates_and_rotates_stations():
    mesh = wing_mesh()
    spar = spar_of(mesh)
    rng = np.random.default_rng(3)
    translation = 1e-2 * rng.standard_normal((NY, 3))
    moved = displacement_transfer(mesh, spar, translation, np.zeros((NY, 3)))
    np.testing.assert_allclose(moved - mesh, np.broadcast_to(translation, mesh.shape), atol=1e-15)
    # a single-axis rotation (about y, the twist) is an exact rigid rotation of each station
    twist = np.zeros((NY, 3))
    twist[:, 1] = np.linspace(0.1, 0.0, NY)
    twisted = displacement_transfer(mesh, spar, np.zeros((NY, 3)), twist)
    np.testing.assert_allclose(np.linalg.norm(twisted - spar[None], axis=2),
                               np.linalg.norm(mesh - spar[None], axis=2), rtol=1e-13)
    # the spar line of the deformed mesh is the displaced spar, for any rotation
    rotation = 0.1 * rng.standard_normal((NY, 3))
    deformed = displacement_transfer(mesh, spar, translation, rotation)
    np.testing.assert_allclose(spar_of(deformed), spar + translation, atol=1e-14)


# ---------------------------------------------------------------------------------------------
# numpy twins: load transfer
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("moment_arm_points", ["panel", "station"])
def test_load_transfer_is_consistent(moment_arm_points):
    """Nodal loads have the panel forces' resultant force and resultant moment about any point."""
    mesh, forces = wing_mesh(), random_loads()
    spar = spar_of(mesh)
    nodal_f, nodal_m = load_transfer(mesh, spar, forces, moment_arm_points)
    np.testing.assert_allclose(nodal_f.sum(axis=0), forces.sum(axis=(0, 1)), rtol=1e-13)
    origin = np.array([0.1, -0.4, 0.2])
    aero_moment = np.cross(force_points(mesh) - origin, forces).sum(axis=(0, 1))
    nodal_moment = (np.cross(spar - origin, nodal_f) + nodal_m).sum(axis=0)
    np.testing.assert_allclose(nodal_moment, aero_moment, rtol=1e-12)


def test_load_transfer_conserves_virtual_work_through_rigid_links():
    """delta W of panel forces on force points carried half by each strip node = delta W of the
    nodal loads on the spar, for any virtual (delta u, delta theta)."""
    mesh, forces = wing_mesh(), random_loads()
    spar = spar_of(mesh)
    nodal_f, nodal_m = load_transfer(mesh, spar, forces)
    rng = np.random.default_rng(7)
    du, dtheta = rng.standard_normal((NY, 3)), rng.standard_normal((NY, 3))
    a = force_points(mesh)
    da = 0.5 * sum(du[None, sl] + np.cross(dtheta[None, sl], a - spar[None, sl])
                   for sl in (slice(0, -1), slice(1, None)))
    work_aero = np.sum(forces * da)
    work_struct = np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)
    assert relative_gap(work_aero, work_struct) < 1e-10


def _mesh_virtual_work(mesh, spar, forces, du, dtheta):
    """Virtual work of panel forces on the linearised displacement transfer of the mesh."""
    dmesh = du[None] + np.cross(dtheta[None], mesh - spar[None])      # d/dtheta of (R - I) at 0
    return np.sum(forces * force_points(dmesh))


def test_load_transfer_conserves_virtual_work_on_the_mesh_for_rigid_motion():
    mesh, forces = wing_mesh(), random_loads()
    spar = spar_of(mesh)
    nodal_f, nodal_m = load_transfer(mesh, spar, forces)
    rng = np.random.default_rng(11)
    du0, dtheta0 = rng.standard_normal(3), rng.standard_normal(3)
    du = du0[None] + np.cross(dtheta0[None], spar)
    dtheta = np.broadcast_to(dtheta0, (NY, 3))
    work_mesh = _mesh_virtual_work(mesh, spar, forces, du, dtheta)
    work_struct = np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)
    assert relative_gap(work_mesh, work_struct) < 1e-10


def test_mesh_virtual_work_gap_is_the_second_order_term():
    """For general deformation, OpenAeroStruct's transfer differs from the mesh-interpolated virtual
    work by exactly sum F . (dtheta_j+1 - dtheta_j) x (a_j+1 - a_j) / 4 (a_j: quarter-chord points of
    the panel's two stations); this is the documented, second-order non-conservation."""
    mesh, forces = wing_mesh(), random_loads()
    spar = spar_of(mesh)
    nodal_f, nodal_m = load_transfer(mesh, spar, forces)
    rng = np.random.default_rng(13)
    du, dtheta = rng.standard_normal((NY, 3)), rng.standard_normal((NY, 3))
    work_mesh = _mesh_virtual_work(mesh, spar, forces, du, dtheta)
    work_struct = np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)
    station = 0.75 * mesh[:-1] + 0.25 * mesh[1:]
    rotation_step = (dtheta[1:] - dtheta[:-1])[None]
    gap = 0.25 * np.sum(forces * np.cross(rotation_step, station[:, 1:] - station[:, :-1]))
    assert relative_gap(work_mesh - work_struct, gap) < 1e-10


def test_station_arms_conserve_virtual_work_on_the_mesh():
    """The "station" option is the exact adjoint of the linearised displacement transfer: equal
    virtual work on the mesh for any (delta u, delta theta)."""
    mesh, forces = wing_mesh(), random_loads()
    spar = spar_of(mesh)
    nodal_f, nodal_m = load_transfer(mesh, spar, forces, "station")
    rng = np.random.default_rng(19)
    du, dtheta = rng.standard_normal((NY, 3)), rng.standard_normal((NY, 3))
    work_struct = np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)
    assert relative_gap(_mesh_virtual_work(mesh, spar, forces, du, dtheta), work_struct) < 1e-10


def test_mesh_virtual_work_gap_vanishes_quadratically_with_refinement():
    """Smooth loads and virtual rotations: halving the strip width divides the gap by about 4."""
    def gap_ratio(ny):
        mesh = wing_mesh(ny=ny, noise=0.0)
        spar = spar_of(mesh)
        y_mid = 0.5 * (mesh[0, 1:, 1] + mesh[0, :-1, 1])
        width = np.abs(np.diff(mesh[0, :, 1]))
        forces = np.zeros((NX - 1, ny - 1, 3))
        forces[..., 2] = np.sqrt(1.0 - y_mid**2)[None] * width[None]          # elliptic lift
        forces[..., 0] = -0.1 * forces[..., 2]
        y = mesh[0, :, 1]
        du = np.stack([0.0 * y, 0.0 * y, y**2], axis=1)
        dtheta = np.stack([2.0 * y, np.sin(3.0 * y), 0.5 * y**2], axis=1)
        nodal_f, nodal_m = load_transfer(mesh, spar, forces)
        work_struct = np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)
        return (_mesh_virtual_work(mesh, spar, forces, du, dtheta) - work_struct) / work_struct

    coarse, fine = gap_ratio(11), gap_ratio(21)
    assert 0.2 < fine / coarse < 0.3


# ---------------------------------------------------------------------------------------------
# the Pyomo block
# ---------------------------------------------------------------------------------------------

def transfer_model(moment_arms="deformed", conditions=("cruise", "gust"), moment_arm_points="panel"):
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=list(conditions))
    m.transfer = pyo.Block()
    build_transfer(m.transfer, m.conditions,
                   TransferConfig(num_chordwise_nodes=NX, num_spanwise_nodes=NY, moment_arms=moment_arms,
                                  moment_arm_points=moment_arm_points))
    t = m.transfer
    mesh = wing_mesh()
    spar = spar_of(mesh)
    for index, value in np.ndenumerate(mesh):
        t.mesh_node[index].fix(value)
    for index, value in np.ndenumerate(spar):
        t.spar_node[index].fix(value)
    rng = np.random.default_rng(5)
    inputs = {}
    for number, c in enumerate(conditions):
        forces = random_loads(seed=20 + number)
        disp, rot = 1e-2 * rng.standard_normal((NY, 3)), 0.05 * rng.standard_normal((NY, 3))
        disp[-1], rot[-1] = 0.0, 0.0
        inputs[c] = (forces, disp, rot)
        for index, value in np.ndenumerate(forces):
            t.panel_force[(c,) + index].fix(value)
        for (j, k), value in np.ndenumerate(disp):
            t.spar_displacement[c, j, k].fix(value)
            t.spar_rotation[c, j, k].fix(rot[j, k])
    return m, mesh, spar, inputs


def outputs(t, c):
    force = np.array([[pyo.value(t.nodal_force[c, j, k]) for k in range(3)] for j in range(NY)])
    moment = np.array([[pyo.value(t.nodal_moment[c, j, k]) for k in range(3)] for j in range(NY)])
    deformed = np.array([[[pyo.value(t.deformed_mesh_node[c, i, j, k]) for k in range(3)]
                          for j in range(NY)] for i in range(NX)])
    return force, moment, deformed


@pytest.mark.parametrize("moment_arms, moment_arm_points", [("deformed", "panel"), ("jig", "panel"),
                                                             ("deformed", "station")])
def test_block_counts_units_dof_and_solution(moment_arms, moment_arm_points):
    m, mesh, spar, inputs = transfer_model(moment_arms, moment_arm_points=moment_arm_points)
    t = m.transfer
    assert_units_consistent(m)
    nc = 2
    assert len(t.deformed_mesh_definition) == nc * NX * NY * 3
    assert len(t.nodal_force_transfer) == len(t.nodal_moment_transfer) == nc * NY * 3
    equalities = list(m.component_data_objects(pyo.Constraint, active=True))
    free = {id(v) for con in equalities for v in identify_variables(con.body, include_fixed=False)}
    assert len(free) == len(equalities)                   # zero degrees of freedom
    for con in m.component_objects(pyo.Constraint):
        assert con.doc
    results = solve(m, options={"tol": 1e-12})
    assert pyo.check_optimal_termination(results)
    for c, (forces, disp, rot) in inputs.items():
        deformed_expected = displacement_transfer(mesh, spar, disp, rot)
        if moment_arms == "deformed":
            expected_f, expected_m = load_transfer(deformed_expected, spar + disp, forces,
                                                   moment_arm_points)
        else:
            expected_f, expected_m = load_transfer(mesh, spar, forces, moment_arm_points)
        force, moment, deformed = outputs(t, c)
        np.testing.assert_allclose(deformed, deformed_expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(force, expected_f, rtol=0, atol=1e-10)
        np.testing.assert_allclose(moment, expected_m, rtol=0, atol=1e-10)


def test_block_initialize_satisfies_the_equations():
    m, *_ = transfer_model()
    initialize_transfer(m.transfer)
    residual = max(abs(pyo.value(c.body) - pyo.value(c.upper))
                   for c in m.component_data_objects(pyo.Constraint, active=True))
    assert residual < 1e-12
    assert all(value > 0 for value in m.transfer.scaling_factor.values())


@pytest.mark.parametrize("moment_arm_points", ["panel", "station"])
def test_block_loads_conserve_virtual_work(moment_arm_points):
    """The block's own nodal loads (jig arms) conserve virtual work to 1e-10: OpenAeroStruct's
    ("panel") through rigid links, the "station" option on the mesh displacement itself."""
    m, mesh, spar, inputs = transfer_model("jig", conditions=("cruise",),
                                           moment_arm_points=moment_arm_points)
    initialize_transfer(m.transfer)
    forces = inputs["cruise"][0]
    nodal_f, nodal_m, _ = outputs(m.transfer, "cruise")
    rng = np.random.default_rng(17)
    du, dtheta = rng.standard_normal((NY, 3)), rng.standard_normal((NY, 3))
    if moment_arm_points == "panel":
        a = force_points(mesh)
        da = 0.5 * sum(du[None, sl] + np.cross(dtheta[None, sl], a - spar[None, sl])
                       for sl in (slice(0, -1), slice(1, None)))
        work_aero = np.sum(forces * da)
    else:
        work_aero = _mesh_virtual_work(mesh, spar, forces, du, dtheta)
    assert relative_gap(work_aero, np.sum(nodal_f * du) + np.sum(nodal_m * dtheta)) < 1e-10


# ---------------------------------------------------------------------------------------------
# OpenAeroStruct agreement of the transfer (numpy twins, coupled by fixed-point iteration)
# ---------------------------------------------------------------------------------------------

def oas_fixed_point(case):
    """VLM forces on the deformed mesh -> load transfer -> FEM -> displacement transfer, iterated to
    convergence (OpenAeroStruct's coupled analysis) with the numpy twins. Returns jig mesh, spar
    nodes, converged panel forces, nodal loads, displacements, rotations and CL."""
    # the aero blocks' numpy helpers; imported here so the tests above do not depend on them
    from uav_pyomo.blocks.geometry import surface_mesh
    from uav_pyomo.blocks.vlm import solve_vlm_numpy

    wing, flight = OAS["wing_a"], OAS["flight_condition"]
    mesh = surface_mesh(3, 6, wing["span"], wing["root_chord"], wing["taper"], 0.0, 0.0, np.zeros(6))
    spar = (1 - OAS["fem_origin"]) * mesh[0] + OAS["fem_origin"] * mesh[-1]
    radius, wall = np.full(5, OAS["spar_radius_m"]), np.full(5, OAS["spar_wall_m"])
    disp, rot = np.zeros((6, 3)), np.zeros((6, 3))
    for _ in range(30):
        deformed = displacement_transfer(mesh, spar, disp, rot)
        aero = solve_vlm_numpy([deformed], np.radians(case["alpha_deg"]), flight["V_m_s"],
                               flight["rho_kg_m3"])
        nodal_f, nodal_m = load_transfer(deformed, spar + disp, aero["forces"][0])
        new_disp, rot, _, _ = solve_clamped_spar(spar, radius, wall, ALUMINIUM, nodal_f, nodal_m)
        converged = np.abs(new_disp - disp).max() < 1e-14
        disp = new_disp
        if converged:
            return mesh, spar, aero["forces"][0], nodal_f, nodal_m, disp, rot, aero["CL"]
    raise AssertionError("the fixed-point iteration did not converge")


def assert_close_to_oas(values, reference):
    np.testing.assert_allclose(values, reference, rtol=0, atol=1e-5 * np.abs(reference).max())


def test_numpy_aerostructural_fixed_point_reproduces_oas():
    """Nodal loads, displacements and CL of every aerostruct.json case within 1e-5: this checks both
    transfers against OpenAeroStruct."""
    for case in OAS["cases"].values():
        _, _, _, nodal_f, nodal_m, disp, rot, lift_coefficient = oas_fixed_point(case)
        loads = np.array(case["loads_nodes_tip_to_root"])
        reference = np.array(case["disp_nodes_tip_to_root"])
        assert_close_to_oas(nodal_f, loads[:, :3])
        assert_close_to_oas(nodal_m, loads[:, 3:])
        assert_close_to_oas(disp, reference[:, :3])
        assert_close_to_oas(rot, reference[:, 3:])
        assert lift_coefficient == pytest.approx(case["CL"], rel=1e-5)


def test_pyomo_transfer_and_spar_reproduce_oas_with_converged_panel_forces(solve_and_certify):
    """Transfer and spar blocks sharing their coupling Vars (the transfer refers to the spar's node
    positions, displacements, rotations and load inputs: no linking constraints) with
    OpenAeroStruct's converged panel forces fixed: IPOPT's solution of the nonlinear square system
    (moment arms on the deformed mesh) is OpenAeroStruct's deformation."""
    case = OAS["cases"]["wing_a_nx3_ny11_al_oas_trim_n3"]
    mesh, spar, panel_forces, *_ = oas_fixed_point(case)
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=["n3"])
    m.spar, m.transfer = pyo.Block(), pyo.Block()
    build_tube_spar(m.spar, m.conditions, TubeSparConfig(num_nodes=6, material=ALUMINIUM, failure="ks"))
    s = m.spar
    build_transfer(m.transfer, m.conditions, TransferConfig(num_chordwise_nodes=3, num_spanwise_nodes=6),
                   spar_node=s.node_position, spar_displacement=s.displacement, spar_rotation=s.rotation,
                   nodal_force=s.nodal_force, nodal_moment=s.nodal_moment)
    t = m.transfer
    assert t.nodal_force["n3", 2, 2] is s.nodal_force["n3", 2, 2]
    for index, value in np.ndenumerate(mesh):
        t.mesh_node[index].fix(value)
    for index, value in np.ndenumerate(spar):
        s.node_position[index].fix(value)
    for index, value in np.ndenumerate(panel_forces):
        t.panel_force[("n3",) + index].fix(value)
    s.radius_cp.fix(OAS["spar_radius_m"])
    s.thickness_cp.fix(OAS["spar_wall_m"])
    s.max_radius.fix(1.0)
    assert_units_consistent(m)
    equalities = [con for con in m.component_data_objects(pyo.Constraint, active=True) if con.equality]
    free = {id(v) for con in equalities for v in identify_variables(con.body, include_fixed=False)}
    assert len(free) == len(equalities)
    initialize_transfer(t)            # jig point: no deformation, loads on the jig mesh
    initialize_tube_spar(s)           # the spar's response to them
    solve_and_certify(m, {"tol": 1e-12})
    reference = np.array(case["disp_nodes_tip_to_root"])
    disp = np.array([[pyo.value(s.displacement["n3", j, k]) for k in range(3)] for j in range(6)])
    rot = np.array([[pyo.value(s.rotation["n3", j, k]) for k in range(3)] for j in range(6)])
    assert_close_to_oas(disp, reference[:, :3])
    assert_close_to_oas(rot, reference[:, 3:])
    von_mises = max(pyo.value(v) for v in s.von_mises_stress.values())
    assert von_mises == pytest.approx(case["max_vonmises_Pa"], rel=1e-5)
    assert pyo.value(s.failure_ks["n3"]) == pytest.approx(case["failure_KS"], rel=1e-5)


@pytest.mark.slow
def test_nonlinear_aerostructural_analysis_in_pyomo_reproduces_oas():
    """One square Pyomo system: the VLM on the deformed mesh (a Reference to the transfer's output),
    the transfer sharing the spar's Vars, and one linking constraint for the panel forces; IPOPT's
    solution is OpenAeroStruct's coupled 3 g case (CL, CD, CM, tip displacement, max von Mises,
    KS within 1e-5)."""
    from uav_pyomo.blocks.geometry import surface_mesh
    from uav_pyomo.blocks.vlm import VLMConfig, VLMSurface, build_vlm, initialize_vlm

    name = "wing_a_nx3_ny11_al_oas_trim_n3"
    case, flight, wing = OAS["cases"][name], OAS["flight_condition"], OAS["wing_a"]
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=[name])
    m.spar, m.transfer, m.vlm = pyo.Block(), pyo.Block(), pyo.Block()
    build_tube_spar(m.spar, m.conditions, TubeSparConfig(num_nodes=6, material=ALUMINIUM, failure="ks"))
    s = m.spar
    build_transfer(m.transfer, m.conditions, TransferConfig(num_chordwise_nodes=3, num_spanwise_nodes=6),
                   spar_node=s.node_position, spar_displacement=s.displacement, spar_rotation=s.rotation,
                   nodal_force=s.nodal_force, nodal_moment=s.nodal_moment)
    t, v = m.transfer, m.vlm
    m.deformed_mesh = pyo.Reference(t.deformed_mesh_node[name, :, :, :])
    build_vlm(v, [name], VLMConfig(surfaces=(VLMSurface("wing", 3, 11, mesh=m.deformed_mesh),),
                                   wake="freestream", k_lam=OAS["airfoil"]["k_lam"],
                                   c_max_t=OAS["airfoil"]["c_max_t"]))
    m.panel_force_link = pyo.Constraint(
        m.conditions * t.chordwise_panels * t.strips * t.axes,
        rule=lambda m, *i: m.transfer.panel_force[i] == m.vlm.surface["wing"].panel_force[i],
        doc="The transfer carries the VLM panel forces")
    mesh = surface_mesh(3, 6, wing["span"], wing["root_chord"], wing["taper"], 0.0, 0.0, np.zeros(6))
    spar = (1 - OAS["fem_origin"]) * mesh[0] + OAS["fem_origin"] * mesh[-1]
    for index, value in np.ndenumerate(mesh):
        t.mesh_node[index].fix(value)
    for index, value in np.ndenumerate(spar):
        s.node_position[index].fix(value)
    s.radius_cp.fix(OAS["spar_radius_m"])
    s.thickness_cp.fix(OAS["spar_wall_m"])
    s.max_radius.fix(1.0)
    for var, value in ((v.alpha, np.radians(case["alpha_deg"])), (v.airspeed, flight["V_m_s"]),
                       (v.density, flight["rho_kg_m3"]), (v.reynolds_per_length, flight["Re_per_m"]),
                       (v.mach, flight["Mach"])):
        var[name].fix(value)
    for k in range(3):
        v.moment_reference[k].fix(case["cg_used_for_CM"][k])
    v.cd0.fix(OAS["airfoil"]["CD0"])
    v.surface["wing"].t_over_c.fix(OAS["airfoil"]["t_over_c"])
    # initialization sequence on the jig shape: transfer (mesh), VLM, transfer (loads), spar
    initialize_transfer(t)
    initialize_vlm(v)
    for index, var in t.panel_force.items():
        var.set_value(pyo.value(v.surface["wing"].panel_force[index]))
    initialize_transfer(t)
    initialize_tube_spar(s)
    results = solve(m, options={"tol": 1e-10})
    assert pyo.check_optimal_termination(results)
    assert pyo.value(v.CL[name]) == pytest.approx(case["CL"], rel=1e-5)
    assert pyo.value(v.CD[name]) == pytest.approx(case["CD"], rel=1e-5)
    assert pyo.value(v.CM[name]) == pytest.approx(case["CM_pitch"], rel=1e-5)
    tip = [pyo.value(s.displacement[name, 0, k]) for k in range(3)]
    np.testing.assert_allclose(tip, case["tip_disp_xyz_m"], rtol=1e-5, atol=1e-5 * max(map(abs, tip)))
    von_mises = max(pyo.value(x) for x in s.von_mises_stress.values())
    assert von_mises == pytest.approx(case["max_vonmises_Pa"], rel=1e-5)
    assert pyo.value(s.failure_ks[name]) == pytest.approx(case["failure_KS"], rel=1e-5)


def test_a_referenced_input_must_have_the_block_keys():
    m = pyo.ConcreteModel()
    m.conditions = pyo.Set(initialize=["cruise"])
    m.other = pyo.Var(m.conditions, range(NY + 1), range(3))
    m.transfer = pyo.Block()
    with pytest.raises(ValueError, match="spar_displacement"):
        build_transfer(m.transfer, m.conditions, TransferConfig(NX, NY), spar_displacement=m.other)
