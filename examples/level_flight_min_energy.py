"""Minimum energy for a 1 km level flight of a 7.2 kg wing-only UAV between 25 and 35 m/s.

A published design-and-trajectory study (OpenAeroStruct at every node of a Dymos trajectory),
posed through the scenarios: the full aerostructure (vortex lattice, tube spar, section polars)
at every collocation node of a level leg (objective ``min_energy_level``),
with

- a wing-only aircraft (``tail=False``: pitch trim not modelled) on a 3 m x 0.45 m straight wing,
  its spar 12 mm in radius, the baseline's other masses with an empty mass that makes the
  baseline 7.2 kg (the spar's mass follows its thickness);
- thrust as the control (``propulsion="thrust_control"``: 0 to 30 N, battery power T V / eta with a
  constant overall efficiency of 0.6, an assumption, no battery model);
- no sizing pull-up (``sizing=False``): the spar's stress limit holds at the flown conditions;
- twist (all but the root point, which is an alpha change) and spar wall thickness the only
  design variables;
- the leg: 1 km at the cruise altitude (100 m), airspeed free in [25, 35] m/s, duration free,
  from and to steady flight at one airspeed.

Run ``python examples/level_flight_min_energy.py`` for the stated setting (wing 5 x 21 nodes,
20 elements), ``--coarse`` for the CI setting (wing 3 x 9, 6 elements). It prints the
certified optimum, the re-simulation's agreement and the timings.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import pyomo.environ as pyo

from uav_pyomo.config import load_config
from uav_pyomo.dae.performance import ThrustControlPropulsion
from uav_pyomo.dae.simulate import resimulate
from uav_pyomo.scenarios.airframe import AirframeOptions
from uav_pyomo.scenarios.legs import LevelLeg
from uav_pyomo.scenarios.problems import Scenario, ScenarioOptions
from uav_pyomo.solver import assert_kkt

#: The study's aircraft (configuration overrides on the baseline data).
AIRCRAFT = {"wing.span_m": 3.0, "wing.root_chord_m": 0.45, "wing.taper": 1.0, "wing.sweep_deg": 0.0,
            "wing.thickness_to_chord": 0.12, "wing.spar.radius_cp_m": [0.012, 0.012],
            "mass.mtow_kg": 7.5}
#: The study's mass (kg) of the baseline design.
MASS_KG = 7.2
LEG = LevelLeg(distance_m=1000.0, airspeed_min_m_s=25.0, airspeed_max_m_s=35.0)
THRUST = ThrustControlPropulsion(thrust_min_N=0.0, thrust_max_N=30.0, efficiency=0.6)
STATED = {"wing_mesh": (5, 21), "nfe": 20}
COARSE = {"wing_mesh": (3, 9), "nfe": 6}


def study_config():
    """The baseline data with the study's aircraft; the empty mass set so that the wing-only
    baseline weighs :data:`MASS_KG`."""
    config = load_config().with_overrides(AIRCRAFT)
    probe = Scenario(config, "TP", "min_energy_level", options(**COARSE))
    probe.airframe.initialize_design()
    excess = pyo.value(probe.airframe.block.mass.total_mass) - MASS_KG
    return config.with_overrides({"mass.empty_mass_kg": config.mass.empty_mass_kg - excess})


def options(wing_mesh, nfe) -> ScenarioOptions:
    airframe = AirframeOptions(wing_mesh=wing_mesh, tail=False, sizing=False, propulsion="thrust_control",
                               thrust_control=THRUST, free_design=("wing_twist_cp", "spar_thickness_cp"))
    return ScenarioOptions(nfe=nfe, airframe=airframe, level_leg=LEG)


def main(wing_mesh=STATED["wing_mesh"], nfe=STATED["nfe"]):
    """Build, initialise, solve, certify and re-simulate; returns the solved scenario, IPOPT's
    results, the re-simulation and the timings (s)."""
    began = time.perf_counter()
    scenario = Scenario(study_config(), "DTP", "min_energy_level", options(wing_mesh, nfe))
    scenario.initialize()
    timings = {"build_and_initialization": time.perf_counter() - began}
    results = scenario.solve()
    timings["solve"] = results.solver.wallclock_time
    report = assert_kkt(scenario.model, results)
    simulation = resimulate(scenario.phase, rtol=1e-8)
    timings["total"] = time.perf_counter() - began
    print_result(scenario, results, simulation, timings)
    print(f"certified optimum; KKT certificate: {report.summary()}")
    return scenario, results, simulation, timings


def readout(scenario) -> dict:
    """What a designer looks at: the largest von Mises stress over the allowable and the
    largest sectional cl over cl_max (the stall margin's basis) over every node, the wing's
    lift and weight per node (N), the thrust (N) and battery power (W) per node."""
    af = scenario.airframe.block
    spar, vlm, section = af.aero.spar, af.aero.vlm, af.wing_section
    allowable = pyo.value(spar.allowable_stress)
    stress = max(pyo.value(v) for v in spar.von_mises_stress.values()) / allowable
    cl = vlm.surface["wing"].sectional_cl
    stall = max(pyo.value(cl[c, j]) / pyo.value(section.cl_max[c, j]) for c, j in cl)
    b = scenario.phase.block
    aircraft = b.aircraft
    return {"stress_ratio_max": stress, "cl_over_cl_max_max": stall,
            "lift_N": np.array([pyo.value(aircraft.lift[t]) for t in b.tau]),
            "weight_N": pyo.value(af.flight_weight),
            "thrust_N": np.array([pyo.value(aircraft.thrust[t]) for t in b.tau]),
            "battery_power_W": np.array([pyo.value(aircraft.battery_power[t]) for t in b.tau])}


def print_result(scenario, results, simulation, timings) -> None:
    phase = scenario.phase
    b = phase.block
    af = scenario.airframe.block
    speed = phase.values("airspeed")
    alpha = np.degrees(phase.values("angle_of_attack"))
    seen = readout(scenario)
    thrust = seen["thrust_N"]
    twist = [math.degrees(pyo.value(v)) for v in af.aero.wing.twist_cp.values()]
    thickness = [1e3 * pyo.value(v) for v in af.aero.spar.thickness_cp.values()]
    print(f"energy {scenario.objective_value():.1f} J over {phase.values('distance')[-1]:.0f} m "
          f"in {pyo.value(b.duration):.2f} s; mass {pyo.value(af.flight_mass):.3f} kg "
          f"(spar {pyo.value(af.mass.spar_mass):.3f} kg)")
    print(f"IPOPT: {results.solver.termination_condition}, {results.solver.iterations} iterations, "
          f"solve {timings['solve']:.1f} s, build + initialization {timings['build_and_initialization']:.1f} s, "
          f"total {timings['total']:.1f} s")
    print(f"airspeed {speed.min():.2f} to {speed.max():.2f} m/s, alpha {alpha.min():.2f} to {alpha.max():.2f} deg, "
          f"thrust {thrust.min():.2f} to {thrust.max():.2f} N")
    print("twist control points (tip to root), deg:", np.round(twist, 3))
    print("spar thickness control points (tip to root), mm:", np.round(thickness, 3))
    print(f"largest stress / allowable {seen['stress_ratio_max']:.3f}, largest sectional cl / cl_max "
          f"{seen['cl_over_cl_max_max']:.3f}, lift / weight {seen['lift_N'].min() / seen['weight_N']:.4f} to "
          f"{seen['lift_N'].max() / seen['weight_N']:.4f}")
    print("re-simulation, largest relative state difference:",
          f"{simulation.summary['relative_difference'].fillna(0.0).max():.2e}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coarse", action="store_true", help="the CI setting (wing 3 x 9, 6 elements)")
    main(**(COARSE if parser.parse_args().coarse else STATED))
