"""Airfoil data preparation (not a discipline block).

:mod:`uav_pyomo.airfoils.fit_polars` turns NeuralFoil polars into the smooth section-polar fits that
:mod:`uav_pyomo.blocks.section_polar` reads from ``data/airfoils/*.toml``. NeuralFoil is an optional
dependency (``pip install -e ".[airfoils]"``), imported only when the tool runs: the package, its
models and its tests use the shipped TOML files without it.
"""
