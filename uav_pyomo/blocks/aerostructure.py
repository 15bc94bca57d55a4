"""Coupled aerostructure of a wing with a tube spar (and an optional rigid tail) as one Pyomo block.

:func:`build_aerostructure` assembles the discipline blocks for a set of flight conditions and the
equality constraints that couple them; there is no fixed-point iteration in the model (the
coupling variables are NLP variables). :func:`initialize_aerostructure` computes a starting point
block by block with numpy, repeated a few Gauss-Seidel passes (only an initial guess).

Sub-blocks
----------
``wing``      lifting-surface geometry (:func:`~uav_pyomo.blocks.geometry.build_lifting_surface`)
``tail``      optional rigid lifting surface (geometry only, no spar)
``spar``      tube-spar FEM of the wing (:func:`~uav_pyomo.blocks.structures.build_tube_spar`)
``transfer``  load and displacement transfer (:func:`~uav_pyomo.blocks.transfer.build_transfer`),
              sharing the spar's displacement, rotation, nodal force and nodal moment Vars
``vlm``       vortex lattice over the wing (and tail) (:func:`~uav_pyomo.blocks.vlm.build_vlm`)

Coupling (DESIGN.md section 4, "two modes")
-------------------------------------------
``nonlinear`` (exact OpenAeroStruct, one condition): the VLM sees the deformed mesh
``transfer.deformed_mesh_node``, wake along the freestream; load-transfer moment arms on the
deformed geometry.

``linear`` (default for several conditions): the VLM works on the jig mesh ``wing.mesh`` with a
body-fixed wake, so its influence coefficients are shared by all conditions; every wing panel of
strip j (between stations j and j + 1) turns by the mean of the two spar nodal rotations,
``panel_rotation[c, i, j, :] = (theta_c,j + theta_c,j+1) / 2`` (the transfer moves the mesh nodes
of station j with theta_j), entering through rotated normals and bound vectors; the load-transfer
moment arms are on the jig. Translations of the panels are neglected (first order they do not
change the normals).

Link constraints: ``jig_mesh_link`` (transfer jig mesh = wing mesh), ``spar_node_link`` (spar
nodes = the wing's spar line), ``panel_force_link`` (the transfer carries the wing's VLM panel
forces), ``t_over_c_link`` (the VLM's t/c of each surface = its geometry's) and, with
``spar_within_airfoil``, ``spar_radius_limit_link`` (the spar's radius limit of element e is half
the airfoil thickness at its outboard station, ``wing.max_spar_radius[e]``).

Inputs the caller fixes or links
--------------------------------
Per condition c: ``vlm.alpha[c]`` (rad), ``vlm.airspeed[c]`` (m/s), ``vlm.density[c]``
(kg/m^3), ``vlm.reynolds_per_length[c]`` (1/m), ``vlm.mach[c]``; ``load_factor[c]`` (the spar's
weight relief uses it; the caller's lift requirement ``L = n W`` too); ``tail_incidence[c]``
(rad, nose up, only with a tail: the trim control, usually free). Once: ``vlm.moment_reference[k]``
(m, the CG), ``vlm.cd0``; the wing's (and tail's) geometry Vars ``span``, ``root_chord``,
``taper``, ``sweep``, ``dihedral``, ``twist_cp[p]``, ``t_over_c``, ``spar_position``,
``x_offset``, ``z_offset``; the spar's ``radius_cp[p]`` and ``thickness_cp[p]`` (m) and, without
``spar_within_airfoil``, ``spar.max_radius[e]`` (m).

Outputs
-------
``vlm.lift[c]``, ``vlm.drag[c]`` (N), ``vlm.pitching_moment[c]`` (N m) and the coefficients
``vlm.CL``, ``vlm.CD``, ``vlm.CM``; ``spar.spar_mass`` (kg), ``spar.spar_cg[k]`` (m),
``spar.displacement[c, j, k]`` (m), ``spar.rotation[c, j, k]`` (rad),
``spar.von_mises_stress[c, e, end]`` (Pa) with the failure constraints of the spar block;
``transfer.deformed_mesh_node[c, i, j, k]`` (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import FLAG, Choice, DomainError, check_domains, ranged
from uav_pyomo.blocks.geometry import (LiftingSurfaceConfig, MeshSurfaceConfig, build_lifting_surface,
                                      initialize_lifting_surface, surface_extent)
from uav_pyomo.blocks.structures import TubeSparConfig, build_tube_spar, initialize_tube_spar
from uav_pyomo.blocks.transfer import MOMENT_ARM_POINTS, TransferConfig, build_transfer, initialize_transfer
from uav_pyomo.blocks.vlm import (LAMINAR_FRACTION_DOMAIN, MAX_THICKNESS_POSITION_DOMAIN, S_REF_TYPES,
                                 WAKE_ANGLE_DOMAIN, WAKE_MODES, VLMConfig, VLMSurface, build_vlm, initialize_vlm)

u = pyo.units
COUPLING_MODES = ("nonlinear", "linear")


@dataclass(frozen=True, eq=False)
class AerostructureConfig:
    """Options of the coupled aerostructure.

    Attributes
    ----------
    wing : LiftingSurfaceConfig or MeshSurfaceConfig
        Wing geometry: parametric trapezoid (mesh size, twist control points) or a given mesh
        (e.g. :func:`~uav_pyomo.blocks.geometry.planform_mesh`) with twist control points.
    spar : TubeSparConfig
        The wing's tube spar; ``spar.num_nodes`` must equal the wing's half-span stations
        ``wing.ny``. Its ``weight_relief`` option adds the spar weight times ``load_factor``.
    tail : LiftingSurfaceConfig or None
        Optional rigid tail (no spar), turned per condition by ``tail_incidence``.
    coupling : str or None
        'nonlinear' (VLM on the deformed mesh; one condition) or 'linear' (jig-mesh VLM, rotated
        normals and bound vectors); None: 'nonlinear' for one condition, 'linear' for several.
    wake : str or None
        VLM wake, 'freestream' or 'body_fixed'; None: 'freestream' in nonlinear mode,
        'body_fixed' in linear mode (the shared influence matrix).
    wake_angle : float
        Angle (rad) of a body-fixed wake above the body x axis, in [-0.5, 0.5].
    with_viscous : bool
        Strip viscous drag (OpenAeroStruct) in the VLM block.
    k_lam : float
        Laminar chord fraction of the skin friction, in [0, 1).
    c_max_t : float
        Chordwise position of the maximum thickness, in (0, 1).
    s_ref_type : str
        'wetted' (OpenAeroStruct) or 'projected' reference area.
    moment_arm_points : str
        Load-transfer arms from the panel's mid-strip point ('panel', OpenAeroStruct) or from its
        station's quarter-chord point ('station', exactly conservative on the mesh).
    spar_within_airfoil : bool
        Link the spar's radius limit to the airfoil thickness (False: the caller fixes
        ``spar.max_radius``, e.g. to a large value as OpenAeroStruct's problems have no limit).
    """

    wing: LiftingSurfaceConfig | MeshSurfaceConfig
    spar: TubeSparConfig
    tail: LiftingSurfaceConfig | None = None
    coupling: str | None = ranged(None, domain=Choice(COUPLING_MODES))
    wake: str | None = ranged(None, domain=Choice(WAKE_MODES))
    wake_angle: float = ranged(0.0, domain=WAKE_ANGLE_DOMAIN)
    with_viscous: bool = ranged(True, domain=FLAG)
    k_lam: float = ranged(0.05, domain=LAMINAR_FRACTION_DOMAIN)
    c_max_t: float = ranged(0.30, domain=MAX_THICKNESS_POSITION_DOMAIN)
    s_ref_type: str = ranged("wetted", domain=Choice(S_REF_TYPES))
    moment_arm_points: str = ranged("panel", domain=Choice(MOMENT_ARM_POINTS))
    spar_within_airfoil: bool = ranged(True, domain=FLAG)

    def __post_init__(self):
        if not isinstance(self.wing, (LiftingSurfaceConfig, MeshSurfaceConfig)):
            raise DomainError("wing", self.wing, "must be a LiftingSurfaceConfig or a MeshSurfaceConfig")
        if not isinstance(self.spar, TubeSparConfig):
            raise DomainError("spar", self.spar, "must be a TubeSparConfig")
        if self.spar.num_nodes != self.wing.ny:
            raise DomainError("spar.num_nodes", self.spar.num_nodes,
                              f"must equal the wing's half-span stations (num_y + 1) / 2 = {self.wing.ny}")
        if self.tail is not None and not isinstance(self.tail, LiftingSurfaceConfig):
            raise DomainError("tail", self.tail, "must be None or a LiftingSurfaceConfig")
        check_domains(self)

    def coupling_mode(self, n_conditions: int) -> str:
        """The coupling used for ``n_conditions`` flight conditions."""
        if self.coupling is not None:
            return self.coupling
        return "nonlinear" if n_conditions == 1 else "linear"

    def wake_mode(self, n_conditions: int) -> str:
        """The VLM wake used for ``n_conditions`` flight conditions."""
        if self.wake is not None:
            return self.wake
        return "freestream" if self.coupling_mode(n_conditions) == "nonlinear" else "body_fixed"

    def vlm_config(self, surfaces, n_conditions: int = 1) -> VLMConfig:
        """The VLM block's configuration for the given surfaces (empty: validation only)."""
        return VLMConfig(surfaces=tuple(surfaces) or (VLMSurface("wing", self.wing.num_x, self.wing.num_y),),
                         wake=self.wake_mode(n_conditions), with_viscous=self.with_viscous, k_lam=self.k_lam,
                         c_max_t=self.c_max_t, s_ref_type=self.s_ref_type, wake_angle=self.wake_angle)


def build_aerostructure(block, conditions, config: AerostructureConfig):
    """Populate ``block`` with the coupled wing aerostructure at every flight condition.

    See the module docstring for the sub-blocks, the coupling modes, the link constraints, the
    inputs to fix or link and the outputs. Declares ``conditions`` (Set), ``load_factor[c]``
    (dimensionless input) and, with a tail, ``tail_incidence[c]`` (rad). Returns ``block``.
    """
    block.conditions = pyo.Set(initialize=list(conditions), ordered=True, doc="flight conditions")
    n_conditions = len(block.conditions)
    mode = config.coupling_mode(n_conditions)
    if mode == "nonlinear" and n_conditions != 1:
        raise ValueError(f"coupling = 'nonlinear' needs exactly one condition (one deformed-mesh VLM), got "
                         f"{n_conditions}: use coupling = 'linear' for several")
    block.config = config
    block.coupling = mode
    nx, ny = config.wing.num_x, config.wing.ny

    block.load_factor = pyo.Var(block.conditions, units=u.dimensionless, initialize=1.0,
                                doc="load factor n (weight relief; the caller's lift requirement)")
    block.wing = pyo.Block()
    build_lifting_surface(block.wing, config.wing)
    block.spar = pyo.Block()
    build_tube_spar(block.spar, block.conditions, config.spar,
                    load_factor=block.load_factor if config.spar.weight_relief else None)
    s = block.spar
    block.transfer = pyo.Block()
    build_transfer(block.transfer, block.conditions,
                   TransferConfig(num_chordwise_nodes=nx, num_spanwise_nodes=ny,
                                  moment_arms="deformed" if mode == "nonlinear" else "jig",
                                  moment_arm_points=config.moment_arm_points),
                   spar_node=s.node_position, spar_displacement=s.displacement, spar_rotation=s.rotation,
                   nodal_force=s.nodal_force, nodal_moment=s.nodal_moment)
    t = block.transfer

    if mode == "nonlinear":
        only = next(iter(block.conditions))
        block.deformed_mesh = pyo.Reference(t.deformed_mesh_node[only, :, :, :])
        wing_surface = VLMSurface("wing", nx, config.wing.num_y, mesh=block.deformed_mesh)
    else:
        block.wing_panel_rotation = pyo.Expression(
            block.conditions, t.chordwise_panels, t.strips, t.axes,
            rule=lambda b, c, i, j, k: 0.5 * (b.spar.rotation[c, j, k] + b.spar.rotation[c, j + 1, k]),
            doc="small rotation of each wing panel: mean of its strip's two spar nodal rotations (rad)")
        wing_surface = VLMSurface("wing", nx, config.wing.num_y, mesh=block.wing.mesh,
                                  panel_rotation=block.wing_panel_rotation)
    surfaces = [wing_surface]
    if config.tail is not None:
        block.tail = pyo.Block()
        build_lifting_surface(block.tail, config.tail)
        block.tail_incidence = pyo.Var(block.conditions, units=u.rad, initialize=0.0,
                                       doc="tail incidence (trim setting), nose up positive")
        surfaces.append(VLMSurface("tail", config.tail.num_x, config.tail.num_y, mesh=block.tail.mesh,
                                   incidence=block.tail_incidence))
    block.vlm = pyo.Block()
    build_vlm(block.vlm, block.conditions, config.vlm_config(surfaces, n_conditions))

    block.jig_mesh_link = pyo.Constraint(
        t.chordwise_nodes, t.spanwise_nodes, t.axes,
        rule=lambda b, i, j, k: b.transfer.mesh_node[i, j, k] == b.wing.mesh[i, j, k],
        doc="the transfer's jig mesh is the wing geometry's mesh")
    block.spar_node_link = pyo.Constraint(
        s.nodes, s.axes, rule=lambda b, j, k: b.spar.node_position[j, k] == b.wing.spar_node[j, k],
        doc="the spar nodes lie on the wing's spar line")
    block.panel_force_link = pyo.Constraint(
        block.conditions * t.chordwise_panels * t.strips * t.axes,
        rule=lambda b, *i: b.transfer.panel_force[i] == b.vlm.surface["wing"].panel_force[i],
        doc="the transfer carries the wing's VLM panel forces")
    geometries = {"wing": block.wing} | ({"tail": block.tail} if config.tail is not None else {})
    block.t_over_c_link = pyo.Constraint(
        list(geometries), rule=lambda b, name: b.vlm.surface[name].t_over_c == geometries[name].t_over_c,
        doc="the viscous drag uses each surface's geometric thickness-to-chord ratio")
    if config.spar_within_airfoil:
        block.spar_radius_limit_link = pyo.Constraint(
            s.elements, rule=lambda b, e: b.spar.max_radius[e] == b.wing.max_spar_radius[e],
            doc="the spar radius limit of each element is half the airfoil thickness at its outboard station")
    return block


def initialize_aerostructure(block, passes: int = 4, lift_target=None):
    """Starting point by numpy, block by block, with ``passes`` Gauss-Seidel passes; scaling.

    Each pass: transfer (displacements to the mesh), VLM (loads), transfer (loads to the spar),
    spar (displacements). ``lift_target``: None (alpha as given) or a dict condition -> lift (N)
    the VLM should give, e.g. ``n W``: after each pass alpha is scaled by target / lift (lift is
    nearly linear in alpha at these angles). Only an initial guess: the NLP holds the coupling.
    Needs values of every input listed in the module docstring. Fixed/free status is unchanged.
    """
    if not isinstance(passes, int) or passes < 1:
        raise ValueError(f"passes = {passes!r}: must be an integer >= 1")
    w, s, t, v = block.wing, block.spar, block.transfer, block.vlm
    initialize_lifting_surface(w)
    if block.config.tail is not None:
        initialize_lifting_surface(block.tail)
    for index, var in t.mesh_node.items():
        var.set_value(pyo.value(w.mesh[index]))
    for index, var in s.node_position.items():
        var.set_value(pyo.value(w.spar_node[index]))
    if block.config.spar_within_airfoil:
        for e, var in s.max_radius.items():
            var.set_value(pyo.value(w.max_spar_radius[e]))
    for name in block.t_over_c_link:
        v.surface[name].t_over_c.set_value(pyo.value((w if name == "wing" else block.tail).t_over_c))
    wing_forces = v.surface["wing"].panel_force
    for _ in range(passes):
        initialize_transfer(t)
        initialize_vlm(v)
        for index, var in t.panel_force.items():
            var.set_value(pyo.value(wing_forces[index]))
        initialize_transfer(t)
        initialize_tube_spar(s)
        if lift_target is not None:
            for c in block.conditions:
                v.alpha[c].set_value(pyo.value(v.alpha[c]) * lift_target[c] / pyo.value(v.lift[c]))
    initialize_transfer(t)
    initialize_vlm(v)
    for index, var in t.panel_force.items():
        var.set_value(pyo.value(wing_forces[index]))
    initialize_transfer(t)

    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    sf = block.scaling_factor
    extent = 1.0 / surface_extent(w)
    for con in (block.jig_mesh_link, block.spar_node_link):
        for data in con.values():
            sf[data] = extent
    for index, data in block.panel_force_link.items():
        sf[data] = v.scaling_factor[wing_forces[index]]
    if block.config.spar_within_airfoil:
        for e, data in block.spar_radius_limit_link.items():
            sf[data] = 1.0 / pyo.value(w.max_spar_radius[e])
