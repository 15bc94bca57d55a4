"""Re-simulation of collocated phases with scipy, simulation-based initial guesses, grid refinement.

The re-simulation integrates the same equations of motion (:func:`point_mass_rates`) with
``scipy.integrate.solve_ivp`` from the phase's collocated initial state, driven by the controls'
collocation polynomials (degree ncp - 1 through each element's collocation nodes: the values the
ODE saw) -- alpha, throttle and the aircraft's extra per-node controls alike -- and given the
battery-energy state at every evaluation (protocol in :mod:`uav_pyomo.dae.performance`); the
mass state of a fuel-burning aircraft is integrated with the others, from the aircraft's numpy
fuel flow. Driving it with piecewise-linear controls instead gives errors one to three orders of
magnitude larger.
Polynomial controls can leave their bounds between nodes (a throttle slightly above 1); the report
gives the largest such excursion rather than clipping, since clipping would integrate different
dynamics from the ones collocated, and a :class:`ControlBoundWarning` names every control whose
excursion exceeds 1 % of its bounds' range. Integration restarts at every element boundary, where the
control polynomials may jump, and element k's polynomials drive it on all of [t_k, t_k+1]; with
``per_element=True`` each element restarts from its collocated start state instead (the error of
each element alone). An integrator's trial stage may probe states far from the path (a negative
or supersonic airspeed, an altitude above the troposphere): the aircraft's numpy model raises
:class:`~uav_pyomo.blocks.block_tools.OutOfDomainError` there, the rates become NaN and the
integrator rejects the step and retries a shorter one; a trajectory that really leaves the domain
ends in an error naming the last such state. :func:`state_jacobian` linearises the open-loop
dynamics about a point of the path (its eigenvalues tell whether small differences grow).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyomo.environ as pyo
from scipy.integrate import solve_ivp

from uav_pyomo.blocks.block_tools import OutOfDomainError, require_in_range
from uav_pyomo.dae.dynamics import CONTROL_NAMES, STANDARD_GRAVITY_M_PER_S2, point_mass_rates
from uav_pyomo.dae.performance import has_numpy_forces, numpy_forces_function
from uav_pyomo.dae.transcription import lagrange_weights


#: Fraction of a control's bounds' range beyond which :func:`resimulate` warns that its
#: collocation polynomial leaves the bounds between nodes.
CONTROL_EXCURSION_WARNING_FRACTION = 0.01


class ControlBoundWarning(UserWarning):
    """A control's collocation polynomial leaves its bounds between nodes (:func:`resimulate`):
    the NLP bounds the node values only, and the aircraft flies the polynomial."""


def exact_tau(phase) -> np.ndarray:
    """Exact normalised time of every point of ``phase.block.tau`` (the set stores 6 digits)."""
    merged = phase.grid.exact_points()
    keys = phase.tau_values()
    if merged.size != keys.size or np.max(np.abs(merged - keys)) > 1e-5:
        raise RuntimeError(f"tau points of {phase.block.name} do not match its element grid")
    return merged


def _phase_forces(phase):
    """(extra control names, forces function) of ``phase``'s aircraft at arbitrary states."""
    if not has_numpy_forces(phase.aircraft):
        raise ValueError(f"aircraft {type(phase.aircraft).__name__} has no numpy_forces(); "
                         "re-simulation needs the aircraft's forces at arbitrary states")
    extra_names = phase.control_names()[len(CONTROL_NAMES):]
    return extra_names, numpy_forces_function(phase.aircraft, extra_names)


def _element_rates(phase, forces, extra_names, element, node_values, tau, y):
    """d(state)/dtau in ``element`` at ``tau``; ``node_values`` (controls, ncp) holds the element's
    control node values in the order alpha, throttle, ``extra_names``."""
    grid = phase.grid
    start, end = grid.boundaries[element], grid.boundaries[element + 1]
    controls = node_values @ lagrange_weights(grid.local_nodes, (tau - start) / (end - start))[0]
    alpha, throttle = controls[0], controls[1]
    _, altitude, airspeed, gamma, energy = y[:5]
    f = forces(altitude, airspeed, alpha, throttle, energy, dict(zip(extra_names, controls[2:])))
    mass, fuel_flow = f.mass_kg, None
    if phase.burns_fuel:
        if f.fuel_flow_kg_s is None:
            raise ValueError(f"{type(phase.aircraft).__name__} burns fuel but its numpy_forces "
                             "returns no fuel_flow_kg_s")
        mass, fuel_flow = y[5], f.fuel_flow_kg_s
    rates = point_mass_rates(airspeed, gamma, alpha, f.lift_N, f.drag_N, f.thrust_N,
                             f.battery_power_W, mass, STANDARD_GRAVITY_M_PER_S2, np.cos, np.sin,
                             fuel_flow=fuel_flow)
    return phase.duration_value() * np.array(rates, dtype=float)


def integrate_phase(phase, initial_state: np.ndarray, controls: dict, rtol: float = 1e-10,
                    element_starts: np.ndarray | None = None) -> np.ndarray:
    """States at the phase's exact tau points from a scipy integration with given controls.

    Parameters
    ----------
    phase : Phase
        A discretised phase whose aircraft has ``numpy_forces``.
    initial_state : ndarray (n_states,)
        State at tau = 0, in the order of ``phase.state_names``.
    controls : dict
        Node values ``controls[name]`` of shape (nfe, ncp), one for every name of
        ``phase.control_names()`` (alpha, throttle and the extra controls).
    rtol : float
        Relative tolerance of the integrator (the absolute one is ``rtol`` times max(|y|, 1)).
    element_starts : ndarray (nfe, n_states), optional
        If given, element k is integrated from ``element_starts[k]`` (at its start boundary)
        instead of from the end of element k - 1: each element separately, so that errors do not
        propagate from one element to the next. Row 0 must equal ``initial_state``.

    Returns
    -------
    ndarray (n_points, n_states)
        States at :func:`exact_tau`: ``initial_state`` at tau = 0, elsewhere those of the
        integration of the element ending at or containing the point (with ``element_starts``,
        an interior boundary holds the end of the element before it, not the next one's start).
    """
    names = phase.control_names()
    if set(controls) != set(names):
        raise ValueError(f"controls given for {sorted(controls)}; the phase {phase.block.name} "
                         f"needs exactly {sorted(names)}")
    if element_starts is not None:
        element_starts = np.asarray(element_starts, dtype=float)
        if element_starts.shape != (phase.grid.nfe, len(phase.state_names)):
            raise ValueError(f"element_starts has shape {element_starts.shape}; the phase "
                             f"{phase.block.name} needs (nfe, n_states) = "
                             f"{(phase.grid.nfe, len(phase.state_names))}")
        if not np.array_equal(element_starts[0], np.asarray(initial_state, dtype=float)):
            raise ValueError("element_starts[0] must equal initial_state (both are the state at "
                             "tau = 0)")
    extra_names, forces = _phase_forces(phase)
    stacked = np.stack([np.asarray(controls[name], dtype=float) for name in names])  # (c, nfe, ncp)
    taus = exact_tau(phase)
    boundaries = phase.grid.boundaries
    states = np.empty((taus.size, len(phase.state_names)))
    states[0] = initial_state
    y = np.asarray(initial_state, dtype=float)
    outside = []  # the last OutOfDomainError of the element's evaluations

    def rates(k, t, z):
        try:
            return _element_rates(phase, forces, extra_names, k, stacked[:, k], t, z)
        except OutOfDomainError as error:
            outside[:] = [error]
            return np.full(len(phase.state_names), np.nan)

    for k in range(phase.grid.nfe):
        if element_starts is not None:
            y = element_starts[k]
        inside = (taus > boundaries[k] + 1e-12) & (taus <= boundaries[k + 1] + 1e-12)
        outside.clear()
        solution = solve_ivp(lambda t, z, k=k: rates(k, t, z), (boundaries[k], boundaries[k + 1]), y,
                             method="DOP853", t_eval=taus[inside], rtol=rtol,
                             atol=rtol * np.maximum(np.abs(y), 1.0))
        if not solution.success:
            reason = f" (last state outside the models' domain: {outside[0]})" if outside else ""
            raise RuntimeError(f"re-simulation of {phase.block.name} failed in element {k}: "
                               f"{solution.message}{reason}")
        states[inside] = solution.y.T
        y = solution.y[:, -1]
    return states


def state_jacobian(phase, tau: float, state: np.ndarray | None = None,
                   relative_step: float = 1e-6) -> np.ndarray:
    """Jacobian of the equations of motion with respect to the states, with the controls held.

    The linearisation of the open-loop dynamics about a point of the phase: its eigenvalues are
    the modes (phugoid, height mode) the aircraft flies with the collocated controls, a positive
    real part meaning that a small difference from the path grows as exp(Re(lambda) t).

    Parameters
    ----------
    phase : Phase
        A discretised phase whose aircraft has ``numpy_forces``, controls set.
    tau : float
        Normalised time in [0, 1]. The controls are those of the element whose interval
        (t_k, t_k+1] holds it (element 0 at tau = 0): at a collocation node, the values the ODE
        saw there.
    state : ndarray (n_states,), optional
        State to linearise about (order ``phase.state_names``); default the collocated state at
        ``tau``, which must then be a point of the discretised set.
    relative_step : float
        Central-difference step of state i: ``relative_step`` times max(|state_i|, 1).

    Returns
    -------
    ndarray (n_states, n_states)
        J[i, j] = d(d state_i / dt) / d state_j, in SI units per second (angles in rad).
    """
    if not 0.0 <= tau <= 1.0:
        raise ValueError(f"tau = {tau!r} must be in [0, 1] (normalised time of the phase)")
    if state is None:
        taus = exact_tau(phase)
        point = int(np.argmin(np.abs(taus - tau)))
        if abs(taus[point] - tau) > 1e-9:
            raise ValueError(f"tau = {tau!r} is no point of {phase.block.name}: give the state "
                             "to linearise about")
        state = np.array([phase.values(name)[point] for name in phase.state_names])
    state = np.asarray(state, dtype=float)
    extra_names, forces = _phase_forces(phase)
    node_values = np.stack([phase.node_values(name) for name in phase.control_names()])
    grid = phase.grid
    element = int(np.clip(np.searchsorted(grid.boundaries, tau, side="left") - 1, 0, grid.nfe - 1))
    jacobian = np.empty((state.size, state.size))
    for j in range(state.size):
        step = relative_step * max(abs(state[j]), 1.0)
        up, down = state.copy(), state.copy()
        up[j] += step
        down[j] -= step
        rates_up, rates_down = (_element_rates(phase, forces, extra_names, element,
                                               node_values[:, element], tau, z) for z in (up, down))
        jacobian[:, j] = (rates_up - rates_down) / (2.0 * step)
    return jacobian / phase.duration_value()


@dataclass
class ResimulationResult:
    """Collocated and simulated states of one phase.

    Attributes
    ----------
    timeseries : pandas.DataFrame
        Columns ``time_s``, then ``<state>`` (collocated), ``<state>_simulated`` and
        ``<state>_difference`` for every state.
    summary : pandas.DataFrame
        One row per state: ``max_abs_difference``, ``state_range`` (max - min of the collocated
        state), ``relative_difference`` (their ratio; NaN for a state held constant).
    control_bound_excursion : dict
        Largest excursion of each control polynomial (extra controls included) beyond its bounds
        (in its units).
    """

    timeseries: pd.DataFrame
    summary: pd.DataFrame
    control_bound_excursion: dict


def resimulate(phase, rtol: float = 1e-10, per_element: bool = False,
               warn_fraction: float = CONTROL_EXCURSION_WARNING_FRACTION) -> ResimulationResult:
    """Re-integrate ``phase`` with its collocated controls and compare with its collocated states.

    Parameters
    ----------
    phase : Phase
        A solved phase whose aircraft has ``numpy_forces``.
    rtol : float
        Relative tolerance of the integrator.
    per_element : bool
        False (default): one open-loop run over the whole phase from the collocated initial state,
        the check that the collocated trajectory is what the aircraft flies with these controls.
        True: every element integrated separately from the collocated state at its start, so
        the differences at its collocation points and end are the collocation error of that
        element alone (the standard accuracy check of a transcription). Use it where the path is
        an open-loop unstable equilibrium (see :func:`state_jacobian`), on which the full run
        amplifies any small difference without saying more about the collocation.
    warn_fraction : float
        A :class:`ControlBoundWarning` names each control whose polynomial leaves its bounds
        between nodes by more than this fraction of its bounds' range (default
        :data:`CONTROL_EXCURSION_WARNING_FRACTION`: 0.01 of the throttle, 0.25 deg of a
        [-10, 15] deg angle of attack); in (0, 1].

    Returns
    -------
    ResimulationResult

    Warns
    -----
    ControlBoundWarning
        Naming the phase, the control, the bound, the excursion and where it is worst.
    """
    require_in_range("warn_fraction", warn_fraction, 0.0, 1.0, low_open=True)
    collocated = np.column_stack([phase.values(name) for name in phase.state_names])
    controls = {name: phase.node_values(name) for name in phase.control_names()}
    taus = exact_tau(phase)
    starts = None
    if per_element:
        starts = collocated[np.searchsorted(taus, phase.grid.boundaries[:-1] - 1e-12)]
    simulated = integrate_phase(phase, collocated[0], controls, rtol, element_starts=starts)
    table = {"time_s": taus * phase.duration_value()}
    rows = []
    for i, name in enumerate(phase.state_names):
        difference = simulated[:, i] - collocated[:, i]
        table[name] = collocated[:, i]
        table[f"{name}_simulated"] = simulated[:, i]
        table[f"{name}_difference"] = difference
        state_range = float(np.ptp(collocated[:, i]))
        max_difference = float(np.max(np.abs(difference)))
        varies = state_range > 1e-6 * max(1.0, float(np.max(np.abs(collocated[:, i]))))
        rows.append({"state": name, "max_abs_difference": max_difference, "state_range": state_range,
                     "relative_difference": max_difference / state_range if varies else np.nan})
    excursion = _control_bound_excursions(phase, controls, warn_fraction)
    return ResimulationResult(pd.DataFrame(table), pd.DataFrame(rows).set_index("state"), excursion)


def _control_bound_excursions(phase, controls: dict, warn_fraction: float) -> dict:
    """Largest excursion of each control polynomial beyond its bounds (its units), sampled 20
    times per node interval; a :class:`ControlBoundWarning` for each above ``warn_fraction`` of
    its bounds' range (of 1 in its units if bounded on one side only)."""
    fine = np.linspace(0.0, 1.0, 20 * phase.grid.nfe * phase.grid.ncp + 1)
    excursion = {}
    for name, values in controls.items():
        first = phase.control(name)[phase.grid.node_keys[0][0]]
        curve = phase.grid.evaluate(values, fine)
        low = getattr(first, "lb", None)
        high = getattr(first, "ub", None)
        low, high = -np.inf if low is None else low, np.inf if high is None else high
        below, above = low - curve, curve - high
        excursion[name] = float(max(np.max(below), np.max(above), 0.0))
        span = high - low
        threshold = warn_fraction * (span if np.isfinite(span) else 1.0)
        if excursion[name] > threshold:
            side, worst = ("upper", int(np.argmax(above))) if np.max(above) >= np.max(below) \
                else ("lower", int(np.argmax(below)))
            units = str(pyo.units.get_units(first))
            amount = f"{excursion[name]:.3g} {units}" + (
                f" ({math.degrees(excursion[name]):.3g} deg)" if units == "rad" else "")
            element = int(phase.grid.element_of(fine[worst:worst + 1])[0])
            warnings.warn(
                f"{phase.block.name}: the collocation polynomial of control {name!r} leaves its "
                f"{side} bound {high if side == 'upper' else low:g} by {amount} between nodes, "
                f"worst at t = {fine[worst] * phase.duration_value():.4g} s (tau = "
                f"{fine[worst]:.4f}, element {element}); above {warn_fraction:g} of its range. The "
                "NLP bounds the node values only: a finer grid there or a lower control order "
                "keeps the flown control within its bounds", ControlBoundWarning, stacklevel=3)
    return excursion


def initialize_from_simulation(phase, initial_state: dict, duration_s: float, controls: dict) -> None:
    """Initial guess from a simulation with constant controls (``controls[name]`` a number).

    ``controls`` must give alpha and throttle; an extra control of the aircraft missing from it
    keeps its current node values (which must be set). States missing from ``initial_state`` start
    at the phase's current initial values.
    """
    missing = [name for name in CONTROL_NAMES if name not in controls]
    if missing:
        raise ValueError(f"controls = {controls!r} lacks {missing} (constant values to simulate with)")
    if not phase.block.duration.fixed:
        phase.block.duration.set_value(duration_s)
    start = np.array([initial_state.get(name, phase.initial(name).value or 0.0)
                      for name in phase.state_names])
    shape = (phase.grid.nfe, phase.grid.ncp)
    node_controls = {name: np.full(shape, float(controls[name])) if name in controls
                     else phase.node_values(name) for name in phase.control_names()}
    unset = [name for name, values in node_controls.items() if np.isnan(values).any()]
    if unset:
        raise ValueError(f"extra controls {unset} of {phase.block.name} have no values: give "
                         "constants for them in controls")
    states = integrate_phase(phase, start, node_controls, rtol=1e-8)
    for i, name in enumerate(phase.state_names):
        phase.set_profile(name, states[:, i])
    for name in CONTROL_NAMES:
        phase.set_profile(name, np.full(states.shape[0], float(controls[name])))
    for name in phase.control_names()[len(CONTROL_NAMES):]:
        phase.set_node_values(name, node_controls[name])


def transfer_solution(source, target) -> None:
    """Initialise ``target`` (a phase, possibly on a finer grid) from the solved ``source``.

    States: linear interpolation in tau; controls (extra controls at the target's collocation
    nodes): the source's collocation polynomials.
    """
    if not target.block.duration.fixed:
        target.block.duration.set_value(source.duration_value())
    source_tau, target_tau = exact_tau(source), exact_tau(target)
    for name in target.state_names:
        target.set_profile(name, np.interp(target_tau, source_tau, source.values(name)))
    for name in CONTROL_NAMES:
        target.set_profile(name, source.grid.evaluate(source.node_values(name), target_tau))
    target_nodes = target.grid.exact_nodes()
    for name in source.control_names()[len(CONTROL_NAMES):]:
        target.set_node_values(name, source.grid.evaluate(
            source.node_values(name), target_nodes.ravel()).reshape(target_nodes.shape))


@dataclass
class RefinementResult:
    """Objective before and after refinement (``relative_change`` = |fine - coarse| / |coarse|)."""

    coarse_objective: float
    fine_objective: float
    relative_change: float
    fine_problem: object
    fine_report: object


def refine_grid(problem, factor: int = 2, options: dict | None = None) -> RefinementResult:
    """Re-solve ``problem`` (already solved) with every phase's nfe times ``factor``, starting from
    its solution, and report the change of the objective."""
    if problem.rebuild is None:
        raise ValueError(f"problem {problem.objective!r} has no rebuild(nfe_factor): give one to "
                         "TrajectoryProblem (or assemble) to refine its grid")
    coarse = problem.objective_value()
    fine = problem.rebuild(factor)
    for name, phase in fine.trajectory.phases.items():
        transfer_solution(problem.trajectory.phases[name], phase)
    report = fine.solve(options)
    value = report.objective_value
    return RefinementResult(coarse, value, abs(value - coarse) / abs(coarse), fine, report)
