"""Results: pandas tables, plots and result files.

- :mod:`uav_pyomo.results.tables`: design, time-series, IPOPT-history and KKT tables, with the
  units in the column names (``airspeed_m_per_s``);
- :mod:`uav_pyomo.results.sensitivity`: post-optimal sensitivities of the optimal objective to
  requirements (stated as the user states them: :class:`Requirement`) and active bounds, from
  the multipliers;
- :mod:`uav_pyomo.results.files`: atomic results folders (CSV, JSON summary, PNG);
- :mod:`uav_pyomo.results.plots`: matplotlib figures of the tables (imported on demand).
"""

from uav_pyomo.results.files import config_hash, package_versions, run_summary, write_results
from uav_pyomo.results.sensitivity import (
    Requirement,
    finite_difference_sensitivity,
    requirement_gradient,
    sensitivity_table,
)
from uav_pyomo.results.tables import (
    column_name,
    design_table,
    history_table,
    kkt_tables,
    time_series_table,
)

__all__ = [
    "Requirement",
    "column_name",
    "config_hash",
    "design_table",
    "finite_difference_sensitivity",
    "history_table",
    "kkt_tables",
    "package_versions",
    "requirement_gradient",
    "run_summary",
    "sensitivity_table",
    "time_series_table",
    "write_results",
]
