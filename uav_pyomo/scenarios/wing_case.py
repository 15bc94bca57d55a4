"""OpenAeroStruct-style wing cases in a few lines: a surface description, an NLP and a fast analysis.

A :class:`WingSurface` plays the part of OpenAeroStruct's surface dictionary (SI units; angles in
degrees at this interface, radians inside the models). :func:`wing_case` poses it as one Pyomo NLP,
rigid VLM or aerostructural (VLM on the deformed mesh, tube-spar FEM, exact OpenAeroStruct
coupling), every input fixed; :meth:`WingCase.require_lift` adds the lift requirement ``L = n W``
(alpha becomes free), :meth:`WingCase.design` frees design variables, :meth:`WingCase.solve`
initializes, solves, certifies, and :meth:`WingCase.tables` returns pandas tables.
:func:`analyze` is the analysis path for a fixed design (numpy, no NLP): the same equations solved
by a converged Gauss-Seidel iteration of the blocks' numpy twins, one or many flight points.

Analysis (rigid VLM at alpha = 5 deg)::

    surface = WingSurface(num_x=3, num_y=31, span=2.0, root_chord=0.25, structure=False)
    point = FlightPoint(alpha_deg=5.0, airspeed_m_s=18.0, density_kg_m3=1.225,
                        reynolds_per_m=1.23e6, mach=0.053)
    print(analyze(surface, point).tables()["surface"])

Defaults that differ from OpenAeroStruct 2.12
---------------------------------------------
- ``failure='element'``: one stress constraint per element end, better for IPOPT than OAS's KS
  aggregate (``'ks'`` with ``ks_rho`` reproduces OAS).
- ``spar_within_airfoil=True``: the spar's outer radius is limited to half the airfoil thickness at
  each station; OAS has no such limit (``False`` reproduces OAS: the radius limit is then the span).
- ``num_y`` counts the nodes of the full span as in OAS (odd); the models hold the left half,
  ``(num_y + 1) / 2`` nodes, and the spar gets that many nodes without being told.
- Control points (twist, radius, thickness) are ordered tip to root, as OAS 2.12's.
- One flight point per aerostructural NLP (the exact deformed-mesh coupling; several points need
  :func:`~uav_pyomo.blocks.aerostructure.build_aerostructure`'s linear mode); :func:`analyze` takes many.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.aerostructure import AerostructureConfig, build_aerostructure, initialize_aerostructure
from uav_pyomo.blocks.block_tools import (FLAG, Choice, Domain, DomainError, check_domains, number, ranged)
from uav_pyomo.blocks.geometry import (SPANWISE_SPACINGS, LiftingSurfaceConfig, MeshSurfaceConfig, PlanformSection,
                                      bspline_basis, bspline_matrix, build_lifting_surface, initialize_lifting_surface,
                                      mesh_spanwise_coordinates, panel_geometry, planform_mesh, surface_mesh,
                                      twist_mesh)
from uav_pyomo.blocks.structures import (FAILURE_MODES, ClampedSpar, SparMaterial, TubeSparConfig,
                                         tube_section_properties, element_frames, von_mises_stress)
from uav_pyomo.blocks.transfer import displacement_transfer, load_transfer
from uav_pyomo.blocks.viscous import viscous_drag_coefficient
from uav_pyomo.blocks.vlm import VLMConfig, VLMSurface, build_vlm, initialize_vlm, solve_vlm_numpy
from uav_pyomo.results.wing_tables import aerostructure_arrays, vlm_arrays, wing_tables

__all__ = ["OAS_ALUMINIUM", "WingSurface", "FlightPoint", "WingCase", "wing_case", "analyze", "WingAnalysis"]

u = pyo.units
#: OpenAeroStruct's tutorial aluminium (E, G, density, yield, safety factor).
OAS_ALUMINIUM = SparMaterial(70e9, 30e9, 3000.0, 500e6, 2.5)
GRAVITY_M_S2 = 9.80665
POINT_NAMES = "point{}"


@dataclass(frozen=True, eq=False)
class WingSurface:
    """A symmetric wing described as OpenAeroStruct describes a surface (SI units, angles in degrees).

    Attributes
    ----------
    name : str
        Surface name (the VLM's surface index).
    num_x, num_y : int
        Chordwise nodes and OpenAeroStruct's full-span node count (odd); ignored with ``mesh``.
    span, root_chord, taper, sweep_deg, dihedral_deg : float
        Trapezoidal planform (m, m, -, quarter-chord sweep deg, deg), as OAS's ``gen_rect_mesh``
        and its transformations; ignored with ``mesh``.
    spacing : str
        Spanwise node spacing 'uniform' (the parametric planform, its Vars free to design) or
        'cosine' (the planform becomes a fixed mesh; twist stays a design variable).
    mesh : numpy.ndarray or None
        A given half mesh ``[nx, ny, 3]`` (m; OAS ordering, tip first), e.g. from
        :func:`~uav_pyomo.blocks.geometry.planform_mesh` of sections with kinks; replaces the planform.
    twist_cp_deg : tuple of float
        Twist control points (deg, tip to root, nose up), added to a given mesh's own twist.
    s_ref_type : str
        'wetted' (OAS default) or 'projected'.
    t_over_c, c_max_t, k_lam, cd0 : float
        Thickness-to-chord ratio, chordwise position of maximum thickness, laminar fraction, and the
        parasitic drag coefficient (OAS's ``CD0``).
    with_viscous : bool
        OAS's ``with_viscous``.
    structure : bool
        Tube spar (aerostructural) or rigid VLM only.
    fem_origin : float
        Spar chordwise position (fraction of chord), OAS's ``fem_origin``.
    radius_cp_m, thickness_cp_m : tuple of float
        Spar outer radius and wall thickness control points (m, tip to root).
    material : SparMaterial
        Spar material (default OAS's aluminium: E 70 GPa, G 30 GPa, 3000 kg/m^3, yield 500 MPa, SF 2.5).
    failure : str
        'element' (default here) or 'ks' (OAS).
    ks_rho : float
        KS aggregation parameter (OAS 100).
    spar_within_airfoil : bool
        Limit the spar radius to half the airfoil thickness (default here; OAS has no limit).
    """

    name: str = "wing"
    num_x: int = ranged(3, domain=Domain(2, integer=True))
    num_y: int = ranged(11, domain=Domain(3, integer=True))
    span: float = number("m", "full span", default=10.0, gt=0.0)
    root_chord: float = number("m", "root chord", default=1.0, gt=0.0)
    taper: float = number("-", "tip chord / root chord", default=1.0, gt=0.0)
    sweep_deg: float = number("deg", "quarter-chord sweep", default=0.0, gt=-80.0, lt=80.0)
    dihedral_deg: float = number("deg", "dihedral", default=0.0, gt=-80.0, lt=80.0)
    spacing: str = ranged("uniform", domain=Choice(SPANWISE_SPACINGS))
    mesh: object = None
    twist_cp_deg: tuple[float, ...] = number("deg", "twist control points, tip to root", default=(0.0, 0.0),
                                             gt=-90.0, lt=90.0, min_len=2)
    s_ref_type: str = ranged("wetted", domain=Choice(("wetted", "projected")))
    t_over_c: float = number("-", "thickness-to-chord ratio", default=0.15, ge=1e-3, le=0.5)
    c_max_t: float = number("-", "chordwise position of maximum thickness", default=0.303, gt=0.0, lt=1.0)
    k_lam: float = number("-", "laminar chord fraction", default=0.05, ge=0.0, lt=1.0)
    cd0: float = number("-", "parasitic drag coefficient", default=0.015, ge=0.0)
    with_viscous: bool = ranged(True, domain=FLAG)
    structure: bool = ranged(True, domain=FLAG)
    fem_origin: float = number("-", "spar chordwise position", default=0.35, ge=0.0, le=1.0)
    radius_cp_m: tuple[float, ...] = number("m", "spar outer radius control points", default=(0.05, 0.05), gt=0.0)
    thickness_cp_m: tuple[float, ...] = number("m", "spar wall thickness control points", default=(0.005, 0.005),
                                               gt=0.0)
    material: SparMaterial = OAS_ALUMINIUM
    failure: str = ranged("element", domain=Choice(FAILURE_MODES))
    ks_rho: float = number("-", "KS parameter", default=100.0, ge=1.0, le=1000.0)
    spar_within_airfoil: bool = ranged(True, domain=FLAG)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise DomainError("name", self.name, "must be a valid identifier string")
        check_domains(self)
        if not isinstance(self.material, SparMaterial):
            raise DomainError("material", self.material, "must be a SparMaterial")
        if self.mesh is None and self.num_y % 2 == 0:
            raise DomainError("num_y", self.num_y, "must be odd (OpenAeroStruct's full-span count)")
        if self.mesh is not None:
            object.__setattr__(self, "mesh", MeshSurfaceConfig(self.mesh).mesh)

    @property
    def parametric(self) -> bool:
        """True for the parametric (uniformly spaced) planform, whose Vars can be designed."""
        return self.mesh is None and self.spacing == "uniform"

    def geometry_config(self):
        """The geometry block's configuration: parametric or a mesh with twist control points."""
        if self.parametric:
            return LiftingSurfaceConfig(self.num_x, self.num_y, len(self.twist_cp_deg), self.s_ref_type)
        return MeshSurfaceConfig(self.base_mesh(), len(self.twist_cp_deg), self.s_ref_type)

    def base_mesh(self) -> np.ndarray:
        """The untwisted mesh a non-parametric surface twists (the given mesh or the cosine planform)."""
        if self.mesh is not None:
            return self.mesh
        tip_chord = self.root_chord * self.taper
        half = 0.5 * self.span
        tip_le = 0.25 * self.root_chord + half * math.tan(math.radians(self.sweep_deg)) - 0.25 * tip_chord
        sections = (PlanformSection(0.0, self.root_chord),
                    PlanformSection(half, tip_chord, tip_le, half * math.tan(math.radians(self.dihedral_deg))))
        return planform_mesh(sections, self.num_x, self.num_y, self.spacing)

    def jig_mesh(self) -> np.ndarray:
        """Numeric jig mesh ``[nx, ny, 3]`` (m) with the twist control points applied."""
        twist = np.radians(self.twist_cp_deg)
        if self.parametric:
            ny = (self.num_y + 1) // 2
            return surface_mesh(self.num_x, ny, self.span, self.root_chord, self.taper,
                                math.radians(self.sweep_deg), math.radians(self.dihedral_deg),
                                bspline_matrix(len(twist), ny) @ twist)
        base = self.base_mesh()
        return twist_mesh(base, bspline_basis(len(twist), mesh_spanwise_coordinates(base)) @ twist)

    def spar_config(self) -> TubeSparConfig:
        """The tube spar's configuration (its node count from the mesh)."""
        return TubeSparConfig(num_nodes=self.geometry_config().ny, material=self.material,
                              num_radius_cp=len(self.radius_cp_m), num_thickness_cp=len(self.thickness_cp_m),
                              failure=self.failure, ks_rho=self.ks_rho)


@dataclass(frozen=True)
class FlightPoint:
    """One flight condition (SI units; angle of attack in degrees).

    Attributes
    ----------
    alpha_deg : float
        Angle of attack (deg); the initial guess when a lift requirement trims it.
    airspeed_m_s, density_kg_m3, reynolds_per_m, mach : float
        Freestream speed, density, Reynolds number per metre, Mach number.
    load_factor : float
        n in the lift requirement ``L = n W``.
    cg_m : tuple of float
        Moment reference point (m).
    """

    alpha_deg: float = number("deg", "angle of attack", default=5.0, gt=-30.0, lt=30.0)
    airspeed_m_s: float = number("m/s", "airspeed", default=18.0, gt=0.0)
    density_kg_m3: float = number("kg/m^3", "air density", default=1.225, gt=0.0)
    reynolds_per_m: float = number("1/m", "Reynolds number per metre", default=1e6, gt=0.0)
    mach: float = number("-", "Mach number", default=0.05, gt=0.0, lt=1.0)
    load_factor: float = number("-", "load factor", default=1.0, gt=0.0)
    cg_m: tuple[float, ...] = number("m", "moment reference point", default=(0.0, 0.0, 0.0), min_len=3)

    def __post_init__(self):
        check_domains(self)


def _points(points) -> tuple:
    points = (points,) if isinstance(points, FlightPoint) else tuple(points)
    if not points or not all(isinstance(p, FlightPoint) for p in points):
        raise DomainError("points", points, "must be a FlightPoint or a non-empty sequence of them")
    return points


class WingCase:
    """A wing case posed as one Pyomo NLP (see :func:`wing_case`).

    Attributes
    ----------
    model : pyo.ConcreteModel
        The model; ``model.aero`` holds ``wing`` (geometry), ``vlm`` and, with a structure, ``spar``
        and ``transfer`` (:func:`~uav_pyomo.blocks.aerostructure.build_aerostructure`).
    surface : WingSurface
    points : dict
        Condition name (``'point0'``, ...) -> :class:`FlightPoint`.
    wing, vlm, spar : pyo.Block
        Shortcuts to the geometry, VLM and spar (None when rigid) blocks.
    """

    def __init__(self, surface: WingSurface, points):
        self.surface, points = surface, _points(points)
        self.points = {POINT_NAMES.format(k): p for k, p in enumerate(points)}
        if surface.structure and len(points) != 1:
            raise DomainError("points", len(points), "an aerostructural NLP takes one flight point (analyze takes many)")
        m = self.model = pyo.ConcreteModel()
        m.aero = pyo.Block()
        if surface.structure:
            config = AerostructureConfig(
                wing=surface.geometry_config(), spar=surface.spar_config(), coupling="nonlinear",
                with_viscous=surface.with_viscous, k_lam=surface.k_lam, c_max_t=surface.c_max_t,
                s_ref_type=surface.s_ref_type, spar_within_airfoil=surface.spar_within_airfoil)
            build_aerostructure(m.aero, list(self.points), config)
            self.spar = m.aero.spar
        else:
            m.aero.conditions = pyo.Set(initialize=list(self.points), ordered=True, doc="flight conditions")
            m.aero.load_factor = pyo.Param(m.aero.conditions, units=u.dimensionless, mutable=True,
                                           initialize={c: p.load_factor for c, p in self.points.items()},
                                           doc="load factor n of the lift requirement")
            m.aero.wing = pyo.Block()
            build_lifting_surface(m.aero.wing, surface.geometry_config())
            geometry = surface.geometry_config()
            m.aero.vlm = pyo.Block()
            build_vlm(m.aero.vlm, m.aero.conditions, VLMConfig(
                surfaces=(VLMSurface(surface.name, geometry.num_x, geometry.num_y, mesh=m.aero.wing.mesh),),
                wake="freestream", with_viscous=surface.with_viscous, k_lam=surface.k_lam,
                c_max_t=surface.c_max_t, s_ref_type=surface.s_ref_type))
            self.spar = None
        self.wing, self.vlm = m.aero.wing, m.aero.vlm
        self._fix_inputs()

    def _fix_inputs(self):
        s, w, v = self.surface, self.wing, self.vlm
        values = [(w.t_over_c, s.t_over_c), (w.spar_position, s.fem_origin), (v.cd0, s.cd0)]
        if s.parametric:
            values += [(w.span, s.span), (w.root_chord, s.root_chord), (w.taper, s.taper),
                       (w.sweep, math.radians(s.sweep_deg)), (w.dihedral, math.radians(s.dihedral_deg)),
                       (w.x_offset, 0.0), (w.z_offset, 0.0)]
        for var, value in values:
            var.fix(value)
        for k, value in enumerate(s.twist_cp_deg):
            w.twist_cp[k].fix(math.radians(value))
        for c, p in self.points.items():
            for var, value in ((v.alpha, math.radians(p.alpha_deg)), (v.airspeed, p.airspeed_m_s),
                               (v.density, p.density_kg_m3), (v.reynolds_per_length, p.reynolds_per_m),
                               (v.mach, p.mach)):
                var[c].fix(value)
        first = next(iter(self.points.values()))
        for k, value in enumerate(first.cg_m):
            v.moment_reference[k].fix(value)
        if self.spar is None:
            v.surface[s.name].t_over_c.fix(s.t_over_c)
            return
        for c, p in self.points.items():
            self.model.aero.load_factor[c].fix(p.load_factor)
        for k, value in enumerate(s.radius_cp_m):
            self.spar.radius_cp[k].fix(value)
        for k, value in enumerate(s.thickness_cp_m):
            self.spar.thickness_cp[k].fix(value)
        if not s.spar_within_airfoil:
            self.spar.max_radius.fix(s.span if s.parametric else float(np.ptp(s.base_mesh()[..., 1])) * 2.0)

    def require_lift(self, empty_mass_kg: float, gravity_m_s2: float = GRAVITY_M_S2):
        """Add the lift requirement ``L = n W`` at every point and free alpha (the trim variable).

        ``W = (W0 + m_spar) g`` (the spar mass only with a structure; no weight relief), ``n`` the
        point's load factor. Declares ``model.empty_mass`` (kg), ``model.weight`` (N) and the
        constraint ``model.lift_requirement[c]``, scaled by ``1 / (n W)`` at initialization.
        Returns the case.
        """
        Domain(0.0, low_open=True, unit="kg").check("empty_mass_kg", empty_mass_kg)
        m = self.model
        m.empty_mass = pyo.Param(initialize=float(empty_mass_kg), units=u.kg, doc="aircraft mass without the spar, W0")
        m.gravity = pyo.Param(initialize=float(gravity_m_s2), units=u.m / u.s**2, doc="gravitational acceleration")
        spar_mass = self.spar.spar_mass if self.spar is not None else 0.0 * u.kg
        m.weight = pyo.Expression(expr=(m.empty_mass + spar_mass) * m.gravity, doc="W = (W0 + m_spar) g (N)")
        m.lift_requirement = pyo.Constraint(
            m.aero.conditions, rule=lambda m, c: m.aero.vlm.lift[c] == m.aero.load_factor[c] * m.weight,
            doc="lift equals the load factor times the weight")
        self.vlm.alpha.unfix()
        return self

    def minimize_spar_mass(self):
        """Objective: the spar mass (kg), OpenAeroStruct's structural-mass objective. Returns the case."""
        if self.spar is None:
            raise ValueError("minimize_spar_mass: the surface has no structure (structure=False)")
        self.model.spar_mass_objective = pyo.Objective(expr=self.spar.spar_mass / u.kg, doc="spar mass (kg)")
        return self

    def design(self, component, lower=None, upper=None, degrees: bool = False):
        """Free every entry of ``component`` (a Var, indexed or not) with bounds; returns the case.

        ``degrees``: the bounds are given in degrees (the component is in radians).
        """
        scale = math.pi / 180.0 if degrees else 1.0
        for data in component.values():
            data.unfix()
            data.setlb(None if lower is None else lower * scale)
            data.setub(None if upper is None else upper * scale)
        return self

    def initialize(self):
        """Numpy starting point (trimmed towards the lift requirement) and scaling."""
        m = self.model
        trimmed = hasattr(m, "lift_requirement")
        if self.spar is not None:
            target = {c: pyo.value(m.aero.load_factor[c] * m.weight) for c in self.points} if trimmed else None
            initialize_aerostructure(m.aero, lift_target=target)
        else:
            initialize_lifting_surface(self.wing)
            for _ in range(3 if trimmed else 1):
                initialize_vlm(self.vlm)
                if trimmed:
                    for c in self.points:
                        alpha = self.vlm.alpha[c]
                        alpha.set_value(pyo.value(alpha) * pyo.value(m.aero.load_factor[c] * m.weight)
                                        / pyo.value(self.vlm.lift[c]))
            initialize_vlm(self.vlm)
        if trimmed:
            if not hasattr(m, "scaling_factor"):
                m.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
            for c in self.points:
                m.scaling_factor[m.lift_requirement[c]] = 1.0 / pyo.value(m.aero.load_factor[c] * m.weight)

    def solve(self, tol: float = 1e-9, certify: bool = True, **options):
        """Initialize, solve with IPOPT (``tol`` and further IPOPT ``options``) and certify (KKT).

        Raises ``RuntimeError`` when IPOPT does not end optimal. Returns the solver results.
        """
        from uav_pyomo.solver import assert_kkt, solve

        self.initialize()
        m = self.model
        if not hasattr(m, "dual"):
            m.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)
        results = solve(m, options={"tol": tol, **options})
        if not pyo.check_optimal_termination(results):
            raise RuntimeError(f"IPOPT did not end optimal: {results.solver.termination_condition}")
        if certify:
            assert_kkt(m, results)
        return results

    def arrays(self) -> dict:
        """Numbers of the current solution per condition (see :func:`uav_pyomo.results.wing_tables.wing_tables`)."""
        if self.spar is None:
            return vlm_arrays(self.vlm, self.surface.name)
        return aerostructure_arrays(self.model.aero, self.surface.name)

    def tables(self) -> dict:
        """pandas DataFrames 'surface', 'strips' and, with a structure, 'spar_nodes', 'spar_elements'."""
        return wing_tables(self.arrays())

    def current_surface(self) -> WingSurface:
        """The surface description at the current values (e.g. an optimum), for :func:`analyze`."""
        s, w = self.surface, self.wing
        changes = {"twist_cp_deg": tuple(math.degrees(pyo.value(w.twist_cp[k])) for k in w.twist_points)}
        if s.parametric:
            changes.update(span=pyo.value(w.span), root_chord=pyo.value(w.root_chord), taper=pyo.value(w.taper),
                           sweep_deg=math.degrees(pyo.value(w.sweep)), dihedral_deg=math.degrees(pyo.value(w.dihedral)))
        if self.spar is not None:
            changes.update(radius_cp_m=tuple(pyo.value(x) for x in self.spar.radius_cp.values()),
                           thickness_cp_m=tuple(pyo.value(x) for x in self.spar.thickness_cp.values()))
        return dataclasses.replace(s, t_over_c=pyo.value(w.t_over_c), fem_origin=pyo.value(w.spar_position), **changes)


def wing_case(surface: WingSurface, points) -> WingCase:
    """Pose ``surface`` at ``points`` (a :class:`FlightPoint` or several; one with a structure) as an NLP.

    Every input is fixed at the description's values: the model is square (an analysis at the given
    alpha). :meth:`WingCase.require_lift` trims alpha to ``L = n W``; :meth:`WingCase.design` and
    :meth:`WingCase.minimize_spar_mass` make it an optimization. Angles of the model are radians.
    """
    return WingCase(surface, points)


# ----------------------------------------------------------------------------------------------
# the analysis path: numpy, converged
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WingAnalysis:
    """Result of :func:`analyze`: ``arrays`` per condition name, ``iterations`` per condition."""

    arrays: dict
    iterations: dict

    def tables(self) -> dict:
        """The same pandas tables as :meth:`WingCase.tables`."""
        return wing_tables(self.arrays)


def _spar_sizes(surface: WingSurface, ny: int):
    radius = bspline_matrix(len(surface.radius_cp_m), ny, "element_midpoints") @ np.array(surface.radius_cp_m)
    thickness = bspline_matrix(len(surface.thickness_cp_m), ny, "element_midpoints") @ np.array(surface.thickness_cp_m)
    return radius, thickness


def _spar_mass(surface: WingSurface, spar_nodes, radius, thickness) -> float:
    area, _, _ = tube_section_properties(radius, thickness)
    return 2.0 * float(np.sum(surface.material.density_kg_per_m3 * area * element_frames(spar_nodes)[0]))


def analyze(surface: WingSurface, points, empty_mass_kg: float | None = None, tol: float = 1e-13,
            max_iterations: int = 500) -> WingAnalysis:
    """Analysis of a fixed design at one or many flight points, without an NLP (numpy).

    Rigid: one VLM solve per point (freestream wake). Aerostructural: OpenAeroStruct's nonlinear
    coupling (VLM on the deformed mesh, load transfer on the deformed geometry, clamped tube spar)
    by Gauss-Seidel iteration of the blocks' numpy twins (accelerated by Anderson mixing of
    displacements, rotations and alpha) until the displacements change by less than ``tol``
    relative. ``empty_mass_kg``: trim alpha to ``L = n W``, ``W = (W0 + m_spar) g`` (alpha steps by
    the lift error over the jig's lift slope, mixed with the structure); None analyses at each
    point's alpha. Gives the NLP's
    numbers (:func:`wing_case`, same description) to the iteration's tolerance.
    """
    points = _points(points)
    jig = surface.jig_mesh()
    nx, ny = jig.shape[:2]
    spar_nodes = (1.0 - surface.fem_origin) * jig[0] + surface.fem_origin * jig[-1]
    radius, thickness = _spar_sizes(surface, ny)
    mass = _spar_mass(surface, spar_nodes, radius, thickness) if surface.structure else 0.0
    spar = ClampedSpar(spar_nodes, radius, thickness, surface.material) if surface.structure else None
    arrays, iterations = {}, {}
    for k, point in enumerate(points):
        name = POINT_NAMES.format(k)
        target = None if empty_mass_kg is None else point.load_factor * (empty_mass_kg + mass) * GRAVITY_M_S2
        alpha = math.radians(point.alpha_deg)
        disp, rot = np.zeros((ny, 3)), np.zeros((ny, 3))
        slope = None if target is None else _lift_slope(surface, jig, alpha, point)
        history, scale = [], None  # Anderson mixing of the whole update: (state, residual) pairs
        for iteration in range(1, max_iterations + 1):
            mesh = displacement_transfer(jig, spar_nodes, disp, rot) if surface.structure else jig
            vlm = solve_vlm_numpy([mesh], alpha, point.airspeed_m_s, point.density_kg_m3, "freestream",
                                  point.cg_m, surface.s_ref_type)
            new_disp, new_rot, change = disp, rot, 0.0
            if surface.structure:
                forces, moments = load_transfer(mesh, spar_nodes + disp, vlm["forces"][0])
                new_disp, new_rot, _, _ = spar.solve(forces, moments)
                change = float(np.abs(new_disp - disp).max() / max(np.abs(new_disp).max(), 1e-300))
            new_alpha = alpha
            if target is not None:
                change = max(change, abs(vlm["lift"] - target) / target)
                new_alpha = alpha + (target - vlm["lift"]) / slope
            if change <= tol:
                break
            if scale is None:  # displacements and rotations as fractions of their first update
                scale = (max(np.abs(new_disp).max(), 1e-300), max(np.abs(new_rot).max(), 1e-300))
            state = np.concatenate([(disp / scale[0]).ravel(), (rot / scale[1]).ravel(), [alpha]])
            update = np.concatenate([(new_disp / scale[0]).ravel(), (new_rot / scale[1]).ravel(), [new_alpha]])
            state = _anderson_step(history, state, update - state)
            disp = state[:3 * ny].reshape(ny, 3) * scale[0]
            rot = state[3 * ny:6 * ny].reshape(ny, 3) * scale[1]
            alpha = float(state[-1])
        else:
            raise RuntimeError(f"analyze: no convergence in {max_iterations} iterations at {name} (change {change:.2e})")
        iterations[name] = iteration
        arrays[name] = _analysis_arrays(surface, point, alpha, mesh, jig, vlm, spar_nodes, radius, thickness,
                                        disp, rot, mass)
    return WingAnalysis(arrays, iterations)


ANDERSON_DEPTH = 4


def _anderson_step(history: list, state: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """Next state of the fixed-point iteration ``x = G(x)`` by Anderson mixing (depth ANDERSON_DEPTH).

    ``history`` holds the previous (state, residual) pairs and is extended; with none it is the
    plain step ``x + r``. The step combines the last differences of states and residuals that best
    cancel the residual (least squares).
    """
    history.append((state, residual))
    del history[:-ANDERSON_DEPTH - 1]
    if len(history) == 1:
        return state + residual
    d_state = np.array([b[0] - a[0] for a, b in zip(history[:-1], history[1:])]).T
    d_residual = np.array([b[1] - a[1] for a, b in zip(history[:-1], history[1:])]).T
    gamma = np.linalg.lstsq(d_residual, residual, rcond=None)[0]
    return state + residual - (d_state + d_residual) @ gamma


def _lift_slope(surface: WingSurface, jig, alpha: float, point: FlightPoint) -> float:
    """dL/dalpha (N/rad) of the jig shape by central differences: the trim's Newton-like step."""
    lifts = [solve_vlm_numpy([jig], alpha + step, point.airspeed_m_s, point.density_kg_m3, "freestream",
                             point.cg_m, surface.s_ref_type)["lift"] for step in (1e-4, -1e-4)]
    return (lifts[0] - lifts[1]) / 2e-4


def _analysis_arrays(surface, point, alpha, mesh, jig, vlm, spar_nodes, radius, thickness, disp, rot, mass):
    """The numbers of one converged analysis point, in the layout of the NLP getters."""
    q = 0.5 * point.density_kg_m3 * point.airspeed_m_s**2
    geometry = vlm["geometry"][0]
    s_ref = vlm["s_ref"]
    cdv = (viscous_drag_coefficient(geometry, point.reynolds_per_m, point.mach, surface.t_over_c, surface.k_lam,
                                    surface.c_max_t) if surface.with_viscous else 0.0)
    forces = vlm["forces"][0]
    ca, sa = math.cos(alpha), math.sin(alpha)
    strip_lift = np.sum(-forces[..., 0] * sa + forces[..., 2] * ca, axis=0)
    strip_drag = np.sum(forces[..., 0] * ca + forces[..., 2] * sa, axis=0)
    jig_geometry = panel_geometry(jig, surface.s_ref_type)
    quarter = 0.75 * jig[0] + 0.25 * jig[-1]
    out = {
        "alpha_rad": alpha, "CL": vlm["CL"], "CDi": vlm["CDi"], "CDv": cdv, "CD": vlm["CDi"] + cdv + surface.cd0,
        "CM": vlm["CM"], "lift_N": vlm["lift"], "drag_N": vlm["drag"] + q * s_ref * (cdv + surface.cd0),
        "reference_area_m2": s_ref,
        "strip_y_m": 0.5 * (quarter[1:, 1] + quarter[:-1, 1]), "strip_width_m": jig_geometry["widths"],
        "strip_chord_m": jig_geometry["strip_chords"], "strip_lift_N": strip_lift, "strip_drag_N": strip_drag,
        "sectional_cl": strip_lift / (q * geometry["strip_chords"] * geometry["widths"]),
    }
    if surface.structure:
        forces_n, moments_n = load_transfer(mesh, spar_nodes + disp, forces)
        stress = von_mises_stress(spar_nodes, radius, disp, rot, surface.material,
                                  surface.spar_config().bending_rotation_floor_rad)
        out.update(node_y_m=spar_nodes[:, 1], displacement_m=disp, rotation_rad=rot, nodal_force_N=forces_n,
                   nodal_moment_N_m=moments_n, radius_m=radius, thickness_m=thickness, von_mises_Pa=stress,
                   allowable_stress_Pa=surface.material.allowable_stress_Pa, spar_mass_kg=mass)
    return out
