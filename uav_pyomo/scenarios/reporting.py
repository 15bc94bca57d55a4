"""Result tables, figures and summary of a solved scenario (units in every column name).

Tables (file stem -> DataFrame):

- ``design``: one row per design variable: value, units, bounds, at-bound flag, baseline value
  (angles in degrees), plus the battery mass; fixed entries are the baseline (TP);
- ``trajectory``: one row per point in time order: the phase's steady start at ``time_s`` = 0
  (``point`` = ``steady start``, ``node`` its flight condition ``<phase>_start``: the aircraft is
  flown there by its own alpha, throttle and tail incidence), then every collocation point
  (``point`` = ``collocation``): states (``distance_m``, ``altitude_m``, ``airspeed_m_per_s``,
  ``flight_path_angle_deg``, ``battery_energy_used_Wh``, ``state_of_charge``), controls
  (``alpha_deg``, ``throttle``, ``tail_incidence_deg``), ``CL``, ``CD`` (the dynamics' drag:
  induced, fuselage and profile), ``lift_to_drag``, ``lift_N``, ``drag_N``, ``thrust_N``,
  ``battery_power_W``, ``battery_current_A``, ``propulsive_efficiency`` (T V / P_batt),
  ``load_factor`` (L / W), and the flight-worthiness columns ``static_margin_percent_mac``,
  ``trim_margin_deg`` (distance of the tail incidence from its nearer limit) and
  ``max_cl_over_cl_max`` (the largest over the strips of wing and tail). A phase without a
  steady start begins with an ``initial state`` row of states only (Radau collocation has no
  equations at t = 0);
- ``spanwise``: one row per (flown condition, surface, strip), wing and tail: ``node``
  (condition name), ``surface`` (``wing``, ``tail``), ``strip`` (tip = 0), ``y_m`` (strip
  centre), ``strip_width_m``, ``lift_per_span_N_per_m`` (both chordwise panels of the strip, per
  unit span), ``sectional_cl``, ``reynolds_number``, ``cl_max`` (the section's stall limit at
  that Reynolds number), ``cl_over_cl_max`` (cl / cl_min for negative cl),
  ``profile_drag_coefficient``, ``twist_deg`` (strip mean), ``spar_radius_m``,
  ``spar_wall_thickness_m`` and ``von_mises_over_allowable`` (the surface's own spar: largest of
  the element's two ends; <= 1 is safe);
- ``planform``: leading and trailing edges, full span, of the wing and the horizontal tail of
  the baseline and of the optimum (``design``, ``surface``, ``y_m``, ``x_leading_edge_m``,
  ``x_trailing_edge_m``).

For the run pipeline: :func:`scenario_run_options` (the resolution as used) and
:func:`scenario_stage_times` (build and initialization stages, each once) give what
:func:`uav_pyomo.results.files.run_summary` records besides the solve itself.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pyomo.environ as pyo

from uav_pyomo.blocks.aerostructure import surface_structures
from uav_pyomo.blocks.geometry import mesh_values, surface_mesh
from uav_pyomo.results.plots import (
    controls_figure,
    planform_figure,
    power_energy_figure,
    spanwise_figure,
    trajectory_figure,
)
from uav_pyomo.results.tables import design_table
from uav_pyomo.scenarios.airframe import SIZING
from uav_pyomo.scenarios.flight_worthiness import altitude_figure, check_limits, span_figure
from uav_pyomo.solver import ReverseTape

JOULE_PER_WH = 3600.0
#: Per-node flight-worthiness columns of ``trajectory.csv``.
NODE_COLUMNS = ["static_margin_percent_mac", "trim_margin_deg", "max_cl_over_cl_max"]
#: Per-strip section columns of ``spanwise.csv``.
STRIP_COLUMNS = ["sectional_cl", "reynolds_number", "cl_max", "cl_over_cl_max", "profile_drag_coefficient"]
#: How the figure titles name the objectives.
OBJECTIVE_TITLES = {"min_energy": "minimum climb energy", "min_time": "minimum time to climb",
                    "max_range": "maximum range", "min_energy_level": "minimum energy of a level leg"}


class _Values:
    """Values of model quantities at the current point, evaluated on one shared tape.

    The tables read hundreds of named Expressions (forces, coefficients) built on the same
    sub-expressions; Pyomo's ``value()`` would walk those again for every quantity.
    A quantity that cannot be evaluated (a variable without a value) is NaN.
    """

    def __init__(self) -> None:
        self._tape = ReverseTape([])

    def __call__(self, expr) -> float:
        try:
            return float(self._tape.value(expr))
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            return math.nan


def baseline_values(scenario) -> dict:
    """Baseline value of every design variable entry, by name, in model units."""
    cfg = scenario.config
    aero = scenario.airframe.block.aero
    values = {aero.wing.span.name: cfg.wing.span_m, aero.wing.root_chord.name: cfg.wing.root_chord_m,
              aero.wing.taper.name: cfg.wing.taper, aero.wing.sweep.name: math.radians(cfg.wing.sweep_deg),
              scenario.airframe.block.mass.battery_mass.name: cfg.battery.mass_kg}
    if scenario.airframe.options.tail:
        values.update({aero.tail.span.name: cfg.tail.span_m, aero.tail.root_chord.name: cfg.tail.root_chord_m})
    incidence = math.radians(cfg.wing.incidence_deg)
    for k, twist in enumerate(cfg.wing.twist_cp_deg):
        values[aero.wing.twist_cp[k].name] = math.radians(twist) + incidence
    for name, _, spar, _ in surface_structures(aero):
        data = cfg.get(f"{name}.spar")
        for k, r in enumerate(data.radius_cp_m):
            values[spar.radius_cp[k].name] = r
        for k, t in enumerate(data.thickness_cp_m):
            values[spar.thickness_cp[k].name] = t
    return values


def trajectory_table(scenario, values: _Values | None = None, phase=None) -> pd.DataFrame:
    """The initial state, then every collocation point (see the module docstring; without a
    battery model, the thrust-control propulsion, the state of charge and current are NaN;
    without a tail, its incidence).

    ``phase``: the phase whose points are tabulated, its own time from 0 (a mission of several
    legs, :mod:`uav_pyomo.scenarios.mission`); None: the scenario's only phase."""
    value = values or _Values()
    phase = scenario.phase if phase is None else phase
    b = phase.block
    conditions = {c: n for c, (name, n) in scenario.airframe.conditions.items() if name == b.local_name}
    craft = b.aircraft
    airframe = scenario.airframe
    vlm = airframe.block.aero.vlm
    battery = craft.component("battery_energy_capacity") is not None
    capacity = value(craft.battery_energy_capacity) if battery else math.nan
    soc0 = scenario.config.mission.initial_state.state_of_charge
    weight = value(airframe.block.flight_weight)
    duration = value(b.duration)

    def states(n) -> dict:
        energy = value(b.battery_energy_used[n])
        return {
            "time_s": n * duration, "distance_m": value(b.distance[n]),
            "altitude_m": value(b.altitude[n]), "airspeed_m_per_s": value(b.airspeed[n]),
            "flight_path_angle_deg": math.degrees(value(b.flight_path_angle[n])),
            "battery_energy_used_Wh": energy / JOULE_PER_WH,
            "state_of_charge": soc0 - energy / capacity,
        }

    nodes = scenario.flight_worthiness().nodes.set_index("node")
    starts = set(airframe.start_conditions) & set(conditions)
    rows = [] if starts else [{"point": "initial state", "node": "", **states(b.tau.first())}]
    for c, n in conditions.items():
        speed = value(b.airspeed[n])
        thrust, power = value(craft.thrust[n]), value(craft.battery_power[n])
        lift, drag = value(craft.lift[n]), value(craft.drag[n])
        cl = value(vlm.CL[c])
        rows.append({
            "point": "steady start" if c in starts else "collocation", "node": c, **states(n),
            "alpha_deg": math.degrees(value(b.angle_of_attack[n])), "throttle": value(b.throttle[n]),
            "tail_incidence_deg": math.degrees(value(airframe.block.aero.tail_incidence[c]))
            if airframe.options.tail else math.nan,
            # the dynamics' drag (induced, fuselage and the sections' profile drag) on the VLM's
            # reference area and dynamic pressure: CD / CL = D / L
            "CL": cl, "CD": cl * drag / lift, "lift_to_drag": lift / drag,
            "lift_N": lift, "drag_N": drag, "thrust_N": thrust, "battery_power_W": power,
            "battery_current_A": value(craft.battery_current[n]) if battery else math.nan,
            "propulsive_efficiency": thrust * speed / power if power > 0 else math.nan,
            "load_factor": lift / weight,
            **nodes.loc[c, NODE_COLUMNS].to_dict(),
        })
    return pd.DataFrame(rows)


def spanwise_table(scenario, values: _Values | None = None) -> pd.DataFrame:
    """Per flown condition, surface and strip (see the module docstring)."""
    value = values or _Values()
    airframe = scenario.airframe
    aero = airframe.block.aero
    vlm = aero.vlm
    spars = {name: spar for name, _, spar, _ in surface_structures(aero)}
    sections = scenario.flight_worthiness().strips.set_index(["node", "surface", "strip"])
    rows = []
    for name in airframe.surfaces:
        geometry, surface = aero.component(name), vlm.surface[name]
        strips = list(surface.strips)
        mesh = mesh_values(geometry)
        y_centre = 0.5 * (mesh[0, :-1, 1] + mesh[0, 1:, 1])
        for c in airframe.flown_conditions:
            alpha = value(vlm.alpha[c])
            for j in strips:
                lift = sum(-value(surface.panel_force[c, i, j, 0]) * math.sin(alpha)
                           + value(surface.panel_force[c, i, j, 2]) * math.cos(alpha)
                           for i in surface.chordwise_panels)
                width = value(geometry.strip_width[j])
                spar = spars[name]
                stress = max(value(spar.von_mises_stress[c, j, end]) for end in spar.ends)
                rows.append({
                    "node": c, "surface": name, "strip": j, "y_m": y_centre[j], "strip_width_m": width,
                    "lift_per_span_N_per_m": lift / width,
                    **sections.loc[(c, name, j), STRIP_COLUMNS].to_dict(),
                    "twist_deg": math.degrees(0.5 * (value(geometry.twist[j]) + value(geometry.twist[j + 1]))),
                    "spar_radius_m": value(spar.radius[j]), "spar_wall_thickness_m": value(spar.thickness[j]),
                    "von_mises_over_allowable": stress / value(spar.allowable_stress),
                })
    return pd.DataFrame(rows)


def _outline(span, root_chord, taper, sweep, x_offset) -> pd.DataFrame:
    """Leading and trailing edge of a surface seen from above, tip to tip (numpy geometry;
    twist and dihedral do not change the top view of the untwisted planform)."""
    half = surface_mesh(2, 2, span, root_chord, taper, sweep, 0.0, np.zeros(2), x_offset)
    y = np.concatenate([half[0, :, 1], -half[0, -2::-1, 1]])  # left tip, root, right tip
    return pd.DataFrame({
        "y_m": y,
        "x_leading_edge_m": np.concatenate([half[0, :, 0], half[0, -2::-1, 0]]),
        "x_trailing_edge_m": np.concatenate([half[-1, :, 0], half[-1, -2::-1, 0]]),
    })


def planform_table(scenario) -> pd.DataFrame:
    """Full-span outlines of wing and tail, baseline (configuration) and optimum (model)."""
    aero = scenario.airframe.block.aero
    frames = []
    for surface in scenario.airframe.surfaces:
        data, block = scenario.config.get(surface), aero.component(surface)
        baseline = _outline(data.span_m, data.root_chord_m, data.taper, math.radians(data.sweep_deg),
                            data.root_leading_edge_x_m)
        optimum = _outline(*(pyo.value(var) for var in (block.span, block.root_chord, block.taper,
                                                        block.sweep, block.x_offset)))
        frames += [baseline.assign(design="baseline", surface=surface),
                   optimum.assign(design="optimum", surface=surface)]
    columns = ["design", "surface", "y_m", "x_leading_edge_m", "x_trailing_edge_m"]
    return pd.concat(frames, ignore_index=True)[columns]


def point_tables(scenario) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(trajectory_table, spanwise_table)`` at the scenario's current point, computed once per
    point (:meth:`~uav_pyomo.scenarios.problems.Scenario.computed_at_point`): the run's tables,
    figures and summary all read them. Copies: a reader may change its own."""
    def both():
        values = _Values()
        return trajectory_table(scenario, values), spanwise_table(scenario, values)

    trajectory, spanwise = scenario.computed_at_point("trajectory and spanwise tables", both)
    return trajectory.copy(), spanwise.copy()


def scenario_tables(scenario, trajectory: pd.DataFrame | None = None) -> dict:
    """The tables of the module docstring; ``trajectory``: the trajectory table if the caller
    has made it (a mission's, one block of rows per leg), else :func:`point_tables`'."""
    airframe = scenario.airframe
    variables = [var for _, var, _ in airframe.design_variables()]
    if not any(var is airframe.block.mass.battery_mass for var in variables):
        variables.append(airframe.block.mass.battery_mass)
    if trajectory is None:
        trajectory, spanwise = point_tables(scenario)
    else:
        spanwise = spanwise_table(scenario)
    return {
        "design": design_table(variables, baseline=baseline_values(scenario)),
        "trajectory": trajectory,
        "spanwise": spanwise,
        "planform": planform_table(scenario),
    }


def figure_title(scenario, what: str) -> str:
    """``"DTP, minimum climb energy: <what>"``: the problem and objective a figure shows."""
    spec = scenario.options.objective_spec
    title = OBJECTIVE_TITLES[scenario.objective] if spec is None else spec.describe()
    return f"{scenario.problem}, {title}: {what}"


def _spanwise_node_labels(scenario, trajectory: pd.DataFrame) -> dict:
    """The first, the middle and the sizing condition, each said in an engineer's words."""
    nodes = trajectory[trajectory["node"] != ""]
    labels = {}
    for row in (nodes.iloc[0], nodes.iloc[len(nodes) // 2]):
        labels[row["node"]] = (f"{row['node']} (t = {row['time_s']:.1f} s, "
                               f"{row['airspeed_m_per_s']:.1f} m/s)")
    vlm = scenario.airframe.block.aero.vlm
    if not scenario.airframe.options.sizing:
        return labels
    labels[SIZING] = (f"sizing pull-up (n = {pyo.value(scenario.airframe.block.sizing_load_factor):g}, "
                      f"{pyo.value(vlm.airspeed[SIZING]):.1f} m/s)")
    return labels


def scenario_figures(scenario) -> dict:
    """Figures of the solved scenario (file stem -> Figure), each titled with problem and
    objective; the planform shows the baseline beside the optimum."""
    trajectory, spanwise = point_tables(scenario)
    semi_span = 0.5 * pyo.value(scenario.airframe.block.aero.wing.span)
    return {
        "trajectory_plot": trajectory_figure(trajectory, figure_title(scenario, "flight path")),
        "controls_plot": controls_figure(trajectory, figure_title(scenario, "controls")),
        "power_energy_plot": power_energy_figure(trajectory,
                                                 figure_title(scenario, "battery power and energy")),
        "spanwise_lift_plot": spanwise_figure(
            spanwise[spanwise["surface"] == "wing"], semi_span, figure_title(scenario, "wing lift per span"),
            node_labels=_spanwise_node_labels(scenario, trajectory)),
        "planform_plot": planform_figure(planform_table(scenario),
                                         figure_title(scenario, "planform, " + " and ".join(
                                             scenario.airframe.surfaces))),
        "stall_margin_plot": span_figure(scenario, scenario.flight_worthiness().strips,
                                         figure_title(scenario, "cl / cl_max at the most critical condition")),
        "altitude_distance_plot": altitude_figure(scenario, figure_title(scenario, "altitude against distance")),
    }


def scenario_summary(scenario) -> dict:
    """Problem-specific summary entries (``details`` of the run summary)."""
    airframe = scenario.airframe
    mass = airframe.block.mass
    phase = scenario.phase
    value = _Values()
    trajectory, spanwise = point_tables(scenario)
    summary = {
        "problem": scenario.problem, "objective_name": scenario.objective,
        "phase": scenario.phase_name, "duration_s": value(phase.block.duration),
        "battery_energy_used_Wh": value(phase.final("battery_energy_used")) / JOULE_PER_WH,
        "final_distance_m": value(phase.final("distance")),
        "total_mass_kg": value(mass.total_mass), "spar_mass_kg": value(mass.spar_mass),
        "tail_spar_mass_kg": value(mass.tail_spar_mass) if airframe.options.tail else 0.0,
        "battery_mass_kg": value(mass.battery_mass), "cg_x_m": value(mass.cg_x),
        "wing_span_m": value(airframe.block.aero.wing.span),
        "max_von_mises_over_allowable": float(spanwise["von_mises_over_allowable"].max()),
        "min_state_of_charge": float(trajectory["state_of_charge"].min()),
        "flight_conditions": len(airframe.block.conditions),
        "flight_worthiness": dict(scenario.flight_worthiness().values),
        "flight_worthiness_limits_violated": check_limits(scenario, scenario.flight_worthiness().values),
        "initialization_notes": list(scenario.initialization_notes),
        # every limit the phase enforces at its points, with value and unit (NaN: no bound)
        "path_limits": phase.path_limits().to_dict("records"),
    }
    summary["components"] = airframe_components(airframe.options)
    if scenario.options.objective_spec is not None:
        summary["objective_spec"] = scenario.options.objective_spec.to_dict()
    if scenario.coarse_objective is not None:
        summary["coarse_start_objective"] = {"value": scenario.coarse_objective,
                                             "units": scenario.objective_units}
    return summary


def airframe_components(options) -> dict:
    """The components an airframe of :class:`~uav_pyomo.scenarios.airframe.AirframeOptions`
    ``options`` builds, resolved: ``tail``, ``trim``, ``sizing``, ``propulsion``, the
    thrust-control model's bounds (N) and efficiency with that propulsion, and ``fixed_mass_kg``
    (None: the computed total mass)."""
    components = {"tail": options.tail, "trim": options.trimmed, "sizing": options.sizing,
                  "propulsion": options.propulsion, "fixed_mass_kg": options.fixed_mass_kg}
    if options.propulsion == "thrust_control":
        components["thrust_control"] = dataclasses.asdict(options.thrust_control)
    return components


def scenario_run_options(scenario) -> dict:
    """The resolution the scenario was built and started with, every value resolved (no None):
    finite elements and collocation points per phase, wing and tail meshes (nodes chordwise,
    full-span spanwise), the aeroelastic coupling, which optional design variables are free, and
    where the initialization started (``polar``, ``coarse``, or ``given`` for a solved scenario
    passed as the start)."""
    transcription = scenario.phase.config.transcription
    airframe = scenario.airframe.options
    if scenario.coarse_objective is None:
        start = "polar"
    else:
        start = "coarse" if "initialization_coarse_solve" in scenario.timings else "given"
    return {
        "nfe": {scenario.phase_name: transcription.nfe},
        "ncp": {scenario.phase_name: transcription.ncp},
        "wing_mesh": list(airframe.wing_mesh), "tail_mesh": list(airframe.resolved_tail_mesh),
        "aeroelastic_coupling": airframe.coupling,
        "design_sweep": airframe.design_sweep, "design_battery": airframe.design_battery,
        "start": start,
    }


def scenario_stage_times(scenario) -> dict:
    """Seconds of each stage of building and initializing the scenario, each counted once.

    ``build``, then ``initialization_<stage>`` in the order run, with the ``nlp`` stage given as
    its two parts ``initialization_nlp_conversion`` (Pyomo to CasADi) and
    ``initialization_nlp_derivatives`` (exact Jacobian and Hessian); the sum over the stages is
    left out. The solve that reuses that NLP converts nothing, so the solver's own conversion
    and derivative times are not stages of a scenario run.
    """
    timings = scenario.timings
    stages = {}
    for name, seconds in timings.items():
        if name == "initialization_nlp":
            stages["initialization_nlp_conversion"] = timings["nlp_conversion"]
            stages["initialization_nlp_derivatives"] = timings["nlp_derivatives"]
        elif name not in ("initialization", "nlp_conversion", "nlp_derivatives"):
            stages[name] = seconds
    return stages
