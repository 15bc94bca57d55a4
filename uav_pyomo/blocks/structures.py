"""Tube-spar beam finite elements (OpenAeroStruct's spatial beam) as explicit Pyomo equations.

The spar of one lifting surface is a chain of ``n`` nodes ordered tip -> root (node ``n - 1`` is the
root, as in OpenAeroStruct's left half wing) joined by ``n - 1`` Euler-Bernoulli space-frame elements
with six degrees of freedom per node: displacement (u, v, w) and rotation (theta_x, theta_y, theta_z)
in the global axes (x aft, y right, z up).

Equations
---------
Geometry and sizing, shared by every flight condition::

    r_e = sum_p B[e, p] r_cp[p],  t_e = sum_p B[e, p] t_cp[p]      B-spline, control points tip -> root,
                                                                  at element midpoints (e + 1/2)/(n - 1)
    A = pi (r^2 - (r - t)^2),  I = pi (r^4 - (r - t)^4) / 4,  J = 2 I   (wall grows inward from r)
    L_e = |P_{e+1} - P_e|,  e_x = (P_{e+1} - P_e) / L_e,
    e_y = unit(e_x x [1, 0, 0]),  e_z = e_x x e_y                   local axes (OpenAeroStruct)
    m_spar = k_m rho sum_e A_e L_e  (k_m mass multiplier; x 2 if mirror-symmetric),
    cg = mass-weighted element midpoints

Equilibrium at each condition c, written element by element (this *is* K u = F, with K assembled
from ``T^T K_loc T``, T = blockdiag(R, R, R, R), R = [e_x; e_y; e_z] per element)::

    q_loc = R [u_end; theta_end]                     local end displacements and rotations
    f_loc = K_loc q_loc                              EA/L, GJ/L, EI/L^3 (12, 6L, 4L^2, 2L^2)
    sum_{elements at node j} R^T f_loc = F_j + F_weight_j (+ root reaction at the root node)
    u_root = 0, theta_root = 0                       root clamp (reaction force/moment are Vars)

The root is clamped by explicit equations ``u = 0`` and ``theta = 0`` at node n - 1; the root node's
equilibrium carries the reaction force and moment as Vars (OpenAeroStruct's Lagrange-multiplier form of
the same clamp), so the reactions are outputs.

Stresses (OpenAeroStruct ``VonMisesTube``) at both ends of every element, from local end values::

    sigma_0 = E (u_1x - u_0x)/L + E r/L sqrt(dtheta_y^2 + dtheta_z^2 + eps^2)
    sigma_1 = E (u_0x - u_1x)/L + (the same bending term)
    tau = G r (theta_1x - theta_0x) / L,   sigma_vm = sqrt(sigma^2 + 3 tau^2)

``eps`` (``bending_rotation_floor_rad``, default 1e-9 rad) keeps the derivative of the bending term
finite at zero load; it changes stresses by less than E r eps / L (a few Pa).

Failure: per element end (default) ``(sigma^2 + 3 tau^2) / sigma_allow^2 <= 1``, sigma_allow =
yield / safety factor; or the OpenAeroStruct KS aggregate
``KS = ln(sum exp(rho (sigma_vm / sigma_allow - 1))) / rho <= 0``. Sizing: t <= r, r <= r_max.

Optional structural weight relief: each element's weight times the load factor, ``w = n g k_m rho A``
per unit length acting along -z, enters as the work-equivalent nodal loads of a uniform line load,
``F = w L / 2`` at both nodes and ``M = +-(L^2 / 12) e_x x w``. (OpenAeroStruct's
``StructureWeightLoads`` uses the horizontal projection of L in the moments and the opposite sign
for the moment about y; the two agree for unswept wings without dihedral.)

Inputs (Vars the user or scenario fixes or links)
    node_position[j, k] (m), radius_cp[p] (m), thickness_cp[p] (m), max_radius[e] (m),
    nodal_force[c, j, k] (N), nodal_moment[c, j, k] (N m), load_factor[c] (only with weight relief).
Outputs
    Vars displacement[c, j, k] (m), rotation[c, j, k] (rad), root_reaction_force[c, k] (N),
    root_reaction_moment[c, k] (N m); Expressions radius, thickness, area, bending_inertia,
    polar_inertia, element_length, spar_mass (kg), spar_cg[k] (m), von_mises_stress[c, e, end] (Pa),
    failure_ks[c]; as numpy arrays at one condition, :func:`spar_results`.
Assumptions: linear elastic, small displacements (stiffness on the jig geometry), circular tube
(exact annulus section properties), isotropic material, Euler-Bernoulli (no shear deformation).
Axis index k: 0 = x (aft), 1 = y (spanwise), 2 = z (up).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
import pyomo.environ as pyo
from uav_pyomo.blocks.block_tools import FLAG, Choice, Domain, DomainError, check_domains, ranged
from uav_pyomo.blocks.geometry import bspline_matrix, cross

u = pyo.units

AXES = (0, 1, 2)
FAILURE_MODES = ("element", "ks")


@dataclass(frozen=True)
class SparMaterial:
    """Isotropic spar material (also the configuration's ``materials.toml`` sections).

    Attributes
    ----------
    youngs_modulus_Pa : float
        E (Pa), in (1e8, 1e12).
    shear_modulus_Pa : float
        G (Pa), in (1e7, 1e12).
    density_kg_per_m3 : float
        rho (kg/m^3), in (1, 25000).
    yield_stress_Pa : float
        Yield (or ultimate, for composites) stress (Pa), in (1e5, 1e11).
    safety_factor : float
        Divides the yield stress to give the allowable stress, in [1, 10].
    """

    youngs_modulus_Pa: float = ranged(domain=Domain(1e8, 1e12, True, True, "Pa"), doc="Young's modulus E")
    shear_modulus_Pa: float = ranged(domain=Domain(1e7, 1e12, True, True, "Pa"), doc="shear modulus G")
    density_kg_per_m3: float = ranged(domain=Domain(1.0, 25000.0, True, True, "kg/m^3"), doc="density")
    yield_stress_Pa: float = ranged(domain=Domain(1e5, 1e11, True, True, "Pa"),
                                    doc="yield (or ultimate, for composites) stress")
    safety_factor: float = ranged(domain=Domain(1.0, 10.0, unit="-"),
                                  doc="divides the yield stress for the allowable stress")

    def __post_init__(self):
        check_domains(self)

    @property
    def allowable_stress_Pa(self) -> float:
        """Yield stress divided by the safety factor (Pa)."""
        return self.yield_stress_Pa / self.safety_factor


SPAR_SIZE_DOMAIN = Domain(0.0, low_open=True, unit="m")  # outer radius and wall thickness


@dataclass(frozen=True)
class TubeSparConfig:
    """Options of the tube-spar block.

    Attributes
    ----------
    num_nodes : int
        Spar nodes on the (half) surface, tip -> root, in [2, 1000]; OpenAeroStruct's (num_y + 1) / 2.
    material : SparMaterial
        Spar material.
    num_radius_cp, num_thickness_cp : int
        B-spline control points of outer radius and wall thickness (tip -> root), in
        [1, num_nodes - 1]; spline order min(n_cp, 4), evaluated at the normalised spanwise
        coordinates of the element midpoints (uniform node spacing), as OpenAeroStruct 2.12.
    failure : str
        "element": one stress constraint per element end (default, best for IPOPT); "ks": one
        KS-aggregated constraint per condition (OpenAeroStruct).
    ks_rho : float
        KS aggregation parameter, in [1, 1000] (OpenAeroStruct: 100).
    weight_relief : bool
        Add the spar's own weight times the load factor to the nodal loads.
    mass_multiplier : float
        Spar mass multiplier (OpenAeroStruct's ``wing_weight_ratio``), in (0, 10].
    mirror_symmetric : bool
        The spar is the left half of a mirror-symmetric surface: spar mass x 2, cg on y = 0.
    gravity_m_s2 : float
        Gravitational acceleration for weight relief (m/s^2), in (0, 30).
    bending_rotation_floor_rad : float
        eps in the bending-stress term sqrt(dtheta_y^2 + dtheta_z^2 + eps^2) (rad), in [0, 1e-4].
    """

    num_nodes: int = ranged(domain=Domain(2, 1000, integer=True))
    material: SparMaterial
    num_radius_cp: int = ranged(2, domain=Domain(1, 999, integer=True))
    num_thickness_cp: int = ranged(2, domain=Domain(1, 999, integer=True))
    failure: str = ranged("element", domain=Choice(FAILURE_MODES))
    ks_rho: float = ranged(100.0, domain=Domain(1.0, 1000.0))
    weight_relief: bool = ranged(False, domain=FLAG)
    mass_multiplier: float = ranged(1.0, domain=Domain(0.0, 10.0, low_open=True))
    mirror_symmetric: bool = ranged(True, domain=FLAG)
    gravity_m_s2: float = ranged(9.80665, domain=Domain(0.0, 30.0, True, True, "m/s^2"))
    bending_rotation_floor_rad: float = ranged(1e-9, domain=Domain(0.0, 1e-4, unit="rad"))

    def __post_init__(self):
        check_domains(self)
        if not isinstance(self.material, SparMaterial):
            raise DomainError("material", self.material, "must be a SparMaterial")
        for name in ("num_radius_cp", "num_thickness_cp"):
            Domain(1, self.num_nodes - 1, integer=True).check(name, getattr(self, name))

    @property
    def num_elements(self) -> int:
        return self.num_nodes - 1


# ----------------------------------------------------------------------------------------------
# numpy twins (initialization, checks)
# ----------------------------------------------------------------------------------------------

def tube_section_properties(radius, thickness):
    """Area, bending inertia (Iy = Iz) and polar inertia J of a tube with the wall grown inward."""
    radius = np.asarray(radius, dtype=float)
    inner = radius - np.asarray(thickness, dtype=float)
    area = np.pi * (radius**2 - inner**2)
    inertia = np.pi * (radius**4 - inner**4) / 4.0
    return area, inertia, 2.0 * inertia


def element_frames(nodes):
    """Element lengths L[ne] and rotation matrices R[ne, 3, 3] (rows e_x, e_y, e_z; local = R global)."""
    nodes = np.asarray(nodes, dtype=float)
    delta = nodes[1:] - nodes[:-1]
    length = np.linalg.norm(delta, axis=1)
    e_x = delta / length[:, None]
    e_y = np.cross(e_x, [1.0, 0.0, 0.0])
    e_y /= np.linalg.norm(e_y, axis=1)[:, None]
    e_z = np.cross(e_x, e_y)
    return length, np.stack([e_x, e_y, e_z], axis=1)


def local_element_stiffness(material: SparMaterial, area, inertia, polar_inertia, length):
    """12 x 12 element stiffness in local axes, DOFs [u, v, w, tx, ty, tz] at end 0 then end 1."""
    E, G = material.youngs_modulus_Pa, material.shear_modulus_Pa
    ne = len(length)
    K = np.zeros((ne, 12, 12))
    L = np.asarray(length, dtype=float)

    def put(dofs, matrix):
        rows, cols = np.ix_(dofs, dofs)
        K[:, rows, cols] += matrix

    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    put([0, 6], (E * area / L)[:, None, None] * bar)
    put([3, 9], (G * polar_inertia / L)[:, None, None] * bar)
    k_b = E * inertia / L**3
    ones, Ls, L2 = np.ones(ne), L, L**2
    # (v, theta_z): theta_z = +dv/dx
    vz = np.array([[12 * ones, 6 * Ls, -12 * ones, 6 * Ls],
                   [6 * Ls, 4 * L2, -6 * Ls, 2 * L2],
                   [-12 * ones, -6 * Ls, 12 * ones, -6 * Ls],
                   [6 * Ls, 2 * L2, -6 * Ls, 4 * L2]]).transpose(2, 0, 1)
    put([1, 5, 7, 11], k_b[:, None, None] * vz)
    # (w, theta_y): theta_y = -dw/dx, so the coupling terms change sign
    sign = np.array([1.0, -1.0, 1.0, -1.0])
    put([2, 4, 8, 10], k_b[:, None, None] * vz * np.outer(sign, sign))
    return K


def global_stiffness(nodes, radius, thickness, material: SparMaterial) -> np.ndarray:
    """Assembled global stiffness K[6n, 6n] (DOFs node-major: u, v, w, tx, ty, tz), no clamp."""
    length, R = element_frames(nodes)
    area, inertia, polar = tube_section_properties(radius, thickness)
    K_loc = local_element_stiffness(material, area, inertia, polar, length)
    ne = len(length)
    T = np.zeros((ne, 12, 12))
    for block in range(4):
        T[:, 3 * block:3 * block + 3, 3 * block:3 * block + 3] = R
    K_e = np.einsum("eai,eab,ebj->eij", T, K_loc, T)
    n = ne + 1
    K = np.zeros((6 * n, 6 * n))
    dofs = 6 * np.arange(ne)[:, None] + np.arange(12)[None, :]
    np.add.at(K, (dofs[:, :, None], dofs[:, None, :]), K_e)
    return K


class ClampedSpar:
    """The static solution of a tube spar with its last (root) node clamped, at one design.

    The stiffness is assembled and LU-factorised once; each load case is then two triangular
    solves. An aeroelastic fixed point solves the same spar at every pass (the airframe's numpy
    twin: 20 solves per force evaluation of a re-simulation), where assembling it again took
    40 % of the re-simulation's time.

    Parameters
    ----------
    nodes : ndarray
        Spar node positions [n, 3] (m), the root last.
    radius, thickness : ndarray
        Element outer radii and wall thicknesses [n - 1] (m).
    material : SparMaterial
    """

    def __init__(self, nodes, radius, thickness, material: SparMaterial):
        from scipy.linalg import lu_factor

        self.stiffness = global_stiffness(nodes, radius, thickness, material)
        self.num_nodes = len(nodes)
        free = 6 * (self.num_nodes - 1)
        self._free_factor = lu_factor(self.stiffness[:free, :free])

    def solve(self, forces, moments):
        """Displacement[n, 3], rotation[n, 3], root reaction force[3] and moment[3] such that
        K q = [forces, moments] + reaction at the root."""
        from scipy.linalg import lu_solve

        n = self.num_nodes
        load = np.hstack([np.asarray(forces, float), np.asarray(moments, float)]).reshape(-1)
        free = 6 * (n - 1)
        q = np.zeros(6 * n)
        q[:free] = lu_solve(self._free_factor, load[:free])
        reaction = self.stiffness[free:, :] @ q - load[free:]
        q = q.reshape(n, 6)
        return q[:, :3], q[:, 3:], reaction[:3], reaction[3:]


def solve_clamped_spar(nodes, radius, thickness, material: SparMaterial, forces, moments):
    """Static solution with the last (root) node clamped, for one load case (see
    :class:`ClampedSpar`, which keeps the factorised stiffness for many).

    Returns displacement[n, 3], rotation[n, 3], root reaction force[3] and moment[3] such that
    K q = [forces, moments] + reaction at the root.
    """
    return ClampedSpar(nodes, radius, thickness, material).solve(forces, moments)


def von_mises_stress(nodes, radius, displacement, rotation, material: SparMaterial,
                     bending_rotation_floor_rad: float = 0.0) -> np.ndarray:
    """von Mises stress [ne, 2] at both ends of each element (OpenAeroStruct's tube formula)."""
    length, R = element_frames(nodes)
    d = np.einsum("eak,ek->ea", R, displacement[1:] - displacement[:-1])
    dr = np.einsum("eak,ek->ea", R, rotation[1:] - rotation[:-1])
    E, G = material.youngs_modulus_Pa, material.shear_modulus_Pa
    axial = E * d[:, 0] / length
    bending = E * radius / length * np.sqrt(dr[:, 1]**2 + dr[:, 2]**2 + bending_rotation_floor_rad**2)
    shear = G * radius * dr[:, 0] / length
    sigma = np.stack([axial + bending, -axial + bending], axis=1)
    return np.sqrt(sigma**2 + 3.0 * shear[:, None]**2)


def ks_aggregate(values, rho: float) -> float:
    """Kreisselmeier-Steinhauser aggregate ln(sum exp(rho g)) / rho, evaluated without overflow."""
    values = np.asarray(values, dtype=float).ravel()
    peak = values.max()
    return float(peak + np.log(np.sum(np.exp(rho * (values - peak)))) / rho)


def weight_relief_loads(nodes, element_weight_per_length, load_factor: float):
    """Work-equivalent nodal forces[n, 3] and moments[n, 3] of the spar weight along -z."""
    length, R = element_frames(nodes)
    line_load = np.zeros((len(length), 3))
    line_load[:, 2] = -load_factor * np.asarray(element_weight_per_length, float)
    end_force = 0.5 * line_load * length[:, None]
    end_moment = np.cross(R[:, 0, :], line_load) * (length**2 / 12.0)[:, None]
    n = len(nodes)
    forces, moments = np.zeros((n, 3)), np.zeros((n, 3))
    forces[:-1] += end_force
    forces[1:] += end_force
    moments[:-1] += end_moment
    moments[1:] -= end_moment
    return forces, moments


# ----------------------------------------------------------------------------------------------
# Pyomo block
# ----------------------------------------------------------------------------------------------

def declare_var_or_reference(block: pyo.Block, name: str, index_sets, source, units, doc: str,
                             **var_options) -> None:
    """Declare Var ``name`` over ``index_sets``: a new Var, or a Reference to the caller's Var.

    ``source`` None declares ``pyo.Var(*index_sets, units=units, doc=doc, **var_options)``.
    Otherwise ``source`` is an indexed Var (or a ``Reference`` or slice of one) of another block
    with exactly the same keys; the input becomes a ``Reference`` to it, so the two blocks share the
    variables and need no coupling constraint.
    """
    if source is None:
        block.add_component(name, pyo.Var(*index_sets, units=units, doc=doc, **var_options))
        return
    keys = list(itertools.product(*[list(s) for s in index_sets]))
    keys = {key[0] if len(key) == 1 else key for key in keys}
    reference = pyo.Reference(source)
    if set(reference.keys()) != keys:
        raise ValueError(f"{name}: the given component {getattr(source, 'name', source)} has "
                         f"{len(reference)} entries whose keys differ from the {len(keys)} keys "
                         "the block indexes it by")
    if reference.ctype is not pyo.Var:
        raise ValueError(f"{name}: the given component must be a Var (or a Reference to Vars)")
    block.add_component(name, reference)


def build_tube_spar(block: pyo.Block, conditions: pyo.Set, config: TubeSparConfig, *,
                    node_position=None, nodal_force=None, nodal_moment=None, load_factor=None) -> None:
    """Populate ``block`` with the tube-spar FEM at every flight condition in ``conditions``.

    See the module docstring for equations, inputs, outputs and assumptions. The keyword inputs
    given as None are declared as Vars of the block; given a Var of another block (same keys, e.g.
    the transfer block's ``nodal_force``), the block refers to it (see :func:`declare_var_or_reference`).
    Example (a 1 m
    cantilever along y with a 10 N tip load; the tip rises P L^3 / (3 E I))::

        m = pyo.ConcreteModel()
        m.conditions = pyo.Set(initialize=["cruise"])
        m.spar = pyo.Block()
        build_tube_spar(m.spar, m.conditions, TubeSparConfig(num_nodes=5, material=aluminium))
        for j, y in enumerate(np.linspace(-1.0, 0.0, 5)):
            m.spar.node_position[j, 0].fix(0.0); m.spar.node_position[j, 1].fix(y)
            m.spar.node_position[j, 2].fix(0.0)
        m.spar.radius_cp.fix(0.012); m.spar.thickness_cp.fix(0.001); m.spar.max_radius.fix(0.02)
        m.spar.nodal_force.fix(0.0); m.spar.nodal_moment.fix(0.0)
        m.spar.nodal_force["cruise", 0, 2].fix(10.0)
        initialize_tube_spar(m.spar)          # numpy solution: already the answer
        uav_pyomo.solve(m)                    # the same, by IPOPT
    """
    block.config = config
    _declare_inputs(block, conditions, config, node_position=node_position, nodal_force=nodal_force,
                    nodal_moment=nodal_moment, load_factor=load_factor)
    _declare_section_properties(block, config)
    _declare_element_stiffness(block)
    _declare_mass(block, config)
    _declare_element_end_loads(block, conditions)
    if config.weight_relief:
        _declare_weight_relief(block, conditions, config)
    _declare_equilibrium(block, conditions, config)
    _declare_stresses_and_failure(block, conditions, config)


def _declare_inputs(block, conditions, config, *, node_position, nodal_force, nodal_moment, load_factor):
    """Inputs section of :func:`build_tube_spar`: index sets, material Params, input and state Vars."""
    material = config.material
    n, ne = config.num_nodes, config.num_elements
    block.nodes = pyo.RangeSet(0, n - 1, doc="Spar nodes, tip (0) -> root (n - 1)")
    block.elements = pyo.RangeSet(0, ne - 1, doc="Elements; element e joins nodes e and e + 1")
    block.axes = pyo.Set(initialize=AXES, ordered=True, doc="0 = x aft, 1 = y spanwise, 2 = z up")
    block.ends = pyo.Set(initialize=(0, 1), ordered=True, doc="Element ends (0 tip side, 1 root side)")
    block.radius_control_points = pyo.RangeSet(0, config.num_radius_cp - 1)
    block.thickness_control_points = pyo.RangeSet(0, config.num_thickness_cp - 1)

    block.youngs_modulus = pyo.Param(initialize=material.youngs_modulus_Pa, units=u.Pa, mutable=True)
    block.shear_modulus = pyo.Param(initialize=material.shear_modulus_Pa, units=u.Pa, mutable=True)
    block.density = pyo.Param(initialize=material.density_kg_per_m3, units=u.kg / u.m**3, mutable=True)
    block.allowable_stress = pyo.Param(initialize=material.allowable_stress_Pa, units=u.Pa,
                                       mutable=True, doc="Yield stress / safety factor")
    block.mass_multiplier = pyo.Param(initialize=config.mass_multiplier, units=u.dimensionless,
                                      mutable=True)
    block.bending_rotation_floor = pyo.Param(initialize=config.bending_rotation_floor_rad,
                                             units=u.rad, mutable=True)

    declare_var_or_reference(block, "node_position", (block.nodes, block.axes), node_position, u.m,
                             "Jig position of the spar nodes (m), tip -> root", initialize=0.0)
    block.radius_cp = pyo.Var(block.radius_control_points, units=u.m, initialize=0.01,
                              bounds=(0.0, None), doc="Outer-radius control points, tip -> root (m)")
    block.thickness_cp = pyo.Var(block.thickness_control_points, units=u.m, initialize=0.001,
                                 bounds=(0.0, None), doc="Wall-thickness control points, tip -> root (m)")
    block.max_radius = pyo.Var(block.elements, units=u.m, initialize=1.0, bounds=(0.0, None),
                               doc="Largest outer radius that fits the element's station (m)")
    declare_var_or_reference(block, "nodal_force", (conditions, block.nodes, block.axes), nodal_force, u.N,
                             "External nodal force, global axes (N)", initialize=0.0)
    declare_var_or_reference(block, "nodal_moment", (conditions, block.nodes, block.axes), nodal_moment,
                             u.N * u.m, "External nodal moment, global axes (N m)", initialize=0.0)
    if config.weight_relief:
        declare_var_or_reference(block, "load_factor", (conditions,), load_factor, u.dimensionless,
                                 "Load factor n scaling the spar weight", initialize=1.0)

    block.displacement = pyo.Var(conditions, block.nodes, block.axes, units=u.m, initialize=0.0,
                                 doc="Nodal displacement, global axes (m)")
    block.rotation = pyo.Var(conditions, block.nodes, block.axes, units=u.rad, initialize=0.0,
                             doc="Nodal rotation about the global axes (rad)")
    block.root_reaction_force = pyo.Var(conditions, block.axes, units=u.N, initialize=0.0,
                                        doc="Force the clamp exerts on the root node (N)")
    block.root_reaction_moment = pyo.Var(conditions, block.axes, units=u.N * u.m, initialize=0.0,
                                         doc="Moment the clamp exerts on the root node (N m)")


def _element_delta(b, e, k):
    """Component k of the vector from node e to node e + 1 (m)."""
    return b.node_position[e + 1, k] - b.node_position[e, k]


def _declare_section_properties(block, config):
    """Section-property section of :func:`build_tube_spar`: sizing, tube section, element axes.

    Shared by all conditions: radius and thickness from their B-splines at the element
    midpoints, area and inertias, element lengths and rotation matrices.
    """
    B_r = bspline_matrix(config.num_radius_cp, config.num_nodes, sampling="element_midpoints")
    B_t = bspline_matrix(config.num_thickness_cp, config.num_nodes, sampling="element_midpoints")
    block.radius = pyo.Expression(block.elements, rule=lambda b, e: sum(
        float(B_r[e, p]) * b.radius_cp[p] for p in b.radius_control_points if B_r[e, p] != 0.0),
        doc="Outer radius per element (m)")
    block.thickness = pyo.Expression(block.elements, rule=lambda b, e: sum(
        float(B_t[e, p]) * b.thickness_cp[p] for p in b.thickness_control_points if B_t[e, p] != 0.0),
        doc="Wall thickness per element (m)")
    block.area = pyo.Expression(block.elements, rule=lambda b, e: math.pi * (
        b.radius[e]**2 - (b.radius[e] - b.thickness[e])**2), doc="Cross-section area (m^2)")
    block.bending_inertia = pyo.Expression(block.elements, rule=lambda b, e: math.pi / 4.0 * (
        b.radius[e]**4 - (b.radius[e] - b.thickness[e])**4), doc="Iy = Iz (m^4)")
    block.polar_inertia = pyo.Expression(block.elements, rule=lambda b, e: 2.0 * b.bending_inertia[e],
                                         doc="Torsion constant J = 2 I (m^4)")

    block.element_length = pyo.Expression(block.elements, rule=lambda b, e: pyo.sqrt(
        sum(_element_delta(b, e, k)**2 for k in AXES)), doc="Element length (m)")

    def frame_rule(b, e, a, k):
        # Row a of R: e_x, e_y = unit(e_x x [1,0,0]) = (0, dz, -dy)/sqrt(dy^2+dz^2), e_z = e_x x e_y
        d = [_element_delta(b, e, i) for i in AXES]
        if a == 0:
            return d[k] / b.element_length[e]
        e_y = np.array([0.0, d[2] / pyo.sqrt(d[1]**2 + d[2]**2), -d[1] / pyo.sqrt(d[1]**2 + d[2]**2)],
                       dtype=object)
        if a == 1:
            return e_y[k]
        e_x = np.array([d[i] / b.element_length[e] for i in AXES], dtype=object)
        return cross(e_x, e_y)[k]

    block.frame = pyo.Expression(block.elements, block.axes, block.axes, rule=frame_rule,
                                 doc="Element rotation matrix R[e, local axis, global axis]")


def _declare_element_stiffness(block):
    """Element-stiffness section of :func:`build_tube_spar`: EA/L, GJ/L and EI/L^3 per element."""
    block.axial_stiffness = pyo.Expression(block.elements, rule=lambda b, e: (
        b.youngs_modulus * b.area[e] / b.element_length[e]), doc="EA / L (N/m)")
    block.torsional_stiffness = pyo.Expression(block.elements, rule=lambda b, e: (
        b.shear_modulus * b.polar_inertia[e] / b.element_length[e] / u.rad), doc="GJ / L (N m/rad)")
    block.bending_stiffness = pyo.Expression(block.elements, rule=lambda b, e: (
        b.youngs_modulus * b.bending_inertia[e] / b.element_length[e]**3), doc="EI / L^3 (N/m)")


def _declare_mass(block, config):
    """Mass section of :func:`build_tube_spar`: element masses, spar mass and centre of gravity."""
    block.element_mass = pyo.Expression(block.elements, rule=lambda b, e: (
        b.mass_multiplier * b.density * b.area[e] * b.element_length[e]), doc="Element mass (kg)")
    mirror = 2.0 if config.mirror_symmetric else 1.0
    block.spar_mass = pyo.Expression(expr=mirror * sum(block.element_mass[e] for e in block.elements),
                                     doc="Spar mass of the whole surface (kg)")

    def cg_rule(b, k):
        if config.mirror_symmetric and k == 1:
            return 0.0 * u.m
        return sum(b.element_mass[e] * 0.5 * (b.node_position[e, k] + b.node_position[e + 1, k])
                   for e in b.elements) / sum(b.element_mass[e] for e in b.elements)

    block.spar_cg = pyo.Expression(block.axes, rule=cg_rule, doc="Spar centre of gravity (m)")


def _declare_element_end_loads(block, conditions):
    """Element-stiffness section of :func:`build_tube_spar` per condition: ``f_loc = K_loc q_loc``.

    Element end displacements and rotations in local axes, and the end forces and moments of the
    local 12 x 12 stiffness written out term by term.
    """
    def local_rule(var_name):
        def rule(b, c, e, end, a):
            var = getattr(b, var_name)
            return sum(b.frame[e, a, k] * var[c, e + end, k] for k in AXES)
        return rule

    block.local_displacement = pyo.Expression(conditions, block.elements, block.ends, block.axes,
                                              rule=local_rule("displacement"),
                                              doc="Element end displacement, local axes (m)")
    block.local_rotation = pyo.Expression(conditions, block.elements, block.ends, block.axes,
                                          rule=local_rule("rotation"),
                                          doc="Element end rotation, local axes (rad)")

    def local_force_rule(b, c, e, end, a):
        q, th = b.local_displacement, b.local_rotation
        sign = 1.0 if end == 0 else -1.0
        L = b.element_length[e]
        if a == 0:
            return sign * b.axial_stiffness[e] * (q[c, e, 0, 0] - q[c, e, 1, 0])
        if a == 1:   # shear in y, with (v, theta_z) bending
            return sign * b.bending_stiffness[e] * (
                12.0 * (q[c, e, 0, 1] - q[c, e, 1, 1])
                + 6.0 * L * (th[c, e, 0, 2] + th[c, e, 1, 2]) / u.rad)
        return sign * b.bending_stiffness[e] * (   # shear in z, with (w, theta_y) bending
            12.0 * (q[c, e, 0, 2] - q[c, e, 1, 2])
            - 6.0 * L * (th[c, e, 0, 1] + th[c, e, 1, 1]) / u.rad)

    def local_moment_rule(b, c, e, end, a):
        q, th = b.local_displacement, b.local_rotation
        L = b.element_length[e]
        near, far = (0, 1) if end == 0 else (1, 0)
        if a == 0:
            sign = 1.0 if end == 0 else -1.0
            return sign * b.torsional_stiffness[e] * (th[c, e, 0, 0] - th[c, e, 1, 0])
        if a == 1:   # (w, theta_y)
            return b.bending_stiffness[e] * L * (
                -6.0 * (q[c, e, 0, 2] - q[c, e, 1, 2])
                + L * (4.0 * th[c, e, near, 1] + 2.0 * th[c, e, far, 1]) / u.rad)
        return b.bending_stiffness[e] * L * (   # (v, theta_z)
            6.0 * (q[c, e, 0, 1] - q[c, e, 1, 1])
            + L * (4.0 * th[c, e, near, 2] + 2.0 * th[c, e, far, 2]) / u.rad)

    block.local_end_force = pyo.Expression(conditions, block.elements, block.ends, block.axes,
                                           rule=local_force_rule,
                                           doc="Element end force K_loc q, local axes (N)")
    block.local_end_moment = pyo.Expression(conditions, block.elements, block.ends, block.axes,
                                            rule=local_moment_rule,
                                            doc="Element end moment K_loc q, local axes (N m)")


def _declare_weight_relief(block, conditions, config):
    """Equilibrium section of :func:`build_tube_spar`: work-equivalent nodal loads of the spar weight."""
    ne = config.num_elements
    block.weight_per_length = pyo.Expression(block.elements, rule=lambda b, e: (
        config.gravity_m_s2 * u.m / u.s**2 * b.mass_multiplier * b.density * b.area[e]),
        doc="Spar weight per unit length (N/m)")

    def weight_force_rule(b, c, j, k):
        if k != 2:
            return 0.0 * u.N
        adjacent = [e for e in (j - 1, j) if 0 <= e < ne]
        return -sum(0.5 * b.load_factor[c] * b.weight_per_length[e] * b.element_length[e]
                    for e in adjacent)

    def weight_moment_rule(b, c, j, k):
        # (L^2/12) e_x x (-w z_hat) = -(w L / 12) (d_y, -d_x, 0), + at the element's node 0
        if k == 2:
            return 0.0 * u.N * u.m
        component = {0: 1, 1: 0}[k]
        flip = 1.0 if k == 0 else -1.0
        total = 0.0 * u.N * u.m
        for e, side in ((j, 1.0), (j - 1, -1.0)):
            if 0 <= e < ne:
                total += (-side * flip / 12.0 * b.load_factor[c] * b.weight_per_length[e]
                          * b.element_length[e] * _element_delta(b, e, component))
        return total

    block.weight_force = pyo.Expression(conditions, block.nodes, block.axes, rule=weight_force_rule,
                                        doc="Nodal force from the spar weight (N)")
    block.weight_moment = pyo.Expression(conditions, block.nodes, block.axes,
                                         rule=weight_moment_rule,
                                         doc="Nodal moment from the spar weight (N m)")


def _declare_equilibrium(block, conditions, config):
    """Equilibrium section of :func:`build_tube_spar`: nodal balance ``K u = F`` and the root clamp."""
    ne, root = config.num_elements, config.num_nodes - 1

    def internal(b, c, j, k, component):
        local = b.local_end_force if component == "force" else b.local_end_moment
        return sum(b.frame[e, a, k] * local[c, e, j - e, a]
                   for e in (j - 1, j) if 0 <= e < ne for a in AXES)

    def force_balance_rule(b, c, j, k):
        applied = b.nodal_force[c, j, k]
        if config.weight_relief:
            applied = applied + b.weight_force[c, j, k]
        if j == root:
            applied = applied + b.root_reaction_force[c, k]
        return internal(b, c, j, k, "force") == applied

    def moment_balance_rule(b, c, j, k):
        applied = b.nodal_moment[c, j, k]
        if config.weight_relief:
            applied = applied + b.weight_moment[c, j, k]
        if j == root:
            applied = applied + b.root_reaction_moment[c, k]
        return internal(b, c, j, k, "moment") == applied

    block.nodal_force_equilibrium = pyo.Constraint(
        conditions, block.nodes, block.axes, rule=force_balance_rule,
        doc="Element end forces at each node balance the applied (and, at the root, reaction) force")
    block.nodal_moment_equilibrium = pyo.Constraint(
        conditions, block.nodes, block.axes, rule=moment_balance_rule,
        doc="Element end moments at each node balance the applied (and, at the root, reaction) moment")
    block.root_clamped_displacement = pyo.Constraint(
        conditions, block.axes, rule=lambda b, c, k: b.displacement[c, root, k] == 0.0,
        doc="The root node does not move")
    block.root_clamped_rotation = pyo.Constraint(
        conditions, block.axes, rule=lambda b, c, k: b.rotation[c, root, k] == 0.0,
        doc="The root node does not rotate")


def _declare_stresses_and_failure(block, conditions, config):
    """Stress and failure section of :func:`build_tube_spar`: von Mises stresses, limits, sizing."""
    block.axial_stress = pyo.Expression(conditions, block.elements, rule=lambda b, c, e: (
        b.youngs_modulus * (b.local_displacement[c, e, 1, 0] - b.local_displacement[c, e, 0, 0])
        / b.element_length[e]), doc="E du_x / L (Pa)")
    block.bending_stress = pyo.Expression(conditions, block.elements, rule=lambda b, c, e: (
        b.youngs_modulus * b.radius[e] / b.element_length[e] / u.rad * pyo.sqrt(
            (b.local_rotation[c, e, 1, 1] - b.local_rotation[c, e, 0, 1])**2
            + (b.local_rotation[c, e, 1, 2] - b.local_rotation[c, e, 0, 2])**2
            + b.bending_rotation_floor**2)), doc="E r / L |dtheta_yz| (Pa)")
    block.shear_stress = pyo.Expression(conditions, block.elements, rule=lambda b, c, e: (
        b.shear_modulus * b.radius[e] / b.element_length[e] / u.rad
        * (b.local_rotation[c, e, 1, 0] - b.local_rotation[c, e, 0, 0])), doc="G r dtheta_x / L (Pa)")
    block.normal_stress = pyo.Expression(conditions, block.elements, block.ends, rule=lambda b, c, e, end: (
        (1.0 if end == 0 else -1.0) * b.axial_stress[c, e] + b.bending_stress[c, e]),
        doc="Axial plus bending stress at the element end (Pa)")
    block.von_mises_stress = pyo.Expression(
        conditions, block.elements, block.ends,
        rule=lambda b, c, e, end: pyo.sqrt(b.normal_stress[c, e, end]**2 + 3.0 * b.shear_stress[c, e]**2),
        doc="von Mises stress at the element end (Pa)")
    block.failure_ks = pyo.Expression(conditions, rule=lambda b, c: pyo.log(sum(
        pyo.exp(config.ks_rho * (b.von_mises_stress[c, e, end] / b.allowable_stress - 1.0))
        for e in b.elements for end in b.ends)) / config.ks_rho,
        doc="KS aggregate of sigma_vm / sigma_allow - 1 (<= 0 is safe)")

    if config.failure == "element":
        block.stress_within_allowable = pyo.Constraint(
            conditions, block.elements, block.ends, rule=lambda b, c, e, end: (
                (b.normal_stress[c, e, end]**2 + 3.0 * b.shear_stress[c, e]**2)
                / b.allowable_stress**2 <= 1.0),
            doc="von Mises stress squared over allowable squared at most 1 at each element end")
    else:
        block.ks_failure_within_limit = pyo.Constraint(
            conditions, rule=lambda b, c: b.failure_ks[c] <= 0.0,
            doc="KS-aggregated failure of all element ends at most 0")
    block.thickness_within_radius = pyo.Constraint(
        block.elements, rule=lambda b, e: b.thickness[e] <= b.radius[e],
        doc="Wall thickness does not exceed the outer radius")
    block.radius_within_max = pyo.Constraint(
        block.elements, rule=lambda b, e: b.radius[e] <= b.max_radius[e],
        doc="Outer radius fits inside the allowed radius at the element")


def spar_arrays(block: pyo.Block):
    """Current node positions[n, 3], element radius[ne] and thickness[ne] of a built block."""
    n, ne = block.config.num_nodes, block.config.num_elements
    nodes = np.array([[pyo.value(block.node_position[j, k]) for k in AXES] for j in range(n)])
    radius = np.array([pyo.value(block.radius[e]) for e in range(ne)])
    thickness = np.array([pyo.value(block.thickness[e]) for e in range(ne)])
    return nodes, radius, thickness


@dataclass(frozen=True)
class SparResults:
    """Numbers of a tube-spar block at one flight condition (see :func:`spar_results`).

    Node arrays run tip (row 0) -> root (row n - 1), columns x, y, z (global axes); element
    arrays run tip -> root (element e joins nodes e and e + 1).

    Attributes
    ----------
    node_position_m : ndarray, shape (n, 3)
        Jig position of the spar nodes (m).
    displacement_m : ndarray, shape (n, 3)
        Nodal displacement (m); row 0 is the tip's.
    rotation_rad : ndarray, shape (n, 3)
        Nodal rotation about the global axes (rad).
    nodal_force_N : ndarray, shape (n, 3)
        External nodal force, the block's ``nodal_force`` input (N); weight relief not included.
    nodal_moment_N_m : ndarray, shape (n, 3)
        External nodal moment, the block's ``nodal_moment`` input (N m).
    root_reaction_force_N : ndarray, shape (3,)
        Force the clamp exerts on the root node (N).
    root_reaction_moment_N_m : ndarray, shape (3,)
        Moment the clamp exerts on the root node (N m).
    radius_m, thickness_m : ndarray, shape (n - 1,)
        Element outer radius and wall thickness (m).
    von_mises_Pa : ndarray, shape (n - 1, 2)
        von Mises stress at the tip-side (column 0) and root-side (column 1) end of each
        element (Pa).
    allowable_stress_Pa : float
        Yield stress over the safety factor (Pa).
    failure_ks : float
        KS aggregate of ``sigma_vm / sigma_allow - 1`` over the element ends (<= 0 is safe),
        whichever failure constraint the block carries.
    spar_mass_kg : float
        Spar mass (kg), both halves when the spar is mirror-symmetric.
    """

    node_position_m: np.ndarray
    displacement_m: np.ndarray
    rotation_rad: np.ndarray
    nodal_force_N: np.ndarray
    nodal_moment_N_m: np.ndarray
    root_reaction_force_N: np.ndarray
    root_reaction_moment_N_m: np.ndarray
    radius_m: np.ndarray
    thickness_m: np.ndarray
    von_mises_Pa: np.ndarray
    allowable_stress_Pa: float
    failure_ks: float
    spar_mass_kg: float


def spar_results(block: pyo.Block, condition) -> SparResults:
    """Displacements, loads, sizes and stresses of a built tube-spar block at its current values.

    Parameters
    ----------
    block : pyomo Block
        A block populated by :func:`build_tube_spar` (solved, or initialised by
        :func:`initialize_tube_spar`).
    condition : hashable
        One of the block's flight conditions.

    Returns
    -------
    SparResults
        numpy arrays in SI units (in the field names), tip -> root.

    Examples
    --------
    On the cantilever of :func:`build_tube_spar`'s example, the tip deflection (P L^3 / (3 E I))
    and the largest stress::

        results = spar_results(m.spar, "cruise")
        results.displacement_m[0, 2], results.von_mises_Pa.max()
    """
    nodes, radius, thickness = spar_arrays(block)
    n, ne = block.config.num_nodes, block.config.num_elements

    def by_node(component):
        return np.array([[pyo.value(component[condition, j, k]) for k in AXES] for j in range(n)])

    return SparResults(
        node_position_m=nodes, displacement_m=by_node(block.displacement),
        rotation_rad=by_node(block.rotation), nodal_force_N=by_node(block.nodal_force),
        nodal_moment_N_m=by_node(block.nodal_moment),
        root_reaction_force_N=np.array([pyo.value(block.root_reaction_force[condition, k])
                                        for k in AXES]),
        root_reaction_moment_N_m=np.array([pyo.value(block.root_reaction_moment[condition, k])
                                           for k in AXES]),
        radius_m=radius, thickness_m=thickness,
        von_mises_Pa=np.array([[pyo.value(block.von_mises_stress[condition, e, end])
                                for end in (0, 1)] for e in range(ne)]),
        allowable_stress_Pa=float(pyo.value(block.allowable_stress)),
        failure_ks=float(pyo.value(block.failure_ks[condition])),
        spar_mass_kg=float(pyo.value(block.spar_mass)))


def initialize_tube_spar(block: pyo.Block) -> None:
    """Solve K u = F with numpy for the current inputs and set outputs and the scaling suffix.

    Uses the block's current Param values (material constants may be changed after build).

    Scaling from physics: forces by the total applied force F_ref, moments by F_ref L_spar,
    displacements by F_ref L^3 / (3 E I_root), rotations by F_ref L^2 / (2 E I_root), radius and
    thickness (and the sizing constraints) by their current values. Inputs keep their values.
    """
    config: TubeSparConfig = block.config
    material = replace(config.material, youngs_modulus_Pa=pyo.value(block.youngs_modulus),
                       shear_modulus_Pa=pyo.value(block.shear_modulus),
                       density_kg_per_m3=pyo.value(block.density))
    n = config.num_nodes
    nodes, radius, thickness = spar_arrays(block)
    area, inertia, _ = tube_section_properties(radius, thickness)
    conditions = list(dict.fromkeys(index[0] for index in block.displacement))
    span = float(np.sum(element_frames(nodes)[0]))
    force_ref = 0.0
    for c in conditions:
        forces = np.array([[pyo.value(block.nodal_force[c, j, k]) for k in AXES] for j in range(n)])
        moments = np.array([[pyo.value(block.nodal_moment[c, j, k]) for k in AXES] for j in range(n)])
        if config.weight_relief:
            weight = (config.gravity_m_s2 * pyo.value(block.mass_multiplier)
                      * material.density_kg_per_m3 * area)
            extra_f, extra_m = weight_relief_loads(nodes, weight, pyo.value(block.load_factor[c]))
            forces, moments = forces + extra_f, moments + extra_m
        force_ref = max(force_ref, float(np.abs(forces).sum()))
        disp, rot, reaction_f, reaction_m = solve_clamped_spar(
            nodes, radius, thickness, material, forces, moments)
        for j in range(n):
            for k in AXES:
                block.displacement[c, j, k].set_value(float(disp[j, k]))
                block.rotation[c, j, k].set_value(float(rot[j, k]))
        for k in AXES:
            block.root_reaction_force[c, k].set_value(float(reaction_f[k]))
            block.root_reaction_moment[c, k].set_value(float(reaction_m[k]))

    force_ref = force_ref if force_ref > 0.0 else 1.0
    stiffness = material.youngs_modulus_Pa * float(inertia[-1])
    displacement_ref = force_ref * span**3 / (3.0 * stiffness)
    rotation_ref = force_ref * span**2 / (2.0 * stiffness)
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    sf = block.scaling_factor
    for var, ref in ((block.displacement, displacement_ref), (block.rotation, rotation_ref),
                     (block.root_reaction_force, force_ref),
                     (block.root_reaction_moment, force_ref * span)):
        for data in var.values():
            sf[data] = 1.0 / ref
    radius_ref = float(np.max(radius)) if np.max(radius) > 0.0 else 1.0
    thickness_ref = float(np.max(thickness)) if np.max(thickness) > 0.0 else 1.0
    for var, ref in ((block.nodal_force, force_ref), (block.nodal_moment, force_ref * span),
                     (block.radius_cp, radius_ref), (block.thickness_cp, thickness_ref),
                     (block.max_radius, radius_ref)):
        for data in var.values():
            sf[data] = 1.0 / ref
    for con, ref in ((block.nodal_force_equilibrium, force_ref),
                     (block.thickness_within_radius, radius_ref), (block.radius_within_max, radius_ref),
                     (block.nodal_moment_equilibrium, force_ref * span),
                     (block.root_clamped_displacement, displacement_ref),
                     (block.root_clamped_rotation, rotation_ref)):
        for data in con.values():
            sf[data] = 1.0 / ref
