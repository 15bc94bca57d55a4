"""The structural tail (issue 19 item 1): the tail's tube spar inside the aerostructure.

The tail spar is the wing's FEM (``build_tube_spar``) built by the same per-surface helper of
:mod:`uav_pyomo.blocks.aerostructure`; these tests check it in place (the ``tail_spar`` block of a
wing-and-tail aerostructure) against the closed forms the wing's spar is checked against in
``test_structures.py`` (the same tests, parametrized over the two spars), its counts, units and
links, the mass and balance with its mass and CG, and the default DTP energy optimum.
"""

from __future__ import annotations

import math

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent
from test_structures import LENGTH, TIP_LOAD, TIP_TORQUE, degrees_of_freedom, straight_beam

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.aerostructure import AerostructureConfig, build_aerostructure, structure_name
from uav_pyomo.blocks.block_tools import DomainError
from uav_pyomo.blocks.geometry import LiftingSurfaceConfig
from uav_pyomo.blocks.mass_balance import build_mass_balance, initialize_mass_balance
from uav_pyomo.blocks.structures import TubeSparConfig, initialize_tube_spar, spar_results, tube_section_properties
from uav_pyomo.config import load_config
from uav_pyomo.scenarios.airframe import SIZING, spar_material, surface_spar_config
from uav_pyomo.solver import kkt_certificate, solve

WING_MESH, TAIL_MESH = (2, 5), (2, 5)
CONDITIONS = ("bend_z", "torsion")


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def aerostructure_config(cfg, tail_mesh=TAIL_MESH, **options) -> AerostructureConfig:
    """Wing and tail with the configuration's spars (the airframe's :func:`surface_spar_config`)."""
    wing, tail = LiftingSurfaceConfig(*WING_MESH), LiftingSurfaceConfig(*tail_mesh)
    return AerostructureConfig(wing=wing, tail=tail, spar=surface_spar_config(cfg, "wing", wing),
                               tail_spar=surface_spar_config(cfg, "tail", tail), **options)


def aerostructure_model(config: AerostructureConfig, conditions=CONDITIONS) -> pyo.ConcreteModel:
    m = pyo.ConcreteModel()
    m.aero = pyo.Block()
    build_aerostructure(m.aero, list(conditions), config)
    return m


# ---------------------------------------------------------------------------------------------
# configuration and structure
# ---------------------------------------------------------------------------------------------

def test_tail_spar_is_optional_and_checked(cfg):
    config = aerostructure_config(cfg)
    assert list(config.spars) == ["wing", "tail"]
    wing_only = AerostructureConfig(wing=config.wing, spar=config.spar, tail=config.tail)
    assert list(wing_only.spars) == ["wing"]
    m = aerostructure_model(wing_only)
    assert not hasattr(m.aero, "tail_spar") and not hasattr(m.aero, "tail_transfer")
    assert not hasattr(m.aero, "tail_panel_rotation")
    with pytest.raises(DomainError, match="tail_spar.*needs a tail"):
        AerostructureConfig(wing=config.wing, spar=config.spar, tail_spar=config.tail_spar)
    with pytest.raises(DomainError, match=r"tail_spar.num_nodes = 3: .*stations .* = 4"):
        AerostructureConfig(wing=config.wing, spar=config.spar, tail=LiftingSurfaceConfig(2, 7),
                            tail_spar=config.tail_spar)


def test_tail_structure_counts_and_links(cfg):
    """Every component of the tail's structure exists once per its index, as the wing's."""
    m = aerostructure_model(aerostructure_config(cfg))
    a = m.aero
    nc = len(CONDITIONS)
    nx, ny = TAIL_MESH[0], (TAIL_MESH[1] + 1) // 2
    panels, ne = (nx - 1) * (ny - 1), ny - 1
    s, t = a.tail_spar, a.tail_transfer
    assert s is a.component(structure_name("tail", "spar")) and a.spar is a.component(structure_name("wing", "spar"))
    assert len(s.displacement) == len(s.rotation) == nc * ny * 3
    assert len(s.nodal_force_equilibrium) == len(s.nodal_moment_equilibrium) == nc * ny * 3
    assert len(s.root_clamped_displacement) == len(s.root_clamped_rotation) == nc * 3
    assert len(s.stress_within_allowable) == nc * ne * 2
    assert len(s.thickness_within_radius) == len(s.radius_within_max) == ne
    assert len(s.radius_cp) == len(cfg.tail.spar.radius_cp_m)
    assert len(s.thickness_cp) == len(cfg.tail.spar.thickness_cp_m)
    assert len(a.tail_jig_mesh_link) == nx * ny * 3
    assert len(a.tail_spar_node_link) == ny * 3
    assert len(a.tail_panel_force_link) == nc * panels * 3
    assert len(a.tail_spar_radius_limit_link) == ne
    assert len(a.tail_panel_rotation) == nc * panels * 3
    # the spar shares the transfer's load and displacement Vars (no coupling constraints)
    assert s.nodal_force[CONDITIONS[0], 0, 2] is t.nodal_force[CONDITIONS[0], 0, 2]
    assert s.rotation[CONDITIONS[0], 0, 1] is t.spar_rotation[CONDITIONS[0], 0, 1]
    for con in a.component_objects(pyo.Constraint, descend_into=True):
        assert con.doc, con.name


def test_tail_structure_units(cfg):
    """Units of the tail's structure and of its couplings (linear mode: the tail's normals turned
    by its spar and its incidence), component by component (the VLM's own units are checked by
    its tests; the check walks every expression tree)."""
    m = aerostructure_model(aerostructure_config(cfg))
    a = m.aero
    assert a.coupling == "linear"
    assert a.vlm.surface["tail"].panel_rotation is not None
    for part in ("spar", "transfer", "jig_mesh_link", "spar_node_link", "panel_force_link",
                 "spar_radius_limit_link"):
        assert_units_consistent(a.component(structure_name("tail", part)))
    assert_units_consistent(a.tail_panel_rotation)


# ---------------------------------------------------------------------------------------------
# closed forms, in place: the same checks for the wing's and the tail's spar
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("spar_name", ["spar", "tail_spar"])
def test_spar_in_place_meets_cantilever_closed_forms(cfg, spar_name):
    """Only the spar's equations active, its jig a straight beam of LENGTH along y, loads at the
    tip: tip deflection P L^3 / (3 E I), twist T L / (G J), root stress M r / I at the element
    midpoint (as ``test_structures.test_cantilever_closed_forms_along_y``), with the spar's own
    material and its configured root tube."""
    m = aerostructure_model(aerostructure_config(cfg))
    a = m.aero
    s = a.component(spar_name)
    for con in m.component_data_objects(pyo.Constraint):
        con.deactivate()
    for con in s.component_data_objects(pyo.Constraint):
        if con.equality:  # not the stress and sizing limits: the closed forms hold at any load
            con.activate()
    # a uniform tube: the configured root tube along the whole spar
    data = cfg.get(f"{'wing' if spar_name == 'spar' else 'tail'}.spar")
    radius, wall = data.radius_cp_m[-1], data.thickness_cp_m[-1]
    s.radius_cp.fix(radius)
    s.thickness_cp.fix(wall)
    n = s.config.num_nodes
    for (j, k), value in np.ndenumerate(straight_beam(LENGTH, [0, 1, 0], n)):
        s.node_position[j, k].fix(value)
    s.max_radius.fix(1.0)
    s.nodal_force.fix(0.0)
    s.nodal_moment.fix(0.0)
    s.nodal_force["bend_z", 0, 2].fix(TIP_LOAD)
    s.nodal_moment["torsion", 0, 1].fix(TIP_TORQUE)
    assert degrees_of_freedom(m) == 0
    initialize_tube_spar(s)
    assert pyo.check_optimal_termination(solve(m, options={"tol": 1e-12}))
    material = s.config.material
    area, inertia, polar = tube_section_properties(radius, wall)
    E, G = material.youngs_modulus_Pa, material.shear_modulus_Pa
    assert spar_results(s, "bend_z").displacement_m[0, 2] == pytest.approx(
        TIP_LOAD * LENGTH**3 / (3 * E * inertia), rel=1e-8)
    assert spar_results(s, "torsion").rotation_rad[0, 1] == pytest.approx(
        TIP_TORQUE * LENGTH / (G * polar), rel=1e-8)
    h = LENGTH / (n - 1)
    for end in (0, 1):
        assert pyo.value(s.von_mises_stress["bend_z", n - 2, end]) == pytest.approx(
            TIP_LOAD * (LENGTH - h / 2) * radius / inertia, rel=1e-8)
    assert pyo.value(s.spar_mass) == pytest.approx(2 * material.density_kg_per_m3 * area * LENGTH, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# mass and balance
# ---------------------------------------------------------------------------------------------

def test_tail_spar_mass_and_cg_of_the_configured_tube(cfg):
    """The baseline tail (rectangular, unswept, flat): spar mass rho A b_t (both halves) and its
    CG on the spar line, x_LE + x_spar c, at the tail's height."""
    m = aerostructure_model(aerostructure_config(cfg))
    tail, s = m.aero.tail, m.aero.tail_spar
    t = cfg.tail
    for var, value in ((tail.span, t.span_m), (tail.root_chord, t.root_chord_m), (tail.taper, t.taper),
                       (tail.sweep, 0.0), (tail.dihedral, 0.0), (tail.x_offset, t.root_leading_edge_x_m),
                       (tail.z_offset, t.root_leading_edge_z_m), (tail.spar_position, t.spar.chord_fraction),
                       (tail.t_over_c, t.thickness_to_chord)):
        var.fix(value)
    tail.twist_cp.fix(0.0)
    assert t.taper == 1.0 and t.sweep_deg == 0.0 and t.dihedral_deg == 0.0
    for k, value in enumerate(t.spar.radius_cp_m):
        s.radius_cp[k].fix(value)
    for k, value in enumerate(t.spar.thickness_cp_m):
        s.thickness_cp[k].fix(value)
    for index, var in s.node_position.items():
        var.set_value(pyo.value(tail.spar_node[index]))
    area = tube_section_properties(t.spar.radius_cp_m[0], t.spar.thickness_cp_m[0])[0]
    density = cfg.tail_spar_material.density_kg_per_m3
    assert pyo.value(s.spar_mass) == pytest.approx(density * area * t.span_m, rel=1e-12)
    assert pyo.value(s.spar_cg[0]) == pytest.approx(
        t.root_leading_edge_x_m + t.spar.chord_fraction * t.root_chord_m, rel=1e-12)
    assert pyo.value(s.spar_cg[2]) == pytest.approx(t.root_leading_edge_z_m, rel=1e-12)
    # the clamped root node (the last) lies on the symmetry plane: the tail boom
    assert pyo.value(tail.spar_node[s.nodes.last(), 1]) == 0.0
    # the radius limit is half the NACA 0009 thickness of the chord
    assert pyo.value(tail.max_spar_radius[0]) == pytest.approx(0.5 * t.thickness_to_chord * t.root_chord_m)


def _mass_model(cfg, tail_spar: bool, tail_spar_mass_kg=0.0, tail_spar_cg_x_m=0.0):
    m = pyo.ConcreteModel()
    m.mass = pyo.Block()
    build_mass_balance(m.mass, cfg.mass, tail_spar=tail_spar)
    b = m.mass
    b.battery_mass.fix(cfg.battery.mass_kg)
    b.spar_mass.fix(0.05)
    b.spar_cg_x.fix(0.12)
    b.wing_root_trailing_edge_x.fix(cfg.wing.root_chord_m)
    if tail_spar:
        b.tail_spar_mass.fix(tail_spar_mass_kg)
        b.tail_spar_cg_x.fix(tail_spar_cg_x_m)
    initialize_mass_balance(b)
    return m


def test_mass_and_cg_change_by_the_tail_spar_mass_and_moment(cfg):
    tail_mass, tail_x = 0.0113, 0.845
    without, with_tail = _mass_model(cfg, False), _mass_model(cfg, True, tail_mass, tail_x)
    assert_units_consistent(with_tail)
    assert len(list(with_tail.mass.component_data_objects(pyo.Var))) == \
        len(list(without.mass.component_data_objects(pyo.Var))) + 2
    for m in (without, with_tail):
        assert pyo.check_optimal_termination(solve(m))
    m0, x0 = pyo.value(without.mass.total_mass), pyo.value(without.mass.cg_x)
    m1, x1 = pyo.value(with_tail.mass.total_mass), pyo.value(with_tail.mass.cg_x)
    assert m1 - m0 == pytest.approx(tail_mass, rel=1e-10)
    assert m1 * x1 - m0 * x0 == pytest.approx(tail_mass * tail_x, rel=1e-9)
    # the CG moves aft by m_t (x_t - x_cg0) / (m0 + m_t)
    assert x1 - x0 == pytest.approx(tail_mass * (tail_x - x0) / m1, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# the default DTP energy optimum
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def dtp_min_energy(cfg):
    from uav_pyomo.scenarios.problems import ScenarioOptions
    from uav_pyomo.scenarios.run import prepare

    scenario = prepare(cfg, "DTP", "min_energy", ScenarioOptions())
    results = scenario.solve()
    return scenario, results


@pytest.mark.slow
def test_dtp_min_energy_with_the_structural_tail(dtp_min_energy, cfg):
    scenario, results = dtp_min_energy
    assert pyo.check_optimal_termination(results)
    assert kkt_certificate(scenario.model, results).passed()
    airframe = scenario.airframe
    b = airframe.block
    s = b.aero.tail_spar
    names = [name for name, _, _ in airframe.design_variables()]
    assert [n for n in names if n.startswith("tail_spar_")] == [
        *(f"tail_spar_radius_cp[{k}]" for k in range(len(cfg.tail.spar.radius_cp_m))),
        *(f"tail_spar_thickness_cp[{k}]" for k in range(len(cfg.tail.spar.thickness_cp_m)))]
    allowable = pyo.value(s.allowable_stress)
    assert allowable == pytest.approx(cfg.tail_spar_material.allowable_stress_Pa)
    sizing = max(pyo.value(s.von_mises_stress[SIZING, e, end]) for e in s.elements for end in s.ends)
    assert 0.0 < sizing <= allowable * (1 + 1e-6)
    for e in s.elements:
        assert pyo.value(s.radius[e]) <= pyo.value(b.aero.tail.max_spar_radius[e]) * (1 + 1e-8)
    # the mass balance carries the FEM's tail spar mass and CG
    mass = b.mass
    assert pyo.value(mass.tail_spar_mass) == pytest.approx(pyo.value(s.spar_mass), rel=1e-8)
    assert pyo.value(mass.tail_spar_cg_x) == pytest.approx(pyo.value(s.spar_cg[0]), rel=1e-8)
    parts = [(mass.empty_mass, mass.empty_cg_x), (mass.battery_mass, mass.battery_cg_x),
             (mass.payload_mass, mass.payload_cg_x), (mass.spar_mass, mass.spar_cg_x),
             (mass.tail_spar_mass, mass.tail_spar_cg_x)]
    total = sum(pyo.value(m) for m, _ in parts)
    assert pyo.value(mass.total_mass) == pytest.approx(total, rel=1e-8)
    assert pyo.value(mass.cg_x) == pytest.approx(sum(pyo.value(m) * pyo.value(x) for m, x in parts) / total,
                                                 rel=1e-8)
    # loaded at the sizing pull-up: the tail's clamp carries the tail's vertical panel force
    tail_force = sum(pyo.value(b.aero.vlm.surface["tail"].panel_force[SIZING, i, j, 2])
                     for i in b.aero.tail_transfer.chordwise_panels for j in b.aero.tail_transfer.strips)
    assert pyo.value(s.root_reaction_force[SIZING, 2]) == pytest.approx(-tail_force, rel=1e-7)
    assert math.isfinite(pyo.value(s.displacement[SIZING, 0, 2]))
