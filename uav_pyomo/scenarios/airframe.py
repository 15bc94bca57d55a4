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
- masses: spar mass and CG from the FEM, battery mass shared by every phase's battery.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.aerostructure import AerostructureConfig, build_aerostructure, initialize_aerostructure
from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.block_tools import OutOfDomainError
from uav_pyomo.blocks.geometry import LiftingSurfaceConfig, initialize_lifting_surface, mesh_values, panel_geometry
from uav_pyomo.blocks.mass_balance import build_mass_balance, initialize_mass_balance
from uav_pyomo.blocks.structures import SparMaterial, TubeSparConfig, solve_clamped_spar, spar_arrays
from uav_pyomo.blocks.transfer import load_transfer
from uav_pyomo.blocks.viscous import viscous_drag_coefficient
from uav_pyomo.blocks.vlm import influence_matrices, rotate_panel_vectors, solve_vlm_numpy, wake_leg_direction
from uav_pyomo.config import ConfigError, UavConfig
from uav_pyomo.dae.performance import ElectricPropulsion, FlightConditions, Forces
from uav_pyomo.scenarios.resolution import check_wing_mesh

u = pyo.units

SIZING = "sizing"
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
    """

    wing_mesh: tuple[int, int] = DEFAULT_WING_MESH
    tail_mesh: tuple[int, int] | None = None
    coupling: str = "linear"
    design_sweep: bool = False
    design_battery: bool = False

    def __post_init__(self):
        object.__setattr__(self, "wing_mesh", check_wing_mesh(tuple(self.wing_mesh)))
        if self.coupling not in ("linear", "nonlinear"):
            raise ConfigError("coupling", self.coupling, "allowed: 'linear', 'nonlinear'")

    @property
    def resolved_tail_mesh(self) -> tuple[int, int]:
        return self.tail_mesh or tail_mesh_for(self.wing_mesh)


def spar_material(config: UavConfig) -> SparMaterial:
    m = config.spar_material
    return SparMaterial(m.youngs_modulus_Pa, m.shear_modulus_Pa, m.density_kg_per_m3,
                        m.yield_stress_Pa, m.safety_factor)


def electric_propulsion(config: UavConfig) -> ElectricPropulsion:
    """The configuration's electric chain as a trajectory propulsion model."""
    return ElectricPropulsion(config.battery, config.esc, config.motor, config.propeller,
                              initial_state_of_charge=config.mission.initial_state.state_of_charge)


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
        self.phases: dict[str, tuple[pyo.Block, FlightConditions]] = {}
        self.conditions: dict[str, tuple[str, object]] = {}
        model.airframe = pyo.Block()
        block = self.block = model.airframe
        block.mass = pyo.Block()
        build_mass_balance(block.mass, config.mass)
        block.mass.battery_mass.setlb(0.05 * config.battery.mass_kg)
        block.mass.battery_mass.fix(config.battery.mass_kg)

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
        for phase, (pblock, flight) in self.phases.items():
            for k, n in enumerate(flight.nodes):
                name = f"{phase}_{k:03d}"
                names.append(name)
                self.conditions[name] = (phase, n)
        names.append(SIZING)
        b.conditions = pyo.Set(initialize=names, ordered=True, doc="flight conditions: nodes + sizing")
        wing_x, wing_y = opts.wing_mesh
        tail_x, tail_y = opts.resolved_tail_mesh
        spar_cfg = cfg.wing.spar
        ny = (wing_y + 1) // 2
        b.aero = pyo.Block()
        build_aerostructure(b.aero, b.conditions, AerostructureConfig(
            wing=LiftingSurfaceConfig(wing_x, wing_y, num_twist_cp=len(cfg.wing.twist_cp_deg)),
            tail=LiftingSurfaceConfig(tail_x, tail_y, num_twist_cp=len(cfg.tail.twist_cp_deg)),
            spar=TubeSparConfig(num_nodes=ny, material=spar_material(cfg),
                                num_radius_cp=len(spar_cfg.radius_cp_m),
                                num_thickness_cp=len(spar_cfg.thickness_cp_m)),
            coupling=opts.coupling, c_max_t=cfg.wing.max_thickness_chord_fraction,
            spar_within_airfoil=True))
        self._set_baseline_design()
        self._link_masses()
        self._link_conditions()
        self._add_sizing_condition(sizing_altitude_m)

    def _set_baseline_design(self) -> None:
        cfg = self.config
        aero = self.block.aero
        for surface, data in ((aero.wing, cfg.wing), (aero.tail, cfg.tail)):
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
        aero.wing.spar_position.fix(cfg.wing.spar.chord_fraction)
        aero.tail.spar_position.fix(cfg.wing.spar.chord_fraction)
        spar = aero.spar
        for k, value in enumerate(cfg.wing.spar.radius_cp_m):
            spar.radius_cp[k].fix(value)
        for k, value in enumerate(cfg.wing.spar.thickness_cp_m):
            spar.thickness_cp[k].fix(value)
        vlm = aero.vlm
        vlm.cd0.fix(cfg.drag.fuselage_cd0)
        bounds = cfg.design_bounds.tail_incidence_deg
        for c in self.block.conditions:
            aero.load_factor[c].fix(cfg.mission.limits.load_factor if c == SIZING else 1.0)
            aero.tail_incidence[c].setlb(math.radians(bounds.lower))
            aero.tail_incidence[c].setub(math.radians(bounds.upper))
            aero.tail_incidence[c].set_value(0.0)

    def design_variables(self) -> list[tuple[str, object, object]]:
        """(name, VarData, Bound) of every design variable (bounds from the configuration)."""
        cfg, opts = self.config, self.options
        aero = self.block.aero
        db = cfg.design_bounds
        out = [("wing_span", aero.wing.span, db.wing_span_m),
               ("wing_root_chord", aero.wing.root_chord, db.wing_root_chord_m),
               ("wing_taper", aero.wing.taper, db.wing_taper)]
        if opts.design_sweep:
            out.append(("wing_sweep", aero.wing.sweep, db.wing_sweep_deg))
        # The root control point stays at the rigging angle: a uniform twist change is, but for
        # the thrust line and the wake direction, the same as an alpha change at every node
        # (with the tail incidence following), a direction so flat that IPOPT crawls along it.
        root = aero.wing.twist_cp.index_set().last()
        out += [(f"wing_twist_cp[{k}]", v, db.wing_twist_cp_deg) for k, v in aero.wing.twist_cp.items()
                if k != root]
        out += [(f"spar_radius_cp[{k}]", v, db.spar_radius_cp_m) for k, v in aero.spar.radius_cp.items()]
        out += [(f"spar_thickness_cp[{k}]", v, db.spar_thickness_cp_m)
                for k, v in aero.spar.thickness_cp.items()]
        out += [("tail_span", aero.tail.span, db.tail_span_m),
                ("tail_root_chord", aero.tail.root_chord, db.tail_root_chord_m)]
        if opts.design_battery:
            out.append(("battery_mass", self.block.mass.battery_mass, None))
        return out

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
        b.spar_mass_link = pyo.Constraint(expr=mass.spar_mass == aero.spar.spar_mass,
                                          doc="mass balance's spar mass is the FEM's")
        b.spar_cg_link = pyo.Constraint(expr=mass.spar_cg_x == aero.spar.spar_cg[0],
                                        doc="mass balance's spar CG is the FEM's")
        b.wing_trailing_edge_link = pyo.Constraint(
            expr=mass.wing_root_trailing_edge_x == aero.wing.x_offset + aero.wing.root_chord,
            doc="root trailing edge from the wing's position and root chord")
        vlm = aero.vlm
        b.moment_reference_link = pyo.Constraint(expr=vlm.moment_reference[0] == mass.cg_x,
                                                 doc="pitching moments about the CG")
        vlm.moment_reference[1].fix(0.0)
        vlm.moment_reference[2].fix(0.0)
        b.trim = pyo.Constraint(b.conditions, rule=lambda _, c: vlm.pitching_moment[c] == 0.0,
                                doc="trimmed: pitching moment about the CG is zero")

    def _link_conditions(self) -> None:
        b = self.block
        vlm = b.aero.vlm
        nodes = [c for c in b.conditions if c != SIZING]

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
                                     == vlm.drag[c], doc="the dynamics' drag is the VLM's")

    def _performance(self, c):
        return self.phases[self.conditions[c][0]][0]

    def _add_sizing_condition(self, altitude_m: float) -> None:
        cfg = self.config
        b = self.block
        vlm = b.aero.vlm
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
            expr=vlm.lift[SIZING] == b.sizing_load_factor * b.mass.weight,
            doc="sizing manoeuvre: lift = n W")
        b.sizing_airspeed_covers_mission = pyo.Constraint(
            [c for c in b.conditions if c != SIZING],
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
        for surface in (aero.wing, aero.tail):
            initialize_lifting_surface(surface)
        for index, var in aero.spar.node_position.items():
            var.set_value(pyo.value(aero.wing.spar_node[index]))
        mass.spar_mass.set_value(pyo.value(aero.spar.spar_mass))
        mass.spar_cg_x.set_value(pyo.value(aero.spar.spar_cg[0]))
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
        # Guess: the airspeed at which n W needs CL = 0.6 (no lower than the mission's highest).
        state = self.sizing_state
        weight = pyo.value(self.block.sizing_load_factor * self.block.mass.weight)
        area = pyo.value(self.block.aero.wing.reference_area + self.block.aero.tail.reference_area)
        top = max(max(pyo.value(vlm.airspeed[c]) for c in self.conditions),
                  math.sqrt(2.0 * weight / (float(state.density_kg_m3) * area * 0.6)))
        self.set_sizing_airspeed(min(top, self.config.mission.limits.airspeed_max_m_per_s))
        vlm.alpha[SIZING].set_value(math.radians(6.0))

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

    def required_lift(self) -> dict[str, float]:
        """Lift each condition needs (N): the normal equation of motion at the phases' current
        point, ``L = m g cos(gamma) + m V dgamma/dt - T sin(alpha)``, and n W at the sizing point."""
        mass = pyo.value(self.block.mass.total_mass)
        g = pyo.value(self.block.mass.gravity)
        out = {}
        for c, (phase, n) in self.conditions.items():
            pblock = self.phases[phase][0].parent_block()
            duration = pyo.value(pblock.duration)
            gamma_rate = pyo.value(pblock.d_flight_path_angle[n]) / duration
            speed = pyo.value(pblock.airspeed[n])
            thrust = pyo.value(self.phases[phase][0].thrust[n])
            alpha = pyo.value(pblock.angle_of_attack[n])
            out[c] = mass * (g * math.cos(pyo.value(pblock.flight_path_angle[n])) + speed * gamma_rate) \
                - thrust * math.sin(alpha)
        out[SIZING] = pyo.value(self.block.sizing_load_factor) * mass * g
        return out

    def initialize_aerostructure(self, trim: bool = True) -> None:
        """Numpy aerostructure at every condition (alpha scaled to the lift the dynamics needs
        when ``trim``; the pitching-moment trim is left to the trimmed-flight stage), then the
        link Vars of the phases."""
        initialize_aerostructure(self.block.aero, lift_target=self.required_lift() if trim else None)
        vlm = self.block.aero.vlm
        for c, (phase, n) in self.conditions.items():
            perf = self.phases[phase][0]
            perf.lift[n].set_value(pyo.value(vlm.lift[c]))
            perf.drag[n].set_value(pyo.value(vlm.drag[c]))
            pblock = perf.parent_block()
            # a guess: the trimmed-flight stage relaxes alpha's bounds, the NLP restores them
            pblock.angle_of_attack[n].set_value(pyo.value(vlm.alpha[c]), skip_validation=True)
        self.block.mass.spar_mass.set_value(pyo.value(self.block.aero.spar.spar_mass))
        self._scale_links()

    def _scale_links(self) -> None:
        b = self.block
        if not hasattr(b, "scaling_factor"):
            b.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
        sf = b.scaling_factor
        weight = pyo.value(b.mass.weight)
        for c in b.lift_link:
            sf[b.lift_link[c]] = 1.0 / weight
            sf[b.drag_link[c]] = 10.0 / weight
            perf = self._performance(c)
            n = self.conditions[c][1]
            sf[perf.lift[n]] = 1.0 / weight
            sf[perf.drag[n]] = 10.0 / weight
        chord = pyo.value(b.aero.wing.root_chord)
        for c in b.trim:
            sf[b.trim[c]] = 1.0 / (weight * chord)
        sf[b.sizing_lift_balance] = 1.0 / weight
        vlm = b.aero.vlm
        for (c, quantity), con in b.flight_condition_link.items():
            speed = pyo.value(vlm.airspeed[c])
            sf[con] = {"alpha": 1.0, "airspeed": 1.0 / speed, "density": 1.0,
                       "reynolds": 1.0 / (pyo.value(vlm.density[c]) * speed), "mach": 1.0 / speed}[quantity]


class AirframeTwin:
    """Numpy twin of the airframe's aerostructure (linear coupling) at the current design.

    :meth:`forces` gives lift and drag at any (altitude, airspeed, alpha, tail incidence): the
    VLM on the jig meshes with a body-fixed wake, the wing's panel normals and bound vectors turned
    by the strip-mean spar rotations and the tail's by the incidence, the load transfer with moment
    arms on the jig, the clamped-spar FEM, iterated to a fixed point (an analysis, for the
    re-simulation; the NLP holds the coupling as equations), plus the viscous strip drag and the
    fuselage CD0 -- the same equations as the Pyomo blocks.
    """

    def __init__(self, airframe: "Airframe", tol: float = 1e-12, max_passes: int = 50):
        aero = airframe.block.aero
        self.meshes = [mesh_values(aero.wing), mesh_values(aero.tail)]
        self.geometries = [panel_geometry(m) for m in self.meshes]
        self.influence = influence_matrices(self.meshes, wake_leg_direction("body_fixed", 0.0))
        self.spar_nodes = np.array([[pyo.value(aero.wing.spar_node[j, k]) for k in range(3)]
                                    for j in aero.wing.spanwise_nodes])
        _, self.radius, self.thickness = spar_arrays(aero.spar)
        self.material = aero.spar.config.material
        self.moment_reference = tuple(pyo.value(aero.vlm.moment_reference[k]) for k in range(3))
        self.cd0 = pyo.value(aero.vlm.cd0)
        self.t_over_c = [pyo.value(aero.wing.t_over_c), pyo.value(aero.tail.t_over_c)]
        self.k_lam, self.c_max_t = aero.config.k_lam, aero.config.c_max_t
        self.moment_arm_points = aero.config.moment_arm_points
        self.tol, self.max_passes = tol, max_passes

    def forces(self, altitude_m: float, airspeed_m_s: float, alpha_rad: float, incidence_rad: float):
        """(lift N, drag N) of the trimmed-or-not aircraft at one condition (scalars).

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
        wing, tail = self.geometries
        tail_vectors = [rotate_panel_vectors(tail[key], incidence=incidence_rad)
                        for key in ("normals", "bound_vectors")]
        panels = wing["normals"].shape[0]
        rotation = np.zeros((len(self.spar_nodes), 3))
        for _ in range(self.max_passes):
            strip = np.broadcast_to(0.5 * (rotation[:-1] + rotation[1:]), (panels,) + rotation[1:].shape)
            result = solve_vlm_numpy(
                self.meshes, alpha_rad, airspeed_m_s, rho, wake="body_fixed",
                moment_reference=self.moment_reference, influence=self.influence,
                normals=[rotate_panel_vectors(wing["normals"], rotation=strip), tail_vectors[0]],
                bound_vectors=[rotate_panel_vectors(wing["bound_vectors"], rotation=strip), tail_vectors[1]])
            nodal_forces, nodal_moments = load_transfer(self.meshes[0], self.spar_nodes, result["forces"][0],
                                                        self.moment_arm_points)
            _, new_rotation, _, _ = solve_clamped_spar(self.spar_nodes, self.radius, self.thickness,
                                                       self.material, nodal_forces, nodal_moments)
            change = np.max(np.abs(new_rotation - rotation))
            rotation = new_rotation
            if change <= self.tol:
                break
        reynolds = rho * airspeed_m_s / float(state.dynamic_viscosity_Pa_s)
        mach = airspeed_m_s / speed_of_sound
        area = result["s_ref"]
        cdv = sum(viscous_drag_coefficient(g, reynolds, mach, tc, self.k_lam, self.c_max_t) * g["s_ref"]
                  for g, tc in zip(self.geometries, self.t_over_c)) / area
        drag = result["drag"] + 0.5 * rho * airspeed_m_s**2 * area * (cdv + self.cd0)
        return result["lift"], drag


class AirframePerformance:
    """Performance model of a phase on the airframe (see the module docstring).

    Outputs per node: ``lift``, ``drag`` (Vars, N; tied to the aerostructure by
    :meth:`Airframe.finalize`), ``thrust``, ``battery_power``, ``battery_current`` and
    ``battery_energy_capacity`` of the electric chain (sub-block ``propulsion``) and ``mass`` (the
    airframe's total mass).
    """

    def __init__(self, airframe: Airframe):
        self.airframe = airframe
        self.propulsion = electric_propulsion(airframe.config)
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
        block.battery_current = pyo.Reference(prop.battery_current)
        block.battery_energy_capacity = pyo.Expression(expr=prop.battery_energy_capacity)
        block.mass = pyo.Expression(expr=design.mass.total_mass, doc="total mass (kg)")
        block.battery_mass_link = pyo.Constraint(
            expr=prop.battery.battery_mass == design.mass.battery_mass,
            doc="the phase's battery is the aircraft's")
        self.airframe.register_phase(block, flight)

    def extra_controls(self, block: pyo.Block) -> dict:
        """The tail incidence of every node of the phase (a per-node control, for re-simulation)."""
        tail = self.airframe.block.aero.tail_incidence
        return {"tail_incidence": {n: tail[c] for c, (phase, n) in self.airframe.conditions.items()
                                   if self.airframe.phases[phase][0] is block}}

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, *, battery_energy_used_J=0.0,
                     controls=None) -> Forces:
        """Forces at one state with the current design (numpy; see :class:`AirframeTwin`).

        ``controls["tail_incidence"]`` (rad) sets the tail; without it the tail is at 0.
        """
        if self._twin is None:
            self._twin = AirframeTwin(self.airframe)
        incidence = (controls or {}).get("tail_incidence", 0.0)
        lift, drag = self._twin.forces(float(altitude_m), float(airspeed_m_s), float(alpha_rad), float(incidence))
        thrust, power = self.propulsion.numpy_thrust_and_power(
            throttle, airspeed_m_s, altitude_m, battery_energy_used_J=battery_energy_used_J)
        return Forces(lift, drag, thrust, power, float(pyo.value(self.airframe.block.mass.total_mass)))

    def reset_twin(self) -> None:
        """Forget the numpy twin (call after the design changed, e.g. after a solve)."""
        self._twin = None

    def initialize(self, block: pyo.Block) -> None:
        from uav_pyomo.blocks.propulsion import initialize_electric_propulsion

        prop = block.propulsion
        prop.battery.battery_mass.set_value(pyo.value(self.airframe.block.mass.battery_mass))
        initialize_electric_propulsion(prop)
