"""Re-simulation interface: extra per-node controls and the original four-argument numpy_forces.

Toy aircraft: the baseline polar aircraft with a drag brake, D = D_polar + q S dCD_brake b, the
brake setting b in [0, 1] a per-node control of the aircraft block (like the full aircraft's
horizontal-tail incidence).
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pyomo.environ as pyo
import pytest

import uav_pyomo  # noqa: F401  (registers the solver)
from uav_pyomo.blocks.atmosphere import isa_troposphere
from uav_pyomo.blocks.block_tools import OutOfDomainError
from uav_pyomo.dae.dynamics import STANDARD_GRAVITY_M_PER_S2, STATE_NAMES
from uav_pyomo.dae.performance import PolarAircraft
from uav_pyomo.dae.phase import PhaseConfig
from uav_pyomo.dae.simulate import exact_tau, integrate_phase, resimulate, state_jacobian, transfer_solution
from uav_pyomo.dae.trajectory import build_climb_problem
from uav_pyomo.dae.transcription import TranscriptionConfig

BRAKE_DRAG_COEFFICIENT = 0.02  # two thirds of the baseline CD0 (0.03) at full brake


@dataclass(frozen=True)
class DragBrakeAircraft:
    """Polar aircraft (sub-block ``base``) plus a drag brake ``brake[n]`` in [0, 1]."""

    base: PolarAircraft = field(default_factory=PolarAircraft)

    def build(self, block, flight):
        block.base = pyo.Block()
        self.base.build(block.base, flight)
        block.brake = pyo.Var(flight.nodes, bounds=(0.0, 1.0), initialize=0.0,
                              units=pyo.units.dimensionless, doc="drag-brake setting")
        block.drag = pyo.Expression(flight.nodes, rule=lambda b, n: b.base.drag[n] + 0.5
                                    * flight.density[n] * flight.airspeed[n] ** 2
                                    * block.base.reference_area * BRAKE_DRAG_COEFFICIENT * b.brake[n])
        for name in ("lift", "thrust", "battery_power", "lift_coefficient"):
            block.add_component(name, pyo.Reference(block.base.component(name)))
        for name in ("mass", "lift_coefficient_max", "reference_area"):
            block.add_component(name, pyo.Expression(expr=block.base.component(name)))

    def extra_controls(self, block):
        return {"brake": block.brake}

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, *,
                     battery_energy_used_J=0.0, controls=None):
        forces = self.base.numpy_forces(altitude_m, airspeed_m_s, alpha_rad, throttle,
                                        battery_energy_used_J=battery_energy_used_J)
        brake = 0.0 if controls is None else controls["brake"]
        dynamic_pressure = 0.5 * isa_troposphere(altitude_m).density_kg_m3 * airspeed_m_s**2
        return replace(forces, drag_N=forces.drag_N + dynamic_pressure
                       * self.base.polar.reference_area_m2 * BRAKE_DRAG_COEFFICIENT * brake)


@dataclass(frozen=True)
class RecordingDragBrakeAircraft(DragBrakeAircraft):
    """Records (throttle, brake) of every numpy_forces call given controls (the re-simulation's)."""

    calls: list = field(default_factory=list, compare=False)

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, **keywords):
        if keywords.get("controls") is not None:
            self.calls.append((throttle, keywords["controls"]["brake"]))
        return super().numpy_forces(altitude_m, airspeed_m_s, alpha_rad, throttle, **keywords)


def _brake_profile(tau):
    """Four full brake cycles over the phase."""
    return 0.5 * (1.0 - np.cos(8.0 * math.pi * tau))


def test_extra_controls_drive_the_integrator_as_collocation_polynomials():
    aircraft = RecordingDragBrakeAircraft()
    nfe = 10
    problem = build_climb_problem(aircraft, config=PhaseConfig(
        transcription=TranscriptionConfig(nfe=nfe)))
    climb = problem.trajectory.phases["climb"]
    assert climb.control_names() == ("angle_of_attack", "throttle", "brake")
    tau = climb.grid.exact_nodes()
    # Throttle linear and brake quadratic in tau at the nodes: their degree-2 element polynomials
    # are exactly those functions, so every call must see brake = (2 throttle - 1)^2. A
    # piecewise-linear brake would be off by up to h^2 / 8 = 1.25e-3 between nodes.
    controls = {"angle_of_attack": np.full(tau.shape, math.radians(4.0)), "throttle": 0.5 + 0.5 * tau,
                "brake": tau**2}
    start = np.array([0.0, 0.0, 15.0, 0.0, 0.0])
    integrate_phase(climb, start, controls, rtol=1e-8)
    throttle, brake = np.array(aircraft.calls, dtype=float).T
    assert np.unique(throttle).size > 10 * nfe  # interior times of every element
    np.testing.assert_allclose(brake, (2.0 * throttle - 1.0) ** 2, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"needs exactly \['angle_of_attack', 'brake', 'throttle'\]"):
        integrate_phase(climb, start, {k: v for k, v in controls.items() if k != "brake"})


@pytest.fixture(scope="module")
def braked_climb(solve_and_certify):
    """Minimum-time climb with the brake prescribed at the nodes (fixed after discretisation)."""
    problem = build_climb_problem(DragBrakeAircraft(), objective="min_time")
    climb = problem.trajectory.phases["climb"]
    brake = climb.control("brake")
    for key, tau in zip(climb.grid.collocation_keys(), climb.grid.exact_nodes().ravel()):
        brake[key].fix(float(_brake_profile(tau)))
    solve_and_certify(problem)
    return problem


def test_braked_climb_resimulates_within_half_percent(braked_climb):
    climb = braked_climb.trajectory.phases["climb"]
    result = resimulate(climb)
    relative = result.summary["relative_difference"].dropna()
    assert list(relative.index) == list(STATE_NAMES)
    assert (relative < 5e-3).all(), result.summary
    assert result.control_bound_excursion["brake"] < 1e-2  # 0 <= brake polynomial <= 1 nearly
    # The brake matters: re-simulating without it misses the collocated states by far more.
    controls = {name: climb.node_values(name) for name in climb.control_names()}
    controls["brake"] = np.zeros_like(controls["brake"])
    unbraked = integrate_phase(climb, result.timeseries[list(STATE_NAMES)].to_numpy()[0], controls)
    collocated = result.timeseries[list(STATE_NAMES)].to_numpy()
    miss = np.max(np.abs(unbraked - collocated), axis=0) / np.ptp(collocated, axis=0)
    assert miss[STATE_NAMES.index("altitude")] > 10 * 5e-3, miss


def test_per_element_resimulation_restarts_each_element_from_its_collocated_state(braked_climb):
    climb = braked_climb.trajectory.phases["climb"]
    full = resimulate(climb)
    per_element = resimulate(climb, per_element=True)
    # each element's own collocation error, within the half percent
    relative = per_element.summary["relative_difference"].dropna()
    assert (relative < 5e-3).all(), per_element.summary
    # restarting every element from the state the full run reached there reproduces that run
    taus = exact_tau(climb)
    controls = {name: climb.node_values(name) for name in climb.control_names()}
    simulated = full.timeseries[[f"{name}_simulated" for name in STATE_NAMES]].to_numpy()
    starts = simulated[np.searchsorted(taus, climb.grid.boundaries[:-1] - 1e-12)]
    np.testing.assert_array_equal(integrate_phase(climb, starts[0], controls, element_starts=starts),
                                  simulated)
    with pytest.raises(ValueError, match=r"element_starts has shape \(3, 5\)"):
        integrate_phase(climb, starts[0], controls, element_starts=starts[:3])


def test_state_jacobian_has_the_kinematics_of_the_point_mass(braked_climb):
    climb = braked_climb.trajectory.phases["climb"]
    tau = float(climb.grid.exact_nodes()[3, 1])
    point = int(np.argmin(np.abs(exact_tau(climb) - tau)))
    airspeed, gamma = climb.values("airspeed")[point], climb.values("flight_path_angle")[point]
    jacobian = state_jacobian(climb, tau)
    x, h, v, g, e = (STATE_NAMES.index(name) for name in STATE_NAMES)
    # dx/dt = V cos(gamma), dh/dt = V sin(gamma), gravity in dV/dt = ... - g sin(gamma)
    expected = {(x, v): math.cos(gamma), (x, g): -airspeed * math.sin(gamma), (h, v): math.sin(gamma),
                (h, g): airspeed * math.cos(gamma), (v, g): -STANDARD_GRAVITY_M_PER_S2 * math.cos(gamma)}
    for (i, j), value in expected.items():
        assert jacobian[i, j] == pytest.approx(value, rel=1e-6, abs=1e-9), (STATE_NAMES[i], STATE_NAMES[j])
    np.testing.assert_array_equal(jacobian[:, x], 0.0)  # nothing depends on the distance flown
    with pytest.raises(ValueError, match="no point of"):
        state_jacobian(climb, 0.5 * (tau + climb.grid.boundaries[4]))


@dataclass(frozen=True)
class CeilingAircraft(PolarAircraft):
    """Polar aircraft whose model is declared valid only below ``ceiling_m``."""

    ceiling_m: float = 0.0

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle, **keywords):
        if altitude_m > self.ceiling_m:
            raise OutOfDomainError(f"altitude_m = {altitude_m!r} is above the ceiling {self.ceiling_m} m")
        return super().numpy_forces(altitude_m, airspeed_m_s, alpha_rad, throttle, **keywords)


def test_resimulation_leaving_the_model_domain_names_the_state():
    problem = build_climb_problem(PolarAircraft(), objective="min_time")
    assert problem.solve().optimal
    climb = problem.trajectory.phases["climb"]
    top = float(np.max(climb.values("altitude")))
    climb.aircraft = CeilingAircraft(ceiling_m=top + 1.0)
    assert (resimulate(climb).summary["relative_difference"].dropna() < 5e-3).all()
    climb.aircraft = CeilingAircraft(ceiling_m=top - 1.0)  # the climb ends above it
    with pytest.raises(RuntimeError, match=r"failed in element .*altitude_m = .* is above the ceiling"):
        resimulate(climb)


def test_extra_controls_transfer_to_a_finer_grid(braked_climb):
    source = braked_climb.trajectory.phases["climb"]
    fine = braked_climb.rebuild(2).trajectory.phases["climb"]
    transfer_solution(source, fine)
    tau = fine.grid.exact_nodes()
    # The source's element polynomials interpolate the cosine profile, with the interpolation error
    # bound max|b'''| h^3 max|w(s)| / 3!, w(s) = prod (s - s_j) over the element's nodes, s in [0, 1]
    # (largest at s = 0, extrapolated below the first Radau node).
    s = np.linspace(0.0, 1.0, 1001)
    node_polynomial = np.prod(s[:, None] - source.grid.local_nodes[None, :], axis=1)
    h = 1.0 / source.grid.nfe
    bound = 0.5 * (8.0 * math.pi) ** 3 * h**3 * np.max(np.abs(node_polynomial)) / 6.0
    error = np.abs(fine.node_values("brake") - _brake_profile(tau))
    assert 0.5 * bound < error.max() <= bound
    np.testing.assert_allclose(fine.node_values("brake"), source.grid.evaluate(
        source.node_values("brake"), tau.ravel()).reshape(tau.shape), atol=1e-12)


@dataclass(frozen=True)
class FourArgumentAircraft:
    """An aircraft written against the original interface: numpy_forces without keywords."""

    polar: PolarAircraft = field(default_factory=PolarAircraft)

    def build(self, block, flight):
        self.polar.build(block, flight)

    def numpy_forces(self, altitude_m, airspeed_m_s, alpha_rad, throttle):
        return self.polar.numpy_forces(altitude_m, airspeed_m_s, alpha_rad, throttle)


def test_four_argument_numpy_forces_still_resimulates():
    problem = build_climb_problem(FourArgumentAircraft(), objective="min_time")
    assert problem.solve().optimal
    climb = problem.trajectory.phases["climb"]
    legacy = resimulate(climb).summary
    climb.aircraft = PolarAircraft()  # same forces, keyword interface
    current = resimulate(climb).summary
    assert (legacy["relative_difference"].dropna() < 5e-3).all(), legacy
    np.testing.assert_allclose(legacy["max_abs_difference"], current["max_abs_difference"], rtol=1e-9)
