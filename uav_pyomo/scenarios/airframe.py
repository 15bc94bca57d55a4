"""The full aircraft of the scenarios: aerostructure at every flight condition, propulsion, masses.

One :class:`Airframe` per model holds the design (wing and tail geometry, tube spar, battery mass)
and, once every trajectory phase exists, one aerostructural block (VLM on wing and horizontal
tail, tube-spar FEM, load and displacement transfer) built for **all** flight conditions at once:
every collocation node of every phase plus the structural sizing condition. With several
conditions the influence matrix is shared (body-fixed wake) and the coupling is ``linear``
(DESIGN.md section 4), so the set-up cost of the dense VLM is paid once, not once per node.

The trajectory layer sees the airframe through :class:`AirframePerformance`, the performance model
of a phase (the hook of :mod:`uav_pyomo.dae.performance`): per node it declares ``lift`` and
``drag`` Vars (tied to the aerostructure by :meth:`Airframe.finalize`), builds the electric
propulsion chain and refers to the airframe's total mass.

Equations added by :meth:`Airframe.finalize` (per condition ``c``; node ``n`` of phase ``p``):

- flight condition into the aerostructure: ``alpha_c = alpha_p[n]``, ``V_c = V_p[n]``,
  ``rho_c = rho_p[n]``, ``Re/l_c = rho V / mu``, ``M_c = V / a`` (``flight_condition_link``);
- forces out: ``L_p[n] = L_c``, ``D_p[n] = D_c`` (``lift_link``, ``drag_link``): the VLM's lift
  and drag are normal and parallel to the freestream, the flight-path frame of the dynamics;
- trim: pitching moment about the CG = 0 at every condition, through the per-condition
  horizontal-tail incidence (``trim``); the thrust line passes through the CG (assumption);
- sizing condition: ``L = n_sizing W`` at the altitude of the mission start, at an airspeed no
  lower than the highest airspeed of the mission and no higher than the envelope's maximum (a
  pull-up at n g needs about sqrt(n) times the 1 g airspeed, so it is free in that range)
  (``sizing_lift_balance``, ``sizing_airspeed_covers_mission``);
  stress within the allowable at every element end of every condition (the spar block);
- masses: spar masses and CGs of wing and tail from their FEMs (``spar_mass_link``,
  ``spar_cg_link``, ``tail_spar_mass_link``, ``tail_spar_cg_link``), battery mass shared by every
  phase's battery;
- structure: the tail has a tube spar as the wing (``aero.tail_spar``, its root clamped at the
  boom on the symmetry plane), loaded by the tail's VLM panel forces at every condition and the
  sizing pull-up, with the wing's stress and spar-within-airfoil constraints and the same linear
  aeroelastic coupling (rotated panel normals, on top of the trim incidence).

Components (issue 26; :class:`AirframeOptions`): without the tail (``tail=False``) there is no
tail surface, tail spar, tail incidence, ``trim``, trim margin or static-margin twin (pitch trim
is not modelled); with the tail but without trim (``trim=False``) the tail is built and flown at
its configured incidence, no ``trim`` and no trim margin (the pitching moment is not balanced);
without the sizing condition (``sizing=False``) none of the sizing equations
below; ``propulsion='thrust_control'`` builds
:class:`~uav_pyomo.dae.performance.ThrustControlPropulsion` instead of the electric chain (no
battery block, no ``battery_mass_link``); ``fixed_mass_kg`` makes ``flight_mass`` (the mass the
dynamics, the sizing pull-up and the lift targets use) a Param instead of the mass balance's
total. The defaults build all of them as described here.

Flyable optima (issue 18; limits from ``mission.flight_worthiness`` and the airfoils named in
``baseline.toml``):

- the phase's start (tau = 0, :attr:`PhaseConfig.steady_initial`) is one more flight condition,
  ``<phase>_start``, flown in steady, trimmed flight by its own alpha, throttle and tail incidence;
- sectional aerodynamics of wing and tail at every flown condition (nodes, start, sizing): strip
  Reynolds number ``Re_cj = (Re/l)_c c_j`` within the airfoil fit's range
  (``<surface>_strip_reynolds_range``), the section-polar block
  (:mod:`uav_pyomo.blocks.section_polar`) on the VLM's ``sectional_cl[c, j]``: stall
  ``cl <= cl_max(Re) - margin`` and ``cl >= cl_min(Re) + margin``; at the start the stall speed
  margin ``k^2 cl_j <= cl_max_j`` (``launch_stall_margin``: the start flown at V = k V_stall
  would need k^2 times its lift coefficients at the same lift, the spanwise shape and the
  Reynolds numbers of cl_max held, which is slightly optimistic: at V_stall the Reynolds numbers
  are k times lower and cl_max a little lower);
- profile drag ``D_p,c = 2 q_c sum_s sum_j c_j w_j cd_j(cl_cj, Re_cj)`` replaces the VLM's
  lift-independent viscous drag (the VLM is built ``with_viscous=False``): ``D = D_i + q S CD0 +
  D_p`` in ``drag_link``;
- trim margin: the tail incidence stays ``tail_incidence_margin_deg`` inside its limits at every
  flown condition;
- static margin: a perturbed twin ``<c>_np`` of the start and of the sizing condition (alpha +
  ``static_margin_alpha_step_deg``, the same airspeed, density, Reynolds and Mach numbers, tail
  incidence and load factor; the spar deflects under the twin's own loads, so the neutral point is
  the elastic aircraft's); ``x_np = x_cg - MAC (CM_2 - CM_1) / (CL_2 - CL_1)`` and
  ``static_margin``: ``-(M_2 - M_1) >= SM_min MAC (L_2 - L_1)``. By default
  (``AirframeOptions.static_margin_at = 'start_and_sizing'``) only the start and the sizing
  condition have twins: the lowest and the highest dynamic pressure the aircraft sees (the
  elastic shift of the neutral point grows with q), at one condition each, about 4 % of the NLP;
  ``'all'`` twins every flown condition (twice the conditions and about twice the solve). The
  margin is not the same at every node: the near-field Kutta-Joukowski forces (local velocity,
  tail in the wing's downwash) make dCM/dCL depend on alpha, and on the coarse DTP energy optimum
  it is 15.4 % at the start, 16.3 % at the sizing pull-up and 13.1 % at the fastest, lowest-lift
  node of the climb. :func:`~uav_pyomo.scenarios.flight_worthiness.node_table` reports it at
  every node (numpy twin, the same equations), and the tests check that minimum against SM_min.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.aerostructure import (AerostructureConfig, build_aerostructure, initialize_aerostructure,
                                            surface_structures)
from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.block_tools import DomainError, OutOfDomainError
from uav_pyomo.blocks.geometry import LiftingSurfaceConfig, initialize_lifting_surface, mesh_values, panel_geometry
from uav_pyomo.blocks.mass_balance import build_mass_balance, initialize_mass_balance
from uav_pyomo.blocks.section_polar import build_section_polar, section_cd_numpy
from uav_pyomo.blocks.structures import ClampedSpar, SparMaterial, TubeSparConfig, spar_arrays
from uav_pyomo.blocks.transfer import load_transfer
from uav_pyomo.blocks.vlm import influence_matrices, rotate_panel_vectors, solve_vlm_numpy, wake_leg_direction
from uav_pyomo.config import Bound, ConfigError, UavConfig
from uav_pyomo.dae.performance import ElectricPropulsion, FlightConditions, Forces, ThrustControlPropulsion
from uav_pyomo.blocks.mass_balance import FLIGHT_MASS_DOMAIN
from uav_pyomo.scenarios.resolution import (DEFAULT_FREE_DESIGN, DESIGN_VARIABLE_FAMILIES, check_design_bounds,
                                            check_free_design, check_wing_mesh)

u = pyo.units

SIZING = "sizing"
#: Suffix of a static-margin twin condition's name.
TWIN_SUFFIX = "_np"
SURFACES = ("wing", "tail")
#: The propulsion models of :attr:`AirframeOptions.propulsion`.
PROPULSION_CHOICES = ("electric", "thrust_control")
#: The design-variable families of the tail (not with ``AirframeOptions.tail = False``).
TAIL_FAMILIES = ("tail_span", "tail_root_chord", "tail_spar_radius_cp", "tail_spar_thickness_cp")


def strip_sectional_cl(result, geometries, alpha: float, dynamic_pressure: float) -> list:
    """Sectional lift coefficient per strip of each surface from a numpy VLM solution (the VLM
    block's ``sectional_cl``)."""
    out = []
    for f, g in zip(result["forces"], geometries):
        strip_lift = np.sum(-f[..., 0] * math.sin(alpha) + f[..., 2] * math.cos(alpha), axis=0)
        out.append(strip_lift / (dynamic_pressure * g["strip_chords"] * g["widths"]))
    return out


def profile_drag_numpy(polars, geometries, sectional_cls, reynolds_per_length: float,
                       dynamic_pressure: float) -> float:
    """Profile drag (N, both halves) ``2 q sum_s sum_j c_j w_j cd_j(cl_j, Re_j)`` of the
    surfaces (numpy twin of the airframe's ``profile_drag``)."""
    total_drag = 0.0
    for polar, g, cl in zip(polars, geometries, sectional_cls):
        chords = np.asarray(g["strip_chords"], dtype=float)
        cd = section_cd_numpy(polar, cl, reynolds_per_length * chords)
        total_drag += 2.0 * dynamic_pressure * float(np.sum(chords * np.asarray(g["widths"], dtype=float) * cd))
    return total_drag
#: Mesh of the default resolution: wing (num_x, num_y) as OpenAeroStruct counts nodes.
DEFAULT_WING_MESH = (3, 11)


def tail_mesh_for(wing_mesh: tuple[int, int]) -> tuple[int, int]:
    """Tail mesh with a third of the wing's panels in each direction (at least 1 x 2)."""
    num_x, num_y = wing_mesh
    panels_x = max(1, round((num_x - 1) / 3))
    panels_y = max(2, round((num_y - 1) / 2 / 3))
    return panels_x + 1, 2 * panels_y + 1


@dataclass(frozen=True)
class AirframeOptions:
    """Resolution and modelling options of the airframe.

    Attributes
    ----------
    wing_mesh : tuple of int
        Wing ``(num_x, num_y)``: chordwise nodes and odd full-span nodes, within
        :data:`~uav_pyomo.scenarios.resolution.WING_NUM_X_RANGE` and
        :data:`~uav_pyomo.scenarios.resolution.WING_NUM_Y_RANGE`.
    tail_mesh : tuple of int or None
        Tail mesh; None: a third of the wing's panels in each direction.
    coupling : str
        'linear' (default; one jig-mesh influence matrix for all conditions) or 'nonlinear'.
    design_sweep : bool
        Wing sweep is a design variable (else fixed at its baseline value).
    design_battery : bool
        Battery mass is a design variable (else fixed at its configured value).
    static_margin_at : str
        Where the static-margin constraint holds: 'start_and_sizing' (default; two twin
        conditions) or 'all' (a twin of every flown condition: twice the conditions).
    free_design : tuple of str or None
        The design variables a design problem (DP, DTP) frees, by family
        (:data:`~uav_pyomo.scenarios.resolution.DESIGN_VARIABLE_FAMILIES`); None (default):
        :data:`~uav_pyomo.scenarios.resolution.DEFAULT_FREE_DESIGN`. ``design_sweep`` and
        ``design_battery`` add ``wing_sweep`` and ``battery_mass`` to either. The others stay
        at their configured values. ``wing_twist_root`` frees the root twist control point,
        which the default leaves at the rigging angle: with every other twist point free, a
        uniform twist change is, but for the thrust line and the wake direction, the same as
        an alpha change at every node (with the tail incidence following), a direction so flat
        that IPOPT crawls along it.
    free_design_bounds : mapping of str to (float, float)
        Bounds ``(lower, upper)`` of free families overriding the configuration's
        ``design_bounds`` (its units: m, deg, kg; every control point of a family alike; the
        root twist point may differ from the others); stored as sorted ``(name, lower,
        upper)`` triples. ``battery_mass`` has no configured bound.
    tail : bool
        Build the horizontal tail (default True). False: a wing-only aircraft, no tail surface,
        tail spar or tail spar mass, no per-node tail incidence, trim, trim margin or static
        margin: pitch trim is not modelled (the aircraft is assumed trimmed by means outside
        the model, at no drag cost); the tail families cannot be freed (the default design
        list leaves them out). The mass balance keeps the configured empty mass.
    trim : bool or None
        Balance the pitching moment about the CG at every flown condition through a per-condition
        tail incidence, kept ``tail_incidence_margin_deg`` inside its limits (the trim margin).
        None (default): as ``tail`` (trimmed with the tail, no trim without it). False with the
        tail: the tail is built (surface, spar, mass, lift, drag, static margin) and flown at a
        fixed incidence, its configured ``tail.incidence_deg`` at every condition, with no trim
        or trim-margin constraint: the pitching moment is not balanced, so the aircraft as
        modelled would pitch; the tail's lift and drag are those of a tail that does not move.
        Valid only as a study simplification (a trade in which pitch balance is assumed met by
        means outside the model). True needs ``tail=True``.
    sizing : bool
        Build the n-g structural sizing pull-up (default True). False: no sizing condition;
        the stress limits then hold only at the flown conditions.
    propulsion : str
        ``'electric'`` (default): the electric chain (battery, ESC, motor, propeller) of the
        configuration, throttle in [0, 1]. ``'thrust_control'``: thrust is the control
        (:class:`~uav_pyomo.dae.performance.ThrustControlPropulsion`: the phase's throttle is
        the thrust setting between ``thrust_control``'s bounds, battery power T V / eta, no
        battery model).
    thrust_control : ThrustControlPropulsion
        Bounds (N) and overall efficiency (-) of the thrust-control model (with
        ``propulsion='thrust_control'`` only).
    fixed_mass_kg : float or None
        None (default): the dynamics, the sizing pull-up and the lift the initialization aims
        at use the computed total mass. A value (kg, in (0, 1000)): they use it instead; the
        mass balance still gives the CG.
    """

    wing_mesh: tuple[int, int] = DEFAULT_WING_MESH
    tail_mesh: tuple[int, int] | None = None
    coupling: str = "linear"
    design_sweep: bool = False
    design_battery: bool = False
    static_margin_at: str = "start_and_sizing"
    free_design: tuple[str, ...] | None = None
    free_design_bounds: tuple[tuple[str, float, float], ...] = ()
    tail: bool = True
    sizing: bool = True
    propulsion: str = "electric"
    thrust_control: ThrustControlPropulsion = dataclasses.field(default_factory=ThrustControlPropulsion)
    fixed_mass_kg: float | None = None
    trim: bool | None = None

    def __post_init__(self):
        for name in ("tail", "sizing", "design_sweep", "design_battery"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, getattr(self, name), "allowed: True, False")
        if not isinstance(self.trim, (bool, type(None))):
            raise ConfigError("trim", self.trim, "allowed: None (as tail), True, False")
        if self.trim and not self.tail:
            raise ConfigError("trim", self.trim, "True needs the tail (tail=True); allowed without "
                              "it: None, False")
        if self.propulsion not in PROPULSION_CHOICES:
            raise ConfigError("propulsion", self.propulsion,
                              "allowed: " + ", ".join(repr(c) for c in PROPULSION_CHOICES))
        if not isinstance(self.thrust_control, ThrustControlPropulsion):
            raise ConfigError("thrust_control", self.thrust_control, "must be a ThrustControlPropulsion")
        if self.fixed_mass_kg is not None:
            try:
                FLIGHT_MASS_DOMAIN.check("fixed_mass_kg", self.fixed_mass_kg)
            except DomainError as err:
                raise ConfigError("fixed_mass_kg", self.fixed_mass_kg, f"None or a number; {err.allowed}") from None
        if self.static_margin_at not in ("start_and_sizing", "all"):
            raise ConfigError("static_margin_at", self.static_margin_at,
                              "allowed: 'start_and_sizing', 'all'")
        object.__setattr__(self, "wing_mesh", check_wing_mesh(tuple(self.wing_mesh)))
        if self.coupling not in ("linear", "nonlinear"):
            raise ConfigError("coupling", self.coupling, "allowed: 'linear', 'nonlinear'")
        object.__setattr__(self, "free_design", check_free_design(self.free_design))
        tail_families = [f for f in self.free_design or () if f in TAIL_FAMILIES]
        if tail_families and not self.tail:
            raise ConfigError("free_design", list(self.free_design),
                              f"names {', '.join(tail_families)}, but the aircraft has no tail (tail=False)")
        object.__setattr__(self, "free_design_bounds",
                           check_design_bounds(self.free_design_bounds, self.free_families))

    @property
    def free_families(self) -> tuple[str, ...]:
        """The design-variable families a design problem frees, in the design table's order."""
        chosen = set(DEFAULT_FREE_DESIGN if self.free_design is None else self.free_design)
        chosen -= set() if self.tail else set(TAIL_FAMILIES)
        chosen |= {"wing_sweep"} if self.design_sweep else set()
        chosen |= {"battery_mass"} if self.design_battery else set()
        return tuple(name for name in DESIGN_VARIABLE_FAMILIES if name in chosen)

    @property
    def trimmed(self) -> bool:
        """Whether the pitch trim and the trim margin are built (``trim``, None resolved)."""
        return self.tail if self.trim is None else self.trim

    @property
    def resolved_tail_mesh(self) -> tuple[int, int]:
        return self.tail_mesh or tail_mesh_for(self.wing_mesh)

    @property
    def surfaces(self) -> tuple[str, ...]:
        """The lifting surfaces built: ``('wing', 'tail')``, or ``('wing',)`` without a tail."""
        return SURFACES if self.tail else SURFACES[:1]


def spar_material(config: UavConfig, surface: str = "wing") -> SparMaterial:
    """The spar material of ``surface`` ('wing' or 'tail') from the configuration."""
    m = config.materials[config.get(f"{surface}.spar.material")]
    return SparMaterial(m.youngs_modulus_Pa, m.shear_modulus_Pa, m.density_kg_per_m3,
                        m.yield_stress_Pa, m.safety_factor)


#: The spar block's control-point counts and the spar configuration's lists that set them.
SPAR_CONTROL_POINTS = {"num_radius_cp": "radius_cp_m", "num_thickness_cp": "thickness_cp_m"}


def surface_spar_config(config: UavConfig, surface: str, geometry: LiftingSurfaceConfig) -> TubeSparConfig:
    """The tube-spar block options of ``surface`` ('wing' or 'tail') on its mesh ``geometry``: one
    node per half-span station, the configured material and numbers of control points.

    Raises
    ------
    ConfigError
        Naming ``<surface>.spar.radius_cp_m`` (or ``thickness_cp_m``) when the block rejects its
        number of control points on this mesh (at most one per spar element), before anything
        is built.
    """
    paths = {name: f"{surface}.spar.{key}" for name, key in SPAR_CONTROL_POINTS.items()}
    counts = {name: len(config.get(path)) for name, path in paths.items()}
    try:
        return TubeSparConfig(num_nodes=geometry.ny, material=spar_material(config, surface), **counts)
    except DomainError as err:
        path = paths.get(err.field)
        if path is None:
            raise
        raise ConfigError(path, list(config.get(path)),
                          f"{counts[err.field]} control points on the {geometry.num_x} x {geometry.num_y} "
                          f"{surface} mesh: {err.allowed} (at most one per spar element; a finer mesh allows "
                          "more)") from None


#: The configuration's ``design_bounds`` entry of each design-variable family (None: none).
FAMILY_BOUND_KEYS = {"wing_span": "wing_span_m", "wing_root_chord": "wing_root_chord_m", "wing_taper": "wing_taper",
                     "wing_sweep": "wing_sweep_deg", "wing_twist_cp": "wing_twist_cp_deg",
                     "wing_twist_root": "wing_twist_cp_deg", "spar_radius_cp": "spar_radius_cp_m",
                     "spar_thickness_cp": "spar_thickness_cp_m", "tail_span": "tail_span_m",
                     "tail_root_chord": "tail_root_chord_m", "tail_spar_radius_cp": "tail_spar_radius_cp_m",
                     "tail_spar_thickness_cp": "tail_spar_thickness_cp_m", "battery_mass": None}


def design_bounds(config: UavConfig, options: AirframeOptions) -> dict[str, tuple[Bound | None, str | None]]:
    """Bounds of every free family: ``{family: (Bound or None, configuration key or None)}``, the
    key None where the options' ``free_design_bounds`` override the configuration's.

    Raises
    ------
    ConfigError
        Naming ``free_design_bounds.<family>`` for an override outside the physical domain the
        configuration checks its own bounds against (a battery mass outside the flight mass's).
    """
    out: dict[str, tuple[Bound | None, str | None]] = {}
    for family in options.free_families:
        key = FAMILY_BOUND_KEYS[family]
        out[family] = (None if key is None else getattr(config.design_bounds, key), key)
    for family, lower, upper in options.free_design_bounds:
        key, field = FAMILY_BOUND_KEYS[family], f"free_design_bounds.{family}"
        bound = Bound(lower, upper)
        if key is None:
            if not (FLIGHT_MASS_DOMAIN.contains(lower) and FLIGHT_MASS_DOMAIN.contains(upper)):
                raise ConfigError(field, (lower, upper), f"out of range; {FLIGHT_MASS_DOMAIN.describe()}")
        else:
            try:
                dataclasses.replace(config.design_bounds, **{key: bound})
            except ConfigError as err:
                raise ConfigError(field, (lower, upper), err.allowed) from None
        out[family] = (bound, None)
    return out


def electric_propulsion(config: UavConfig) -> ElectricPropulsion:
    """The configuration's electric chain as a trajectory propulsion model."""
    return ElectricPropulsion(config.battery, config.esc, config.motor, config.propeller,
                              initial_state_of_charge=config.mission.initial_state.state_of_charge)


def propulsion_model(config: UavConfig, options: AirframeOptions):
    """The trajectory propulsion model :attr:`AirframeOptions.propulsion` chooses."""
    return electric_propulsion(config) if options.propulsion == "electric" else options.thrust_control


class Airframe:
    """Design, masses and (after :meth:`finalize`) the aerostructure of all flight conditions.

    Parameters
    ----------
    model : pyomo Block
        The scenario model; the airframe adds ``model.airframe`` (mass balance ``mass`` now, the
        aerostructure ``aero`` and the links at :meth:`finalize`).
    config : UavConfig
    options : AirframeOptions
    """

    def __init__(self, model: pyo.Block, config: UavConfig, options: AirframeOptions):
        self.model = model
        self.config = config
        self.options = options
        meshes = {"wing": options.wing_mesh, "tail": options.resolved_tail_mesh}
        self.surfaces = options.surfaces
        self.surface_meshes = {
            name: LiftingSurfaceConfig(*meshes[name], num_twist_cp=len(config.get(name).twist_cp_deg))
            for name in self.surfaces}
        # checked before anything is built: the control points must fit each mesh
        self.spar_configs = {surface: surface_spar_config(config, surface, mesh)
                             for surface, mesh in self.surface_meshes.items()}
        self.design_bounds = design_bounds(config, options)
        self.phases: dict[str, tuple[pyo.Block, FlightConditions]] = {}
        self.conditions: dict[str, tuple[str, object]] = {}
        model.airframe = pyo.Block()
        block = self.block = model.airframe
        block.mass = pyo.Block()
        build_mass_balance(block.mass, config.mass, tail_spar=options.tail)
        block.mass.battery_mass.setlb(0.05 * config.battery.mass_kg)
        block.mass.battery_mass.fix(config.battery.mass_kg)
        if options.fixed_mass_kg is None:
            block.flight_mass = pyo.Expression(expr=block.mass.total_mass,
                                               doc="mass the dynamics fly (kg): the mass balance's total")
        else:
            block.fixed_mass = pyo.Param(initialize=options.fixed_mass_kg, units=u.kg,
                                         doc="fixed flight mass (AirframeOptions.fixed_mass_kg)")
            block.flight_mass = pyo.Expression(expr=block.fixed_mass, doc="mass the dynamics fly (kg): fixed")
        block.flight_weight = pyo.Expression(expr=block.flight_mass * block.mass.gravity,
                                             doc="weight the dynamics fly (N)")

    # ------------------------------------------------------------------ phases
    def performance(self) -> "AirframePerformance":
        """The performance model a trajectory phase builds at its nodes."""
        return AirframePerformance(self)

    def register_phase(self, block: pyo.Block, flight: FlightConditions) -> None:
        name = block.parent_block().local_name
        self.phases[name] = (block, flight)

    # ------------------------------------------------------------------ assembly
    def finalize(self, sizing_altitude_m: float) -> None:
        """Build the aerostructure for every registered node and the sizing condition; link."""
        cfg, opts = self.config, self.options
        b = self.block
        names = []
        self.start_conditions = []
        for phase, (pblock, flight) in self.phases.items():
            collocation = set(pblock.parent_block().nodes)
            k = 0
            for n in flight.nodes:
                if n in collocation:
                    name = f"{phase}_{k:03d}"
                    k += 1
                else:  # tau = 0 of a steady start
                    name = f"{phase}_start"
                    self.start_conditions.append(name)
                names.append(name)
                self.conditions[name] = (phase, n)
        if opts.sizing:
            names.append(SIZING)
        #: base condition -> its static-margin twin (none without a tail: no pitch model)
        based = names if opts.static_margin_at == "all" else self.start_conditions + [SIZING] * opts.sizing
        self.twins = {c: c + TWIN_SUFFIX for c in based} if opts.tail else {}
        names.extend(self.twins.values())
        b.conditions = pyo.Set(initialize=names, ordered=True, doc="flight conditions: nodes + sizing")
        b.aero = pyo.Block()
        build_aerostructure(b.aero, b.conditions, AerostructureConfig(
            wing=self.surface_meshes["wing"], tail=self.surface_meshes.get("tail"),
            spar=self.spar_configs["wing"], tail_spar=self.spar_configs.get("tail"),
            coupling=opts.coupling, c_max_t=cfg.wing.max_thickness_chord_fraction,
            spar_within_airfoil=True, with_viscous=False))
        self._set_baseline_design()
        self._link_masses()
        self._add_sections()
        self._link_conditions()
        if opts.sizing:
            self._add_sizing_condition(sizing_altitude_m)
        if opts.tail:
            self._add_static_margin()

    @property
    def flown_conditions(self) -> list:
        """Every condition but the static-margin twins: the nodes, the start(s), the sizing point
        (if built)."""
        twins = set(self.twins.values())
        return [c for c in self.block.conditions if c not in twins]

    def _add_sections(self) -> None:
        """Strip Reynolds numbers, section polars (stall, profile drag) of wing and tail."""
        cfg = self.config
        fw = cfg.mission.flight_worthiness
        b = self.block
        aero, vlm = b.aero, b.aero.vlm
        b.flown = pyo.Set(initialize=self.flown_conditions, ordered=True,
                          doc="flight conditions flown (nodes, start, sizing): not the twins")
        self.section_polars = {}
        for name in self.surfaces:
            surface = aero.component(name)
            polar = cfg.section_polar(name)
            self.section_polars[name] = polar
            strips = vlm.surface[name].strips
            reynolds = pyo.Expression(
                b.flown, strips,
                rule=lambda _, c, j, s=surface: vlm.reynolds_per_length[c] * s.strip_chord[j],
                doc=f"chord Reynolds number of each {name} strip")
            b.add_component(f"{name}_strip_reynolds", reynolds)
            low, high = polar.reynolds_range
            b.add_component(f"{name}_strip_reynolds_range", pyo.Constraint(
                b.flown, strips, ["min", "max"],
                rule=lambda _, c, j, end, r=reynolds, low=low, high=high:
                    r[c, j] / low >= 1.0 if end == "min" else r[c, j] / high <= 1.0,
                doc=f"strip Reynolds numbers within the {polar.airfoil} fit's range [{low:g}, {high:g}]"))
            section = pyo.Block()
            b.add_component(f"{name}_section", section)
            cl = vlm.surface[name].sectional_cl
            build_section_polar(section, b.flown * strips, polar, sectional_cl=cl, reynolds_number=reynolds)
        k2 = fw.launch_stall_speed_factor ** 2

        def launch_rule(_, c, name, j, side):
            section = b.component(f"{name}_section")
            polar = self.section_polars[name]
            cl = vlm.surface[name].sectional_cl[c, j]
            if side == "max":
                return k2 * cl <= section.cl_max[c, j] - polar.stall_margin
            return k2 * cl >= section.cl_min[c, j] + polar.stall_margin

        # k = 1 is the sectional stall limit itself, which every condition has already
        index = [(c, name, j, side) for c in self.start_conditions for name in self.surfaces
                 for j in vlm.surface[name].strips for side in ("max", "min")] if k2 > 1.0 else []
        b.launch_stall_margin = pyo.Constraint(
            index, rule=launch_rule,
            doc=f"start: V >= {fw.launch_stall_speed_factor:g} V_stall, as k^2 cl_j within the "
                "section's stall limits at the start's lift")

        def profile_drag_rule(_, c):
            return 2.0 * vlm.dynamic_pressure[c] * sum(
                aero.component(name).strip_chord[j] * aero.component(name).strip_width[j]
                * b.component(f"{name}_section").profile_drag_coefficient[c, j]
                for name in self.surfaces for j in vlm.surface[name].strips)

        b.profile_drag = pyo.Expression(b.flown, rule=profile_drag_rule,
                                        doc="profile drag of the surfaces, both halves (N)")

    def _add_static_margin(self) -> None:
        """Twin conditions at alpha + step and the static-margin constraints (module docstring)."""
        cfg = self.config
        fw = cfg.mission.flight_worthiness
        b = self.block
        aero, vlm = b.aero, b.aero.vlm
        step = math.radians(fw.static_margin_alpha_step_deg)
        pairs = list(self.twins.items())

        def twin_rule(_, base, quantity):
            twin = self.twins[base]
            if quantity == "alpha":
                return vlm.alpha[twin] == vlm.alpha[base] + step
            if quantity == "tail_incidence":
                return aero.tail_incidence[twin] == aero.tail_incidence[base]
            var = vlm.component(quantity)
            return var[twin] == var[base]

        b.twin_condition_link = pyo.Constraint(
            [base for base, _ in pairs], ["alpha", "airspeed", "density", "reynolds_per_length", "mach",
                                          "tail_incidence"],
            rule=twin_rule, doc=f"static-margin twin: alpha + {fw.static_margin_alpha_step_deg:g} deg, "
                                "everything else as its base condition")
        for base, twin in pairs:
            aero.load_factor[twin].fix(pyo.value(aero.load_factor[base]))
            aero.tail_incidence[twin].setlb(None)
            aero.tail_incidence[twin].setub(None)
        sm = fw.static_margin_min_mac
        b.static_margin = pyo.Constraint(
            [base for base, _ in pairs],
            rule=lambda _, base: -(vlm.pitching_moment[self.twins[base]] - vlm.pitching_moment[base])
            >= sm * aero.wing.mean_aerodynamic_chord * (vlm.lift[self.twins[base]] - vlm.lift[base]),
            doc=f"static margin (x_np - x_cg) / MAC >= {sm:g}: -dM >= SM_min MAC dL between the "
                "condition and its alpha twin")

    def static_margins(self) -> dict:
        """(x_np - x_cg) / MAC at each base condition of a twin, from the model's current values."""
        vlm = self.block.aero.vlm
        mac = pyo.value(self.block.aero.wing.mean_aerodynamic_chord)
        return {base: -(pyo.value(vlm.pitching_moment[twin]) - pyo.value(vlm.pitching_moment[base]))
                / (mac * (pyo.value(vlm.lift[twin]) - pyo.value(vlm.lift[base])))
                for base, twin in self.twins.items()}

    def spars(self) -> list:
        """(geometry block, spar block, name prefix of the mass balance's ``spar_mass`` and
        ``spar_cg_x`` inputs) of the wing and the tail."""
        aero = self.block.aero
        return [(geometry, spar, "" if name == "wing" else f"{name}_")
                for name, geometry, spar, _ in surface_structures(aero)]

    def _set_baseline_design(self) -> None:
        cfg = self.config
        aero = self.block.aero
        for surface, data in ((aero.component(name), cfg.get(name)) for name in self.surfaces):
            incidence = math.radians(data.incidence_deg)
            for var, value in ((surface.span, data.span_m), (surface.root_chord, data.root_chord_m),
                               (surface.taper, data.taper), (surface.sweep, math.radians(data.sweep_deg)),
                               (surface.dihedral, math.radians(data.dihedral_deg)),
                               (surface.t_over_c, data.thickness_to_chord),
                               (surface.x_offset, data.root_leading_edge_x_m),
                               (surface.z_offset, data.root_leading_edge_z_m)):
                var.fix(value)
            for k, twist in enumerate(data.twist_cp_deg):
                surface.twist_cp[k].fix(math.radians(twist) + incidence)
        for surface, spar, _ in self.spars():
            data = cfg.get(f"{surface.local_name}.spar")
            surface.spar_position.fix(data.chord_fraction)
            for k, value in enumerate(data.radius_cp_m):
                spar.radius_cp[k].fix(value)
            for k, value in enumerate(data.thickness_cp_m):
                spar.thickness_cp[k].fix(value)
        vlm = aero.vlm
        vlm.cd0.fix(cfg.drag.fuselage_cd0)
        for c in self.block.conditions:
            aero.load_factor[c].fix(cfg.mission.limits.load_factor if c == SIZING else 1.0)
        if self.options.trimmed:
            self._set_trim_margin()
        elif self.options.tail:  # flown at the configured incidence (the twins follow their bases)
            for c in self.flown_conditions:
                aero.tail_incidence[c].fix(0.0)

    def _set_trim_margin(self) -> None:
        """Tail incidence bounds at every condition: ``tail_incidence_margin_deg`` inside the
        configured limits (the trim margin)."""
        cfg = self.config
        aero = self.block.aero
        bounds = cfg.design_bounds.tail_incidence_deg
        margin = cfg.mission.flight_worthiness.tail_incidence_margin_deg
        if not bounds.lower + margin < bounds.upper - margin:
            raise ConfigError("mission.flight_worthiness.tail_incidence_margin_deg", margin,
                              f"leaves no tail incidence inside [{bounds.lower}, {bounds.upper}] deg")
        for c in self.block.conditions:
            aero.tail_incidence[c].setlb(math.radians(bounds.lower + margin))
            aero.tail_incidence[c].setub(math.radians(bounds.upper - margin))
            aero.tail_incidence[c].set_value(0.0)

    def design_variables(self) -> list[tuple[str, object, object]]:
        """(name, VarData, Bound or None) of every free design variable
        (:attr:`AirframeOptions.free_families`; bounds from :func:`design_bounds`)."""
        return [(name, var, self.design_bounds[family][0])
                for family in self.options.free_families for name, var in self._family_variables(family)]

    def design_bound_key(self, name: str) -> str | None:
        """The configuration's ``design_bounds`` key bounding design variable ``name`` (e.g.
        ``wing_twist_cp[0]``), None where no configuration value does (the options' bounds)."""
        family = next(f for f in self.options.free_families
                      if any(n == name for n, _ in self._family_variables(f)))
        return self.design_bounds[family][1]

    def _family_variables(self, family: str) -> list[tuple[str, object]]:
        """(name, VarData) of the design variables of ``family``."""
        aero = self.block.aero
        twist = aero.wing.twist_cp
        root = twist.index_set().last()
        return {
            "wing_span": lambda: [("wing_span", aero.wing.span)],
            "wing_root_chord": lambda: [("wing_root_chord", aero.wing.root_chord)],
            "wing_taper": lambda: [("wing_taper", aero.wing.taper)],
            "wing_sweep": lambda: [("wing_sweep", aero.wing.sweep)],
            "wing_twist_cp": lambda: [(f"wing_twist_cp[{k}]", v) for k, v in twist.items() if k != root],
            "wing_twist_root": lambda: [(f"wing_twist_cp[{root}]", twist[root])],
            "spar_radius_cp": lambda: [(f"spar_radius_cp[{k}]", v) for k, v in aero.spar.radius_cp.items()],
            "spar_thickness_cp": lambda: [(f"spar_thickness_cp[{k}]", v) for k, v in aero.spar.thickness_cp.items()],
            "tail_span": lambda: [("tail_span", aero.tail.span)],
            "tail_root_chord": lambda: [("tail_root_chord", aero.tail.root_chord)],
            "tail_spar_radius_cp": lambda: [(f"tail_spar_radius_cp[{k}]", v)
                                            for k, v in aero.tail_spar.radius_cp.items()],
            "tail_spar_thickness_cp": lambda: [(f"tail_spar_thickness_cp[{k}]", v)
                                               for k, v in aero.tail_spar.thickness_cp.items()],
            "battery_mass": lambda: [("battery_mass", self.block.mass.battery_mass)],
        }[family]()

    def free_design(self) -> None:
        """Unfix the design variables within their configured bounds (angles: degrees -> rad)."""
        for name, var, bound in self.design_variables():
            var.unfix()
            if bound is None:
                continue
            low, high = bound.lower, bound.upper
            if pyo.units.get_units(var) == u.rad:
                low, high = math.radians(low), math.radians(high)
            var.setlb(low)
            var.setub(high)

    def _link_masses(self) -> None:
        b = self.block
        aero, mass = b.aero, b.mass
        for _, spar, prefix in self.spars():
            b.add_component(f"{prefix}spar_mass_link", pyo.Constraint(
                expr=mass.component(f"{prefix}spar_mass") == spar.spar_mass,
                doc=f"mass balance's {prefix.replace('_', ' ')}spar mass is the FEM's"))
            b.add_component(f"{prefix}spar_cg_link", pyo.Constraint(
                expr=mass.component(f"{prefix}spar_cg_x") == spar.spar_cg[0],
                doc=f"mass balance's {prefix.replace('_', ' ')}spar CG is the FEM's"))
        b.wing_trailing_edge_link = pyo.Constraint(
            expr=mass.wing_root_trailing_edge_x == aero.wing.x_offset + aero.wing.root_chord,
            doc="root trailing edge from the wing's position and root chord")
        vlm = aero.vlm
        b.moment_reference_link = pyo.Constraint(expr=vlm.moment_reference[0] == mass.cg_x,
                                                 doc="pitching moments about the CG")
        vlm.moment_reference[1].fix(0.0)
        vlm.moment_reference[2].fix(0.0)
        if self.options.trimmed:
            b.trim = pyo.Constraint(self.flown_conditions, rule=lambda _, c: vlm.pitching_moment[c] == 0.0,
                                    doc="trimmed: pitching moment about the CG is zero (not the twins)")

    def _link_conditions(self) -> None:
        b = self.block
        vlm = b.aero.vlm
        nodes = list(self.conditions)

        def flight(c):
            phase, n = self.conditions[c]
            pblock = self.phases[phase][0].parent_block()
            return pblock, n

        def condition_rule(_, c, quantity):
            pblock, n = flight(c)
            atm = pblock.atmosphere
            speed = pblock.airspeed[n]
            if quantity == "alpha":
                return vlm.alpha[c] == pblock.angle_of_attack[n]
            if quantity == "airspeed":
                return vlm.airspeed[c] == speed
            if quantity == "density":
                return vlm.density[c] == atm.density[n]
            if quantity == "reynolds":
                return vlm.reynolds_per_length[c] * atm.dynamic_viscosity[n] == atm.density[n] * speed
            return vlm.mach[c] * atm.speed_of_sound[n] == speed

        b.flight_condition_link = pyo.Constraint(
            nodes, ["alpha", "airspeed", "density", "reynolds", "mach"], rule=condition_rule,
            doc="the aerostructure flies the phase's node: alpha, V, rho, Re per length, Mach")
        b.lift_link = pyo.Constraint(nodes, rule=lambda _, c: self._performance(c).lift[self.conditions[c][1]]
                                     == vlm.lift[c], doc="the dynamics' lift is the VLM's")
        b.drag_link = pyo.Constraint(nodes, rule=lambda _, c: self._performance(c).drag[self.conditions[c][1]]
                                     == vlm.drag[c] + b.profile_drag[c],
                                     doc="the dynamics' drag: induced and parasitic (VLM) plus profile drag")

    def _performance(self, c):
        return self.phases[self.conditions[c][0]][0]

    def _add_sizing_condition(self, altitude_m: float) -> None:
        cfg = self.config
        b = self.block
        vlm = b.aero.vlm
        self.sizing_altitude_m = altitude_m
        state = self.sizing_state = isa_troposphere(altitude_m)
        rho = float(state.density_kg_m3)
        b.sizing_load_factor = pyo.Param(initialize=cfg.mission.limits.load_factor, mutable=True,
                                         units=u.dimensionless, doc="structural sizing load factor n")
        vlm.density[SIZING].fix(rho)
        mu = float(state.dynamic_viscosity_Pa_s)
        sound = float(state.speed_of_sound_m_s)
        b.sizing_reynolds = pyo.Constraint(
            expr=vlm.reynolds_per_length[SIZING] * mu * (u.Pa * u.s) == rho * (u.kg / u.m**3) * vlm.airspeed[SIZING],
            doc="Reynolds number per length of the sizing condition")
        b.sizing_mach = pyo.Constraint(expr=vlm.mach[SIZING] * sound * (u.m / u.s) == vlm.airspeed[SIZING],
                                       doc="Mach number of the sizing condition")
        b.sizing_lift_balance = pyo.Constraint(
            expr=vlm.lift[SIZING] == b.sizing_load_factor * b.flight_weight,
            doc="sizing manoeuvre: lift = n W")
        b.sizing_airspeed_covers_mission = pyo.Constraint(
            list(self.conditions),
            rule=lambda _, c: vlm.airspeed[SIZING] >= vlm.airspeed[c],
            doc="the sizing manoeuvre is flown at the highest airspeed of the mission")
        vlm.airspeed[SIZING].setub(cfg.mission.limits.airspeed_max_m_per_s)
        alpha = cfg.mission.limits
        vlm.alpha[SIZING].setlb(math.radians(alpha.alpha_min_deg))
        vlm.alpha[SIZING].setub(math.radians(alpha.alpha_max_deg))

    # ------------------------------------------------------------------ initialization
    def initialize_design(self) -> None:
        """Geometry scaling, spar mass and CG and the mass balance from the current design."""
        aero, mass = self.block.aero, self.block.mass
        for name in self.surfaces:
            initialize_lifting_surface(aero.component(name))
        for surface, spar, prefix in self.spars():
            for index, var in spar.node_position.items():
                var.set_value(pyo.value(surface.spar_node[index]))
            mass.component(f"{prefix}spar_mass").set_value(pyo.value(spar.spar_mass))
            mass.component(f"{prefix}spar_cg_x").set_value(pyo.value(spar.spar_cg[0]))
        mass.wing_root_trailing_edge_x.set_value(pyo.value(aero.wing.x_offset + aero.wing.root_chord))
        initialize_mass_balance(mass)
        aero.vlm.moment_reference[0].set_value(pyo.value(mass.cg_x))

    def copy_flight_conditions(self) -> None:
        """Set the aerostructure's condition inputs from the phases' current values."""
        vlm = self.block.aero.vlm
        for c, (phase, n) in self.conditions.items():
            pblock = self.phases[phase][0].parent_block()
            atm = pblock.atmosphere
            rho, speed = pyo.value(atm.density[n]), pyo.value(pblock.airspeed[n])
            vlm.alpha[c].set_value(pyo.value(pblock.angle_of_attack[n]))
            vlm.airspeed[c].set_value(speed)
            vlm.density[c].set_value(rho)
            vlm.reynolds_per_length[c].set_value(rho * speed / pyo.value(atm.dynamic_viscosity[n]))
            vlm.mach[c].set_value(speed / pyo.value(atm.speed_of_sound[n]))
        if self.options.sizing:
            self._guess_sizing_condition()
        self.copy_twin_conditions()

    def _guess_sizing_condition(self) -> None:
        """Guess: the sizing airspeed at which n W needs CL = 0.6 (no lower than the mission's
        highest), alpha 6 deg."""
        vlm = self.block.aero.vlm
        state = self.sizing_state
        weight = pyo.value(self.block.sizing_load_factor * self.block.flight_weight)
        area = pyo.value(sum(self.block.aero.component(name).reference_area for name in self.surfaces))
        top = max(max(pyo.value(vlm.airspeed[c]) for c in self.conditions),
                  math.sqrt(2.0 * weight / (float(state.density_kg_m3) * area * 0.6)))
        self.set_sizing_airspeed(min(top, self.config.mission.limits.airspeed_max_m_per_s))
        vlm.alpha[SIZING].set_value(math.radians(6.0))

    def copy_twin_conditions(self) -> None:
        """Set each static-margin twin's inputs from its base condition (alpha + step)."""
        aero = self.block.aero
        vlm = aero.vlm
        step = math.radians(self.config.mission.flight_worthiness.static_margin_alpha_step_deg)
        for base, twin in self.twins.items():
            for name in ("airspeed", "density", "reynolds_per_length", "mach"):
                var = vlm.component(name)
                var[twin].set_value(pyo.value(var[base]))
            alpha = vlm.alpha[base].value
            vlm.alpha[twin].set_value((0.0 if alpha is None else alpha) + step)
            aero.tail_incidence[twin].set_value(pyo.value(aero.tail_incidence[base]))

    def set_sizing_airspeed(self, airspeed_m_s: float) -> None:
        """Airspeed of the sizing condition (m/s) with its Reynolds number per length and Mach.

        The airspeed is clipped into its bounds: a value taken from an IPOPT optimum may sit up
        to IPOPT's bound relaxation (1e-8 relative) outside them."""
        state = self.sizing_state
        vlm = self.block.aero.vlm
        low, high = vlm.airspeed[SIZING].bounds
        airspeed_m_s = min(max(airspeed_m_s, -math.inf if low is None else low),
                           math.inf if high is None else high)
        vlm.airspeed[SIZING].set_value(airspeed_m_s)
        vlm.reynolds_per_length[SIZING].set_value(
            float(state.density_kg_m3) * airspeed_m_s / float(state.dynamic_viscosity_Pa_s))
        vlm.mach[SIZING].set_value(airspeed_m_s / float(state.speed_of_sound_m_s))
        if SIZING in getattr(self, "twins", {}):
            self.copy_twin_conditions()

    def required_lift(self) -> dict[str, float]:
        """Lift each condition needs (N): the normal equation of motion at the phases' current
        point, ``L = m g cos(gamma) + m V dgamma/dt - T sin(alpha)``, and n W at the sizing point
        (if built); m the flight mass."""
        mass = pyo.value(self.block.flight_mass)
        g = pyo.value(self.block.mass.gravity)
        out = {}
        for c, (phase, n) in self.conditions.items():
            pblock = self.phases[phase][0].parent_block()
            duration = pyo.value(pblock.duration)
            # a steady start: no flight-path-angle rate there
            gamma_rate = 0.0 if c in self.start_conditions else \
                pyo.value(pblock.d_flight_path_angle[n]) / duration
            speed = pyo.value(pblock.airspeed[n])
            thrust = pyo.value(self.phases[phase][0].thrust[n])
            alpha = pyo.value(pblock.angle_of_attack[n])
            out[c] = mass * (g * math.cos(pyo.value(pblock.flight_path_angle[n])) + speed * gamma_rate) \
                - thrust * math.sin(alpha)
        if self.options.sizing:
            out[SIZING] = pyo.value(self.block.sizing_load_factor) * mass * g
        return out

    def profile_drag_values(self) -> dict:
        """Profile drag (N) of every flown condition at the current values: the section polars'
        numpy twins on the VLM's sectional cl and the strips' Reynolds numbers."""
        aero = self.block.aero
        vlm = aero.vlm
        geometries = []
        for name in self.surfaces:
            surface = aero.component(name)
            strips = list(vlm.surface[name].strips)
            geometries.append({"strip_chords": np.array([pyo.value(surface.strip_chord[j]) for j in strips]),
                               "widths": np.array([pyo.value(surface.strip_width[j]) for j in strips])})
        polars = [self.section_polars[name] for name in self.surfaces]
        out = {}
        for c in self.flown_conditions:
            cls = [np.array([pyo.value(vlm.surface[name].sectional_cl[c, j]) for j in vlm.surface[name].strips])
                   for name in self.surfaces]
            out[c] = profile_drag_numpy(polars, geometries, cls, pyo.value(vlm.reynolds_per_length[c]),
                                        pyo.value(vlm.dynamic_pressure[c]))
        return out

    def initialize_aerostructure(self, trim: bool = True) -> None:
        """Numpy aerostructure at every condition (alpha scaled to the lift the dynamics needs
        when ``trim``; the pitching-moment trim is left to the trimmed-flight stage), then the
        link Vars of the phases."""
        target = self.required_lift() if trim else None
        if target is not None:
            target.update({twin: target[base] for base, twin in self.twins.items()})
        initialize_aerostructure(self.block.aero, lift_target=target)
        # the twins at alpha + step of their (now lift-matched) base conditions
        self.copy_twin_conditions()
        initialize_aerostructure(self.block.aero, passes=2)
        vlm = self.block.aero.vlm
        profile = self.profile_drag_values()
        for c, (phase, n) in self.conditions.items():
            perf = self.phases[phase][0]
            perf.lift[n].set_value(pyo.value(vlm.lift[c]))
            perf.drag[n].set_value(pyo.value(vlm.drag[c]) + profile[c])
            pblock = perf.parent_block()
            # a guess: the trimmed-flight stage relaxes alpha's bounds, the NLP restores them
            pblock.angle_of_attack[n].set_value(pyo.value(vlm.alpha[c]), skip_validation=True)
        for _, spar, prefix in self.spars():
            self.block.mass.component(f"{prefix}spar_mass").set_value(pyo.value(spar.spar_mass))
        self._scale_links()

    def _scale_links(self) -> None:
        b = self.block
        if not hasattr(b, "scaling_factor"):
            b.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
        sf = b.scaling_factor
        weight = pyo.value(b.flight_weight)
        for c in b.lift_link:
            sf[b.lift_link[c]] = 1.0 / weight
            sf[b.drag_link[c]] = 10.0 / weight
            perf = self._performance(c)
            n = self.conditions[c][1]
            sf[perf.lift[n]] = 1.0 / weight
            sf[perf.drag[n]] = 10.0 / weight
        chord = pyo.value(b.aero.wing.root_chord)
        if self.options.sizing:
            sf[b.sizing_lift_balance] = 1.0 / weight
        if self.options.tail:
            self._scale_pitch(weight * chord)
        vlm = b.aero.vlm
        for (c, quantity), con in b.flight_condition_link.items():
            speed = pyo.value(vlm.airspeed[c])
            sf[con] = {"alpha": 1.0, "airspeed": 1.0 / speed, "density": 1.0,
                       "reynolds": 1.0 / (pyo.value(vlm.density[c]) * speed), "mach": 1.0 / speed}[quantity]

    def _scale_pitch(self, moment: float) -> None:
        """Scaling of the trim and static-margin rows (``moment``: weight x root chord, N m) and
        of the twins' links."""
        b = self.block
        sf = b.scaling_factor
        for con in (b.trim.values() if self.options.trimmed else ()):
            sf[con] = 1.0 / moment
        for con in b.static_margin.values():
            sf[con] = 1.0 / moment
        for (base, quantity), con in b.twin_condition_link.items():
            speed = pyo.value(b.aero.vlm.airspeed[base])
            sf[con] = {"airspeed": 1.0 / speed, "reynolds_per_length": 1.0 / pyo.value(b.aero.vlm.reynolds_per_length[base]),
                       "mach": 1.0 / pyo.value(b.aero.vlm.mach[base])}.get(quantity, 1.0)


class AirframeTwin:
    """Numpy twin of the airframe's aerostructure (linear coupling) at the current design.

    :meth:`forces` gives lift and drag at any (altitude, airspeed, alpha, tail incidence): the
    VLM on the jig meshes with a body-fixed wake, the panel normals and bound vectors of wing and
    tail turned by the strip-mean rotations of their spars (the tail's also by the incidence),
    the load transfer with moment arms on the jig, the clamped-spar FEM of each surface, iterated
    to a fixed point (an analysis, for the
    re-simulation; the NLP holds the coupling as equations), plus the profile drag of the
    section polars on the strips' sectional cl and the fuselage CD0 -- the same equations as the
    Pyomo blocks. A wing-only airframe (``AirframeOptions.tail = False``) has the wing alone; the
    tail incidence is then ignored.
    """

    def __init__(self, airframe: "Airframe", tol: float = 1e-12, max_passes: int = 50):
        aero = airframe.block.aero
        self.meshes = [mesh_values(aero.component(name)) for name in airframe.surfaces]
        self.geometries = [panel_geometry(m) for m in self.meshes]
        self.influence = influence_matrices(self.meshes, wake_leg_direction("body_fixed", 0.0))
        #: per surface (wing, tail): spar nodes and the spar's factorised static solution
        self.spars = []
        for _, _, spar, _ in surface_structures(aero):
            nodes, radius, thickness = spar_arrays(spar)
            self.spars.append((nodes, ClampedSpar(nodes, radius, thickness, spar.config.material)))
        self.moment_reference = tuple(pyo.value(aero.vlm.moment_reference[k]) for k in range(3))
        self.cd0 = pyo.value(aero.vlm.cd0)
        self.polars = [airframe.section_polars[name] for name in airframe.surfaces]
        self.mac = float(self.geometries[0]["mac"])
        self.moment_arm_points = aero.config.moment_arm_points
        self.tol, self.max_passes = tol, max_passes

    def forces(self, altitude_m: float, airspeed_m_s: float, alpha_rad: float, incidence_rad: float):
        """(lift N, drag N) of the trimmed-or-not aircraft at one condition (scalars); see
        :meth:`solve`."""
        result = self.solve(altitude_m, airspeed_m_s, alpha_rad, incidence_rad)
        return result["lift"], result["drag"]

    def solve(self, altitude_m: float, airspeed_m_s: float, alpha_rad: float, incidence_rad: float) -> dict:
        """The aircraft at one condition: ``lift``, ``drag`` (N), ``pitching_moment`` about the CG
        (N m), ``sectional_cl`` and ``reynolds`` (one array per surface, wing then tail if any),
        ``profile_drag`` (N), ``dynamic_pressure`` (Pa), ``s_ref`` (m^2), ``mac`` (m).

        Raises :class:`~uav_pyomo.blocks.block_tools.OutOfDomainError` for an altitude outside the
        troposphere or an airspeed outside (0, speed of sound): the body-fixed wake and the
        Reynolds and Mach numbers of the viscous drag (raised to fractional powers) assume forward
        flight, the VLM incompressible flow.
        """
        state = isa_troposphere(altitude_m)
        speed_of_sound = float(state.speed_of_sound_m_s)
        if not 0.0 < airspeed_m_s < speed_of_sound:
            raise OutOfDomainError(f"airspeed_m_s = {airspeed_m_s!r} is outside (0, {speed_of_sound:.1f}) "
                                   "m/s: the airframe's aerodynamics are those of subsonic forward flight")
        rho = float(state.density_kg_m3)
        incidences = (None, incidence_rad)[:len(self.meshes)]  # wing, tail
        rotations = [np.zeros((len(nodes), 3)) for nodes, _ in self.spars]

        def turned(key):
            vectors = []
            for geometry, rotation, incidence in zip(self.geometries, rotations, incidences):
                strip = np.broadcast_to(0.5 * (rotation[:-1] + rotation[1:]),
                                        geometry[key].shape[:1] + rotation[1:].shape)
                vectors.append(rotate_panel_vectors(geometry[key], rotation=strip, incidence=incidence))
            return vectors

        for _ in range(self.max_passes):
            result = solve_vlm_numpy(
                self.meshes, alpha_rad, airspeed_m_s, rho, wake="body_fixed",
                moment_reference=self.moment_reference, influence=self.influence,
                normals=turned("normals"), bound_vectors=turned("bound_vectors"))
            change = 0.0
            for s, (nodes, spar) in enumerate(self.spars):
                nodal_forces, nodal_moments = load_transfer(self.meshes[s], nodes, result["forces"][s],
                                                            self.moment_arm_points)
                _, rotation, _, _ = spar.solve(nodal_forces, nodal_moments)
                change = max(change, float(np.max(np.abs(rotation - rotations[s]))))
                rotations[s] = rotation
            if change <= self.tol:
                break
        reynolds = rho * airspeed_m_s / float(state.dynamic_viscosity_Pa_s)
        area = result["s_ref"]
        q = 0.5 * rho * airspeed_m_s**2
        cls = strip_sectional_cl(result, self.geometries, alpha_rad, q)
        profile = profile_drag_numpy(self.polars, self.geometries, cls, reynolds, q)
        drag = result["drag"] + q * area * self.cd0 + profile
        return {"lift": result["lift"], "drag": drag, "pitching_moment": result["CM"] * q * area * self.mac,
                "sectional_cl": cls, "reynolds": [reynolds * np.asarray(g["strip_chords"]) for g in self.geometries],
                "profile_drag": profile, "dynamic_pressure": q, "s_ref": area, "mac": self.mac}


class AirframePerformance:
    """Performance model of a phase on the airframe (see the module docstring).

    Outputs per node: ``lift``, ``drag`` (Vars, N; tied to the aerostructure by
    :meth:`Airframe.finalize`), ``thrust`` and ``battery_power`` of the propulsion model
    (sub-block ``propulsion``, :func:`propulsion_model`); with the electric chain also
    ``battery_current``, ``battery_energy_capacity`` and ``initial_state_of_charge``; and
    ``mass`` (the airframe's flight mass: the total, or ``AirframeOptions.fixed_mass_kg``).
    """

    def __init__(self, airframe: Airframe):
        self.airframe = airframe
        self.propulsion = propulsion_model(airframe.config, airframe.options)
        self._twin = None

    def build(self, block: pyo.Block, flight: FlightConditions) -> None:
        design = self.airframe.block
        block.lift = pyo.Var(flight.nodes, units=u.N, initialize=40.0, doc="lift (from the VLM)")
        block.drag = pyo.Var(flight.nodes, units=u.N, initialize=3.0, doc="drag (from the VLM)")
        block.propulsion = pyo.Block()
        self.propulsion.build(block.propulsion, flight)
        prop = block.propulsion
        block.thrust = pyo.Reference(prop.thrust)
        block.battery_power = pyo.Reference(prop.battery_power)
        block.mass = pyo.Expression(expr=design.flight_mass, doc="flight mass (kg)")
        if isinstance(self.propulsion, ElectricPropulsion):
            block.battery_current = pyo.Reference(prop.battery_current)
            block.battery_energy_capacity = pyo.Expression(expr=prop.battery_energy_capacity)
            block.initial_state_of_charge = pyo.Expression(expr=prop.initial_state_of_charge,
                                                           doc="state of charge s0 at the start (-)")
            block.battery_mass_link = pyo.Constraint(
                expr=prop.battery.battery_mass == design.mass.battery_mass,
                doc="the phase's battery is the aircraft's")
        self.airframe.register_phase(block, flight)

    def extra_controls(self, block: pyo.Block) -> dict:
        """The tail incidence of every node of the phase (a per-node control, for re-simulation);
        none without a tail."""
        if not self.airframe.options.tail:
            return {}
        tail = self.airframe.block.aero.tail_incidence
        return {"tail_incidence": {n: tail[c] for c, (phase, n) in self.airframe.conditions.items()
                                   if self.airframe.phases[phase][0] is block}}

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, *, battery_energy_used_J=0.0,
                     controls=None) -> Forces:
        """Forces at one state with the current design (numpy; see :class:`AirframeTwin`).

        ``controls["tail_incidence"]`` (rad) sets the tail; without it the tail is at 0. The
        mass is the flight mass (``AirframeOptions.fixed_mass_kg`` when given).
        """
        if self._twin is None:
            self._twin = AirframeTwin(self.airframe)
        incidence = (controls or {}).get("tail_incidence", 0.0)
        lift, drag = self._twin.forces(float(altitude_m), float(airspeed_m_s), float(alpha_rad), float(incidence))
        thrust, power = self.propulsion.numpy_thrust_and_power(
            throttle, airspeed_m_s, altitude_m, battery_energy_used_J=battery_energy_used_J)
        return Forces(lift, drag, thrust, power, float(pyo.value(self.airframe.block.flight_mass)))

    def reset_twin(self) -> None:
        """Forget the numpy twin (call after the design changed, e.g. after a solve)."""
        self._twin = None

    def initialize(self, block: pyo.Block) -> None:
        """The electric chain's operating point at the current inputs (the thrust-control model's
        outputs are Expressions: nothing to do)."""
        from uav_pyomo.blocks.propulsion import initialize_electric_propulsion

        if not isinstance(self.propulsion, ElectricPropulsion):
            return
        prop = block.propulsion
        prop.battery.battery_mass.set_value(pyo.value(self.airframe.block.mass.battery_mass))
        initialize_electric_propulsion(prop)
