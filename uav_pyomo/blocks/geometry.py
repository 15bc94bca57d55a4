"""Parametric lifting-surface geometry (OpenAeroStruct-compatible mesh), numpy and Pyomo.

The mesh of a symmetric half surface follows OpenAeroStruct 2.12 (DESIGN.md section 4):
``mesh[i, j, :]`` with ``i = 0..num_x-1`` chordwise (leading edge first) and ``j = 0..ny-1``
spanwise on the left half, tip first (``y`` from ``-b/2`` to ``0``), ``ny = (num_y + 1) / 2``.
From a rectangular planform with uniform spacing the transformations are applied in the order
taper, sweep, span, dihedral, twist, which gives the closed form used here

    f_j   = 1 - j / (ny - 1)                      (spanwise fraction, 1 at the tip)
    tau_j = 1 + (taper - 1) f_j                   (chord scale about the quarter chord)
    qc_j  = (c_r/4 + f_j b/2 tan(sweep), -f_j b/2, f_j b/2 tan(dihedral))
    d_ij  = (xi_i - 1/4) c_r tau_j                (chordwise offset from the quarter chord)
    mesh_ij = qc_j + d_ij (cos ty_j, sin tx_j sin ty_j, -cos tx_j sin ty_j)

with ``xi_i = i / (num_x - 1)``, ``ty_j`` the B-spline twist (nose up positive) and ``tx_j`` the
OpenAeroStruct rotation about x, ``atan(dz/dy)`` of the quarter-chord line, i.e. ``-dihedral``
outboard of the root and 0 at the root. ``sweep`` acts on the quarter-chord line.

Surfaces from data (section "Surfaces from data" below): :func:`planform_mesh` builds the mesh of
a planform given by sections (chord, twist, leading-edge position, kinks allowed) with uniform or
cosine spanwise spacing; :func:`twist_mesh` twists any mesh; :class:`MeshSurfaceConfig` makes a
block of a given mesh with twist control points, the same outputs as the parametric block.

Functions in this module are generic: they accept floats/numpy arrays or Pyomo expressions
(numpy object arrays), so the same formulas give numbers (fixed geometry) and symbolic Pyomo
expressions (design).
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real

import numpy as np
import pyomo.environ as pyo
from scipy.interpolate import BSpline

from uav_pyomo.blocks.block_tools import Choice, Domain, DomainError, check_domains, ranged

__all__ = [
    "cross",
    "dot",
    "norm",
    "total",
    "bspline_basis",
    "bspline_matrix",
    "surface_mesh",
    "panel_geometry",
    "LiftingSurfaceConfig",
    "build_lifting_surface",
    "initialize_lifting_surface",
    "mesh_values",
    "PlanformSection",
    "SPANWISE_SPACINGS",
    "spanwise_fractions",
    "planform_mesh",
    "twist_mesh",
    "MeshSurfaceConfig",
    "surface_extent",
]


CHORDWISE_NODES_DOMAIN = Domain(2, integer=True)  # num_x
SPANWISE_NODES_DOMAIN = Domain(3, integer=True)  # num_y, OpenAeroStruct's full-span count, odd
# planform inputs: the Vars' bounds, and the range of the configuration values that fix them
SPAN_DOMAIN = Domain(1e-3, unit="m")
ROOT_CHORD_DOMAIN = Domain(1e-4, unit="m")
TAPER_DOMAIN = Domain(1e-3, unit="-")
THICKNESS_TO_CHORD_DOMAIN = Domain(1e-3, 0.5, unit="-")
#: Number of twist B-spline control points of a surface (the configuration's twist_cp_deg lists).
TWIST_CP_COUNT_DOMAIN = Domain(2, integer=True)


def require_odd_span_nodes(num_y: int) -> None:
    """Raise :class:`DomainError` unless the full-span node count ``num_y`` is odd (a root node)."""
    if num_y % 2 == 0:
        raise DomainError("num_y", num_y, f"must be odd; {SPANWISE_NODES_DOMAIN.describe()}")


def _is_number(x) -> bool:
    return isinstance(x, (Real, np.floating, np.integer))


def _elementwise(numeric, symbolic):
    """Apply ``numeric`` to numbers and ``symbolic`` (a Pyomo intrinsic) to expressions."""

    def apply(x):
        if isinstance(x, np.ndarray):
            if x.dtype != object:
                return numeric(x)
            return np.array([apply(v) for v in x.ravel()], dtype=object).reshape(x.shape)
        return numeric(x) if _is_number(x) else symbolic(x)

    return apply


sin = _elementwise(np.sin, pyo.sin)
cos = _elementwise(np.cos, pyo.cos)
tan = _elementwise(np.tan, pyo.tan)
log10 = _elementwise(np.log10, pyo.log10)


def cross(a, b):
    """Cross product along the last axis (numbers or expressions)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def dot(a, b):
    """Dot product along the last axis (numbers or expressions)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm(a):
    """Euclidean norm along the last axis (numbers or expressions)."""
    return dot(a, a) ** 0.5


def total(a, axis=None):
    """Sum of an array of numbers or expressions (numpy reductions fail on Pyomo arrays)."""
    a = np.asarray(a)
    if a.dtype != object:
        return np.sum(a, axis=axis)
    if axis is None:
        return sum(a.ravel().tolist())
    moved = np.moveaxis(a, axis, 0)
    out = moved[0].copy()
    for item in moved[1:]:
        out = out + item
    return out


def bspline_basis(num_cp: int, eta) -> np.ndarray:
    """Basis matrix ``B[len(eta), num_cp]`` of a clamped uniform B-spline on [0, 1].

    Order ``min(num_cp, 4)`` (OpenMDAO's ``bsplines`` interpolation with control points spanning
    [0, 1]); one control point gives a constant, two linear interpolation. ``eta`` are the
    normalised parameters (0 at the tip, 1 at the root); ``values = B @ control_points``.
    """
    eta = np.asarray(eta, dtype=float)
    if num_cp == 1:
        return np.ones((eta.size, 1))
    order = min(num_cp, 4)
    degree = order - 1
    interior = np.linspace(0.0, 1.0, num_cp - order + 2)
    knots = np.concatenate([np.zeros(degree), interior, np.ones(degree)])
    return BSpline.design_matrix(eta, knots, degree).toarray()


BSPLINE_SAMPLINGS = ("nodes", "element_midpoints")


def bspline_matrix(num_cp: int, num_nodes: int, sampling: str = "nodes") -> np.ndarray:
    """Basis matrix of OpenAeroStruct's spanwise B-splines on uniformly spaced nodes, tip first.

    :func:`bspline_basis` (order ``min(num_cp, 4)``, clamped uniform knots) evaluated at the
    normalised spanwise coordinates of ``num_nodes`` uniformly spaced nodes. ``values = B @
    control_points``.

    Parameters
    ----------
    num_cp : int
        Control points (tip -> root), >= 1.
    num_nodes : int
        Nodes along the span, >= 2.
    sampling : str
        'nodes': at the nodes, ``eta = linspace(0, 1, num_nodes)``, ``B[num_nodes, num_cp]`` (the
        twist, OpenAeroStruct 2.12's node coordinates); 'element_midpoints': at the midpoints of
        the ``num_nodes - 1`` elements between them, ``eta_e = (e + 1/2) / (num_nodes - 1)``,
        ``B[num_nodes - 1, num_cp]`` (spar radius and wall thickness, OpenAeroStruct 2.12's
        ``get_normalized_span_coords(surface, mid_panel=True)``: the end control points are then
        not attained by the end elements).
    """
    if sampling not in BSPLINE_SAMPLINGS:
        raise ValueError(f"sampling = {sampling!r}: allowed values are {', '.join(map(repr, BSPLINE_SAMPLINGS))}")
    if not isinstance(num_nodes, int) or num_nodes < 2:
        raise ValueError(f"num_nodes = {num_nodes!r}: must be an integer >= 2")
    if sampling == "nodes":
        return bspline_basis(num_cp, np.linspace(0.0, 1.0, num_nodes))
    num_elements = num_nodes - 1
    return bspline_basis(num_cp, (np.arange(num_elements) + 0.5) / num_elements)


def surface_mesh(num_x, ny, span, root_chord, taper, sweep, dihedral, twist,
                 x_offset=0.0, z_offset=0.0):
    """Half-surface mesh ``[num_x, ny, 3]`` (m) from planform parameters (angles in radians).

    ``twist`` holds the nodal twist angles ``[ny]`` (tip first); the other parameters are
    scalars. Numbers give a float array, Pyomo expressions an object array of expressions.
    """
    f = np.linspace(1.0, 0.0, ny)
    xi = np.linspace(0.0, 1.0, num_x)
    twist = np.asarray(twist, dtype=object if not _is_number(np.ravel(twist)[0]) else float)
    half_span = 0.5 * span
    tau = 1.0 + (taper - 1.0) * f
    qc_x = 0.25 * root_chord + f * half_span * tan(sweep) + x_offset
    qc_y = -f * half_span
    qc_z = f * half_span * tan(dihedral) + z_offset
    rot_x = np.array([-dihedral] * (ny - 1) + [0.0 * dihedral], dtype=object)
    if _is_number(dihedral):
        rot_x = rot_x.astype(float)
    cos_ty, sin_ty = cos(twist), sin(twist)
    cos_tx, sin_tx = cos(rot_x), sin(rot_x)
    direction = np.stack([cos_ty, sin_tx * sin_ty, -cos_tx * sin_ty], axis=-1)  # [ny, 3]
    offset = np.outer(xi - 0.25, np.ones(ny)) * root_chord * tau[None, :]  # [num_x, ny]
    qc = np.stack([qc_x * np.ones(ny), qc_y, qc_z * np.ones(ny)], axis=-1)
    return qc[None, :, :] + offset[:, :, None] * direction[None, :, :]


def panel_geometry(mesh, s_ref_type: str = "wetted"):
    """Strip and panel quantities of a half-surface mesh (OpenAeroStruct VLMGeometry).

    Returns a dict of arrays (numbers or expressions): ``normals[nx-1, ny-1, 3]`` (unit),
    ``s_ref`` (full surface, m^2), ``widths[ny-1]`` (quarter-chord strip width in the y-z plane),
    ``lengths_3d[ny-1]`` (quarter-chord strip length), ``cos_sweep[ny-1]`` (widths /
    lengths_3d), ``chords[ny]`` (leading to trailing edge distance), ``lengths[ny]`` (camber-line
    length), ``strip_chords[ny-1]`` (mean of the two node chords), ``mac`` (mean aerodynamic
    chord), ``force_points[nx-1, ny-1, 3]`` (1/4 chord, mid-span of each panel),
    ``collocation_points[nx-1, ny-1, 3]`` (3/4 chord), ``bound_vectors[nx-1, ny-1, 3]``
    (1/4-chord bound segment of each panel, from node j+1 to node j).
    """
    if s_ref_type not in ("wetted", "projected"):
        raise ValueError(f"s_ref_type = {s_ref_type!r}: allowed values are 'wetted', 'projected'")
    diag_1 = mesh[:-1, 1:, :] - mesh[1:, :-1, :]
    diag_2 = mesh[:-1, :-1, :] - mesh[1:, 1:, :]
    normal_raw = cross(diag_1, diag_2)
    normal_norm = norm(normal_raw)
    normals = normal_raw / normal_norm[..., None]
    # 0.5 |n| per panel, doubled for the mirror half
    if s_ref_type == "wetted":
        s_ref = total(normal_norm)
    else:
        projected = normal_raw[..., 2]
        s_ref = total((projected * projected) ** 0.5)
    quarter_chord = 0.75 * mesh[0] + 0.25 * mesh[-1]
    dqc = quarter_chord[1:] - quarter_chord[:-1]
    widths = (dqc[:, 1] * dqc[:, 1] + dqc[:, 2] * dqc[:, 2]) ** 0.5
    lengths_3d = norm(dqc)
    chords = norm(mesh[0] - mesh[-1])
    lengths = total(norm(mesh[1:] - mesh[:-1]), axis=0)
    strip_chords = 0.5 * (chords[1:] + chords[:-1])
    mac = 2.0 * total(strip_chords * strip_chords * widths) / s_ref
    bound_points = 0.75 * mesh[:-1] + 0.25 * mesh[1:]
    force_points = 0.5 * (bound_points[:, :-1] + bound_points[:, 1:])
    colloc_line = 0.25 * mesh[:-1] + 0.75 * mesh[1:]
    collocation_points = 0.5 * (colloc_line[:, :-1] + colloc_line[:, 1:])
    bound_vectors = bound_points[:, :-1] - bound_points[:, 1:]
    return {
        "normals": normals,
        "s_ref": s_ref,
        "widths": widths,
        "lengths_3d": lengths_3d,
        "cos_sweep": widths / lengths_3d,
        "chords": chords,
        "lengths": lengths,
        "strip_chords": strip_chords,
        "mac": mac,
        "force_points": force_points,
        "collocation_points": collocation_points,
        "bound_vectors": bound_vectors,
    }


@dataclass(frozen=True)
class LiftingSurfaceConfig:
    """Options of a lifting-surface geometry block.

    Attributes
    ----------
    num_x : int
        Chordwise mesh nodes (>= 2); ``num_x - 1`` panels along the chord.
    num_y : int
        Full-span spanwise nodes as in OpenAeroStruct (odd, >= 3); the block models the left
        half, ``(num_y + 1) / 2`` nodes, tip first.
    num_twist_cp : int
        Number of twist B-spline control points (>= 2), ordered tip to root.
    s_ref_type : str
        Reference area used as ``reference_area``: 'wetted' (OpenAeroStruct default, area of the
        mesh surface) or 'projected' (area projected on the x-y plane).
    """

    num_x: int = ranged(3, domain=CHORDWISE_NODES_DOMAIN)
    num_y: int = ranged(11, domain=SPANWISE_NODES_DOMAIN)
    num_twist_cp: int = ranged(2, domain=TWIST_CP_COUNT_DOMAIN)
    s_ref_type: str = ranged("wetted", domain=Choice(("wetted", "projected")))

    def __post_init__(self):
        check_domains(self)
        require_odd_span_nodes(self.num_y)

    @property
    def ny(self) -> int:
        """Spanwise nodes of the half surface."""
        return (self.num_y + 1) // 2


def build_lifting_surface(block, config):
    """Populate ``block`` with a parametric symmetric lifting surface (wing or tail).

    ``config``: :class:`LiftingSurfaceConfig` (the parametric trapezoid described here) or
    :class:`MeshSurfaceConfig` (a given mesh twisted by ``twist_cp``; see :func:`build_mesh_surface`).

    Inputs (Vars, fixed for analysis or free for design): ``span`` (m, full span measured on
    the quarter-chord line), ``root_chord`` (m), ``taper`` (tip/root chord), ``sweep``
    (quarter-chord sweep, rad), ``dihedral`` (rad), ``twist_cp[k]`` (rad, tip to root, nose up),
    ``t_over_c`` (thickness-to-chord), ``spar_position`` (spar chordwise position, fraction of
    chord), ``x_offset`` and ``z_offset`` (m, root leading-edge position).

    Outputs (named Expressions): ``mesh[i, j, k]`` (m, OpenAeroStruct ordering, see module
    docstring), ``twist[j]`` (rad), ``wetted_area`` and ``projected_area`` (m^2, full surface),
    ``reference_area`` (the one chosen by ``s_ref_type``), ``mean_aerodynamic_chord`` (m),
    ``chord[j]`` (m, node chords), ``strip_width[j]`` and ``strip_chord[j]`` (m),
    ``strip_sweep[j]`` (rad, planform quarter-chord sweep of each strip, aft positive) and
    ``strip_cos_sweep[j]`` (its cosine in the 3-D sense used by the form factor),
    ``spar_node[j, k]`` (m, ``(1 - x_spar) LE + x_spar TE``) and ``max_spar_radius[j]`` (m,
    half the airfoil thickness at each spar station, ``(t/c) c_j / 2``).

    Assumptions: uniform spanwise and chordwise spacing, symmetric surface, one thickness-to-chord
    ratio for the surface.
    """
    if isinstance(config, MeshSurfaceConfig):
        return build_mesh_surface(block, config)
    _declare_planform_inputs(block, config)
    named_mesh = _declare_mesh(block, config)
    _declare_surface_properties(block, config, named_mesh)
    block.config = config
    return block


def _declare_index_sets(block, config) -> None:
    """Node, strip, axis and twist-point index sets of a lifting-surface block."""
    block.chordwise_nodes = pyo.RangeSet(0, config.num_x - 1)
    block.spanwise_nodes = pyo.RangeSet(0, config.ny - 1)
    block.strips = pyo.RangeSet(0, config.ny - 2)
    block.axes = pyo.RangeSet(0, 2)
    block.twist_points = pyo.RangeSet(0, config.num_twist_cp - 1)


def _declare_planform_inputs(block, config):
    """Inputs section of :func:`build_lifting_surface`: index sets and the planform Vars."""
    u = pyo.units
    _declare_index_sets(block, config)

    block.span = pyo.Var(bounds=(SPAN_DOMAIN.low, None), units=u.m, doc="full span on the quarter-chord line")
    block.root_chord = pyo.Var(bounds=(ROOT_CHORD_DOMAIN.low, None), units=u.m, doc="root chord")
    block.taper = pyo.Var(bounds=(TAPER_DOMAIN.low, None), units=u.dimensionless, doc="tip chord / root chord")
    block.sweep = pyo.Var(bounds=(-1.4, 1.4), units=u.rad, doc="quarter-chord sweep angle")
    block.dihedral = pyo.Var(bounds=(-1.4, 1.4), units=u.rad, doc="dihedral angle")
    block.twist_cp = pyo.Var(block.twist_points, units=u.rad, doc="twist control points, tip to root")
    block.t_over_c = pyo.Var(bounds=(THICKNESS_TO_CHORD_DOMAIN.low, THICKNESS_TO_CHORD_DOMAIN.high),
                             units=u.dimensionless, doc="thickness-to-chord ratio")
    block.spar_position = pyo.Var(bounds=(0.0, 1.0), units=u.dimensionless,
                                  doc="spar chordwise position as a fraction of chord")
    block.x_offset = pyo.Var(units=u.m, doc="x of the root leading edge")
    block.z_offset = pyo.Var(units=u.m, doc="z of the root leading edge")


def _declare_mesh(block, config):
    """Mesh section of :func:`build_lifting_surface`: twist and mesh nodes; returns the named mesh array."""
    nx, ny = config.num_x, config.ny
    basis = bspline_matrix(config.num_twist_cp, ny)
    cps = [block.twist_cp[k] for k in block.twist_points]
    block.twist = pyo.Expression(
        block.spanwise_nodes, rule=lambda b, j: sum(basis[j, k] * cps[k] for k in range(len(cps)) if basis[j, k] != 0.0),
        doc="nodal twist (rad), B-spline of the control points",
    )
    twist = np.array([block.twist[j] for j in block.spanwise_nodes], dtype=object)
    mesh = surface_mesh(nx, ny, block.span, block.root_chord, block.taper, block.sweep, block.dihedral,
                        twist, block.x_offset, block.z_offset)
    block.mesh = pyo.Expression(block.chordwise_nodes, block.spanwise_nodes, block.axes,
                                rule=lambda b, i, j, k: mesh[i, j, k], doc="mesh nodes (m)")
    return np.array([[[block.mesh[i, j, k] for k in range(3)] for j in range(ny)] for i in range(nx)],
                    dtype=object)


def _declare_surface_properties(block, config, named):
    """Properties section of :func:`build_lifting_surface`: areas, chords, strips, MAC, spar line."""
    nx = config.num_x
    wetted = panel_geometry(named, "wetted")
    block.wetted_area = pyo.Expression(expr=wetted["s_ref"], doc="wetted (mesh) area of the full surface")
    block.projected_area = pyo.Expression(expr=panel_geometry(named, "projected")["s_ref"],
                                          doc="area of the full surface projected on the x-y plane")
    area = block.wetted_area if config.s_ref_type == "wetted" else block.projected_area
    block.reference_area = pyo.Expression(expr=area, doc=f"reference area ({config.s_ref_type})")
    block.chord = pyo.Expression(block.spanwise_nodes, rule=lambda b, j: wetted["chords"][j],
                                 doc="leading- to trailing-edge distance per node")
    block.strip_width = pyo.Expression(block.strips, rule=lambda b, j: wetted["widths"][j],
                                       doc="quarter-chord strip width in the y-z plane")
    block.strip_chord = pyo.Expression(block.strips, rule=lambda b, j: 0.5 * (b.chord[j] + b.chord[j + 1]),
                                       doc="mean chord of each strip")
    block.strip_cos_sweep = pyo.Expression(block.strips, rule=lambda b, j: wetted["cos_sweep"][j],
                                           doc="cosine of the quarter-chord sweep of each strip")

    def strip_sweep_rule(b, j):
        qc = [[0.75 * b.mesh[0, n, k] + 0.25 * b.mesh[nx - 1, n, k] for k in (0, 1)] for n in (j, j + 1)]
        return pyo.atan((qc[0][0] - qc[1][0]) / (qc[1][1] - qc[0][1]))

    block.strip_sweep = pyo.Expression(block.strips, rule=strip_sweep_rule,
                                       doc="quarter-chord sweep angle of each strip in planform view (rad, aft positive)")
    block.mean_aerodynamic_chord = pyo.Expression(
        expr=2.0 * sum(block.strip_chord[j] ** 2 * block.strip_width[j] for j in block.strips) / area,
        doc="mean aerodynamic chord (OpenAeroStruct definition)",
    )
    block.spar_node = pyo.Expression(
        block.spanwise_nodes, block.axes,
        rule=lambda b, j, k: (1 - b.spar_position) * b.mesh[0, j, k] + b.spar_position * b.mesh[nx - 1, j, k],
        doc="spar (beam) node coordinates",
    )
    block.max_spar_radius = pyo.Expression(
        block.spanwise_nodes, rule=lambda b, j: 0.5 * b.t_over_c * b.chord[j],
        doc="largest spar outer radius the airfoil allows at each spar station",
    )


def initialize_lifting_surface(block):
    """Set a ``scaling_factor`` Suffix on the design variables from their magnitudes.

    The geometry is explicit (Expressions of the inputs), so there is nothing to solve; the
    inputs must have values (fixed or initial guesses).
    """
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    if isinstance(block.config, MeshSurfaceConfig):
        return  # the twist control points are O(1) radians already
    span, chord = pyo.value(block.span), pyo.value(block.root_chord)
    block.scaling_factor[block.span] = 1.0 / span
    block.scaling_factor[block.root_chord] = 1.0 / chord
    block.scaling_factor[block.x_offset] = 1.0 / span
    block.scaling_factor[block.z_offset] = 1.0 / span


def mesh_values(block) -> np.ndarray:
    """Numeric mesh ``[num_x, ny, 3]`` (m) of a lifting-surface block at the current inputs."""
    nx, ny = block.config.num_x, block.config.ny
    return np.array([[[pyo.value(block.mesh[i, j, k]) for k in range(3)] for j in range(ny)] for i in range(nx)])


def surface_extent(block) -> float:
    """Largest planform dimension (m) of a surface block: span or root chord (parametric) or the
    largest extent of the given mesh; a length scale for scaling."""
    if isinstance(block.config, MeshSurfaceConfig):
        mesh = np.asarray(block.config.mesh)
        return float(max(2.0 * np.ptp(mesh[..., 1]), np.ptp(mesh[..., 0])))
    return max(pyo.value(block.span), pyo.value(block.root_chord))


# ----------------------------------------------------------------------------------------------
# Surfaces from data
# ----------------------------------------------------------------------------------------------

SPANWISE_SPACINGS = ("uniform", "cosine")


@dataclass(frozen=True)
class PlanformSection:
    """One spanwise section of a planform description (SI units; twist in degrees).

    Attributes
    ----------
    y : float
        Spanwise distance from the root (m), >= 0; the first section is the root (y = 0).
    chord : float
        Chord (m), > 0.
    leading_edge_x : float
        x of the leading edge (m, aft positive).
    leading_edge_z : float
        z of the leading edge (m, up positive): dihedral as a height.
    twist_deg : float
        Twist (degrees, nose up positive) about the section's quarter-chord point.
    """

    y: float = ranged(domain=Domain(0.0, unit="m"))
    chord: float = ranged(domain=Domain(0.0, low_open=True, unit="m"))
    leading_edge_x: float = ranged(0.0, domain=Domain(unit="m"))
    leading_edge_z: float = ranged(0.0, domain=Domain(unit="m"))
    twist_deg: float = ranged(0.0, domain=Domain(-90.0, 90.0, True, True, unit="deg"))

    def __post_init__(self):
        check_domains(self)


def spanwise_fractions(ny: int, spacing: str = "uniform", kinks=()) -> np.ndarray:
    """Spanwise node positions as fractions of the half span, tip first: ``[ny]`` from 1 to 0.

    'uniform': equal steps; 'cosine': the full-span cosine distribution ``cos(pi/2 j/(ny-1))`` (nodes
    closer together towards the tip, OpenAeroStruct's full cosine spacing). Each fraction in ``kinks``
    (interior sections, in (0, 1)) moves the node nearest to it onto it, so a kinked planform is
    exact; two kinks sharing a nearest node raise ``ValueError`` (use more nodes).
    """
    if spacing not in SPANWISE_SPACINGS:
        raise DomainError("spacing", spacing, "allowed values " + ", ".join(map(repr, SPANWISE_SPACINGS)))
    steps = np.arange(ny) / (ny - 1)
    fractions = 1.0 - steps if spacing == "uniform" else np.cos(0.5 * np.pi * steps)
    fractions[0], fractions[-1] = 1.0, 0.0
    moved = set()
    for kink in kinks:
        j = int(np.argmin(np.abs(fractions[1:-1] - kink))) + 1
        if j in moved:
            raise ValueError(f"sections at {kink:g} of the half span and another share node {j}: give more "
                             "spanwise nodes (num_y)")
        moved.add(j)
        fractions[j] = kink
    return fractions


def twist_mesh(mesh, twist):
    """Mesh ``[nx, ny, 3]`` with each station twisted by ``twist[j]`` (rad, nose up) about its quarter chord.

    Station j turns by ``R = R_x(tx) R_y(ty) R_x(-tx)`` about its quarter-chord point, ``tx = atan(dz/dy)``
    of the quarter-chord segment to the next inboard node (0 at the root): on a mesh whose chords lie
    along x this is OpenAeroStruct's ``R_x(tx) R_y(ty)``, and zero twist leaves any mesh unchanged.
    ``mesh`` is numeric; ``twist`` numbers or Pyomo expressions (the result then holds expressions).
    """
    mesh = np.asarray(mesh, dtype=float)
    quarter = 0.75 * mesh[0] + 0.25 * mesh[-1]
    dq = quarter[1:] - quarter[:-1]
    tx = np.append(np.arctan(dq[:, 2] / dq[:, 1]), 0.0)  # y increases towards the root
    cx, sx = np.cos(tx), np.sin(tx)
    arm = mesh - quarter[None]
    # R_x(-tx) arm
    ay = cx[None] * arm[..., 1] + sx[None] * arm[..., 2]
    az = -sx[None] * arm[..., 1] + cx[None] * arm[..., 2]
    twist = np.asarray(twist, dtype=object if not _is_number(np.ravel(twist)[0]) else float)
    ct, st = cos(twist), sin(twist)
    # R_y(ty): x' = c x + s z, z' = -s x + c z
    bx = ct[None] * arm[..., 0] + st[None] * az
    bz = -st[None] * arm[..., 0] + ct[None] * az
    # R_x(tx)
    out_y = cx[None] * ay - sx[None] * bz
    out_z = sx[None] * ay + cx[None] * bz
    return quarter[None] + np.stack([bx * np.ones_like(arm[..., 0]), out_y, out_z], axis=-1)


def mesh_spanwise_coordinates(mesh) -> np.ndarray:
    """Normalised spanwise coordinate ``[ny]`` of the mesh's leading-edge nodes, 0 at the tip, 1 at the
    root: where the twist B-spline is evaluated (``linspace(0, 1, ny)`` for uniform spacing)."""
    y = np.asarray(mesh, dtype=float)[0, :, 1]
    return (y - y[0]) / (y[-1] - y[0])


def planform_mesh(sections, num_x: int, num_y: int, spacing: str = "uniform") -> np.ndarray:
    """Half mesh ``[num_x, (num_y + 1)/2, 3]`` (m) of a planform given by sections, tip first.

    ``sections``: :class:`PlanformSection` root first (y = 0) with increasing y; between sections the
    chord, leading-edge x and z and the twist vary linearly along the span, so interior sections are
    kinks (each lands on a mesh node, :func:`spanwise_fractions`). Chordwise nodes are uniform along
    each chord; the stations are twisted about their quarter chord (:func:`twist_mesh`). ``num_y`` is
    OpenAeroStruct's full-span node count (odd, >= 3).
    """
    CHORDWISE_NODES_DOMAIN.check("num_x", num_x)
    SPANWISE_NODES_DOMAIN.check("num_y", num_y)
    require_odd_span_nodes(num_y)
    sections = tuple(sections)
    if len(sections) < 2 or not all(isinstance(s, PlanformSection) for s in sections):
        raise DomainError("sections", sections, "must be at least 2 PlanformSection, root first")
    ys = np.array([s.y for s in sections])
    if ys[0] != 0.0 or np.any(np.diff(ys) <= 0.0):
        raise DomainError("sections", list(ys), "y must start at 0 (the root) and increase")
    half_span = ys[-1]
    fractions = spanwise_fractions((num_y + 1) // 2, spacing, ys[1:-1] / half_span)
    y = fractions * half_span

    def along(values):
        return np.interp(y, ys, values)

    chord = along([s.chord for s in sections])
    le_x, le_z = along([s.leading_edge_x for s in sections]), along([s.leading_edge_z for s in sections])
    twist = np.radians(along([s.twist_deg for s in sections]))
    xi = np.linspace(0.0, 1.0, num_x)
    mesh = np.zeros((num_x, len(y), 3))
    mesh[..., 0] = le_x[None] + xi[:, None] * chord[None]
    mesh[..., 1] = -y[None]
    mesh[..., 2] = le_z[None]
    return twist_mesh(mesh, twist)


@dataclass(frozen=True, eq=False)
class MeshSurfaceConfig:
    """Options of a lifting surface on a given mesh (twist control points on top of it).

    Attributes
    ----------
    mesh : numpy.ndarray
        Half mesh ``[num_x, ny, 3]`` (m), OpenAeroStruct ordering (leading edge first, tip first, y
        from -b/2 to 0), e.g. :func:`planform_mesh` or a mesh from a file.
    num_twist_cp : int
        Twist B-spline control points (>= 2, tip to root), evaluated at the mesh's normalised
        leading-edge y (:func:`mesh_spanwise_coordinates`) and added to the mesh's own twist.
    s_ref_type : str
        'wetted' (OpenAeroStruct default) or 'projected' reference area.
    """

    mesh: np.ndarray
    num_twist_cp: int = ranged(2, domain=TWIST_CP_COUNT_DOMAIN)
    s_ref_type: str = ranged("wetted", domain=Choice(("wetted", "projected")))

    def __post_init__(self):
        mesh = np.array(self.mesh, dtype=float)
        if (mesh.ndim != 3 or mesh.shape[2] != 3 or mesh.shape[0] < 2 or mesh.shape[1] < 2
                or not np.all(np.isfinite(mesh))):
            raise DomainError("mesh", mesh.shape, "must be a finite array [num_x >= 2, ny >= 2, 3]")
        if np.any(np.diff(mesh[0, :, 1]) <= 0.0) or abs(mesh[0, -1, 1]) > 1e-12 * np.ptp(mesh[0, :, 1]):
            raise DomainError("mesh", "y of the leading edge", "must increase from the tip to y = 0 at the root")
        mesh.setflags(write=False)
        object.__setattr__(self, "mesh", mesh)
        check_domains(self)

    @property
    def num_x(self) -> int:
        """Chordwise nodes."""
        return self.mesh.shape[0]

    @property
    def ny(self) -> int:
        """Spanwise nodes of the half surface."""
        return self.mesh.shape[1]

    @property
    def num_y(self) -> int:
        """OpenAeroStruct's full-span node count, ``2 ny - 1``."""
        return 2 * self.ny - 1


def build_mesh_surface(block, config: MeshSurfaceConfig):
    """Populate ``block`` with a lifting surface on a given mesh, twisted by control points.

    Inputs (Vars): ``twist_cp[k]`` (rad, tip to root, added to the mesh's own twist),
    ``t_over_c``, ``spar_position`` (as :func:`build_lifting_surface`). Outputs: the same named
    Expressions as :func:`build_lifting_surface` (``mesh``, ``twist``, areas, chords, strips, MAC,
    ``spar_node``, ``max_spar_radius``). There are no planform Vars (span, chord, sweep ...).
    """
    u = pyo.units
    nx, ny = config.num_x, config.ny
    _declare_index_sets(block, config)
    block.twist_cp = pyo.Var(block.twist_points, units=u.rad, initialize=0.0,
                             doc="twist control points added to the mesh's twist, tip to root")
    block.t_over_c = pyo.Var(bounds=(THICKNESS_TO_CHORD_DOMAIN.low, THICKNESS_TO_CHORD_DOMAIN.high),
                             units=u.dimensionless, doc="thickness-to-chord ratio")
    block.spar_position = pyo.Var(bounds=(0.0, 1.0), units=u.dimensionless,
                                  doc="spar chordwise position as a fraction of chord")
    basis = bspline_basis(config.num_twist_cp, mesh_spanwise_coordinates(config.mesh))
    cps = [block.twist_cp[k] for k in block.twist_points]
    block.twist = pyo.Expression(
        block.spanwise_nodes, rule=lambda b, j: sum(basis[j, k] * cps[k] for k in range(len(cps)) if basis[j, k] != 0.0),
        doc="nodal twist added to the mesh (rad), B-spline of the control points")
    twisted = twist_mesh(config.mesh, np.array([block.twist[j] for j in block.spanwise_nodes], dtype=object))
    block.mesh = pyo.Expression(block.chordwise_nodes, block.spanwise_nodes, block.axes,
                                rule=lambda b, i, j, k: twisted[i, j, k] * u.m, doc="mesh nodes (m)")
    named = np.array([[[block.mesh[i, j, k] for k in range(3)] for j in range(ny)] for i in range(nx)],
                     dtype=object)
    _declare_surface_properties(block, config, named)
    block.config = config
    return block
