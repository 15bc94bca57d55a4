"""The optional mass state of a fuel-burning aircraft (dm/dt = -fuel flow).

Aircraft: the baseline polar UAV of ``PolarAircraft`` given an engine whose fuel flow is
T / (g Isp) with Isp = 100 s, a deliberately thirsty engine so that the climb burns several
per cent of the mass (a model for the test, not a real engine). The optimum is checked for
optimal termination, the KKT certificate, the units and physical sense: the mass falls by the
fuel flow integrated by scipy along the optimal controls, and the lightening aircraft climbs
faster than the same aircraft at its take-off mass.
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.dae.dynamics import MASS_STATE, STANDARD_GRAVITY_M_PER_S2, STATE_NAMES
from uav_pyomo.dae.performance import PolarAircraft
from uav_pyomo.dae.phase import Phase, PhaseConfig
from uav_pyomo.dae.simulate import initialize_from_simulation, refine_grid, resimulate
from uav_pyomo.dae.trajectory import build_climb_problem
from uav_pyomo.solver import assert_kkt

SPECIFIC_IMPULSE_S = 100.0
CONFIG = PhaseConfig()  # 30 elements: re-simulation within 0.5 % (TranscriptionConfig)


@dataclass(frozen=True)
class FuelPolarAircraft:
    """A polar aircraft whose engine burns fuel at T / (g Isp) (kg/s); ``mass_kg`` is its
    take-off mass."""

    base: PolarAircraft = field(default_factory=PolarAircraft)
    specific_impulse_s: float = SPECIFIC_IMPULSE_S
    burns_fuel = True

    def build(self, block, flight):
        self.base.build(block, flight)
        block.specific_impulse = pyo.Param(initialize=self.specific_impulse_s, units=pyo.units.s,
                                           doc="Specific impulse of the engine (s)")
        block.standard_gravity = pyo.Param(initialize=STANDARD_GRAVITY_M_PER_S2,
                                           units=pyo.units.m / pyo.units.s**2)
        block.fuel_flow = pyo.Expression(
            flight.nodes, rule=lambda b, n: b.thrust[n] / (b.standard_gravity * b.specific_impulse),
            doc="Fuel flow T / (g Isp) (kg/s)")

    def initialize(self, block):
        self.base.initialize(block)

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, **keywords):
        forces = self.base.numpy_forces(altitude_m, airspeed_m_s, alpha_rad, throttle, **keywords)
        return dataclasses.replace(forces, fuel_flow_kg_s=forces.thrust_N / (
            STANDARD_GRAVITY_M_PER_S2 * self.specific_impulse_s))


def _solved(aircraft, solve_and_certify):
    """The minimum-time climb of ``aircraft`` on the tests' grid, optimal and certified."""
    problem = build_climb_problem(aircraft, objective="min_time", config=CONFIG)
    return problem, solve_and_certify(problem).report


@pytest.fixture(scope="module")
def fuel_climb(solve_and_certify):
    return _solved(FuelPolarAircraft(), solve_and_certify)


def test_fuel_burning_climb_is_certified_and_unit_consistent(fuel_climb):
    problem, _ = fuel_climb
    assert_units_consistent(problem.model)
    climb = problem.trajectory.phases["climb"]
    assert climb.state_names == STATE_NAMES + (MASS_STATE,)
    assert climb.initial(MASS_STATE).fixed
    assert climb.initial(MASS_STATE).value == PolarAircraft().mass_kg


def test_mass_falls_by_the_integrated_fuel_flow(fuel_climb):
    """Re-integrated with scipy along the optimal controls, the mass (the integral of the fuel
    flow) and every other state agree with the collocation to 0.5 % of their range; the climb
    burns a few per cent of the take-off mass."""
    problem, _ = fuel_climb
    climb = problem.trajectory.phases["climb"]
    result = resimulate(climb)
    assert (result.summary["relative_difference"].dropna() < 5e-3).all(), result.summary
    mass = climb.values(MASS_STATE)
    assert np.all(np.diff(mass) < 0.0)
    burnt = mass[0] - mass[-1]
    simulated_burnt = mass[0] - result.timeseries[f"{MASS_STATE}_simulated"].iloc[-1]
    assert burnt == pytest.approx(simulated_burnt, rel=5e-3)
    assert 0.01 * mass[0] < burnt < 0.2 * mass[0]


def test_lightening_aircraft_climbs_faster_than_at_take_off_mass(fuel_climb, solve_and_certify):
    _, fuel_report = fuel_climb
    constant_problem, constant_report = _solved(PolarAircraft(), solve_and_certify)
    assert constant_problem.trajectory.phases["climb"].state_names == STATE_NAMES
    assert constant_problem.model.climb.component(MASS_STATE) is None
    assert fuel_report.objective_value < constant_report.objective_value


def test_fuel_flow_without_the_declaration_is_rejected():
    @dataclass(frozen=True)
    class Undeclared(FuelPolarAircraft):
        burns_fuel = False

    model = pyo.ConcreteModel()
    model.phase = pyo.Block()
    with pytest.raises(ValueError, match="does not declare burns_fuel"):
        Phase(model.phase, Undeclared(), CONFIG)


def test_refinement_carries_the_mass_state(fuel_climb):
    """refine_grid re-poses the climb on twice the elements from the coarse optimum (mass
    included): certified, and the time to climb changes by less than 0.1 %."""
    problem, _ = fuel_climb
    refinement = refine_grid(problem)
    assert refinement.fine_report.optimal, refinement.fine_report.message
    assert_kkt(refinement.fine_problem.model, refinement.fine_report.results)
    assert refinement.relative_change < 1e-3


def test_simulated_guess_burns_the_fuel_of_its_controls():
    """initialize_from_simulation integrates the mass too: at full throttle and constant alpha the
    mass falls by the fuel flow the thrust implies, to the integrator's accuracy."""
    aircraft = FuelPolarAircraft()
    problem = build_climb_problem(aircraft, objective="min_time", config=CONFIG)
    climb = problem.trajectory.phases["climb"]
    initialize_from_simulation(climb, {}, 10.0, {"angle_of_attack": 0.05, "throttle": 1.0})
    table = climb.timeseries()
    forces = aircraft.numpy_forces(table["altitude"].to_numpy(), table["airspeed"].to_numpy(), 0.05, 1.0)
    burnt = np.trapezoid(forces.fuel_flow_kg_s, table["time_s"].to_numpy())
    mass = climb.values(MASS_STATE)
    assert mass[0] == aircraft.base.mass_kg
    assert mass[0] - mass[-1] == pytest.approx(burnt, rel=1e-3)
