"""Load and displacement transfer between a lifting-surface mesh and its spar (OpenAeroStruct 2.12).

Mesh nodes ``mesh[i, j, :]`` (i chordwise, leading edge first; j spanwise, tip first), spar nodes
``s[j, :]`` at the same stations j (the spar at a fixed chord fraction, (1 - x_s) LE + x_s TE), panel
forces ``F[i, j, :]`` on panels i = 0..nx-2, strips j = 0..ny-2 (strip j between stations j, j + 1).

Displacement transfer (OpenAeroStruct ``DisplacementTransfer``), every node of station j moves with
spar node j::

    P'_ij = P_ij + u_j + [(R_x(theta_x) - I) + (R_y(theta_y) - I) + (R_z(theta_z) - I)] (P_ij - s_j)

(the three rotations are superposed, not composed). Load transfer (OpenAeroStruct ``LoadTransfer``)::

    F_j = sum_i (F_i,j-1 + F_i,j) / 2
    M_j = sum_i sum_{strip in {j-1, j}} (a_i,strip - s'_j) x F_i,strip / 2

with a the panel's quarter-chord mid-strip point (the VLM force point) and s' the spar node, both
on the deformed geometry (``moment_arms = "deformed"``, OpenAeroStruct) or on the jig geometry
(``"jig"``, for the linear aeroelastic mode). The transfer is consistent (nodal loads have the panel
forces' resultant force and moment) and conservative: the nodal loads do the same virtual work on
(delta u, delta theta) as the panel forces do on force points carried half by each bounding spar
node through rigid links, ``delta a = sum_{j in strip} (delta u_j + delta theta_j x (a - s_j)) / 2``.
Measured on the bilinearly interpolated mesh displacement instead, the two virtual works differ by
``sum F . (delta theta_j+1 - delta theta_j) x (a_j+1 - a_j) / 4`` per panel (a_j the panel's
quarter-chord points on stations j and j + 1), which vanishes for rigid-body motion and is second
order in the mesh size. ``moment_arm_points = "station"`` measures node j's arm from a_j instead of
the mid-strip point, ``M_j = sum (a_i,j - s'_j) x F / 2``: the exact adjoint of the (linearised)
displacement transfer, conservative on the mesh itself, but no longer OpenAeroStruct's numbers.

Inputs (Vars to fix or link): mesh_node[i, j, k] (m, jig), spar_node[j, k] (m, jig),
panel_force[c, i, j, k] (N), spar_displacement[c, j, k] (m), spar_rotation[c, j, k] (rad).
Outputs (Vars defined by equality constraints): deformed_mesh_node[c, i, j, k] (m),
nodal_force[c, j, k] (N), nodal_moment[c, j, k] (N m). Axis index k: 0 = x aft, 1 = y, 2 = z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import Choice, Domain, check_domains, current_values, entries, ranged
from uav_pyomo.blocks.structures import declare_var_or_reference

u = pyo.units

AXES = (0, 1, 2)
MOMENT_ARMS = ("deformed", "jig")
MOMENT_ARM_POINTS = ("panel", "station")


@dataclass(frozen=True)
class TransferConfig:
    """Options of the transfer block.

    Attributes
    ----------
    num_chordwise_nodes : int
        Mesh nodes along the chord, nx in [2, 100].
    num_spanwise_nodes : int
        Mesh stations on the half surface = spar nodes, ny in [2, 1000].
    moment_arms : str
        "deformed" (OpenAeroStruct: arms on the deformed mesh) or "jig" (arms on the jig mesh).
    moment_arm_points : str
        "panel" (OpenAeroStruct: arms from the panel's mid-strip quarter-chord point) or "station"
        (from the panel's quarter-chord point on the node's own station; exactly conservative on
        the mesh).
    """

    num_chordwise_nodes: int = ranged(domain=Domain(2, 100, integer=True))
    num_spanwise_nodes: int = ranged(domain=Domain(2, 1000, integer=True))
    moment_arms: str = ranged("deformed", domain=Choice(MOMENT_ARMS))
    moment_arm_points: str = ranged("panel", domain=Choice(MOMENT_ARM_POINTS))

    def __post_init__(self):
        check_domains(self)


# ----------------------------------------------------------------------------------------------
# numpy twins
# ----------------------------------------------------------------------------------------------

def rotation_operator(rotation) -> np.ndarray:
    """(R_x - I) + (R_y - I) + (R_z - I) for rotations[..., 3]; returns [..., 3, 3]."""
    rotation = np.asarray(rotation, dtype=float)
    c, s = np.cos(rotation) - 1.0, np.sin(rotation)
    T = np.zeros(rotation.shape[:-1] + (3, 3))
    T[..., 0, 0] = c[..., 1] + c[..., 2]
    T[..., 1, 1] = c[..., 0] + c[..., 2]
    T[..., 2, 2] = c[..., 0] + c[..., 1]
    T[..., 0, 1], T[..., 1, 0] = -s[..., 2], s[..., 2]
    T[..., 0, 2], T[..., 2, 0] = s[..., 1], -s[..., 1]
    T[..., 1, 2], T[..., 2, 1] = -s[..., 0], s[..., 0]
    return T


def displacement_transfer(mesh, spar_nodes, displacement, rotation) -> np.ndarray:
    """Deformed mesh[nx, ny, 3] from spar displacement[ny, 3] and rotation[ny, 3]."""
    mesh = np.asarray(mesh, dtype=float)
    arm = mesh - np.asarray(spar_nodes, dtype=float)[None, :, :]
    rotated = np.einsum("jab,ijb->ija", rotation_operator(rotation), arm)
    return mesh + np.asarray(displacement)[None] + rotated


def force_points(mesh) -> np.ndarray:
    """Quarter-chord mid-strip point of every panel, [nx-1, ny-1, 3]."""
    station = 0.75 * mesh[:-1] + 0.25 * mesh[1:]
    return 0.5 * (station[:, :-1] + station[:, 1:])


def load_transfer(mesh, spar_nodes, panel_forces, moment_arm_points="panel"):
    """Nodal forces[ny, 3] and moments[ny, 3] from panel forces[nx-1, ny-1, 3].

    ``mesh`` and ``spar_nodes`` are the geometry the moment arms are measured on;
    ``moment_arm_points`` as in :class:`TransferConfig` ("panel" is OpenAeroStruct's).
    """
    panel_forces = np.asarray(panel_forces, dtype=float)
    mesh = np.asarray(mesh, dtype=float)
    s = np.asarray(spar_nodes, dtype=float)
    ny = s.shape[0]
    half = 0.5 * panel_forces
    forces, moments = np.zeros((ny, 3)), np.zeros((ny, 3))
    forces[:-1] += half.sum(axis=0)
    forces[1:] += half.sum(axis=0)
    if moment_arm_points == "panel":
        outboard = inboard = force_points(mesh)
    else:
        station = 0.75 * mesh[:-1] + 0.25 * mesh[1:]
        outboard, inboard = station[:, :-1], station[:, 1:]
    moments[:-1] += np.cross(outboard - s[None, :-1], half).sum(axis=0)
    moments[1:] += np.cross(inboard - s[None, 1:], half).sum(axis=0)
    return forces, moments


# ----------------------------------------------------------------------------------------------
# Pyomo block
# ----------------------------------------------------------------------------------------------

def build_transfer(block: pyo.Block, conditions: pyo.Set, config: TransferConfig, *, mesh_node=None,
                   spar_node=None, panel_force=None, spar_displacement=None, spar_rotation=None,
                   deformed_mesh_node=None, nodal_force=None, nodal_moment=None) -> None:
    """Populate ``block`` with the load and displacement transfer at every flight condition.

    See the module docstring for the equations, inputs and outputs. The keyword arguments given as
    None are declared as Vars of the block; given a Var of another block with the same keys, the
    block refers to it (:func:`uav_pyomo.blocks.structures.declare_var_or_reference`): e.g.
    ``spar_displacement=spar.displacement`` and ``nodal_force=spar.nodal_force`` couple the
    transfer to a spar block without any linking constraint (the transfer's equations then define
    the spar's load inputs).
    """
    block.config = config
    _declare_inputs(block, conditions, config, mesh_node=mesh_node, spar_node=spar_node, panel_force=panel_force,
                    spar_displacement=spar_displacement, spar_rotation=spar_rotation,
                    deformed_mesh_node=deformed_mesh_node, nodal_force=nodal_force, nodal_moment=nodal_moment)
    _declare_displacement_transfer(block, conditions)
    _declare_load_transfer(block, conditions, config)


def _declare_inputs(block, conditions, config, *, mesh_node, spar_node, panel_force, spar_displacement,
                    spar_rotation, deformed_mesh_node, nodal_force, nodal_moment):
    """Inputs section of :func:`build_transfer`: index sets and the Vars (or References) it links."""
    nx, ny = config.num_chordwise_nodes, config.num_spanwise_nodes
    block.chordwise_nodes = pyo.RangeSet(0, nx - 1)
    block.spanwise_nodes = pyo.RangeSet(0, ny - 1, doc="Mesh stations = spar nodes, tip -> root")
    block.chordwise_panels = pyo.RangeSet(0, nx - 2)
    block.strips = pyo.RangeSet(0, ny - 2, doc="Strip j lies between stations j and j + 1")
    block.axes = pyo.Set(initialize=AXES, ordered=True, doc="0 = x aft, 1 = y spanwise, 2 = z up")

    node_index = (conditions, block.spanwise_nodes, block.axes)
    mesh_index = (block.chordwise_nodes, block.spanwise_nodes, block.axes)
    declare_var_or_reference(block, "mesh_node", mesh_index, mesh_node, u.m, "Jig mesh node (m)",
                             initialize=0.0)
    declare_var_or_reference(block, "spar_node", (block.spanwise_nodes, block.axes), spar_node, u.m,
                             "Jig spar node at each station (m)", initialize=0.0)
    panel_index = (conditions, block.chordwise_panels, block.strips, block.axes)
    declare_var_or_reference(block, "panel_force", panel_index, panel_force, u.N,
                             "Aerodynamic force on each panel (N)", initialize=0.0)
    declare_var_or_reference(block, "spar_displacement", node_index, spar_displacement, u.m,
                             "Spar node displacement (m)", initialize=0.0)
    declare_var_or_reference(block, "spar_rotation", node_index, spar_rotation, u.rad,
                             "Spar node rotation about the global axes (rad)", initialize=0.0)

    declare_var_or_reference(block, "deformed_mesh_node", (conditions,) + mesh_index, deformed_mesh_node,
                             u.m, "Mesh node after the spar deformation (m)", initialize=0.0)
    declare_var_or_reference(block, "nodal_force", node_index, nodal_force, u.N,
                             "Force transferred to each spar node (N)", initialize=0.0)
    declare_var_or_reference(block, "nodal_moment", node_index, nodal_moment, u.N * u.m,
                             "Moment transferred to each spar node (N m)", initialize=0.0)


def _declare_displacement_transfer(block, conditions):
    """Displacement section of :func:`build_transfer`: mesh nodes move with their station's spar node."""
    def operator_rule(b, c, j, row, col):
        theta = [b.spar_rotation[c, j, k] for k in AXES]
        if row == col:
            return sum(pyo.cos(theta[k]) - 1.0 for k in AXES if k != row)
        other = 3 - row - col          # the axis of the rotation that couples row and col
        sign = 1.0 if (row - col) % 3 == 1 else -1.0
        return sign * pyo.sin(theta[other])

    block.rotation_operator = pyo.Expression(
        conditions, block.spanwise_nodes, block.axes, block.axes, rule=operator_rule,
        doc="(R_x - I) + (R_y - I) + (R_z - I) of each spar node's rotation")
    block.deformed_mesh_definition = pyo.Constraint(
        conditions, block.chordwise_nodes, block.spanwise_nodes, block.axes,
        rule=lambda b, c, i, j, k: b.deformed_mesh_node[c, i, j, k] == (
            b.mesh_node[i, j, k] + b.spar_displacement[c, j, k]
            + sum(b.rotation_operator[c, j, k, l] * (b.mesh_node[i, j, l] - b.spar_node[j, l])
                  for l in AXES)),
        doc="Each mesh node moves with the spar node of its station (translation plus rotation)")


def _declare_load_transfer(block, conditions, config):
    """Load section of :func:`build_transfer`: panel forces and their moments to the spar nodes.

    Arms on the deformed or the jig mesh (``config.moment_arms``), from the panel's mid-strip or
    its station's quarter-chord point (``config.moment_arm_points``).
    """
    ny = config.num_spanwise_nodes
    if config.moment_arms == "deformed":
        def geometry_node(b, c, i, j, k):
            return b.deformed_mesh_node[c, i, j, k]

        def spar_point(b, c, j, k):
            return b.spar_node[j, k] + b.spar_displacement[c, j, k]
    else:
        def geometry_node(b, c, i, j, k):
            return b.mesh_node[i, j, k]

        def spar_point(b, c, j, k):
            return b.spar_node[j, k]

    block.force_point = pyo.Expression(
        conditions, block.chordwise_panels, block.strips, block.axes,
        rule=lambda b, c, i, j, k: 0.5 * sum(
            0.75 * geometry_node(b, c, i, jj, k) + 0.25 * geometry_node(b, c, i + 1, jj, k)
            for jj in (j, j + 1)),
        doc="Quarter-chord mid-strip point of each panel, where its force acts (m)")

    def adjacent_strips(j):
        return [strip for strip in (j - 1, j) if 0 <= strip < ny - 1]

    block.nodal_force_transfer = pyo.Constraint(
        conditions, block.spanwise_nodes, block.axes,
        rule=lambda b, c, j, k: b.nodal_force[c, j, k] == sum(
            0.5 * b.panel_force[c, i, strip, k] for strip in adjacent_strips(j)
            for i in b.chordwise_panels),
        doc="Each spar node carries half the force of the panels of its two adjacent strips")

    def moment_rule(b, c, j, k):
        k1, k2 = (k + 1) % 3, (k + 2) % 3

        def arm(i, strip, axis):
            if config.moment_arm_points == "panel":
                point = b.force_point[c, i, strip, axis]
            else:   # the panel's quarter-chord point on station j
                point = 0.75 * geometry_node(b, c, i, j, axis) + 0.25 * geometry_node(b, c, i + 1, j, axis)
            return point - spar_point(b, c, j, axis)

        force = b.panel_force
        return b.nodal_moment[c, j, k] == sum(
            0.5 * (arm(i, strip, k1) * force[c, i, strip, k2] - arm(i, strip, k2) * force[c, i, strip, k1])
            for strip in adjacent_strips(j) for i in b.chordwise_panels)

    block.nodal_moment_transfer = pyo.Constraint(
        conditions, block.spanwise_nodes, block.axes, rule=moment_rule,
        doc="Each spar node carries the moment of half the adjacent panel forces about the node")


def initialize_transfer(block: pyo.Block) -> None:
    """Compute the outputs with numpy for the current inputs and set the scaling suffix.

    Scaling from physics: lengths by the mesh extent, forces by the largest nodal force,
    moments by that force times the mesh extent.
    """
    config: TransferConfig = block.config
    nx, ny = config.num_chordwise_nodes, config.num_spanwise_nodes
    mesh_values, spar_values = current_values(block.mesh_node), current_values(block.spar_node)
    mesh = np.array([[[mesh_values[i, j, k] for k in AXES] for j in range(ny)] for i in range(nx)])
    spar = np.array([[spar_values[j, k] for k in AXES] for j in range(ny)])
    displacements, rotations = current_values(block.spar_displacement), current_values(block.spar_rotation)
    panel_forces = current_values(block.panel_force)
    nodal_forces, nodal_moments = entries(block.nodal_force), entries(block.nodal_moment)
    conditions = list(dict.fromkeys(index[0] for index in block.nodal_force))
    force_ref = 0.0
    for c in conditions:
        disp = np.array([[displacements[c, j, k] for k in AXES] for j in range(ny)])
        rot = np.array([[rotations[c, j, k] for k in AXES] for j in range(ny)])
        forces = np.array([[[panel_forces[c, i, j, k] for k in AXES] for j in range(ny - 1)]
                           for i in range(nx - 1)])
        deformed = displacement_transfer(mesh, spar, disp, rot)
        if config.moment_arms == "deformed":
            nodal_f, nodal_m = load_transfer(deformed, spar + disp, forces, config.moment_arm_points)
        else:
            nodal_f, nodal_m = load_transfer(mesh, spar, forces, config.moment_arm_points)
        force_ref = max(force_ref, float(np.abs(nodal_f).max()))
        for index, value in np.ndenumerate(deformed):
            block.deformed_mesh_node[(c,) + index].set_value(float(value))
        for (j, k), value in np.ndenumerate(nodal_f):
            nodal_forces[c, j, k].set_value(float(value))
            nodal_moments[c, j, k].set_value(float(nodal_m[j, k]))

    extent = float(np.ptp(mesh.reshape(-1, 3), axis=0).max()) or 1.0
    force_ref = force_ref if force_ref > 0.0 else 1.0
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    sf = block.scaling_factor
    for component, ref in ((block.deformed_mesh_node, extent), (block.deformed_mesh_definition, extent),
                           (block.nodal_force, force_ref), (block.nodal_force_transfer, force_ref),
                           (block.nodal_moment, force_ref * extent),
                           (block.nodal_moment_transfer, force_ref * extent)):
        for data in component.values():
            sf[data] = 1.0 / ref
