"""The shipped data: the baseline aircraft, propulsion chain, materials and mission (TOML).

This folder is the package ``uav_pyomo.data`` (``pyproject.toml`` maps it), so that a wheel
carries it and :func:`uav_pyomo.config.default_data_dir` finds it with ``importlib.resources``.
"""
