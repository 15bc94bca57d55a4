"""Vortex-lattice aerodynamics (OpenAeroStruct 2.12-compatible): numpy core and Pyomo block.

Vortex rings on the quarter-panel-shifted mesh, mirror images for the symmetric half, Biot-Savart
influence coefficients, circulation equations at the 3/4-chord collocation points, near-field
Kutta-Joukowski forces at the 1/4-chord force points with the local velocity (DESIGN.md section
4). The numpy functions work on float arrays and on object arrays of Pyomo expressions, so one
implementation gives the numeric reference (:func:`solve_vlm_numpy`, used by
:func:`initialize_vlm`) and the symbolic influence coefficients of a free geometry.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import pyomo.environ as pyo
from pyomo.common.gc_manager import PauseGC
from pyomo.core.base.indexed_component import IndexedComponent

from uav_pyomo.blocks.block_tools import FLAG, Choice, Domain, DomainError, check_domains, current_values, ranged
from uav_pyomo.blocks.geometry import (CHORDWISE_NODES_DOMAIN, SPANWISE_NODES_DOMAIN, THICKNESS_TO_CHORD_DOMAIN, cos,
                                      cross, dot, norm, panel_geometry, require_odd_span_nodes, sin)
from uav_pyomo.blocks.viscous import viscous_drag_coefficient

u = pyo.units

SINGULAR_TOLERANCE = 1e-10  # OpenAeroStruct's cut-off of the finite-segment denominator


def mirrored_vortex_mesh(mesh):
    """Vortex-ring nodes ``[nx, 2 ny - 1, 3]`` of a half mesh and its mirror image (y -> -y).

    Node lines ``i < nx - 1`` sit a quarter panel aft (``0.75 P_i + 0.25 P_{i+1}``); the last line
    is the trailing edge. Columns ``0..ny-1`` are the real half (tip first), the others its mirror,
    so that the full span runs continuously from the left tip to the right tip.
    """
    return mirror_image(vortex_ring_nodes(mesh))


def vortex_ring_nodes(mesh):
    """Vortex-ring nodes ``[nx, ny, 3]`` of the half mesh (see :func:`mirrored_vortex_mesh`)."""
    rings = mesh.copy()
    rings[:-1] = 0.75 * mesh[:-1] + 0.25 * mesh[1:]
    return rings


def mirror_image(nodes):
    """Half-surface nodes ``[nx, ny, 3]`` followed by their mirror image: ``[nx, 2 ny - 1, 3]``.

    Negation is exact, so mirroring before or after the quarter-panel shift gives the same numbers;
    for expressions the mirror nodes are the real nodes' own x and z and their negated y, so the
    influence coefficients depend on the real half only.
    """
    mirror = nodes[:, :-1, :][:, ::-1, :].copy()
    mirror[:, :, 1] = -mirror[:, :, 1]
    return np.concatenate([nodes, mirror], axis=1)


def _finite_segments(r_start, r_end, n_start, n_end, keep_mask=None):
    """Biot-Savart velocity per unit circulation of segments A -> B at points P.

    ``r_start = P - A``, ``r_end = P - B`` (..., 3) with norms ``n_start``, ``n_end``. Where
    ``|r1||r2| + r1.r2 <= tol`` (point on the segment) the velocity is zero (OpenAeroStruct);
    for expressions ``keep_mask`` (True = keep) decides.
    """
    denominator = n_start * n_end + dot(r_start, r_end)
    numerator = cross(r_start, r_end)
    inverse_sum = 1.0 / n_start + 1.0 / n_end
    if keep_mask is None:
        keep = np.abs(denominator) > SINGULAR_TOLERANCE
        factor = np.where(keep, inverse_sum / (4 * np.pi * np.where(keep, denominator, 1.0)), 0.0)
        return numerator * factor[..., None]
    kept = inverse_sum[keep_mask] / (4 * np.pi * denominator[keep_mask])
    factor = np.ones(denominator.shape, dtype=object)
    factor[keep_mask] = kept
    velocity = numerator * factor[..., None]
    velocity[~keep_mask] = 0  # a plain zero keeps the sums unit-consistent
    return velocity


def _semi_infinite(direction, r):
    """Velocity per unit circulation of a semi-infinite line from C along ``direction``, r = P - C."""
    n = norm(r)
    return cross(np.broadcast_to(direction, r.shape), r) / (
        4 * np.pi * n * (n - dot(np.broadcast_to(direction, r.shape), r))
    )[..., None]


def ring_influence(points, vortex_mesh, keep_mask=None):
    """Velocity at ``points[P, 3]`` induced by unit ring circulations, wake legs excluded.

    Returns ``[P, nx-1, ny-1, 3]`` (1/m); mirror rings are added to their real twin; the
    trailing-edge rings lack their trailing-edge segment (they are horseshoes, closed by
    :func:`wake_influence`). For expressions, ``keep_mask`` flags the non-singular finite
    segments (dict with 'spanwise' ``[P, nx, 2ny-2]`` and 'chordwise' ``[P, nx-1, 2ny-1]``).
    Expressions built here share their sub-expressions (one point-node distance serves every
    segment at that node), which the solver converts once each.
    """
    ny = (vortex_mesh.shape[1] + 1) // 2
    r = points[:, None, None, :] - vortex_mesh[None, :, :, :]
    distance = norm(r)

    def segments(kind, first, second):
        mask = None if keep_mask is None else keep_mask[kind]
        return _finite_segments(r[first], r[second], distance[first], distance[second], mask)

    full = slice(None)
    spanwise = segments("spanwise", (full, full, slice(None, -1)), (full, full, slice(1, None)))
    chordwise = segments("chordwise", (full, slice(None, -1)), (full, slice(1, None)))
    # ring (i, j): A=(i, j+1) -> B=(i, j) -> C=(i+1, j) -> D=(i+1, j+1) -> A
    rings = -spanwise[:, :-1] + chordwise[:, :, :-1] - chordwise[:, :, 1:]
    rings[:, :-1] = rings[:, :-1] + spanwise[:, 1:-1]
    return rings[:, :, : ny - 1] + rings[:, :, ny - 1 :][:, :, ::-1]


def structural_keep_mask(n_points, vortex_mesh_shape, own_bound_segments=None):
    """Non-singular finite segments for symbolic influence (see :func:`ring_influence`).

    The only point lying on a vortex segment is a force point on its own 1/4-chord bound
    segment: ``own_bound_segments`` lists ``(point, row, column)`` of those in the full
    (mirrored) vortex mesh.
    """
    nx, n_full, _ = vortex_mesh_shape
    mask = {
        "spanwise": np.ones((n_points, nx, n_full - 1), dtype=bool),
        "chordwise": np.ones((n_points, nx - 1, n_full), dtype=bool),
    }
    for point, row, column in own_bound_segments or ():
        mask["spanwise"][point, row, column] = False
    return mask


def ring_template_declaration(points, vortex_nodes, keep_mask):
    """Shape label and arguments of every entry of symbolic :func:`ring_influence`.

    For ``ring_influence(points, mirror_image(vortex_nodes), keep_mask)`` with named-Expression
    ``points[P, 3]`` and ``vortex_nodes[nx, ny, 3]``: the template declaration the solver reads
    (:mod:`uav_pyomo.solver.templates`, item 6). The shape of entry (point p, ring (i, j), axis k)
    follows from k, from whether the ring is in the last row (a horseshoe of three finite
    segments), whether it borders the plane of symmetry (its chordwise segment on the centreline
    is its mirror image's too) and which of the eight finite segments of the ring and its mirror
    image ``keep_mask`` leaves out; the label encodes these. The arguments are the point's three
    coordinates and the nodes (i, j), (i, j + 1), (i + 1, j), (i + 1, j + 1) of the ring, which
    are the mirror image's nodes too.

    Returns
    -------
    labels : numpy.ndarray
        ``[P, nx-1, ny-1, 3]`` integers.
    arguments : numpy.ndarray
        ``[P, nx-1, ny-1, 3, 15]`` objects, the roles in the order above.
    """
    n_points = len(points)
    nx, ny = vortex_nodes.shape[:2]
    rows = np.arange(nx - 1)[:, None]
    strips = np.arange(ny - 1)[None, :]
    mirror = 2 * ny - 3 - strips  # the mirror image's ring in the full span
    spanwise, chordwise = keep_mask["spanwise"], keep_mask["chordwise"]
    kept = (spanwise[:, rows, strips], spanwise[:, rows, mirror], spanwise[:, rows + 1, strips],
            spanwise[:, rows + 1, mirror], chordwise[:, rows, strips], chordwise[:, rows, strips + 1],
            chordwise[:, rows, mirror], chordwise[:, rows, mirror + 1])
    left_out = sum((~segment).astype(np.int64) << bit for bit, segment in enumerate(kept))
    shape = (left_out | (rows == nx - 2).astype(np.int64) << len(kept)
             | (strips == ny - 2).astype(np.int64) << (len(kept) + 1))
    labels = 3 * shape[..., None] + np.arange(3)
    corners = np.concatenate([vortex_nodes[rows, strips], vortex_nodes[rows, strips + 1],
                              vortex_nodes[rows + 1, strips], vortex_nodes[rows + 1, strips + 1]], axis=-1)
    arguments = np.concatenate([np.broadcast_to(points[:, None, None, :], (n_points,) + corners.shape[:2] + (3,)),
                                np.broadcast_to(corners, (n_points,) + corners.shape)], axis=-1)
    return labels, np.broadcast_to(arguments[..., None, :], labels.shape + arguments.shape[-1:])


def wake_influence(points, vortex_mesh, wake_direction):
    """Velocity ``[P, ny-1, 3]`` of the two semi-infinite legs of each trailing-edge horseshoe."""
    ny = (vortex_mesh.shape[1] + 1) // 2
    r = points[:, None, :] - vortex_mesh[None, -1, :, :]
    legs = _semi_infinite(np.asarray(wake_direction), r)  # [P, 2ny-1, 3]
    pair = legs[:, :-1] - legs[:, 1:]
    return pair[:, : ny - 1] + pair[:, ny - 1 :][:, ::-1]


def wake_template_declaration(points, vortex_nodes, alphas):
    """Shape label and arguments of every entry of symbolic freestream-wake legs.

    For :func:`wake_influence` of ``points[P, 3]`` and ``mirror_image(vortex_nodes)`` along
    ``(cos a_c, 0, sin a_c)``, stacked over the conditions of the angles of attack ``alphas``
    (Vars): the template declaration the solver reads (:mod:`uav_pyomo.solver.templates`, item
    6). The shape of entry (condition c, point p, strip j, axis k) follows from k and from whether
    the strip borders the plane of symmetry (its leg on the centreline is its mirror image's too).
    The arguments are ``alphas[c]``, the point's coordinates and the trailing-edge nodes j and
    j + 1.

    Returns
    -------
    labels : numpy.ndarray
        ``[K, P, ny-1, 3]`` integers.
    arguments : numpy.ndarray
        ``[K, P, ny-1, 3, 10]`` objects, the roles in the order above.
    """
    n_conditions, n_points, n_strips = len(alphas), len(points), vortex_nodes.shape[1] - 1
    shape = (n_conditions, n_points, n_strips, 3)
    labels = 3 * (np.arange(n_strips) == n_strips - 1).astype(np.int64)[:, None] + np.arange(3)
    trailing_edge = vortex_nodes[-1]
    geometry = np.concatenate([np.broadcast_to(points[:, None, :], (n_points, n_strips, 3)),
                               np.broadcast_to(np.concatenate([trailing_edge[:-1], trailing_edge[1:]], axis=-1),
                                               (n_points, n_strips, 6))], axis=-1)
    angles = np.empty(n_conditions, dtype=object)
    angles[:] = list(alphas)
    arguments = np.concatenate([np.broadcast_to(angles[:, None, None, None, None], shape + (1,)),
                                np.broadcast_to(geometry[None, :, :, None, :], shape + geometry.shape[-1:])], axis=-1)
    return np.broadcast_to(labels, shape), arguments


def influence_matrix(points, vortex_mesh, wake_direction):
    """Full influence ``[P, nx-1, ny-1, 3]`` of unit ring circulations (rings and wake legs)."""
    rings = ring_influence(points, vortex_mesh)
    rings[:, -1] = rings[:, -1] + wake_influence(points, vortex_mesh, wake_direction)
    return rings


def rotate_panel_vectors(vectors, rotation=None, incidence=None):
    """Panel normals or bound vectors ``[..., 3]`` turned by a control incidence and a deformation.

    ``v' = R_y(d) v + theta x v``: ``incidence`` (rad, a number or a Pyomo expression) is a finite
    rotation about the spanwise y axis, nose up positive (``R_y(d) v = (v_x cos d + v_z sin d,
    v_y, -v_x sin d + v_z cos d)``); ``rotation[..., 3]`` (rad) are small rotation vectors whose
    linearised effect ``theta x v`` is added (to first order the two commute). Works on numbers and
    on Pyomo expressions; ``None`` leaves a part out.
    """
    vectors = np.asarray(vectors)
    out = vectors
    if incidence is not None:
        cos_d, sin_d = cos(incidence), sin(incidence)
        out = np.stack([vectors[..., 0] * cos_d + vectors[..., 2] * sin_d, vectors[..., 1],
                        vectors[..., 2] * cos_d - vectors[..., 0] * sin_d], axis=-1)
    if rotation is not None:
        out = out + cross(np.asarray(rotation), vectors)
    return out


def wake_leg_direction(wake, alpha, wake_angle=0.0):
    """Unit direction of the semi-infinite wake legs in body axes (see :func:`solve_vlm_numpy`)."""
    angle = alpha if wake == "freestream" else wake_angle
    return np.array([np.cos(angle), 0.0, np.sin(angle)])


def influence_matrices(meshes, wake_direction):
    """Ring influence of all surfaces at every collocation and force point, numbers.

    Returns a dict with 'collocation' and 'force': ``[P, N, 3]`` (1/m), the points and rings of
    all surfaces in order. They depend on the meshes and the wake direction only, so the
    conditions of a body-fixed wake share one computation (:func:`solve_vlm_numpy` ``influence``).
    """
    geoms = [panel_geometry(m) for m in meshes]
    vms = [mirrored_vortex_mesh(m) for m in meshes]
    out = {}
    for kind, key in (("collocation", "collocation_points"), ("force", "force_points")):
        points = np.concatenate([g[key].reshape(-1, 3) for g in geoms])
        out[kind] = np.concatenate(
            [influence_matrix(points, vm, wake_direction).reshape(len(points), -1, 3) for vm in vms], axis=1)
    return out


def solve_vlm_numpy(meshes, alpha, airspeed, density, wake="freestream", moment_reference=(0, 0, 0),
                    s_ref_type="wetted", normals=None, bound_vectors=None, wake_angle=0.0, influence=None):
    """Reference numpy VLM analysis of half meshes at one condition (angles in radians).

    ``wake``: 'freestream' (legs along the freestream) or 'body_fixed' (legs along
    ``(cos wake_angle, 0, sin wake_angle)`` in body axes).

    ``normals`` and ``bound_vectors`` (lists per surface, entries ``[nx-1, ny-1, 3]`` or None)
    replace the mesh's own panel normals (in the circulation equations) and bound vectors (in the
    Kutta-Joukowski forces), e.g. by :func:`rotate_panel_vectors` of them: the rotated-normal
    (linear aeroelastic and control-incidence) model, influence coefficients on the given mesh.

    ``influence``: :func:`influence_matrices` of these meshes and this wake, computed beforehand
    (conditions of a body-fixed wake share them); computed here when None.

    Returns a dict: per surface lists ``gamma[nx-1, ny-1]`` (ring circulations),
    ``induced_velocity[nx-1, ny-1, 3]`` (at the force points), ``collocation_velocity[nx-1, ny-1,
    3]`` (induced at the collocation points) and ``forces[nx-1, ny-1, 3]`` (half surface) and
    ``geometry`` (:func:`panel_geometry`); totals ``lift``, ``drag`` (induced, N, both halves),
    ``CL``, ``CDi``, ``CM`` (over the summed reference area ``s_ref`` and the first surface's
    mean aerodynamic chord).
    """
    geoms = [panel_geometry(m, s_ref_type) for m in meshes]
    surface_normals = [g["normals"] if n is None else np.asarray(n, dtype=float)
                       for g, n in zip(geoms, normals or [None] * len(meshes))]
    surface_bounds = [g["bound_vectors"] if b is None else np.asarray(b, dtype=float)
                      for g, b in zip(geoms, bound_vectors or [None] * len(meshes))]
    ca, sa = np.cos(alpha), np.sin(alpha)
    v_inf = airspeed * np.array([ca, 0.0, sa])
    normals = np.concatenate([n.reshape(-1, 3) for n in surface_normals])
    if influence is None:
        influence = influence_matrices(meshes, wake_leg_direction(wake, alpha, wake_angle))
    n_panels = sum((m.shape[0] - 1) * (m.shape[1] - 1) for m in meshes)
    if any(influence[kind].shape != (n_panels, n_panels, 3) for kind in ("collocation", "force")):
        raise ValueError(f"influence: matrices must have shape {(n_panels, n_panels, 3)} for these meshes")
    collocation_matrix = influence["collocation"]
    aic = np.einsum("pkc,pc->pk", collocation_matrix, normals)
    gamma = np.linalg.solve(aic, -normals @ v_inf)
    w = np.einsum("pkc,k->pc", influence["force"], gamma)
    w_colloc = np.einsum("pkc,k->pc", collocation_matrix, gamma)
    out = {"gamma": [], "induced_velocity": [], "collocation_velocity": [], "forces": [], "geometry": geoms}
    start = 0
    lift = drag = 0.0
    moment = 0.0
    for m, g, bound in zip(meshes, geoms, surface_bounds):
        shape = (m.shape[0] - 1, m.shape[1] - 1)
        n = shape[0] * shape[1]
        gam = gamma[start:start + n].reshape(shape)
        hs = gam.copy()
        hs[1:] -= gam[:-1]
        vel = v_inf + w[start:start + n].reshape(shape + (3,))
        f = density * hs[..., None] * cross(vel, bound)
        arm = g["force_points"] - np.asarray(moment_reference)
        moment += 2 * np.sum(arm[..., 2] * f[..., 0] - arm[..., 0] * f[..., 2])
        lift += 2 * np.sum(-f[..., 0] * sa + f[..., 2] * ca)
        drag += 2 * np.sum(f[..., 0] * ca + f[..., 2] * sa)
        out["gamma"].append(gam)
        out["induced_velocity"].append(w[start:start + n].reshape(shape + (3,)))
        out["collocation_velocity"].append(w_colloc[start:start + n].reshape(shape + (3,)))
        out["forces"].append(f)
        start += n
    q = 0.5 * density * airspeed**2
    s_total = sum(g["s_ref"] for g in geoms)
    out.update(lift=lift, drag=drag, CL=lift / (q * s_total), CDi=drag / (q * s_total),
               CM=moment / (q * s_total * geoms[0]["mac"]), s_ref=s_total)
    return out


# ---------------------------------------------------------------------------------- Pyomo block

WAKE_MODES = ("freestream", "body_fixed")
S_REF_TYPES = ("wetted", "projected")
LAMINAR_FRACTION_DOMAIN = Domain(0.0, 1.0, high_open=True, unit="-")  # of the chord
MAX_THICKNESS_POSITION_DOMAIN = Domain(0.0, 1.0, True, True, unit="-")  # x/c of the maximum thickness
WAKE_ANGLE_DOMAIN = Domain(-0.5, 0.5, unit="rad")


@dataclass(frozen=True, eq=False)
class VLMSurface:
    """One symmetric lifting surface of a VLM block.

    Attributes
    ----------
    name : str
        Surface name (index of ``block.surface``), e.g. 'wing' or 'tail'. The first surface of a
        block is the main wing: its mean aerodynamic chord normalises the pitching moment.
    num_x, num_y : int
        Chordwise nodes (>= 2) and OpenAeroStruct full-span nodes (odd, >= 3) of its mesh.
    mesh : numpy.ndarray, Pyomo indexed component or None
        numpy array: fixed geometry, the half mesh ``[num_x, (num_y + 1)/2, 3]`` in metres; the
        influence coefficients are then numbers. Pyomo component indexed ``[i, j, k]`` (e.g. the
        ``mesh`` Expression of a lifting-surface geometry block): the block refers to it
        (``surface[name].mesh`` is a ``Reference``) and the influence coefficients are symbolic in
        the geometry's design variables. ``None``: ``surface[name].mesh`` is an input Var (to be
        coupled by equality constraints) and the coefficients are symbolic in it. Referring to the
        geometry's Expression is much cheaper to differentiate than coupling 3 nx ny mesh Vars.
    panel_rotation : Pyomo indexed component or None
        Small rotation vector (rad) of every panel, indexed ``[c, i, j, k]`` (condition,
        chordwise panel, strip, axis): the linear aeroelastic mode. The panel normals in the
        circulation equations and the bound vectors in the Kutta-Joukowski forces become
        ``v + theta x v``; the influence coefficients stay those of ``mesh`` (the jig).
    incidence : Pyomo indexed component or None
        Finite rotation (rad, nose up positive) of the surface's normals and bound vectors about
        the spanwise y axis, indexed ``[c]``: a per-condition control setting such as an
        all-moving tail's trim incidence, AVL-style (the influence coefficients are unchanged).
    """

    name: str
    num_x: int = ranged(domain=CHORDWISE_NODES_DOMAIN)
    num_y: int = ranged(domain=SPANWISE_NODES_DOMAIN)
    mesh: object = None
    panel_rotation: object = None
    incidence: object = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise DomainError("name", self.name, "must be a valid identifier string")
        check_domains(self)
        require_odd_span_nodes(self.num_y)
        shape = (self.num_x, self.ny, 3)
        if self.linked:
            if self.mesh.dim() != 3 or len(self.mesh) != np.prod(shape):
                raise ValueError(f"mesh of {self.name}: component {self.mesh.name} must be indexed [i, j, k] "
                                 f"with shape {shape}")
        elif self.mesh is not None:
            mesh = np.asarray(self.mesh, dtype=float)
            if mesh.shape != shape or not np.all(np.isfinite(mesh)):
                raise ValueError(f"mesh of {self.name}: shape {mesh.shape}, must be finite with shape {shape}")
        panels = (self.num_x - 1) * (self.ny - 1)
        for input_name, dim, per_condition in (("panel_rotation", 4, 3 * panels), ("incidence", 1, 1)):
            value = getattr(self, input_name)
            if value is None:
                continue
            if not isinstance(value, IndexedComponent) or value.dim() != dim or len(value) % per_condition:
                raise ValueError(f"{input_name} of {self.name}: must be a Pyomo component indexed by "
                                 f"{'[c, i, j, k] over the panels' if dim == 4 else '[c]'}, got {value!r}")

    @property
    def rotated(self) -> bool:
        """True when the normals and bound vectors are turned (panel rotation or incidence)."""
        return self.panel_rotation is not None or self.incidence is not None

    @property
    def linked(self) -> bool:
        """True when the mesh refers to a Pyomo component (symbolic geometry)."""
        return isinstance(self.mesh, IndexedComponent)

    @property
    def fixed(self) -> bool:
        """True when the mesh is a numeric array (numeric influence coefficients)."""
        return self.mesh is not None and not self.linked

    @property
    def ny(self) -> int:
        """Spanwise nodes of the half surface."""
        return (self.num_y + 1) // 2


@dataclass(frozen=True, eq=False)
class VLMConfig:
    """Options of a vortex-lattice block.

    Attributes
    ----------
    surfaces : tuple of VLMSurface
        Lifting surfaces, all with a numeric mesh (fixed geometry) or none.
    wake : str or None
        'freestream': semi-infinite legs along each condition's freestream (exact OpenAeroStruct,
        one influence matrix per condition); 'body_fixed': legs along the body axis turned by
        ``wake_angle``, one
        influence matrix shared by all conditions. ``None``: 'freestream' for one condition,
        'body_fixed' for several.
    with_viscous : bool
        Add the strip viscous drag (OpenAeroStruct skin friction and form factor).
    k_lam : float
        Laminar fraction of the chord for the skin friction, in [0, 1).
    c_max_t : float
        Chordwise position of the maximum thickness (fraction of chord), in (0, 1).
    s_ref_type : str
        'wetted' (OpenAeroStruct default) or 'projected' reference areas.
    wake_angle : float
        Angle (rad) of the body-fixed wake above the body x axis, in [-0.5, 0.5]: the legs run
        along ``(cos, 0, sin)`` of it (e.g. a mission's typical angle of attack); unused with the
        freestream wake.
    """

    surfaces: tuple
    wake: str | None = ranged(None, domain=Choice(WAKE_MODES))
    with_viscous: bool = ranged(True, domain=FLAG)
    k_lam: float = ranged(0.05, domain=LAMINAR_FRACTION_DOMAIN)
    c_max_t: float = ranged(0.30, domain=MAX_THICKNESS_POSITION_DOMAIN)
    s_ref_type: str = ranged("wetted", domain=Choice(S_REF_TYPES))
    wake_angle: float = ranged(0.0, domain=WAKE_ANGLE_DOMAIN)

    def __post_init__(self):
        surfaces = tuple(self.surfaces)
        object.__setattr__(self, "surfaces", surfaces)
        if not surfaces or not all(isinstance(s, VLMSurface) for s in surfaces):
            raise DomainError("surfaces", self.surfaces, "must be a non-empty tuple of VLMSurface")
        names = [s.name for s in surfaces]
        if len(set(names)) != len(names):
            raise DomainError("surfaces", names, "names must be unique")
        if len({s.fixed for s in surfaces}) != 1:
            raise DomainError("surfaces", names, "give a fixed (numeric) mesh for all surfaces or for none")
        check_domains(self)

    @property
    def fixed_geometry(self) -> bool:
        """True when every surface has a numeric mesh."""
        return self.surfaces[0].fixed

    def wake_mode(self, n_conditions: int) -> str:
        """The wake mode used for ``n_conditions`` flight conditions."""
        if self.wake is not None:
            return self.wake
        return "freestream" if n_conditions == 1 else "body_fixed"


def _named_array(block, name, array, units_doc, template=None):
    """Declare ``array`` (object array of expressions) as a named Expression; return its data.

    ``template``: ``(labels, arguments)`` of the entries (:func:`ring_template_declaration`),
    ``labels`` shaped like ``array``, ``arguments`` with one more axis, set as the Expression's
    template declaration (plain data the solver reads: :mod:`uav_pyomo.solver.templates`, item 6).
    """
    flat = array.ravel()
    index = pyo.RangeSet(0, max(len(flat) - 1, 0))
    block.add_component(name + "_index", index)
    expression = pyo.Expression(index, rule=lambda b, n: flat[n], doc=units_doc)
    block.add_component(name, expression)
    if template is not None:
        labels, arguments = template
        expression.template_declaration = {"groups": labels.ravel().tolist(),
                                           "arguments": arguments.reshape(len(flat), -1).tolist()}
    return np.array([expression[n] for n in range(len(flat))], dtype=object).reshape(array.shape)


def _rotation_inputs(spec, c, numeric=False):
    """Panel rotation vectors ``[P, 3]`` and incidence of a rotated surface at condition c.

    Pyomo components (``numeric=False``) or their current values; ``None`` for a missing input.
    Read from the given components, not through the block's ``Reference`` to them: every
    lookup through a Reference builds a slice, about 50 us, which the per-panel reads multiply.
    """
    get = pyo.value if numeric else (lambda x: x)
    rotation = None
    if spec.panel_rotation is not None:
        rotation = np.array([[get(spec.panel_rotation[c, i, j, k]) for k in range(3)]
                             for i in range(spec.num_x - 1) for j in range(spec.ny - 1)],
                            dtype=float if numeric else object)
    incidence = None if spec.incidence is None else get(spec.incidence[c])
    return rotation, incidence


def rotated_panel_vectors(block, spec, geometry, c):
    """Numeric normals and bound vectors ``[nx-1, ny-1, 3]`` a VLM block's surface uses at c.

    ``geometry`` is :func:`panel_geometry` of the surface's current mesh; ``(None, None)`` when the
    surface is not rotated (the mesh's own vectors apply).
    """
    if not spec.rotated:
        return None, None
    rotation, incidence = _rotation_inputs(spec, c, numeric=True)
    return tuple(rotate_panel_vectors(geometry[key].reshape(-1, 3), rotation, incidence).reshape(geometry[key].shape)
                 for key in ("normals", "bound_vectors"))


def _cyclic_gc_paused(build):
    """Run ``build`` with Python's cyclic garbage collector paused.

    A symbolic VLM block creates millions of expression nodes, all of which stay alive; every
    full collection on the way walks all of them (measured on the wing (7, 31) + tail with the
    planform free and 20 conditions: 17 full collections, 6.4 s of a 9.8 s model build).
    """
    @functools.wraps(build)
    def paused(*args, **kwargs):
        with PauseGC():
            return build(*args, **kwargs)
    return paused


@_cyclic_gc_paused
def build_vlm(block, conditions, config: VLMConfig):
    """Populate ``block`` with a vortex-lattice model of several lifting surfaces.

    Equations (DESIGN.md section 4; OpenAeroStruct 2.12): per condition ``c`` and panel ``i``
    the circulation balance ``sum_k (AIC_ik . n_i) Gamma_ck = -V_c . n_i`` (``V_c = V (cos a, 0,
    sin a)``); induced velocity at the 1/4-chord force points ``w_ci = sum_k B_ik Gamma_ck``;
    near-field Kutta-Joukowski panel forces ``F_ci = rho (Gamma_ci - Gamma_c,i-1) (V_c + w_ci) x
    l_i``; lift, induced drag and pitching moment (about ``moment_reference``) from their wind-
    axis projections, doubled for the mirror half. Mirror images of every ring are included in
    the influence coefficients.

    Rotated surfaces (:class:`VLMSurface` ``panel_rotation`` and/or ``incidence``): the normals
    and bound vectors of condition c are ``n'_c = R_y(d_c) n + theta_c x n`` (and likewise ``l'``)
    with the jig's influence coefficients; the circulation balance is then written with the
    induced velocity at the collocation points as Vars, ``w_ci = sum_k A_ik Gamma_ck`` (vector
    coefficients, constant for fixed geometry) and ``(V_c + w_ci) . n'_ci = 0``, which keeps the
    cost linear in the number of conditions (3 N^2 constant-coefficient terms each). Surfaces
    that are not rotated keep the scalar form above. The rotation inputs are referred to as
    ``surface[s].panel_rotation[c, i, j, k]`` and ``surface[s].incidence[c]``.

    Inputs (Vars, per condition): ``alpha`` (rad), ``airspeed`` (m/s), ``density`` (kg/m^3),
    ``reynolds_per_length`` (1/m), ``mach``; per block: ``moment_reference[k]`` (m), ``cd0``
    (parasitic drag coefficient); per surface ``surface[s].t_over_c`` and the mesh (see
    :class:`VLMSurface`: numbers, a ``Reference`` to a geometry block's ``mesh`` Expression, or
    input Vars ``surface[s].mesh[i, j, k]``).

    Influence coefficients: with fixed geometry they are numpy numbers in the constraints; with
    free geometry they are named Expressions (``surface[s].aic``, ``surface[s].force_influence``),
    each entry one Biot-Savart expression of the mesh-level named Expressions (points, normals,
    vortex nodes), so the solver maps one kernel per shape over the entries. The
    body-fixed wake makes them common to every condition; the freestream wake adds per-condition
    leg terms that depend on ``alpha`` (named Expressions
    ``surface[s].<collocation|force>_wake_influence_from_<source>[n]``, any geometry). A force
    point lies on its own bound segment, whose (singular, zero) contribution is left out, as
    OpenAeroStruct does with its 1e-10 cut-off.

    States: ``freestream[c, k]`` (m/s), ``surface[s].circulation[c, i, j]`` (m^2/s, ring
    circulations, negative for positive lift on the left half),
    ``surface[s].induced_velocity[c, i, j, k]`` (m/s), rotated surfaces also
    ``surface[s].collocation_velocity[c, i, j, k]`` (m/s),
    ``surface[s].panel_force[c, i, j, k]`` (N, half surface).

    Outputs: Vars ``lift[c]``, ``drag_induced[c]``, ``drag[c]`` (N, total with viscous and
    parasitic drag), ``pitching_moment[c]`` (N m); Expressions ``CL``, ``CDi``, ``CDv``, ``CD``,
    ``CM`` (all over the total reference area; CM over the wing's mean aerodynamic chord),
    ``dynamic_pressure[c]``, ``reference_area``, ``surface[s].sectional_cl[c, j]``,
    ``surface[s].lift[c]`` and ``surface[s].drag_induced[c]`` (N, both halves),
    ``surface[s].reference_area`` (m^2), ``surface[s].CL[c]`` and ``surface[s].CDi[c]`` (over the
    surface's own reference area, as OpenAeroStruct reports a surface), ``surface[s].strip_lift[c, j]``
    and ``surface[s].strip_drag[c, j]`` (N, induced, each strip of the half surface). The side force
    of the symmetric configuration is zero.

    Built section by section, in the order of declaration (which is the NLP's order of variables
    and constraints): inputs, surface geometry, influence coefficients (numbers, then the named
    Expressions of a free geometry), states, the freestream wake's per-condition legs,
    circulation equations and forces per surface, totals, per-surface outputs, coefficients.

    Assumptions: symmetric flight (no sideslip, no roll), incompressible (no Prandtl-Glauert),
    steady, rigid surfaces (the given mesh) unless rotated (small panel rotations, linearised), uniform
    strips.
    """
    layout = _declare_inputs(block, conditions, config)
    for spec in config.surfaces:
        _declare_surface_geometry(layout, spec)
    _compute_influence_coefficients(layout)
    _declare_influence_expressions(layout)
    _declare_states(layout)
    if layout.wake == "freestream":
        _declare_freestream_wake_influence(layout)
    for spec in config.surfaces:
        _declare_circulation_equations(layout, spec)
        _declare_force_equations(layout, spec)
    _declare_totals(layout)
    _declare_surface_outputs(layout)
    _declare_coefficients(layout)
    return block


@dataclass(eq=False)
class _VLMLayout:
    """What the sections of :func:`build_vlm` share: the block, its options and the surfaces' data.

    Dicts are keyed by surface name (``geometry``: :func:`panel_geometry`, numbers or named
    Expressions; ``vortex_nodes``: named vortex-ring nodes of a free surface; ``vortex_meshes``:
    the mirrored vortex mesh; ``force_points`` and ``collocation_points``: ``[P, 3]``;
    ``offsets``: first global ring column; ``trailing_edge_columns``: global columns of the
    trailing-edge rings), by ``(target, kind)`` (``coefficients``: ring influence ``[P, N, 3]``,
    wake included for a body-fixed wake; ``templates``: their template declarations), or by
    condition (``circulations``: all ring circulations in global column order).
    """

    block: pyo.Block
    config: VLMConfig
    wake: str
    fixed: bool
    length: object
    conditions: list
    names: list
    geometry: dict = field(default_factory=dict)
    vortex_nodes: dict = field(default_factory=dict)
    vortex_meshes: dict = field(default_factory=dict)
    force_points: dict = field(default_factory=dict)
    collocation_points: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)
    trailing_edge_columns: dict = field(default_factory=dict)
    n_rings: int = 0
    coefficients: dict = field(default_factory=dict)
    templates: dict = field(default_factory=dict)
    aic: dict = field(default_factory=dict)
    circulations: dict = field(default_factory=dict)
    per_condition_wake: dict = field(default_factory=dict)
    rotated_vectors: dict = field(default_factory=dict)

    def points_of(self, target, kind):
        """Force or collocation points ``[P, 3]`` of surface ``target``."""
        return self.force_points[target] if kind == "force" else self.collocation_points[target]

    def keep_mask(self, target, source, kind):
        """Non-singular segments of symbolic ``source`` rings at ``target`` points (None for numbers)."""
        if self.fixed:
            return None
        own = []
        if kind == "force" and target == source:
            spec = next(s for s in self.config.surfaces if s.name == target)
            own = [(i * (spec.ny - 1) + j, i, j) for i in range(spec.num_x - 1) for j in range(spec.ny - 1)]
        return structural_keep_mask(len(self.points_of(target, kind)), self.vortex_meshes[source].shape, own)

    def wake_terms(self, target, source, kind, direction):
        """Velocity of ``source``'s wake legs along ``direction`` at ``target``'s points."""
        return wake_influence(self.points_of(target, kind), self.vortex_meshes[source], direction)

    def panel_vectors(self, spec, key, c):
        """Normals or bound vectors ``[P, 3]`` of a surface at condition c, turned if it is rotated."""
        base = self.geometry[spec.name][key].reshape(-1, 3)
        if not spec.rotated:
            return base
        if (spec.name, key, c) not in self.rotated_vectors:
            rotation, incidence = _rotation_inputs(spec, c)
            self.rotated_vectors[spec.name, key, c] = rotate_panel_vectors(base, rotation, incidence)
        return self.rotated_vectors[spec.name, key, c]

    def linear_combination(self, coeffs, c, target, kind, p, axis=None):
        """sum_k coeffs[k] Gamma_k (+ per-condition wake terms) at condition c, as an expression."""
        circulation = self.circulations[c]
        terms = [coeffs[k] * circulation[k] for k in range(self.n_rings) if not (self.fixed and coeffs[k] == 0.0)]
        if self.wake == "freestream":
            for cols, w in self.per_condition_wake[c, target, kind]:
                if axis is None:
                    values = dot(w[p], self.geometry[target]["normals"].reshape(-1, 3)[p][None, :])
                else:
                    values = w[p, :, axis]
                terms.extend(values[n] * circulation[col] for n, col in enumerate(cols))
        return sum(terms)


def _declare_inputs(block, conditions, config):
    """Inputs section of :func:`build_vlm`: the conditions, their input Vars and the surface blocks."""
    block.conditions = pyo.Set(initialize=list(conditions), ordered=True, doc="flight conditions")
    if len(block.conditions) == 0:
        raise ValueError("conditions: at least one flight condition is needed")
    wake = config.wake_mode(len(block.conditions))
    fixed = config.fixed_geometry
    block.config = config
    block.wake = wake
    block.axes = pyo.RangeSet(0, 2)

    block.alpha = pyo.Var(block.conditions, units=u.rad, doc="angle of attack")
    block.airspeed = pyo.Var(block.conditions, bounds=(1e-3, None), units=u.m / u.s, doc="true airspeed")
    block.density = pyo.Var(block.conditions, bounds=(1e-6, None), units=u.kg / u.m**3, doc="air density")
    block.reynolds_per_length = pyo.Var(block.conditions, bounds=(1.0, None), units=u.m**-1,
                                        doc="Reynolds number per unit length")
    block.mach = pyo.Var(block.conditions, bounds=(1e-6, 1.0), units=u.dimensionless, doc="Mach number")
    block.moment_reference = pyo.Var(block.axes, units=u.m, doc="pitching-moment reference point (CG)")
    block.cd0 = pyo.Var(units=u.dimensionless, doc="parasitic drag coefficient (fuselage and the rest)")

    names = [s.name for s in config.surfaces]
    block.surface = pyo.Block(names)
    return _VLMLayout(block=block, config=config, wake=wake, fixed=fixed,
                      length=u.m if fixed else 1.0,  # numeric geometry carries no Pyomo units
                      conditions=list(block.conditions), names=names)


def _declare_surface_geometry(layout, spec):
    """Inputs section of :func:`build_vlm` for one surface: its mesh and panel geometry.

    A free geometry's panel vectors, points, areas and vortex nodes become named Expressions.
    """
    sb = layout.block.surface[spec.name]
    sb.chordwise_panels = pyo.RangeSet(0, spec.num_x - 2)
    sb.strips = pyo.RangeSet(0, spec.ny - 2)
    sb.t_over_c = pyo.Var(bounds=(THICKNESS_TO_CHORD_DOMAIN.low, THICKNESS_TO_CHORD_DOMAIN.high),
                          units=u.dimensionless, doc="thickness-to-chord ratio")
    if layout.fixed:
        mesh = np.asarray(spec.mesh, dtype=float)
    else:
        if spec.linked:
            sb.mesh = pyo.Reference(spec.mesh)
        else:
            sb.chordwise_nodes = pyo.RangeSet(0, spec.num_x - 1)
            sb.spanwise_nodes = pyo.RangeSet(0, spec.ny - 1)
            sb.mesh = pyo.Var(sb.chordwise_nodes, sb.spanwise_nodes, layout.block.axes, units=u.m,
                              doc="mesh nodes (input, OpenAeroStruct ordering)")
        mesh = np.array([[[sb.mesh[i, j, k] for k in range(3)] for j in range(spec.ny)]
                         for i in range(spec.num_x)], dtype=object)
    g = panel_geometry(mesh, layout.config.s_ref_type)
    if layout.fixed:
        vortex_mesh = mirrored_vortex_mesh(mesh)
    else:
        for key in ("normals", "bound_vectors", "force_points", "collocation_points"):
            g[key] = _named_array(sb, key, g[key], key.replace("_", " "))
        for key in ("s_ref", "mac"):
            g[key] = _named_array(sb, key, np.array([g[key]], dtype=object), key)[0]
        layout.vortex_nodes[spec.name] = _named_array(sb, "vortex_mesh", vortex_ring_nodes(mesh),
                                                      "vortex-ring nodes of the half surface (m)")
        vortex_mesh = mirror_image(layout.vortex_nodes[spec.name])
    layout.geometry[spec.name] = g
    layout.vortex_meshes[spec.name] = vortex_mesh
    layout.force_points[spec.name] = g["force_points"].reshape(-1, 3)
    layout.collocation_points[spec.name] = g["collocation_points"].reshape(-1, 3)


def _compute_influence_coefficients(layout):
    """Influence-coefficient section of :func:`build_vlm`: ring (and body-fixed wake) influence.

    Numbers for fixed geometry, expressions of the named geometry otherwise (with their template
    declarations); nothing is declared on the block yet.
    """
    start = 0
    for spec in layout.config.surfaces:
        layout.offsets[spec.name] = start
        layout.trailing_edge_columns[spec.name] = start + (spec.num_x - 2) * (spec.ny - 1) + np.arange(spec.ny - 1)
        start += (spec.num_x - 1) * (spec.ny - 1)
    layout.n_rings = start

    body_axis = np.array([np.cos(layout.config.wake_angle), 0.0, np.sin(layout.config.wake_angle)])
    for target in layout.names:
        for kind in ("collocation", "force"):
            points = layout.points_of(target, kind)
            blocks, labels, arguments = [], [], []
            for source in layout.names:
                mask = layout.keep_mask(target, source, kind)
                part = ring_influence(points, layout.vortex_meshes[source], mask).reshape(len(points), -1, 3)
                if layout.wake == "body_fixed":
                    # the legs start at the last row's trailing-edge nodes: its label covers them
                    part = part.copy()
                    cols = layout.trailing_edge_columns[source] - layout.offsets[source]
                    part[:, cols] = part[:, cols] + layout.wake_terms(target, source, kind, body_axis)
                blocks.append(part)
                if not layout.fixed:
                    source_labels, source_arguments = ring_template_declaration(
                        points, layout.vortex_nodes[source], mask)
                    labels.append(source_labels.reshape(part.shape))
                    arguments.append(source_arguments.reshape(part.shape + source_arguments.shape[-1:]))
            layout.coefficients[target, kind] = np.concatenate(blocks, axis=1)
            if not layout.fixed:
                layout.templates[target, kind] = np.concatenate(labels, axis=1), np.concatenate(arguments, axis=1)


def _declare_influence_expressions(layout):
    """Influence-coefficient section of :func:`build_vlm`: the coefficients the equations use.

    Circulation-balance coefficients AIC . n of the jig normals, or the AIC vectors of a surface
    whose normals turn per condition, and the force-point influence; named Expressions for free
    geometry.
    """
    for spec in layout.config.surfaces:
        target = spec.name
        sb = layout.block.surface[target]
        if spec.rotated:
            if not layout.fixed:
                layout.coefficients[target, "collocation"] = _named_array(
                    sb, "collocation_influence", layout.coefficients[target, "collocation"],
                    "velocity at collocation points per unit ring circulation (1/m)",
                    layout.templates[target, "collocation"])
        else:
            normals = layout.geometry[target]["normals"].reshape(-1, 3)
            a = dot(layout.coefficients[target, "collocation"], normals[:, None, :])
            if not layout.fixed:
                # one entry per axis-0 label, its arguments followed by the point's normal
                labels, arguments = layout.templates[target, "collocation"]
                arguments = np.concatenate(
                    [arguments[:, :, 0], np.broadcast_to(normals[:, None, :], a.shape + (3,))], axis=-1)
                a = _named_array(sb, "aic", a, "influence coefficient AIC . n (1/m)", (labels[:, :, 0], arguments))
            layout.aic[target] = a
        if not layout.fixed:
            layout.coefficients[target, "force"] = _named_array(
                sb, "force_influence", layout.coefficients[target, "force"],
                "velocity at force points per unit ring circulation (1/m)", layout.templates[target, "force"])


def _declare_states(layout):
    """States of :func:`build_vlm`: freestream velocity, circulations, induced velocities, forces."""
    block = layout.block
    # the freestream velocity as Vars keeps the circulation equations linear in the states
    block.freestream = pyo.Var(block.conditions, block.axes, units=u.m / u.s,
                               doc="freestream velocity in body axes, V (cos a, 0, sin a)")
    block.freestream_definition = pyo.Constraint(
        block.conditions, block.axes,
        rule=lambda b, c, k: b.freestream[c, k] == b.airspeed[c] * (pyo.cos(b.alpha[c]), 0.0, pyo.sin(b.alpha[c]))[k],
        doc="freestream velocity from airspeed and angle of attack (no sideslip)")
    for spec in layout.config.surfaces:
        sb = block.surface[spec.name]
        sb.circulation = pyo.Var(block.conditions, sb.chordwise_panels, sb.strips, units=u.m**2 / u.s,
                                 doc="vortex-ring circulation")
        sb.induced_velocity = pyo.Var(block.conditions, sb.chordwise_panels, sb.strips, block.axes,
                                      units=u.m / u.s, doc="velocity induced at the 1/4-chord force point")
        sb.panel_force = pyo.Var(block.conditions, sb.chordwise_panels, sb.strips, block.axes, units=u.N,
                                 doc="Kutta-Joukowski force on each panel (half surface)")
        if spec.panel_rotation is not None:
            sb.panel_rotation = pyo.Reference(spec.panel_rotation)
        if spec.incidence is not None:
            sb.incidence = pyo.Reference(spec.incidence)
        if spec.rotated:
            sb.collocation_velocity = pyo.Var(block.conditions, sb.chordwise_panels, sb.strips, block.axes,
                                              units=u.m / u.s, doc="velocity induced at the 3/4-chord collocation point")
    for c in layout.conditions:
        layout.circulations[c] = [block.surface[spec.name].circulation[c, i, j] for spec in layout.config.surfaces
                                  for i in block.surface[spec.name].chordwise_panels
                                  for j in block.surface[spec.name].strips]


def _declare_freestream_wake_influence(layout):
    """Influence-coefficient section of :func:`build_vlm` for the freestream wake, per condition.

    The leg terms depend on alpha, so they are symbolic even for fixed geometry; as one named
    Expression per (target, source, kind) over all conditions the solver maps one kernel over
    their entries instead of differentiating every Biot-Savart expression flat.
    """
    block = layout.block
    for target in layout.names:
        for kind in ("collocation", "force"):
            for source in layout.names:
                legs = np.stack([layout.wake_terms(target, source, kind, _freestream_direction(block, c))
                                 for c in layout.conditions])
                template = None if layout.fixed else wake_template_declaration(
                    layout.points_of(target, kind), layout.vortex_nodes[source],
                    [block.alpha[c] for c in layout.conditions])
                legs = _named_array(block.surface[target], f"{kind}_wake_influence_from_{source}", legs,
                                    "velocity of the trailing-edge wake legs per unit circulation (1/m), "
                                    "per condition", template)
                for position, c in enumerate(layout.conditions):
                    layout.per_condition_wake.setdefault((c, target, kind), []).append(
                        (layout.trailing_edge_columns[source], legs[position]))


def _freestream_direction(block, c):
    """Unit freestream direction ``(cos a, 0, sin a)`` of condition c, expressions of ``alpha``."""
    return np.array([pyo.cos(block.alpha[c]), 0.0, pyo.sin(block.alpha[c])], dtype=object)


def _declare_circulation_equations(layout, spec):
    """Circulation-equation section of :func:`build_vlm` for one surface.

    Flow tangency at the collocation points; a rotated surface writes it with the induced
    collocation velocity as Vars, defined by their own Biot-Savart equations.
    """
    block, length = layout.block, layout.length
    name, sb, ncols = spec.name, block.surface[spec.name], spec.ny - 1

    def balance_rule(b, c, i, j):
        p = i * ncols + j
        normal = layout.panel_vectors(spec, "normals", c)[p]
        if spec.rotated:
            return sum((block.freestream[c, k] + b.collocation_velocity[c, i, j, k]) * normal[k]
                       for k in range(3)) == 0
        lhs = layout.linear_combination(layout.aic[name][p], c, name, "collocation", p)
        v_dot_n = block.freestream[c, 0] * normal[0] + block.freestream[c, 2] * normal[2]
        return lhs / length == -v_dot_n

    sb.circulation_balance = pyo.Constraint(
        block.conditions, sb.chordwise_panels, sb.strips, rule=balance_rule,
        doc="flow tangency at the collocation point: induced + freestream normal velocity is zero")

    if spec.rotated:
        def collocation_rule(b, c, i, j, k):
            p = i * ncols + j
            return b.collocation_velocity[c, i, j, k] == layout.linear_combination(
                layout.coefficients[name, "collocation"][p, :, k], c, name, "collocation", p, axis=k) / length

        sb.collocation_velocity_definition = pyo.Constraint(
            block.conditions, sb.chordwise_panels, sb.strips, block.axes, rule=collocation_rule,
            doc="Biot-Savart velocity induced by all rings and wake legs at the collocation point")


def _declare_force_equations(layout, spec):
    """Force section of :func:`build_vlm` for one surface: induced velocity and Kutta-Joukowski force."""
    block, length = layout.block, layout.length
    name, sb, ncols = spec.name, block.surface[spec.name], spec.ny - 1

    def induced_rule(b, c, i, j, k):
        p = i * ncols + j
        coeffs = layout.coefficients[name, "force"][p, :, k]
        return b.induced_velocity[c, i, j, k] == layout.linear_combination(
            coeffs, c, name, "force", p, axis=k) / length

    sb.induced_velocity_definition = pyo.Constraint(
        block.conditions, sb.chordwise_panels, sb.strips, block.axes, rule=induced_rule,
        doc="Biot-Savart velocity induced by all rings and wake legs at the force point")

    def force_rule(b, c, i, j, k):
        p = i * ncols + j
        gamma_bound = b.circulation[c, i, j] - (b.circulation[c, i - 1, j] if i > 0 else 0.0)
        velocity = [b.induced_velocity[c, i, j, k] + block.freestream[c, k] for k in range(3)]
        l = layout.panel_vectors(spec, "bound_vectors", c)[p]
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        v_cross_l = velocity[k1] * l[k2] - velocity[k2] * l[k1]
        return b.panel_force[c, i, j, k] == block.density[c] * gamma_bound * v_cross_l * length

    sb.kutta_joukowski_force = pyo.Constraint(
        block.conditions, sb.chordwise_panels, sb.strips, block.axes, rule=force_rule,
        doc="near-field Kutta-Joukowski force on the 1/4-chord bound segment with the local velocity")


def _surface_lift(block, c, sb):
    """Lift (N, both halves) of the panel forces of surface block ``sb`` at condition c."""
    return 2 * sum(-sb.panel_force[c, i, j, 0] * pyo.sin(block.alpha[c])
                   + sb.panel_force[c, i, j, 2] * pyo.cos(block.alpha[c])
                   for i in sb.chordwise_panels for j in sb.strips)


def _declare_totals(layout):
    """Totals section of :func:`build_vlm`: lift, induced drag and pitching moment of all surfaces."""
    block, names, length = layout.block, layout.names, layout.length
    block.dynamic_pressure = pyo.Expression(
        block.conditions, rule=lambda b, c: 0.5 * b.density[c] * b.airspeed[c] ** 2, doc="dynamic pressure")
    block.reference_area = pyo.Expression(
        expr=sum(layout.geometry[n]["s_ref"] for n in names) * (u.m**2 if layout.fixed else 1.0),
        doc="total reference area (sum over surfaces, OpenAeroStruct)")

    block.lift = pyo.Var(block.conditions, units=u.N, doc="total lift (both halves)")
    block.drag_induced = pyo.Var(block.conditions, units=u.N, doc="induced drag (both halves)")
    block.drag = pyo.Var(block.conditions, units=u.N, doc="total drag: induced, viscous, parasitic")
    block.pitching_moment = pyo.Var(block.conditions, units=u.N * u.m,
                                    doc="pitching moment about moment_reference (nose up positive)")
    block.lift_definition = pyo.Constraint(
        block.conditions, rule=lambda b, c: b.lift[c] == sum(_surface_lift(b, c, b.surface[n]) for n in names),
        doc="lift is the sum of panel forces normal to the freestream, both halves")
    block.drag_induced_definition = pyo.Constraint(
        block.conditions,
        rule=lambda b, c: b.drag_induced[c] == 2 * sum(
            sb.panel_force[c, i, j, 0] * pyo.cos(b.alpha[c]) + sb.panel_force[c, i, j, 2] * pyo.sin(b.alpha[c])
            for sb in (b.surface[n] for n in names) for i in sb.chordwise_panels for j in sb.strips),
        doc="induced drag is the sum of panel forces along the freestream, both halves")

    def moment_rule(b, c):
        total = 0.0
        for n in names:
            sb = b.surface[n]
            pts = layout.geometry[n]["force_points"]
            for i in sb.chordwise_panels:
                for j in sb.strips:
                    arm_x = pts[i, j, 0] * length - b.moment_reference[0]
                    arm_z = pts[i, j, 2] * length - b.moment_reference[2]
                    total += arm_z * sb.panel_force[c, i, j, 0] - arm_x * sb.panel_force[c, i, j, 2]
        return b.pitching_moment[c] == 2 * total

    block.pitching_moment_definition = pyo.Constraint(
        block.conditions, rule=moment_rule, doc="pitching moment of the panel forces about the reference point")


def _declare_surface_outputs(layout):
    """Totals section of :func:`build_vlm` per surface: lift, sectional cl and viscous drag."""
    block, config, length = layout.block, layout.config, layout.length
    for spec in config.surfaces:
        sb = block.surface[spec.name]
        g = layout.geometry[spec.name]
        sb.lift = pyo.Expression(block.conditions, rule=lambda s, c: _surface_lift(block, c, s),
                                 doc="lift of the surface (N)")
        sb.drag_induced = pyo.Expression(
            block.conditions,
            rule=lambda s, c: 2 * sum(s.panel_force[c, i, j, 0] * pyo.cos(block.alpha[c])
                                      + s.panel_force[c, i, j, 2] * pyo.sin(block.alpha[c])
                                      for i in s.chordwise_panels for j in s.strips),
            doc="induced drag of the surface (N, both halves)")
        sb.reference_area = pyo.Expression(expr=g["s_ref"] * length**2,
                                           doc="reference area of the surface (m^2, both halves)")
        sb.CL = pyo.Expression(block.conditions,
                               rule=lambda s, c: s.lift[c] / (block.dynamic_pressure[c] * s.reference_area),
                               doc="lift coefficient of the surface over its own reference area")
        sb.CDi = pyo.Expression(
            block.conditions, rule=lambda s, c: s.drag_induced[c] / (block.dynamic_pressure[c] * s.reference_area),
            doc="induced drag coefficient of the surface over its own reference area")
        sb.strip_lift = pyo.Expression(
            block.conditions, sb.strips,
            rule=lambda s, c, j: sum(-s.panel_force[c, i, j, 0] * pyo.sin(block.alpha[c])
                                     + s.panel_force[c, i, j, 2] * pyo.cos(block.alpha[c]) for i in s.chordwise_panels),
            doc="lift of each strip of the half surface (N)")
        sb.strip_drag = pyo.Expression(
            block.conditions, sb.strips,
            rule=lambda s, c, j: sum(s.panel_force[c, i, j, 0] * pyo.cos(block.alpha[c])
                                     + s.panel_force[c, i, j, 2] * pyo.sin(block.alpha[c]) for i in s.chordwise_panels),
            doc="induced drag of each strip of the half surface (N)")

        def sectional_rule(s, c, j, g=g):
            strip_lift = sum(-s.panel_force[c, i, j, 0] * pyo.sin(block.alpha[c])
                             + s.panel_force[c, i, j, 2] * pyo.cos(block.alpha[c]) for i in s.chordwise_panels)
            return strip_lift / (block.dynamic_pressure[c] * g["strip_chords"][j] * g["widths"][j] * length**2)

        sb.sectional_cl = pyo.Expression(block.conditions, sb.strips, rule=sectional_rule,
                                         doc="sectional lift coefficient of each strip")
        if config.with_viscous:
            sb.CDv = pyo.Expression(
                block.conditions,
                rule=lambda s, c, g=g: viscous_drag_coefficient(
                    g, block.reynolds_per_length[c] * length, block.mach[c], s.t_over_c, config.k_lam,
                    config.c_max_t),
                doc="viscous drag coefficient of the surface (over its own reference area)")


def _declare_coefficients(layout):
    """Totals section of :func:`build_vlm`: total drag and the aerodynamic coefficients."""
    block, names, config = layout.block, layout.names, layout.config
    mac_wing = layout.geometry[names[0]]["mac"] * layout.length

    def cdv_rule(b, c):
        if not config.with_viscous:
            return 0.0
        return (sum(b.surface[n].CDv[c] * layout.geometry[n]["s_ref"] for n in names)
                * (u.m**2 if layout.fixed else 1.0) / b.reference_area)

    block.CDv = pyo.Expression(block.conditions, rule=cdv_rule, doc="viscous drag coefficient")
    block.drag_definition = pyo.Constraint(
        block.conditions,
        rule=lambda b, c: b.drag[c] == b.drag_induced[c] + b.dynamic_pressure[c] * b.reference_area * (b.CDv[c] + b.cd0),
        doc="total drag is induced plus viscous plus parasitic drag")
    block.CL = pyo.Expression(block.conditions, rule=lambda b, c: b.lift[c] / (b.dynamic_pressure[c] * b.reference_area),
                              doc="lift coefficient")
    block.CDi = pyo.Expression(block.conditions,
                               rule=lambda b, c: b.drag_induced[c] / (b.dynamic_pressure[c] * b.reference_area),
                               doc="induced drag coefficient")
    block.CD = pyo.Expression(block.conditions, rule=lambda b, c: b.drag[c] / (b.dynamic_pressure[c] * b.reference_area),
                              doc="total drag coefficient")
    block.CM = pyo.Expression(
        block.conditions,
        rule=lambda b, c: b.pitching_moment[c] / (b.dynamic_pressure[c] * b.reference_area * mac_wing),
        doc="pitching-moment coefficient (wing mean aerodynamic chord)")


def vlm_mesh_values(block):
    """Numeric half meshes (list, m) the VLM block sees: fixed meshes or current mesh Var values."""
    meshes = []
    for spec in block.config.surfaces:
        if spec.fixed:
            meshes.append(np.asarray(spec.mesh, dtype=float))
            continue
        values = current_values(block.surface[spec.name].mesh)
        meshes.append(np.array([[[values[i, j, k] for k in range(3)] for j in range(spec.ny)]
                                for i in range(spec.num_x)]))
    return meshes


def initialize_vlm(block):
    """Solve the circulations with numpy and set every state and output Var; set scaling factors.

    Needs values for the inputs (conditions, ``moment_reference``, ``cd0``, ``t_over_c``, for
    free geometry the mesh Vars, for rotated surfaces their ``panel_rotation`` and ``incidence``).
    Fixed/free status of Vars is not changed.
    """
    config = block.config
    meshes = vlm_mesh_values(block)
    mref = [pyo.value(block.moment_reference[k]) for k in block.axes]
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    sf = block.scaling_factor
    geometries = [panel_geometry(mesh, config.s_ref_type) for mesh in meshes]
    shared = (influence_matrices(meshes, wake_leg_direction(block.wake, 0.0, config.wake_angle))
              if block.wake == "body_fixed" else None)
    for c in block.conditions:
        alpha, speed, rho = (pyo.value(block.alpha[c]), pyo.value(block.airspeed[c]), pyo.value(block.density[c]))
        normals, bounds = zip(*(rotated_panel_vectors(block, spec, geometry, c)
                                for spec, geometry in zip(config.surfaces, geometries)))
        result = solve_vlm_numpy(meshes, alpha, speed, rho, block.wake, mref, config.s_ref_type, normals, bounds,
                                 config.wake_angle, shared)
        for k, component in enumerate((np.cos(alpha), 0.0, np.sin(alpha))):
            block.freestream[c, k].set_value(speed * component)
            sf[block.freestream[c, k]] = 1.0 / speed
            sf[block.freestream_definition[c, k]] = 1.0 / speed
        q_s = 0.5 * rho * speed**2 * result["s_ref"]
        chord = result["geometry"][0]["mac"]
        for spec, gam, w, w_colloc, f in zip(config.surfaces, result["gamma"], result["induced_velocity"],
                                             result["collocation_velocity"], result["forces"]):
            sb = block.surface[spec.name]
            panels = gam.size
            for i in sb.chordwise_panels:
                for j in sb.strips:
                    sb.circulation[c, i, j].set_value(gam[i, j])
                    sf[sb.circulation[c, i, j]] = 1.0 / (speed * chord)
                    sf[sb.circulation_balance[c, i, j]] = 1.0 / speed
                    for k in block.axes:
                        if spec.rotated:
                            sb.collocation_velocity[c, i, j, k].set_value(w_colloc[i, j, k])
                            sf[sb.collocation_velocity[c, i, j, k]] = 1.0 / speed
                            sf[sb.collocation_velocity_definition[c, i, j, k]] = 1.0 / speed
                        sb.induced_velocity[c, i, j, k].set_value(w[i, j, k])
                        sb.panel_force[c, i, j, k].set_value(f[i, j, k])
                        sf[sb.induced_velocity[c, i, j, k]] = 1.0 / speed
                        sf[sb.induced_velocity_definition[c, i, j, k]] = 1.0 / speed
                        sf[sb.panel_force[c, i, j, k]] = panels / q_s
                        sf[sb.kutta_joukowski_force[c, i, j, k]] = panels / q_s
        block.lift[c].set_value(result["lift"])
        block.drag_induced[c].set_value(result["drag"])
        moment = result["CM"] * q_s * chord
        block.pitching_moment[c].set_value(moment)
        # Viscous drag from the numeric geometry: evaluating the block's Expressions would walk the
        # symbolic geometry of a free planform once per condition.
        cdv = 0.0
        reynolds, mach = block.reynolds_per_length[c].value, block.mach[c].value
        # O(1) when scaled, like the other inputs: unscaled, a Reynolds number per length of
        # 1e6 / m, on which the drag depends weakly, is a nearly free direction of IPOPT's steps
        for var, value in ((block.reynolds_per_length[c], reynolds), (block.mach[c], mach)):
            if value:
                sf[var] = 1.0 / value
        if config.with_viscous:
            cdv = sum(viscous_drag_coefficient(g, reynolds, mach, pyo.value(block.surface[spec.name].t_over_c),
                                               config.k_lam, config.c_max_t) * g["s_ref"]
                      for spec, g in zip(config.surfaces, geometries)) / result["s_ref"]
        block.drag[c].set_value(result["drag"] + q_s * (cdv + pyo.value(block.cd0)))
        for var, con in ((block.lift, block.lift_definition), (block.drag_induced, block.drag_induced_definition),
                         (block.drag, block.drag_definition)):
            sf[var[c]] = 1.0 / q_s
            sf[con[c]] = 1.0 / q_s
        sf[block.pitching_moment[c]] = 1.0 / (q_s * chord)
        sf[block.pitching_moment_definition[c]] = 1.0 / (q_s * chord)
