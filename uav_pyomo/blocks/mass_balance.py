"""Mass and balance: total mass, centre of gravity, MTOW limit.

The electric aircraft's mass does not change in flight, so this block is not indexed by flight
condition: the dynamics and trim blocks at every condition read its scalar outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import Domain, check_domains, number

u = pyo.units

#: Flight mass of an aircraft of the classes modelled (kg): the polar aircraft's ``mass_kg`` and
#: the configuration's ``mass.mtow_kg``.
FLIGHT_MASS_DOMAIN = Domain(0.0, 1000.0, True, True, unit="kg")


@dataclass(frozen=True)
class MassConfig:
    """Masses and component positions (x aft of the wing root leading edge)."""

    mtow_kg: float = number("kg", "maximum take-off mass", domain=FLIGHT_MASS_DOMAIN)
    empty_mass_kg: float = number("kg", "empty mass without battery, payload and spar", gt=0.0)
    payload_mass_kg: float = number("kg", "payload mass", ge=0.0)
    empty_cg_ahead_of_wing_trailing_edge_m: float = number("m", "empty CG distance ahead of root TE")
    battery_cg_x_m: float = number("m", "battery CG x")
    payload_cg_x_m: float = number("m", "payload CG x")
    skin_areal_mass_kg_per_m2: float = number("kg/m^2", "skin/rib mass per planform area", ge=0.0)

    def __post_init__(self):
        check_domains(self)


def build_mass_balance(block: pyo.Block, config: MassConfig, tail_spar: bool = False) -> None:
    """Total mass and CG position (x aft of the wing root leading edge).

    Equations::

        m      = m_empty + m_batt + m_payload + m_spar (+ m_skin)
                 (+ m_tail_spar)                                         total_mass_definition
        m x_cg = m_empty x_empty + m_batt x_batt + m_payload x_payload
                 + m_spar x_spar (+ m_skin x_spar)
                 (+ m_tail_spar x_tail_spar)                             cg_moment_balance
        x_empty = x_TE,root - d_empty                                    (empty CG d_empty ahead
                                                                          of the root trailing edge)
        m     <= MTOW                                                    mtow_limit
        m_skin = k_skin S  (only when skin_areal_mass_kg_per_m2 > 0)

    Inputs: ``battery_mass`` [kg], ``spar_mass`` [kg] (both halves), ``spar_cg_x`` [m],
    ``wing_root_trailing_edge_x`` [m] (root leading-edge x + root chord), and ``wing_area`` [m^2]
    when the skin model is on; with ``tail_spar``, ``tail_spar_mass`` [kg] (both halves) and
    ``tail_spar_cg_x`` [m] of the tail's tube spar. Outputs: ``total_mass`` [kg], ``cg_x`` [m];
    Expression ``weight`` [N] = g m. Params (mutable): masses and positions from the config.
    Assumptions: the skin/rib mass acts at the spar CG; lateral CG on the symmetry plane.
    """
    if not isinstance(config, MassConfig):
        raise TypeError(f"expected a MassConfig, got {type(config).__name__}")
    block.empty_mass = pyo.Param(initialize=config.empty_mass_kg, units=u.kg, mutable=True)
    block.payload_mass = pyo.Param(initialize=config.payload_mass_kg, units=u.kg, mutable=True)
    block.mtow = pyo.Param(initialize=config.mtow_kg, units=u.kg, mutable=True)
    block.empty_cg_ahead_of_trailing_edge = pyo.Param(
        initialize=config.empty_cg_ahead_of_wing_trailing_edge_m, units=u.m, mutable=True)
    block.battery_cg_x = pyo.Param(initialize=config.battery_cg_x_m, units=u.m, mutable=True)
    block.payload_cg_x = pyo.Param(initialize=config.payload_cg_x_m, units=u.m, mutable=True)
    block.gravity = pyo.Param(initialize=9.80665, units=u.m / u.s**2, doc="standard gravity")

    block.battery_mass = pyo.Var(within=pyo.PositiveReals, initialize=1.0, units=u.kg,
                                 doc="input: battery pack mass")
    block.spar_mass = pyo.Var(within=pyo.NonNegativeReals, initialize=0.1, units=u.kg,
                              doc="input: spar mass of both wing halves")
    block.spar_cg_x = pyo.Var(initialize=0.1, units=u.m, doc="input: spar CG x")
    block.wing_root_trailing_edge_x = pyo.Var(initialize=0.3, units=u.m,
                                              doc="input: x of the wing root trailing edge")
    block.total_mass = pyo.Var(within=pyo.PositiveReals, initialize=config.mtow_kg, units=u.kg,
                               doc="output: total mass")
    block.cg_x = pyo.Var(initialize=0.1, units=u.m, doc="output: CG x")

    distributed = [(block.spar_mass, block.spar_cg_x)]
    if config.skin_areal_mass_kg_per_m2 > 0.0:
        block.skin_areal_mass = pyo.Param(initialize=config.skin_areal_mass_kg_per_m2,
                                          units=u.kg / u.m**2, mutable=True)
        block.wing_area = pyo.Var(within=pyo.PositiveReals, initialize=0.5, units=u.m**2,
                                  doc="input: wing planform area")
        block.skin_mass = pyo.Expression(expr=block.skin_areal_mass * block.wing_area)
        distributed.append((block.skin_mass, block.spar_cg_x))
    if tail_spar:
        block.tail_spar_mass = pyo.Var(within=pyo.NonNegativeReals, initialize=0.01, units=u.kg,
                                       doc="input: spar mass of both tail halves")
        block.tail_spar_cg_x = pyo.Var(initialize=0.8, units=u.m, doc="input: tail spar CG x")
        distributed.append((block.tail_spar_mass, block.tail_spar_cg_x))

    block.empty_cg_x = pyo.Expression(
        expr=block.wing_root_trailing_edge_x - block.empty_cg_ahead_of_trailing_edge)
    components = [
        (block.empty_mass, block.empty_cg_x),
        (block.battery_mass, block.battery_cg_x),
        (block.payload_mass, block.payload_cg_x),
        *distributed,
    ]

    block.component_mass_sum = pyo.Expression(expr=sum(m for m, _ in components))
    block.component_moment_sum = pyo.Expression(expr=sum(m * x for m, x in components))
    block.total_mass_definition = pyo.Constraint(
        expr=block.total_mass == block.component_mass_sum,
        doc="total mass = sum of component masses")
    block.cg_moment_balance = pyo.Constraint(
        expr=block.total_mass * block.cg_x == block.component_moment_sum,
        doc="total mass x CG = sum of component first moments")
    block.mtow_limit = pyo.Constraint(expr=block.total_mass <= block.mtow,
                                      doc="total mass <= maximum take-off mass")
    block.weight = pyo.Expression(expr=block.gravity * block.total_mass)


def initialize_mass_balance(block: pyo.Block) -> None:
    """Total mass and CG from the input values (explicit sums); scaling from the MTOW."""
    total = pyo.value(block.component_mass_sum)
    block.total_mass.set_value(total)
    block.cg_x.set_value(pyo.value(block.component_moment_sum) / total)
    if not hasattr(block, "scaling_factor"):
        block.scaling_factor = pyo.Suffix(direction=pyo.Suffix.EXPORT)
    mtow = pyo.value(block.mtow)
    length = max(abs(pyo.value(block.wing_root_trailing_edge_x)), 0.1)
    for component, scale in (
        (block.total_mass, 1.0 / mtow), (block.total_mass_definition, 1.0 / mtow),
        (block.mtow_limit, 1.0 / mtow), (block.battery_mass, 1.0 / mtow),
        (block.spar_mass, 10.0 / mtow), (block.cg_x, 1.0 / length), (block.spar_cg_x, 1.0 / length),
        (block.wing_root_trailing_edge_x, 1.0 / length),
        (block.cg_moment_balance, 1.0 / (mtow * length)),
    ):
        block.scaling_factor[component] = scale
    if hasattr(block, "tail_spar_mass"):
        block.scaling_factor[block.tail_spar_mass] = 100.0 / mtow
        block.scaling_factor[block.tail_spar_cg_x] = 1.0 / max(abs(pyo.value(block.tail_spar_cg_x)), 0.1)
