"""Minimum-time climb of a drag-polar UAV to 100 m, re-simulated with scipy (run: python examples/polar_climb.py)."""

import math

from uav_pyomo.blocks.polar import PolarConfig
from uav_pyomo.dae import (ClimbRequirement, PhaseConfig, PolarAircraft, TranscriptionConfig,
                           build_climb_problem, resimulate)
from uav_pyomo.solver import assert_kkt

aircraft = PolarAircraft(polar=PolarConfig(zero_lift_drag_coefficient=0.03, max_lift_coefficient=1.2),
                         mass_kg=4.0)
requirement = ClimbRequirement(initial_altitude_m=0.0, final_altitude_m=100.0, initial_airspeed_m_s=15.0,
                               final_airspeed_m_s=15.0, final_flight_path_angle_deg=0.0)
problem = build_climb_problem(aircraft, requirement, objective="min_time",
                              config=PhaseConfig(transcription=TranscriptionConfig(nfe=30, ncp=3)))
print(problem.summary())  # the boundary conditions and every path limit, defaults included
report = problem.solve()
print(report.message if not report.optimal else f"time to climb: {report.objective_value:.3f} s")
assert_kkt(problem.model, report.results)

climb = problem.trajectory.phases["climb"]
simulation = resimulate(climb)
print(simulation.summary)
print(simulation.timeseries[["time_s", "altitude", "airspeed"]].iloc[::10].to_string(index=False))
print("max angle of attack:", round(math.degrees(climb.values("angle_of_attack")[1:].max()), 2), "deg")
