"""Coupled aerostructure of a wing and an optional tail, each with an optional tube spar, as one Pyomo block.

:func:`build_aerostructure` assembles the discipline blocks for a set of flight conditions and the
equality constraints that couple them; there is no fixed-point iteration in the model (the
coupling variables are NLP variables). :func:`initialize_aerostructure` computes a starting point
block by block with numpy, repeated a few Gauss-Seidel passes (only an initial guess).

Sub-blocks
----------
``wing``      lifting-surface geometry (:func:`~uav_pyomo.blocks.geometry.build_lifting_surface`)
``spar``      tube-spar FEM of the wing (:func:`~uav_pyomo.blocks.structures.build_tube_spar`)
``transfer``  load and displacement transfer (:func:`~uav_pyomo.blocks.transfer.build_transfer`),
              sharing the spar's displacement, rotation, nodal force and nodal moment Vars
``tail``      optional tail geometry; without ``tail_spar`` rigid and massless in the structure
``tail_spar``, ``tail_transfer``  with ``AerostructureConfig.tail_spar``: the tail's tube spar
              (root clamped on the symmetry plane, the boom) and transfer, built by the same
              function as the wing's (:func:`structure_name` gives every structural name)
``vlm``       vortex lattice over the wing (and tail) (:func:`~uav_pyomo.blocks.vlm.build_vlm`)

Coupling (DESIGN.md section 4, "two modes"), the same for every surface with a spar
--------------------------------------------------------------------------------------
``nonlinear`` (exact OpenAeroStruct, one condition): the VLM sees the deformed mesh
``transfer.deformed_mesh_node`` (``deformed_mesh``; the tail's ``tail_deformed_mesh``, turned by
its incidence), wake along the freestream; load-transfer moment arms on the deformed geometry.

``linear`` (default for several conditions): the VLM works on the jig meshes with a body-fixed
wake, so its influence coefficients are shared by all conditions; every panel of strip j (between
stations j and j + 1) of a surface with a spar turns by the mean of the two spar nodal rotations,
``<surface>_panel_rotation[c, i, j, :] = (theta_c,j + theta_c,j+1) / 2`` (the transfer moves the
mesh nodes of station j with theta_j), entering through rotated normals and bound vectors (for
the tail on top of its incidence); the load-transfer moment arms are on the jig. Translations of
the panels are neglected (first order they do not change the normals).

Link constraints, per surface with a spar (the tail's prefixed ``tail_``): ``jig_mesh_link``
(transfer jig mesh = surface mesh), ``spar_node_link`` (spar nodes = the surface's spar line),
``panel_force_link`` (the transfer carries the surface's VLM panel forces) and, with
``spar_within_airfoil``, ``spar_radius_limit_link`` (the spar's radius limit of element e is half
the airfoil thickness at its outboard station, ``<surface>.max_spar_radius[e]``); once:
``t_over_c_link`` (the VLM's t/c of each surface = its geometry's).

Inputs the caller fixes or links
--------------------------------
Per condition c: ``vlm.alpha[c]`` (rad), ``vlm.airspeed[c]`` (m/s), ``vlm.density[c]``
(kg/m^3), ``vlm.reynolds_per_length[c]`` (1/m), ``vlm.mach[c]``; ``load_factor[c]`` (the spars'
weight relief uses it; the caller's lift requirement ``L = n W`` too); ``tail_incidence[c]``
(rad, nose up, only with a tail: the trim control, usually free). Once: ``vlm.moment_reference[k]``
(m, the CG), ``vlm.cd0``; the wing's (and tail's) geometry Vars ``span``, ``root_chord``,
``taper``, ``sweep``, ``dihedral``, ``twist_cp[p]``, ``t_over_c``, ``spar_position``,
``x_offset``, ``z_offset``; each spar's ``radius_cp[p]`` and ``thickness_cp[p]`` (m) and, without
``spar_within_airfoil``, its ``max_radius[e]`` (m).

Outputs
-------
``vlm.lift[c]``, ``vlm.drag[c]`` (N), ``vlm.pitching_moment[c]`` (N m) and the coefficients
``vlm.CL``, ``vlm.CD``, ``vlm.CM``; per spar (``spar``, ``tail_spar``): ``spar_mass`` (kg, both
halves), ``spar_cg[k]`` (m), ``displacement[c, j, k]`` (m), ``rotation[c, j, k]`` (rad),
``von_mises_stress[c, e, end]`` (Pa) with the failure constraints of the spar block;
``transfer.deformed_mesh_node[c, i, j, k]`` (m) (``tail_transfer``'s for the tail).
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
        Optional tail, turned per condition by ``tail_incidence``.
    tail_spar : TubeSparConfig or None
        The tail's tube spar (needs ``tail``; ``num_nodes`` = ``tail.ny``), coupled like the
        wing's (same ``coupling``). None: the tail is rigid and massless in the structure.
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
    tail_spar: TubeSparConfig | None = None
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
        if self.tail_spar is not None:
            if self.tail is None:
                raise DomainError("tail_spar", self.tail_spar, "needs a tail (tail is None)")
            if not isinstance(self.tail_spar, TubeSparConfig):
                raise DomainError("tail_spar", self.tail_spar, "must be None or a TubeSparConfig")
            if self.tail_spar.num_nodes != self.tail.ny:
                raise DomainError("tail_spar.num_nodes", self.tail_spar.num_nodes,
                                  f"must equal the tail's half-span stations (num_y + 1) / 2 = {self.tail.ny}")
        check_domains(self)

    @property
    def spars(self) -> dict:
        """Surface name -> its spar's configuration, for every surface with a spar (wing first)."""
        return {"wing": self.spar} | ({"tail": self.tail_spar} if self.tail_spar is not None else {})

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


def structure_name(surface: str, part: str) -> str:
    """Name on the aerostructure block of a surface's structural component ``part`` ('spar',
    'transfer', 'deformed_mesh', 'jig_mesh_link', 'spar_node_link', 'panel_force_link',
    'spar_radius_limit_link'): the wing's has no prefix, another surface's is prefixed by its
    name (``tail_spar``, ``tail_transfer``, ...)."""
    return part if surface == "wing" else f"{surface}_{part}"


def surface_structures(block) -> list:
    """(surface name, geometry block, spar block, transfer block) of every surface with a spar of a
    built aerostructure block, wing first."""
    return [(name, block.component(name), block.component(structure_name(name, "spar")),
             block.component(structure_name(name, "transfer"))) for name in block.config.spars]


def _build_surface_structure(block, name: str, num_y: int, spar_config: TubeSparConfig, mode: str,
                             incidence=None) -> VLMSurface:
    """Spar, transfer and aeroelastic coupling of surface ``name`` (geometry ``block.<name>``).

    Declares ``structure_name(name, 'spar')`` (:func:`build_tube_spar`, weight relief with
    ``block.load_factor`` if the spar config asks), ``structure_name(name, 'transfer')``
    (:func:`build_transfer`, sharing the spar's displacement, rotation and nodal load Vars) and,
    in nonlinear mode, ``structure_name(name, 'deformed_mesh')`` (the one condition's deformed
    mesh), in linear mode ``<name>_panel_rotation[c, i, j, k]`` (the mean of the strip's two
    spar nodal rotations, rad). Returns the surface as the VLM sees it (with ``incidence``).
    """
    geometry = block.component(name)
    nx, ny = geometry.config.num_x, geometry.config.ny
    spar = pyo.Block()
    block.add_component(structure_name(name, "spar"), spar)
    build_tube_spar(spar, block.conditions, spar_config,
                    load_factor=block.load_factor if spar_config.weight_relief else None)
    transfer = pyo.Block()
    block.add_component(structure_name(name, "transfer"), transfer)
    build_transfer(transfer, block.conditions,
                   TransferConfig(num_chordwise_nodes=nx, num_spanwise_nodes=ny,
                                  moment_arms="deformed" if mode == "nonlinear" else "jig",
                                  moment_arm_points=block.config.moment_arm_points),
                   spar_node=spar.node_position, spar_displacement=spar.displacement,
                   spar_rotation=spar.rotation, nodal_force=spar.nodal_force,
                   nodal_moment=spar.nodal_moment)
    if mode == "nonlinear":
        only = next(iter(block.conditions))
        deformed = pyo.Reference(transfer.deformed_mesh_node[only, :, :, :])
        block.add_component(structure_name(name, "deformed_mesh"), deformed)
        return VLMSurface(name, nx, num_y, mesh=deformed, incidence=incidence)
    rotation = pyo.Expression(
        block.conditions, transfer.chordwise_panels, transfer.strips, transfer.axes,
        rule=lambda _, c, i, j, k: 0.5 * (spar.rotation[c, j, k] + spar.rotation[c, j + 1, k]),
        doc=f"small rotation of each {name} panel: mean of its strip's two spar nodal rotations (rad)")
    block.add_component(f"{name}_panel_rotation", rotation)
    return VLMSurface(name, nx, num_y, mesh=geometry.mesh, panel_rotation=rotation, incidence=incidence)


def _link_surface_structure(block, name: str) -> None:
    """Link constraints of surface ``name``'s structure (module docstring): the transfer's jig mesh
    and the spar nodes are the geometry's, the transfer carries the surface's VLM panel forces
    and, with ``spar_within_airfoil``, the spar radius limit is half the airfoil thickness."""
    geometry = block.component(name)
    spar = block.component(structure_name(name, "spar"))
    transfer = block.component(structure_name(name, "transfer"))
    forces = block.vlm.surface[name].panel_force
    block.add_component(structure_name(name, "jig_mesh_link"), pyo.Constraint(
        transfer.chordwise_nodes, transfer.spanwise_nodes, transfer.axes,
        rule=lambda _, i, j, k: transfer.mesh_node[i, j, k] == geometry.mesh[i, j, k],
        doc=f"the transfer's jig mesh is the {name} geometry's mesh"))
    block.add_component(structure_name(name, "spar_node_link"), pyo.Constraint(
        spar.nodes, spar.axes, rule=lambda _, j, k: spar.node_position[j, k] == geometry.spar_node[j, k],
        doc=f"the spar nodes lie on the {name}'s spar line"))
    block.add_component(structure_name(name, "panel_force_link"), pyo.Constraint(
        block.conditions * transfer.chordwise_panels * transfer.strips * transfer.axes,
        rule=lambda _, *i: transfer.panel_force[i] == forces[i],
        doc=f"the transfer carries the {name}'s VLM panel forces"))
    if block.config.spar_within_airfoil:
        block.add_component(structure_name(name, "spar_radius_limit_link"), pyo.Constraint(
            spar.elements, rule=lambda _, e: spar.max_radius[e] == geometry.max_spar_radius[e],
            doc="the spar radius limit of each element is half the airfoil thickness at its outboard station"))


def build_aerostructure(block, conditions, config: AerostructureConfig):
    """Populate ``block`` with the coupled aerostructure (wing, optional tail) at every flight condition.

    See the module docstring for the sub-blocks, the coupling modes, the link constraints, the
    inputs to fix or link and the outputs. Declares ``conditions`` (Set), ``load_factor[c]``
    (dimensionless input) and, with a tail, ``tail_incidence[c]`` (rad). Every surface with a spar
    (:attr:`AerostructureConfig.spars`) gets the same spar, transfer, coupling and links
    (:func:`structure_name` names them). Returns ``block``.
    """
    block.conditions = pyo.Set(initialize=list(conditions), ordered=True, doc="flight conditions")
    n_conditions = len(block.conditions)
    mode = config.coupling_mode(n_conditions)
    if mode == "nonlinear" and n_conditions != 1:
        raise ValueError(f"coupling = 'nonlinear' needs exactly one condition (one deformed-mesh VLM), got "
                         f"{n_conditions}: use coupling = 'linear' for several")
    block.config = config
    block.coupling = mode

    block.load_factor = pyo.Var(block.conditions, units=u.dimensionless, initialize=1.0,
                                doc="load factor n (weight relief; the caller's lift requirement)")
    block.wing = pyo.Block()
    build_lifting_surface(block.wing, config.wing)
    surfaces = [_build_surface_structure(block, "wing", config.wing.num_y, config.spar, mode)]
    if config.tail is not None:
        block.tail = pyo.Block()
        build_lifting_surface(block.tail, config.tail)
        block.tail_incidence = pyo.Var(block.conditions, units=u.rad, initialize=0.0,
                                       doc="tail incidence (trim setting), nose up positive")
        if config.tail_spar is not None:
            surfaces.append(_build_surface_structure(block, "tail", config.tail.num_y, config.tail_spar, mode,
                                                     incidence=block.tail_incidence))
        else:
            surfaces.append(VLMSurface("tail", config.tail.num_x, config.tail.num_y, mesh=block.tail.mesh,
                                       incidence=block.tail_incidence))
    block.vlm = pyo.Block()
    build_vlm(block.vlm, block.conditions, config.vlm_config(surfaces, n_conditions))

    for name in config.spars:
        _link_surface_structure(block, name)
    geometries = {"wing": block.wing} | ({"tail": block.tail} if config.tail is not None else {})
    block.t_over_c_link = pyo.Constraint(
        list(geometries), rule=lambda b, name: b.vlm.surface[name].t_over_c == geometries[name].t_over_c,
        doc="the viscous drag uses each surface's geometric thickness-to-chord ratio")
    return block


def _set_structure_inputs(block) -> None:
    """Transfer jig meshes, spar nodes and spar radius limits from the geometries' values."""
    for _, geometry, spar, transfer in surface_structures(block):
        for index, var in transfer.mesh_node.items():
            var.set_value(pyo.value(geometry.mesh[index]))
        for index, var in spar.node_position.items():
            var.set_value(pyo.value(geometry.spar_node[index]))
        if block.config.spar_within_airfoil:
            for e, var in spar.max_radius.items():
                var.set_value(pyo.value(geometry.max_spar_radius[e]))


def _transfer_loads(block) -> None:
    """Every structure's transfer: the current displacements onto its mesh, the VLM's panel forces
    onto its spar nodes."""
    for name, _, _, transfer in surface_structures(block):
        forces = block.vlm.surface[name].panel_force
        for index, var in transfer.panel_force.items():
            var.set_value(pyo.value(forces[index]))
        initialize_transfer(transfer)


def initialize_aerostructure(block, passes: int = 4, lift_target=None):
    """Starting point by numpy, block by block, with ``passes`` Gauss-Seidel passes; scaling.

    Each pass: transfers (displacements to the meshes), VLM (loads), transfers (loads to the
    spars), spars (displacements), for every surface with a spar. ``lift_target``: None (alpha as
    given) or a dict condition -> lift (N) the VLM should give, e.g. ``n W``: after each pass
    alpha is scaled by target / lift (lift is nearly linear in alpha at these angles). Only an
    initial guess: the NLP holds the coupling. Needs values of every input listed in the module
    docstring. Fixed/free status is unchanged.
    """
    if not isinstance(passes, int) or passes < 1:
        raise ValueError(f"passes = {passes!r}: must be an integer >= 1")
    w, v = block.wing, block.vlm
    initialize_lifting_surface(w)
    if block.config.tail is not None:
        initialize_lifting_surface(block.tail)
    _set_structure_inputs(block)
    for name in block.t_over_c_link:
        v.surface[name].t_over_c.set_value(pyo.value((w if name == "wing" else block.tail).t_over_c))
    structures = surface_structures(block)
    for _ in range(passes):
        for _, _, _, transfer in structures:
            initialize_transfer(transfer)
        initialize_vlm(v)
        _transfer_loads(block)
        for _, _, spar, _ in structures:
            initialize_tube_spar(spar)
        if lift_target is not None:
            for c in block.conditions:
                v.alpha[c].set_value(pyo.value(v.alpha[c]) * lift_target[c] / pyo.value(v.lift[c]))
    for _, _, _, transfer in structures:
        initialize_transfer(transfer)
    initialize_vlm(v)
    _transfer_loads(block)

    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    sf = block.scaling_factor
    for name, geometry, _, _ in structures:
        extent = 1.0 / surface_extent(geometry)
        for part in ("jig_mesh_link", "spar_node_link"):
            for data in block.component(structure_name(name, part)).values():
                sf[data] = extent
        forces = v.surface[name].panel_force
        for index, data in block.component(structure_name(name, "panel_force_link")).items():
            sf[data] = v.scaling_factor[forces[index]]
        if block.config.spar_within_airfoil:
            for e, data in block.component(structure_name(name, "spar_radius_limit_link")).items():
                sf[data] = 1.0 / pyo.value(geometry.max_spar_radius[e])
