"""Result tables, figures and summary of a solved scenario (units in every column name).

Tables (file stem -> DataFrame):

- ``design``: one row per design variable: value, units, bounds, at-bound flag, baseline value
  (angles in degrees), plus the battery mass; fixed entries are the baseline (TP);
- ``trajectory``: one row per collocation node in time order: ``time_s``, states
  (``distance_m``, ``altitude_m``, ``airspeed_m_per_s``, ``flight_path_angle_deg``,
  ``battery_energy_used_W_h``, ``state_of_charge``), controls (``alpha_deg``, ``throttle``,
  ``tail_incidence_deg``), ``CL``, ``CD``, ``lift_to_drag``, ``lift_N``, ``drag_N``,
  ``thrust_N``, ``battery_power_W``, ``battery_current_A``, ``propulsive_efficiency`` (T V / P_batt),
  ``load_factor`` (L / W);
- ``spanwise``: one row per (condition, wing strip): ``node`` (condition name), ``y_m`` (strip
  centre), ``lift_per_span_N_per_m`` (both chordwise panels of the strip, per unit span),
  ``sectional_cl``, ``twist_deg`` (strip mean), ``spar_radius_m``, ``spar_wall_thickness_m`` and
  ``von_mises_over_allowable`` (largest of the element's two ends; <= 1 is safe);
- ``planform``: baseline and optimum leading and trailing edges of the half wing.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from uav_pyomo.results.plots import (
    controls_figure,
    planform_figure,
    power_energy_figure,
    spanwise_figure,
    trajectory_figure,
)
from uav_pyomo.results.tables import design_table
from uav_pyomo.scenarios.airframe import SIZING
from uav_pyomo.solver import ReverseTape

JOULE_PER_WH = 3600.0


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
              aero.tail.span.name: cfg.tail.span_m, aero.tail.root_chord.name: cfg.tail.root_chord_m,
              scenario.airframe.block.mass.battery_mass.name: cfg.battery.mass_kg}
    incidence = math.radians(cfg.wing.incidence_deg)
    for k, twist in enumerate(cfg.wing.twist_cp_deg):
        values[aero.wing.twist_cp[k].name] = math.radians(twist) + incidence
    for k, r in enumerate(cfg.wing.spar.radius_cp_m):
        values[aero.spar.radius_cp[k].name] = r
    for k, t in enumerate(cfg.wing.spar.thickness_cp_m):
        values[aero.spar.thickness_cp[k].name] = t
    return values


def trajectory_table(scenario, values: _Values | None = None) -> pd.DataFrame:
    value = values or _Values()
    phase = scenario.phase
    b = phase.block
    craft = b.aircraft
    airframe = scenario.airframe
    vlm = airframe.block.aero.vlm
    capacity = value(craft.battery_energy_capacity)
    soc0 = scenario.config.mission.initial_state.state_of_charge
    weight = value(airframe.block.mass.weight)
    duration = value(b.duration)
    rows = []
    for c, (_, n) in airframe.conditions.items():
        energy = value(b.battery_energy_used[n])
        speed = value(b.airspeed[n])
        thrust, power = value(craft.thrust[n]), value(craft.battery_power[n])
        lift, drag = value(craft.lift[n]), value(craft.drag[n])
        rows.append({
            "node": c, "time_s": n * duration, "distance_m": value(b.distance[n]),
            "altitude_m": value(b.altitude[n]), "airspeed_m_per_s": speed,
            "flight_path_angle_deg": math.degrees(value(b.flight_path_angle[n])),
            "battery_energy_used_W_h": energy / JOULE_PER_WH,
            "state_of_charge": soc0 - energy / capacity,
            "alpha_deg": math.degrees(value(b.angle_of_attack[n])), "throttle": value(b.throttle[n]),
            "tail_incidence_deg": math.degrees(value(airframe.block.aero.tail_incidence[c])),
            "CL": value(vlm.CL[c]), "CD": value(vlm.CD[c]), "lift_to_drag": lift / drag,
            "lift_N": lift, "drag_N": drag, "thrust_N": thrust, "battery_power_W": power,
            "battery_current_A": value(craft.battery_current[n]),
            "propulsive_efficiency": thrust * speed / power if power > 0 else math.nan,
            "load_factor": lift / weight,
        })
    return pd.DataFrame(rows)


def spanwise_table(scenario, values: _Values | None = None) -> pd.DataFrame:
    value = values or _Values()
    aero = scenario.airframe.block.aero
    vlm, spar, wing = aero.vlm, aero.spar, aero.wing
    surface = vlm.surface["wing"]
    allowable = value(spar.allowable_stress)
    strips = list(surface.strips)
    mesh = _mesh(wing)
    y_centre = 0.5 * (mesh[0, :-1, 1] + mesh[0, 1:, 1])
    rows = []
    for c in aero.vlm.conditions:
        alpha = value(vlm.alpha[c])
        for j in strips:
            lift = sum(-value(surface.panel_force[c, i, j, 0]) * math.sin(alpha)
                       + value(surface.panel_force[c, i, j, 2]) * math.cos(alpha) for i in surface.chordwise_panels)
            stress = max(value(spar.von_mises_stress[c, j, end]) for end in spar.ends)
            rows.append({
                "node": c, "strip": j, "y_m": y_centre[j],
                "lift_per_span_N_per_m": lift / value(wing.strip_width[j]),
                "sectional_cl": value(surface.sectional_cl[c, j]),
                "twist_deg": math.degrees(0.5 * (value(wing.twist[j]) + value(wing.twist[j + 1]))),
                "spar_radius_m": value(spar.radius[j]), "spar_wall_thickness_m": value(spar.thickness[j]),
                "von_mises_over_allowable": stress / allowable,
            })
    return pd.DataFrame(rows)


def _mesh(surface) -> np.ndarray:
    from uav_pyomo.blocks.geometry import mesh_values

    return mesh_values(surface)


def _planform(config) -> pd.DataFrame:
    """Half-wing leading and trailing edge of a configuration's wing (numpy geometry)."""
    from uav_pyomo.blocks.geometry import surface_mesh

    wing = config.wing
    ny = 11
    twist = np.zeros(ny)
    mesh = surface_mesh(2, ny, wing.span_m, wing.root_chord_m, wing.taper, math.radians(wing.sweep_deg),
                        math.radians(wing.dihedral_deg), twist, wing.root_leading_edge_x_m,
                        wing.root_leading_edge_z_m)
    return pd.DataFrame({"y_m": mesh[0, :, 1], "x_leading_edge_m": mesh[0, :, 0],
                         "x_trailing_edge_m": mesh[-1, :, 0]})


def planform_table(scenario) -> pd.DataFrame:
    aero = scenario.airframe.block.aero
    mesh = _mesh(aero.wing)
    optimum = pd.DataFrame({"y_m": mesh[0, :, 1], "x_leading_edge_m": mesh[0, :, 0],
                            "x_trailing_edge_m": mesh[-1, :, 0]})
    baseline = _planform(scenario.config)
    return pd.concat([baseline.assign(design="baseline"), optimum.assign(design="optimum")],
                     ignore_index=True)


def scenario_tables(scenario) -> dict:
    airframe = scenario.airframe
    variables = [var for _, var, _ in airframe.design_variables()]
    if not any(var is airframe.block.mass.battery_mass for var in variables):
        variables.append(airframe.block.mass.battery_mass)
    values = _Values()
    return {
        "design": design_table(variables, baseline=baseline_values(scenario)),
        "trajectory": trajectory_table(scenario, values),
        "spanwise": spanwise_table(scenario, values),
        "planform": planform_table(scenario),
    }


def scenario_figures(scenario) -> dict:
    values = _Values()
    trajectory = trajectory_table(scenario, values)
    spanwise = spanwise_table(scenario, values)
    nodes = [trajectory["node"].iloc[0], trajectory["node"].iloc[len(trajectory) // 2], SIZING]
    planform = planform_table(scenario)
    return {
        "trajectory_plot": trajectory_figure(trajectory),
        "controls_plot": controls_figure(trajectory),
        "power_energy_plot": power_energy_figure(trajectory),
        "spanwise_lift_plot": spanwise_figure(spanwise, nodes=nodes),
        "planform_plot": planform_figure({name: group for name, group in planform.groupby("design")}),
    }


def scenario_summary(scenario) -> dict:
    airframe = scenario.airframe
    mass = airframe.block.mass
    phase = scenario.phase
    value = _Values()
    spanwise = spanwise_table(scenario, value)
    trajectory = trajectory_table(scenario, value)
    return {
        "problem": scenario.problem, "objective_name": scenario.objective,
        "phase": scenario.phase_name, "duration_s": value(phase.block.duration),
        "battery_energy_used_W_h": value(phase.final("battery_energy_used")) / JOULE_PER_WH,
        "final_distance_m": value(phase.final("distance")),
        "total_mass_kg": value(mass.total_mass), "spar_mass_kg": value(mass.spar_mass),
        "battery_mass_kg": value(mass.battery_mass), "cg_x_m": value(mass.cg_x),
        "wing_span_m": value(airframe.block.aero.wing.span),
        "max_von_mises_over_allowable": float(spanwise["von_mises_over_allowable"].max()),
        "min_state_of_charge": float(trajectory["state_of_charge"].min()),
        "conditions": len(airframe.block.conditions),
        "wing_mesh": list(airframe.options.wing_mesh),
        "tail_mesh": list(airframe.options.resolved_tail_mesh),
        "nfe": phase.config.transcription.nfe, "ncp": phase.config.transcription.ncp,
        # where the initialization started: the coarse optimum's objective, or None (polar)
        "coarse_start_objective": scenario.coarse_objective,
        "timings_s": dict(scenario.timings),
    }
