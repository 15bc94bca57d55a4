"""Coupled design and trajectory optimization of a small electric UAV as one Pyomo NLP.

Importing the package registers the ``cyipopt_casadi`` solver with Pyomo's ``SolverFactory``.
Models are built by functions and classes in the subpackages; nothing is built at import time.
The modelling stack (Pyomo's expression system, CasADi, cyipopt, pandas) is imported where it is
first used, so that ``import uav_pyomo`` and ``uav-pyomo --help`` stay fast.
"""

from pyomo.opt import SolverFactory

__version__ = "0.1.0"

__all__ = ["CyipoptCasadiSolver", "assert_kkt", "kkt_certificate", "solve", "__version__"]

_SOLVER_EXPORTS = ("CyipoptCasadiSolver", "assert_kkt", "kkt_certificate", "solve")


class _CyipoptCasadiSolverFactory:
    """Stands in for :class:`uav_pyomo.solver.CyipoptCasadiSolver` in Pyomo's ``SolverFactory``
    until the solver module is imported (which registers the real class under the same name)."""

    def __new__(cls, **kwds):
        from uav_pyomo.solver import CyipoptCasadiSolver

        return CyipoptCasadiSolver(**kwds)


SolverFactory.register("cyipopt_casadi", doc="IPOPT (cyipopt) on a CasADi conversion of the model")(
    _CyipoptCasadiSolverFactory)


def __getattr__(name):
    if name in _SOLVER_EXPORTS:
        import uav_pyomo.solver

        return getattr(uav_pyomo.solver, name)
    raise AttributeError(f"module 'uav_pyomo' has no attribute {name!r}")
