"""Bryson's F-4 minimum time to climb, flown by a user-defined aircraft model.

Run: ``python examples/f4_min_time_to_climb.py [nfe]`` (default 20 elements).

The classic problem of A. E. Bryson Jr., M. N. Desai and W. C. Hoffman, "Energy-state
approximation in performance optimization of supersonic aircraft", J. Aircraft 6(6), 1969 (also
Bryson, "Dynamic Optimization", 1999): an F-4 at full thrust from level flight at sea level,
Mach 0.38, to level flight at 20 km, Mach 1, in minimum time; published optimum about 321-324 s.
The aircraft's data (``data/f4_min_time_to_climb.toml``, every table with its source) enter the
NLP as natural cubic splines (:mod:`uav_pyomo.blocks.interpolation`) of CL_alpha(M), CD0(M),
eta(M) and of the thrust T(M, h); the blank entries of the published thrust table (far from the
path: supersonic near the ground, low Mach high up) are filled by linear extrapolation along Mach
from the two nearest published values at that altitude. The atmosphere is the 1976 US standard
and the mass a state burning thrust / (g Isp). Path limits other than the ground are set wide
enough not to act.

Optimum (measured on this 2-core machine with IPOPT_OPTIONS below; solve = conversion, derivatives
and IPOPT), every state re-simulated by scipy within 0.5 % of its range (nfe = 40: 0.05 %):

=====  ============  ==========  =========  =====================
nfe    time (s)      iterations  solve (s)  fuel burnt (kg)
=====  ============  ==========  =========  =====================
20     321.929       97          5.4        2104.8
40     321.974       61          7.8        2103.6
=====  ============  ==========  =========  =====================

(30 and 50 elements: 321.971 s in 80 iterations, 321.966 s in 65.)

The path has the shape known for this problem: an acceleration along the ground (h >= 0 active
over the first seconds), a
subsonic climb to 9.5 km, a dive to 7.9 km through the transonic drag rise, an accelerating climb
to Mach 1.7 at 9.6 km and a zoom climb to 20 km.
"""

import sys
import tomllib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.blocks.atmosphere import AtmosphereConfig, us_standard_atmosphere
from uav_pyomo.blocks.interpolation import CubicTable1D, CubicTable2D, build_table, initialize_table
from uav_pyomo.config import default_data_dir
from uav_pyomo.dae import (ClimbRequirement, PathLimits, PhaseConfig, TranscriptionConfig,
                           build_climb_problem, resimulate)
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2 as G
from uav_pyomo.dae.performance import Forces
from uav_pyomo.solver import assert_kkt

FOOT_M, POUND_KG, POUND_FORCE_N = 0.3048, 0.45359237, 0.45359237 * G  # exact definitions
ATMOSPHERE = AtmosphereConfig(model="us1976")
u = pyo.units
AERO_TABLES = {"lift_curve_slope_per_rad": 1 / u.rad, "zero_lift_drag_coefficient": u.dimensionless,
               "induced_drag_factor": u.dimensionless}
# Measured from the straight-line guess at nfe = 20 / 40: the trajectory layer's adaptive barrier
# takes 50 / 231 iterations (the latter through restoration); a monotone one from mu = 0.01, 97 / 61.
IPOPT_OPTIONS = {"mu_strategy": "monotone", "mu_init": 0.01}


def fill_blanks_along_mach(mach: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``table[i, j]`` at ``mach[i]`` with each NaN replaced by the straight line through the two
    nearest published values of column j (below the first one or above the last one)."""
    filled = table.copy()
    for column in filled.T:
        known = np.flatnonzero(~np.isnan(column))
        for (a, b), blanks in (((known[0], known[1]), np.arange(known[0])),
                               ((known[-2], known[-1]), np.arange(known[-1] + 1, mach.size))):
            slope = (column[b] - column[a]) / (mach[b] - mach[a])
            column[blanks] = column[a] + slope * (mach[blanks] - mach[a])
    return filled


@dataclass(frozen=True)
class F4Aircraft:
    """The F-4 of the data file as a trajectory aircraft model (protocol of uav_pyomo.dae.performance):
    CL = CL_a alpha, CD = CD0 + eta CL_a alpha^2 (tables of Mach), thrust = throttle T_max(M, h)
    along the body axis, fuel flow T / (g Isp); no battery."""

    data: dict = field(default_factory=lambda: tomllib.loads(
        (default_data_dir() / "f4_min_time_to_climb.toml").read_text()))
    burns_fuel = True

    @cached_property
    def tables(self) -> dict:
        """The aerodynamic tables (keys of AERO_TABLES) and ``max_thrust`` (N; Mach, altitude m)."""
        aero, thrust = self.data["aerodynamics"], self.data["thrust"]
        mach = np.array(thrust["mach"])
        newtons = fill_blanks_along_mach(mach, np.array(thrust["thrust_klbf"]) * 1e3 * POUND_FORCE_N)
        altitude_m = tuple(np.array(thrust["altitude_kft"]) * 1e3 * FOOT_M)
        return {**{name: CubicTable1D(tuple(aero["mach"]), tuple(aero[name])) for name in AERO_TABLES},
                "max_thrust": CubicTable2D(tuple(mach), altitude_m, newtons)}

    @property
    def mass_kg(self) -> float:
        """Take-off mass (kg)."""
        return self.data["aircraft"]["weight_lb"] * POUND_KG

    @property
    def wing_area_m2(self) -> float:
        """Wing reference area (m^2)."""
        return self.data["aircraft"]["wing_area_ft2"] * FOOT_M**2

    @property
    def exhaust_speed_m_s(self) -> float:
        """g Isp (m/s): fuel flow = thrust / (g Isp)."""
        return G * self.data["aircraft"]["specific_impulse_s"]

    def build(self, block, flight):
        """Populate ``block`` with the outputs of the performance protocol and ``fuel_flow``."""
        nodes, alpha = flight.nodes, flight.angle_of_attack
        block.mass = pyo.Param(initialize=self.mass_kg, units=u.kg, doc="Take-off mass (kg)")
        block.wing_area = pyo.Param(initialize=self.wing_area_m2, units=u.m**2, doc="Wing area (m^2)")
        block.exhaust_speed = pyo.Param(initialize=self.exhaust_speed_m_s, units=u.m / u.s, doc="g Isp (m/s)")
        block.mach = pyo.Var(nodes, units=u.dimensionless, initialize=0.5, doc="Mach number")
        block.mach_of_state = pyo.Expression(
            nodes, rule=lambda b, n: flight.airspeed[n] / flight.speed_of_sound[n],
            doc="V / a (the value initialize gives the Mach number)")
        block.mach_definition = pyo.Constraint(
            nodes, rule=lambda b, n: b.mach[n] * flight.speed_of_sound[n] == flight.airspeed[n],
            doc="M a = V")
        for name, units in AERO_TABLES.items():
            block.add_component(name, pyo.Block())
            build_table(block.component(name), nodes, self.tables[name], units, u.dimensionless,
                        arguments=block.mach, doc=name)
        block.max_thrust = pyo.Block()
        build_table(block.max_thrust, nodes, self.tables["max_thrust"], u.N, (u.dimensionless, u.m),
                    arguments=(block.mach, flight.altitude), doc="maximum thrust T(M, h)")
        slope, cd0, eta = (block.component(name).value for name in AERO_TABLES)
        block.dynamic_pressure_area = pyo.Expression(
            nodes, rule=lambda b, n: 0.5 * flight.density[n] * flight.airspeed[n] ** 2 * b.wing_area,
            doc="q S (N)")
        block.lift = pyo.Expression(nodes, rule=lambda b, n: b.dynamic_pressure_area[n] * slope[n] * alpha[n],
                                    doc="L = q S CL_a alpha")
        block.drag = pyo.Expression(nodes, rule=lambda b, n: b.dynamic_pressure_area[n] * (
            cd0[n] + eta[n] * slope[n] * alpha[n] ** 2 / u.rad), doc="D = q S (CD0 + eta CL_a alpha^2)")
        block.thrust = pyo.Expression(nodes, rule=lambda b, n: flight.throttle[n] * b.max_thrust.value[n],
                                      doc="T = throttle T_max(M, h)")
        block.fuel_flow = pyo.Expression(nodes, rule=lambda b, n: b.thrust[n] / b.exhaust_speed,
                                         doc="T / (g Isp) (kg/s)")
        block.battery_power = pyo.Expression(nodes, rule=lambda b, n: 0.0 * u.W, doc="no battery")

    def initialize(self, block):
        """Mach numbers and table arguments from the phase's current guess."""
        for n, mach in block.mach.items():
            mach.set_value(pyo.value(block.mach_of_state[n]))
        for name in self.tables:
            initialize_table(block.component(name))

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, **_) -> Forces:
        """The numpy twin of :meth:`build` (battery state and extra controls: none, ignored)."""
        air = us_standard_atmosphere(altitude_m, ATMOSPHERE.layer_blend_m)
        mach = airspeed_m_s / air.speed_of_sound_m_s
        slope, cd0, eta = (self.tables[name].evaluate(mach) for name in AERO_TABLES)
        pressure_area = 0.5 * air.density_kg_m3 * airspeed_m_s**2 * self.wing_area_m2
        thrust = throttle * self.tables["max_thrust"].evaluate(mach, altitude_m)
        return Forces(pressure_area * slope * alpha_rad, pressure_area * (cd0 + eta * slope * alpha_rad**2),
                      thrust, np.zeros_like(thrust), self.mass_kg, thrust / self.exhaust_speed_m_s)


def build_problem(nfe: int = 20):
    """Bryson's climb on ``nfe`` elements of 3 Radau points, with its initial guess and scaling."""
    aircraft = F4Aircraft()
    mission = aircraft.data["mission"]
    h0, hf = mission["initial_altitude_m"], mission["final_altitude_m"]
    sound = us_standard_atmosphere(np.array([h0, hf]), ATMOSPHERE.layer_blend_m).speed_of_sound_m_s
    v0, vf = mission["initial_mach"] * float(sound[0]), mission["final_mach"] * float(sound[1])
    requirement = ClimbRequirement(initial_altitude_m=h0, final_altitude_m=hf, initial_airspeed_m_s=v0,
                                   final_airspeed_m_s=vf, initial_flight_path_angle_deg=0.0,
                                   final_flight_path_angle_deg=0.0)
    # the ground (active at the start); the others wide enough not to act (Mach 2 in the stratosphere)
    limits = PathLimits(altitude_min_m=0.0, altitude_max_m=22000.0, airspeed_min_m_s=50.0,
                        airspeed_max_m_s=600.0,
                        flight_path_angle_min_deg=-80.0, flight_path_angle_max_deg=80.0,
                        angle_of_attack_min_deg=-20.0, angle_of_attack_max_deg=20.0,
                        load_factor_min=-10.0, load_factor_max=10.0)
    config = PhaseConfig(transcription=TranscriptionConfig(nfe=nfe), limits=limits, duration_min_s=50.0,
                         duration_max_s=1000.0, throttle_fixed=1.0, atmosphere=ATMOSPHERE)
    problem = build_climb_problem(aircraft, requirement, "min_time", config)
    climb = problem.trajectory.phases["climb"]
    # straight lines between the ends over 320 s, 10 % of the mass burnt
    start = {"distance": 0.0, "altitude": h0, "airspeed": v0, "mass": aircraft.mass_kg}
    end = {"distance": 100e3, "altitude": hf, "airspeed": vf, "mass": 0.9 * aircraft.mass_kg}
    climb.guess_linear(start, end, 320.0, {"angle_of_attack": 0.02})
    climb.initialize_aircraft()
    # No battery: its energy state stays 0, pinned by the collocation equations; its lower bound
    # 0, active at every node as well, makes the problem degenerate (at nfe = 30 IPOPT then fails).
    for energy in climb.state("battery_energy_used").values():
        energy.setlb(None)
    # The table blocks bring scaling factors, so IPOPT scales by the user's: the phase's states
    # and equations need theirs (unscaled, the O(1e5) ODE rows stop at "acceptable").
    climb.set_scaling(equations=True)
    return problem


def main(nfe: int = 20, tee: bool = False):
    """Solve and certify the climb on ``nfe`` elements; print the optimum and the re-simulation.

    Returns
    -------
    (TrajectoryProblem, SolveReport, ResimulationResult)
    """
    problem = build_problem(nfe)
    climb = problem.trajectory.phases["climb"]
    report = problem.solve(IPOPT_OPTIONS, tee=tee)
    solver = report.results.solver
    print(report.message if not report.optimal else f"time to climb: {report.objective_value:.3f} s "
          f"({solver.iterations} iterations, {report.results.timing['total']:.1f} s to convert and solve)")
    assert_kkt(problem.model, report.results)
    simulation = resimulate(climb)
    print(simulation.summary)
    print(climb.timeseries()[["time_s", "altitude", "airspeed", "flight_path_angle_deg", "mass"]].iloc[::6]
          .to_string(index=False))
    return problem, report, simulation


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
