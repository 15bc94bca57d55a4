"""Solver layer: any Pyomo model -> CasADi SX -> IPOPT through cyipopt, plus the KKT certificate.

This layer knows nothing of aircraft. ``import uav_pyomo`` registers the solver with Pyomo as
``SolverFactory('cyipopt_casadi')``; :func:`solve` is the same solve as a plain function.
``README.md`` in this folder draws the chain from a Pyomo model to IPOPT's callbacks.
"""

from uav_pyomo.solver.convert import UnsupportedExpressionError
from uav_pyomo.solver.cyipopt_solver import (
    SOLVER_NAME,
    CyipoptCasadiResults,
    CyipoptCasadiSolver,
    Multipliers,
    solve,
    termination_text,
)
from uav_pyomo.solver.diagnostics import (
    StructuralReport,
    constraint_violations,
    degrees_of_freedom,
    structural_analysis,
)
from uav_pyomo.solver.interruption import ipopt_running, stop_when
from uav_pyomo.solver.kkt import KKTReport, assert_kkt, kkt_certificate
from uav_pyomo.solver.nlp import CasadiNLP, FeasibilityProblem
from uav_pyomo.solver.pyomo_ad import ReverseTape

__all__ = [
    "SOLVER_NAME",
    "CasadiNLP",
    "CyipoptCasadiResults",
    "CyipoptCasadiSolver",
    "KKTReport",
    "FeasibilityProblem",
    "Multipliers",
    "ReverseTape",
    "StructuralReport",
    "UnsupportedExpressionError",
    "assert_kkt",
    "constraint_violations",
    "degrees_of_freedom",
    "ipopt_running",
    "kkt_certificate",
    "solve",
    "stop_when",
    "structural_analysis",
    "termination_text",
]
