"""Minimum-time climb to 100 m of a user-defined electric propeller UAV.

Run: ``python examples/propeller_climb.py``.

The aircraft model is written here, outside the package, against the performance protocol of
:mod:`uav_pyomo.dae.performance`: a ``build(block, flight)`` declaring ``lift``, ``drag``,
``thrust`` and ``battery_power`` on the aircraft points, the scalar ``mass``, the optional
``lift_coefficient``, ``lift_coefficient_max``, ``reference_area`` and
``battery_energy_capacity`` (which switch on the CL, stall-margin and state-of-charge limits), and
its numpy twin ``numpy_forces`` for the initial guess and ``resimulate``.

Model::

    CL = CL0 + CL_alpha alpha,   CD = CD0 + k CL^2,   L = q S CL,   D = q S CD
    P_shaft = throttle P_max
    T = eta(V) P_shaft / V,   eta(V) = eta_max tanh(V / V_eta)
    P_battery = P_shaft / eta_motor

The propeller efficiency rises smoothly from 0 at rest to ``eta_max`` in fast flight, and
T = eta_max P_shaft tanh(V / V_eta) / V tends to the finite static thrust eta_max P_shaft / V_eta
as V -> 0 (smooth everywhere, no singularity at low speed).
"""

import math
from dataclasses import dataclass

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.dae import ClimbRequirement, PhaseConfig, TranscriptionConfig, build_climb_problem, resimulate
from uav_pyomo.dae.performance import Forces
from uav_pyomo.solver import assert_kkt

u = pyo.units


@dataclass(frozen=True)
class PropellerUAV:
    """A 3 kg electric UAV: parabolic drag polar, fixed-pitch propeller, brushless motor.

    Attributes
    ----------
    mass_kg : float
        3.0 kg: a 1.8 m span electric trainer or survey aircraft (airframe 1.6, battery 0.55,
        motor, ESC and propeller 0.35, payload 0.5).
    reference_area_m2 : float
        0.45 m^2: 1.8 m span x 0.25 m chord (aspect ratio 7.2, wing loading 65 N/m^2).
    zero_alpha_lift_coefficient : float
        CL0 = 0.25: a cambered low-Reynolds airfoil (zero-lift angle about -3 deg).
    lift_curve_slope_per_rad : float
        CL_alpha = 2 pi AR / (AR + 2) = 4.92 /rad (lifting-line estimate for AR 7.2).
    zero_lift_drag_coefficient : float
        CD0 = 0.035: wing profile drag about 0.012 plus fuselage, tail, exposed motor and gear.
    induced_drag_factor : float
        k = 1 / (pi e AR) = 0.0553 with Oswald factor e = 0.8 (straight wing with fuselage).
    max_lift_coefficient : float
        CL_max = 1.3: a cambered airfoil's 1.4 less a 3-D loss at Re about 3e5 (stall at 9 m/s).
    max_shaft_power_W : float
        P_max = 300 W: 100 W/kg, a brisk climber (trainers have 70-150 W/kg).
    peak_propeller_efficiency : float
        eta_max = 0.8: a good 10-12 inch fixed-pitch propeller near its design advance ratio.
    efficiency_speed_m_s : float
        V_eta = 13.6 m/s: sets the static thrust eta_max P_max / V_eta = 17.6 N to what momentum
        theory gives a 10-inch (0.254 m) propeller at 300 W with a figure of merit of 0.7,
        (2 rho A (0.7 P_max)^2)^(1/3) = 17.6 N at sea level; then eta = 0.64 at 15 m/s, 0.76 at
        25 m/s.
    motor_efficiency : float
        eta_motor = 0.85: a brushless outrunner and its ESC near their design current.
    battery_energy_J : float
        A 4S 5 Ah lithium-polymer pack (14.8 V, 0.55 kg at 135 Wh/kg): 74 Wh = 266 kJ.
    """

    mass_kg: float = 3.0
    reference_area_m2: float = 0.45
    zero_alpha_lift_coefficient: float = 0.25
    lift_curve_slope_per_rad: float = 2.0 * math.pi * 7.2 / 9.2
    zero_lift_drag_coefficient: float = 0.035
    induced_drag_factor: float = 1.0 / (math.pi * 0.8 * 7.2)
    max_lift_coefficient: float = 1.3
    max_shaft_power_W: float = 300.0
    peak_propeller_efficiency: float = 0.8
    efficiency_speed_m_s: float = 13.6
    motor_efficiency: float = 0.85
    battery_energy_J: float = 14.8 * 5.0 * 3600.0

    def aerodynamics(self, alpha, dynamic_pressure_area):
        """(CL, lift, drag) from the angle of attack ``alpha`` (radians, as a float, an array or a
        dimensionless Pyomo expression) and q S (N); numpy and Pyomo alike."""
        lift_coefficient = self.zero_alpha_lift_coefficient + self.lift_curve_slope_per_rad * alpha
        drag_coefficient = self.zero_lift_drag_coefficient + self.induced_drag_factor * lift_coefficient**2
        return (lift_coefficient, dynamic_pressure_area * lift_coefficient,
                dynamic_pressure_area * drag_coefficient)

    def propulsion(self, throttle, airspeed, max_shaft_power, efficiency_speed, tanh):
        """(thrust, battery power): T = eta_max tanh(V / V_eta) P_shaft / V, P_shaft / eta_motor,
        with P_shaft = throttle P_max; floats and ``np.tanh``, or Pyomo components with units and
        ``pyo.tanh``."""
        shaft_power = throttle * max_shaft_power
        efficiency = self.peak_propeller_efficiency * tanh(airspeed / efficiency_speed)
        return efficiency * shaft_power / airspeed, shaft_power / self.motor_efficiency

    def build(self, block: pyo.Block, flight) -> None:
        """Declare the protocol's outputs on ``block`` for the points ``flight.nodes``."""
        nodes, speed = flight.nodes, flight.airspeed
        block.mass = pyo.Param(initialize=self.mass_kg, units=u.kg, doc="Flight mass")
        block.reference_area = pyo.Param(initialize=self.reference_area_m2, units=u.m**2, doc="Wing area")
        block.lift_coefficient_max = pyo.Param(initialize=self.max_lift_coefficient, units=u.dimensionless)
        block.battery_energy_capacity = pyo.Param(initialize=self.battery_energy_J, units=u.J)
        block.max_shaft_power = pyo.Param(initialize=self.max_shaft_power_W, units=u.W)
        block.efficiency_speed = pyo.Param(initialize=self.efficiency_speed_m_s, units=u.m / u.s)

        def aero(b, n, which):
            q_area = 0.5 * flight.density[n] * speed[n] ** 2 * b.reference_area
            return self.aerodynamics(flight.angle_of_attack[n] / u.rad, q_area)[which]

        def propulsion(b, n, which):
            return self.propulsion(flight.throttle[n], speed[n], b.max_shaft_power, b.efficiency_speed,
                                   pyo.tanh)[which]

        for which, name in enumerate(("lift_coefficient", "lift", "drag")):
            block.add_component(name, pyo.Expression(nodes, rule=lambda b, n, i=which: aero(b, n, i)))
        for which, name in enumerate(("thrust", "battery_power")):
            block.add_component(name, pyo.Expression(nodes, rule=lambda b, n, i=which: propulsion(b, n, i)))

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, *, battery_energy_used_J=0.0,
                     controls=None) -> Forces:
        """The numpy twin of :meth:`build` (the protocol's arguments; this aircraft has no extra
        controls and its performance does not depend on the battery state)."""
        density = isa_troposphere(altitude_m).density_kg_m3
        _, lift, drag = self.aerodynamics(alpha_rad, 0.5 * density * airspeed_m_s**2 * self.reference_area_m2)
        thrust, battery_power = self.propulsion(throttle, airspeed_m_s, self.max_shaft_power_W,
                                                self.efficiency_speed_m_s, np.tanh)
        return Forces(lift, drag, thrust, battery_power, self.mass_kg)


def build_problem(nfe: int = 20):
    """Minimum time from 15 m/s level at sea level to 100 m, arriving level at 15 m/s, on ``nfe``
    elements (three Radau points each), with the default path limits (stall margin 1.2, CL <=
    CL_max, load factor in [-1, 3], state of charge >= 0.2)."""
    requirement = ClimbRequirement(initial_altitude_m=0.0, final_altitude_m=100.0, initial_airspeed_m_s=15.0,
                                   final_airspeed_m_s=15.0, final_flight_path_angle_deg=0.0)
    config = PhaseConfig(transcription=TranscriptionConfig(nfe=nfe, ncp=3))
    return build_climb_problem(PropellerUAV(), requirement, objective="min_time", config=config)


def main(nfe: int = 20):
    """Pose, print, solve, certify and re-simulate the climb; returns (problem, report, simulation)."""
    problem = build_problem(nfe)
    print(problem.summary())
    report = problem.solve()
    print(report.message if not report.optimal else f"time to climb: {report.objective_value:.3f} s")
    assert_kkt(problem.model, report.results)
    climb = problem.trajectory.phases["climb"]
    simulation = resimulate(climb)
    print(simulation.summary)
    print(climb.timeseries()[["time_s", "altitude", "airspeed", "flight_path_angle_deg", "throttle"]]
          .iloc[::nfe // 4].to_string(index=False))
    return problem, report, simulation


if __name__ == "__main__":
    main()
