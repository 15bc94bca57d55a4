"""Study descriptions shipped with the package (TOML; read by
:func:`uav_pyomo.scenarios.study_description.load_study`, e.g. ``uav-pyomo run --study
dtp_min_energy``)."""
