"""Wing results as numbers and pandas tables: surface coefficients, strip loads, spar results.

:func:`vlm_arrays` and :func:`aerostructure_arrays` read a solved VLM block or coupled
aerostructure block (one dict of numpy values per flight condition;
:func:`spar_arrays_by_condition` is the spar part, from
:func:`uav_pyomo.blocks.structures.spar_results`); the analysis path
(:func:`uav_pyomo.scenarios.wing_case.analyze`) produces the same dicts, and :func:`wing_tables`
turns either into DataFrames with the units in the column names (angles in degrees).

Keys of a condition's dict: ``alpha_rad``, ``CL``, ``CDi``, ``CDv``, ``CD``, ``CM``, ``lift_N``,
``drag_N``, ``reference_area_m2``; per strip of the half surface (tip first) ``strip_y_m`` (jig
quarter-chord mid-strip), ``strip_width_m``, ``strip_chord_m`` (jig), ``strip_lift_N``,
``strip_drag_N`` (induced), ``sectional_cl``; with a spar, per node ``node_y_m``,
``displacement_m[n, 3]``, ``rotation_rad[n, 3]``, ``nodal_force_N[n, 3]``, ``nodal_moment_N_m[n, 3]``
(the aerodynamic loads on the spar), per element ``radius_m``, ``thickness_m``,
``von_mises_Pa[ne, 2]`` (both ends), and ``allowable_stress_Pa``, ``spar_mass_kg``.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pyomo.environ as pyo

from uav_pyomo.blocks.structures import spar_results

__all__ = ["vlm_arrays", "aerostructure_arrays", "spar_arrays_by_condition", "wing_tables"]

AXIS_NAMES = ("x", "y", "z")


def vlm_arrays(vlm: pyo.Block, surface: str, geometry: pyo.Block | None = None) -> dict:
    """Aerodynamic numbers of surface ``surface`` of a VLM block, per condition.

    ``geometry``: the lifting-surface block of the surface, for the strip positions (default: the
    VLM block's parent's ``wing``).
    """
    geometry = geometry if geometry is not None else vlm.parent_block().wing
    sb = vlm.surface[surface]
    strips = list(sb.strips)
    nx = len(geometry.chordwise_nodes)
    quarter_y = [pyo.value(0.75 * geometry.mesh[0, j, 1] + 0.25 * geometry.mesh[nx - 1, j, 1])
                 for j in geometry.spanwise_nodes]
    fixed = {"strip_y_m": 0.5 * (np.array(quarter_y[1:]) + np.array(quarter_y[:-1])),
             "strip_width_m": np.array([pyo.value(geometry.strip_width[j]) for j in strips]),
             "strip_chord_m": np.array([pyo.value(geometry.strip_chord[j]) for j in strips])}
    out = {}
    for c in vlm.conditions:
        q_s = pyo.value(vlm.dynamic_pressure[c] * vlm.reference_area)
        out[c] = {"alpha_rad": pyo.value(vlm.alpha[c]), "CL": pyo.value(vlm.CL[c]), "CDi": pyo.value(vlm.CDi[c]),
                  "CDv": pyo.value(vlm.CDv[c]), "CD": pyo.value(vlm.CD[c]), "CM": pyo.value(vlm.CM[c]),
                  "lift_N": pyo.value(vlm.lift[c]), "drag_N": pyo.value(vlm.drag[c]),
                  "reference_area_m2": q_s / pyo.value(vlm.dynamic_pressure[c]),
                  "strip_lift_N": np.array([pyo.value(sb.strip_lift[c, j]) for j in strips]),
                  "strip_drag_N": np.array([pyo.value(sb.strip_drag[c, j]) for j in strips]),
                  "sectional_cl": np.array([pyo.value(sb.sectional_cl[c, j]) for j in strips]), **fixed}
    return out


def spar_arrays_by_condition(spar: pyo.Block) -> dict:
    """:func:`uav_pyomo.blocks.structures.spar_results` of a solved tube-spar block at each of
    its conditions, as the dicts of this module (keys as in the module docstring)."""
    conditions = list(dict.fromkeys(index[0] for index in spar.displacement))
    out = {}
    for c in conditions:
        r = spar_results(spar, c)
        out[c] = {"node_y_m": r.node_position_m[:, 1], "displacement_m": r.displacement_m,
                  "rotation_rad": r.rotation_rad, "nodal_force_N": r.nodal_force_N,
                  "nodal_moment_N_m": r.nodal_moment_N_m, "radius_m": r.radius_m,
                  "thickness_m": r.thickness_m, "von_mises_Pa": r.von_mises_Pa,
                  "allowable_stress_Pa": r.allowable_stress_Pa, "spar_mass_kg": r.spar_mass_kg}
    return out


def aerostructure_arrays(aero: pyo.Block, surface: str = "wing") -> dict:
    """:func:`vlm_arrays` and :func:`spar_arrays_by_condition` of a coupled aerostructure block,
    per condition."""
    aerodynamics, spar = vlm_arrays(aero.vlm, surface, aero.wing), spar_arrays_by_condition(aero.spar)
    return {c: {**aerodynamics[c], **spar[c]} for c in aerodynamics}


def wing_tables(arrays: dict) -> dict:
    """DataFrames of per-condition arrays: 'surface' (one row per condition), 'strips' (condition,
    strip), and with a spar 'spar_nodes' (condition, node) and 'spar_elements' (condition, element)."""
    surface_rows, strips, nodes, elements = [], [], [], []
    for c, a in arrays.items():
        surface_rows.append({"condition": c, "alpha_deg": math.degrees(a["alpha_rad"]), "CL": a["CL"],
                             "CDi": a["CDi"], "CDv": a["CDv"], "CD": a["CD"], "CM": a["CM"], "lift_N": a["lift_N"],
                             "drag_N": a["drag_N"], "reference_area_m2": a["reference_area_m2"],
                             **({"spar_mass_kg": a["spar_mass_kg"]} if "spar_mass_kg" in a else {})})
        strips.append(pd.DataFrame({"condition": c, "strip": np.arange(len(a["strip_y_m"])),
                                    "y_m": a["strip_y_m"], "width_m": a["strip_width_m"], "chord_m": a["strip_chord_m"],
                                    "lift_N": a["strip_lift_N"], "drag_induced_N": a["strip_drag_N"],
                                    "cl": a["sectional_cl"]}))
        if "displacement_m" not in a:
            continue
        node = {"condition": c, "node": np.arange(len(a["node_y_m"])), "y_m": a["node_y_m"]}
        for key, unit, name in (("displacement_m", "m", "displacement"), ("rotation_rad", "rad", "rotation"),
                                ("nodal_force_N", "N", "force"), ("nodal_moment_N_m", "N_m", "moment")):
            node.update({f"{name}_{axis}_{unit}": a[key][:, k] for k, axis in enumerate(AXIS_NAMES)})
        nodes.append(pd.DataFrame(node))
        stress = a["von_mises_Pa"].max(axis=1)
        elements.append(pd.DataFrame({"condition": c, "element": np.arange(len(a["radius_m"])),
                                      "radius_m": a["radius_m"], "thickness_m": a["thickness_m"],
                                      "von_mises_max_Pa": stress,
                                      "stress_over_allowable": stress / a["allowable_stress_Pa"]}))
    tables = {"surface": pd.DataFrame(surface_rows), "strips": pd.concat(strips, ignore_index=True)}
    if nodes:
        tables["spar_nodes"] = pd.concat(nodes, ignore_index=True)
        tables["spar_elements"] = pd.concat(elements, ignore_index=True)
    return tables
