"""Drag-polar aerodynamics: a linear lift curve and a parabolic drag polar.

Equations::

    CL = CL0 + CL_alpha alpha
    CD = CD0 + k CL^2
    q  = rho V^2 / 2
    L  = q S_ref CL,   D = q S_ref CD

Inputs: angle of attack alpha[c] (rad), airspeed V[c] (m/s), density rho[c] (kg/m^3).
Outputs (named Expressions): dynamic_pressure, lift_coefficient, drag_coefficient, lift, drag.
Parameters (mutable, every one settable after build): CL0, CL_alpha (1/rad), CD0, k, S_ref (m^2),
CL_max. Assumptions: attached flow (the model holds below CL_max, which a trajectory imposes as a
path constraint), no compressibility, no Reynolds-number dependence.

The default numbers describe the project's baseline 4 kg UAV wing (span 2.0 m, chord 0.25 m, the
rectangular wing (a) of the OpenAeroStruct reference cases, aspect ratio 8):
CL_alpha = 2 pi AR / (AR + 2) = 5.03 /rad (high-aspect-ratio lifting-line estimate);
k = 1 / (pi e AR) with Oswald factor e = 0.8 (typical straight wing with fuselage, Raymer 12.6);
CD0 = 0.03 (wing profile drag about 0.01 plus fuselage, tail and gear of a small UAV);
CL0 = 0.2 (cambered low-Reynolds airfoil, about -2 deg zero-lift angle); CL_max = 1.2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pyomo.environ as pyo

from uav_pyomo.blocks.block_tools import check_domains, declare_input, number, require_in_range

u = pyo.units

_BASELINE_ASPECT_RATIO = 2.0**2 / 0.5


@dataclass(frozen=True)
class PolarConfig:
    """Drag-polar coefficients.

    Attributes
    ----------
    zero_alpha_lift_coefficient : float
        CL0, lift coefficient at zero angle of attack, in [-1, 1].
    lift_curve_slope_per_rad : float
        CL_alpha (1/rad), in (0, 2 pi] (thin-airfoil limit).
    zero_lift_drag_coefficient : float
        CD0, in (0, 0.5).
    induced_drag_factor : float
        k = 1 / (pi e AR), in (0, 1).
    reference_area_m2 : float
        S_ref (m^2), in (0, 100).
    max_lift_coefficient : float
        CL_max, in (0, 3].
    """

    zero_alpha_lift_coefficient: float = number("-", "CL0", default=0.2, ge=-1.0, le=1.0)
    lift_curve_slope_per_rad: float = number(
        "1/rad", "CL_alpha", default=2 * math.pi * _BASELINE_ASPECT_RATIO / (_BASELINE_ASPECT_RATIO + 2),
        gt=0.0, le=2 * math.pi)
    zero_lift_drag_coefficient: float = number("-", "CD0", default=0.03, gt=0.0, lt=0.5)
    induced_drag_factor: float = number("-", "k = 1 / (pi e AR)", default=1.0 / (math.pi * 0.8 * _BASELINE_ASPECT_RATIO),
                                        gt=0.0, lt=1.0)
    reference_area_m2: float = number("m^2", "S_ref", default=0.5, gt=0.0, lt=100.0)
    max_lift_coefficient: float = number("-", "CL_max", default=1.2, gt=0.0, le=3.0)

    def __post_init__(self):
        check_domains(self)
        require_in_range("max_lift_coefficient - zero_alpha_lift_coefficient",
                         self.max_lift_coefficient - self.zero_alpha_lift_coefficient, 0.0,
                         low_open=True)

    def lift_coefficient(self, alpha_rad):
        """CL (numpy twin)."""
        return self.zero_alpha_lift_coefficient + self.lift_curve_slope_per_rad * alpha_rad

    def drag_coefficient(self, lift_coefficient):
        """CD (numpy twin)."""
        return self.zero_lift_drag_coefficient + self.induced_drag_factor * lift_coefficient**2

    def max_lift_to_drag(self) -> float:
        """(L/D)_max = 1 / (2 sqrt(CD0 k)), reached at CL = sqrt(CD0 / k)."""
        return 0.5 / math.sqrt(self.zero_lift_drag_coefficient * self.induced_drag_factor)


def build_polar(block: pyo.Block, conditions: pyo.Set, config: PolarConfig, *,
                angle_of_attack=None, airspeed=None, density=None) -> None:
    """Populate ``block`` with drag-polar lift and drag at each flight condition.

    Inputs given as None are declared as Vars of the block (to be fixed by the user); otherwise the
    given indexed components (with units rad, m/s, kg/m^3) are used. See the module docstring for
    the equations.
    """
    declare_input(block, "angle_of_attack", conditions, angle_of_attack, u.rad,
                  "Angle of attack of the wing reference line (rad)")
    declare_input(block, "airspeed", conditions, airspeed, u.m / u.s, "True airspeed (m/s)",
                  initialize=15.0, bounds=(0.0, None))
    declare_input(block, "density", conditions, density, u.kg / u.m**3, "Air density (kg/m^3)",
                  initialize=1.225, bounds=(0.0, None))
    block.zero_alpha_lift_coefficient = pyo.Param(
        initialize=config.zero_alpha_lift_coefficient, mutable=True, units=u.dimensionless)
    block.lift_curve_slope = pyo.Param(initialize=config.lift_curve_slope_per_rad, mutable=True,
                                       units=1 / u.rad)
    block.zero_lift_drag_coefficient = pyo.Param(
        initialize=config.zero_lift_drag_coefficient, mutable=True, units=u.dimensionless)
    block.induced_drag_factor = pyo.Param(initialize=config.induced_drag_factor, mutable=True,
                                          units=u.dimensionless)
    block.reference_area = pyo.Param(initialize=config.reference_area_m2, mutable=True, units=u.m**2)
    block.lift_coefficient_max = pyo.Param(initialize=config.max_lift_coefficient, mutable=True,
                                           units=u.dimensionless)

    block.dynamic_pressure = pyo.Expression(
        conditions, rule=lambda b, c: 0.5 * b.density[c] * b.airspeed[c] ** 2,
        doc="Dynamic pressure (Pa)")
    block.lift_coefficient = pyo.Expression(
        conditions,
        rule=lambda b, c: b.zero_alpha_lift_coefficient + b.lift_curve_slope * b.angle_of_attack[c],
        doc="Lift coefficient CL0 + CL_alpha alpha")
    block.drag_coefficient = pyo.Expression(
        conditions,
        rule=lambda b, c: b.zero_lift_drag_coefficient + b.induced_drag_factor * b.lift_coefficient[c] ** 2,
        doc="Drag coefficient CD0 + k CL^2")
    block.lift = pyo.Expression(
        conditions, rule=lambda b, c: b.dynamic_pressure[c] * b.reference_area * b.lift_coefficient[c],
        doc="Lift, normal to the airspeed (N)")
    block.drag = pyo.Expression(
        conditions, rule=lambda b, c: b.dynamic_pressure[c] * b.reference_area * b.drag_coefficient[c],
        doc="Drag, opposite to the airspeed (N)")
