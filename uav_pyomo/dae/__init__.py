"""Trajectory layer: normalised-time phases, pyomo.dae collocation, flight dynamics, re-simulation.

Public API::

    PolarAircraft, SimplePropulsion, ElectricPropulsion, FlightConditions,
    AircraftPerformance, PropulsionModel                                      (performance interface)
    TranscriptionConfig, PathLimits, PhaseConfig, Phase, Trajectory           (building blocks)
    TrajectoryProblem, SolveReport, set_objective                              (your own problem)
    ClimbRequirement, RangeRequirement, build_climb_problem, build_range_problem
    resimulate, ControlBoundWarning, state_jacobian, refine_grid, initialize_from_simulation
"""

from uav_pyomo.dae.performance import (AircraftPerformance, ElectricPropulsion, FlightConditions,
                                       PolarAircraft, PropulsionModel, SimplePropulsion)
from uav_pyomo.dae.phase import PathLimits, Phase, PhaseConfig
from uav_pyomo.dae.simulate import (ControlBoundWarning, initialize_from_simulation, refine_grid,
                                    resimulate, state_jacobian)
from uav_pyomo.dae.trajectory import (ClimbRequirement, RangeRequirement, SolveReport, Trajectory,
                                      TrajectoryProblem, build_climb_problem, build_range_problem,
                                      set_objective)
from uav_pyomo.dae.transcription import TranscriptionConfig

__all__ = [
    "AircraftPerformance", "ClimbRequirement", "ControlBoundWarning", "ElectricPropulsion",
    "FlightConditions", "PathLimits", "Phase", "PhaseConfig", "PolarAircraft", "PropulsionModel",
    "RangeRequirement", "SimplePropulsion", "SolveReport", "Trajectory", "TrajectoryProblem",
    "TranscriptionConfig", "build_climb_problem", "build_range_problem",
    "initialize_from_simulation", "refine_grid", "resimulate", "set_objective", "state_jacobian",
]
