"""Shared test configuration: test kinds, worker groups, and fixtures used by several files.

Kinds (markers, one per test file, listed here so that each file's kind is stated once):

- ``unit``: functions and small blocks against closed forms or stored numbers, seconds in all;
- ``component``: one discipline block, the solver path or the trajectory layer on small models;
- ``integration``: scenarios, the command line and the installed package end to end.

``slow`` marks the long tests inside any kind (set in the files); ``pytest -m "not slow"`` builds
no full scenario. Tests run on one worker per core (pytest-xdist ``loadgroup``): a file's tests
stay on one worker, so that its session fixtures (solved scenarios) are shared as in a serial
run, except the scenario tests, whose climbs and cruises are two groups on two workers.
"""

from __future__ import annotations

import pytest

KINDS = {
    "unit": ("test_atmosphere.py", "test_config.py", "test_conventions.py", "test_geometry.py",
             "test_mass_balance.py", "test_propulsion.py", "test_evaluation.py",
             "test_section_polar.py", "test_standard_atmosphere.py", "test_interpolation.py"),
    "component": ("test_vlm.py", "test_vlm_rotation.py", "test_structures.py", "test_transfer.py",
                  "test_aerostruct_linear.py", "test_aerostruct_optimization.py",
                  "test_solver.py", "test_templates.py", "test_row_templates.py",
                  "test_template_declarations.py", "test_jacobian.py", "test_diagnostics.py",
                  "test_dynamics.py", "test_sensitivity.py", "test_resimulation.py",
                  "test_trajectory.py", "test_results.py", "test_wing_case.py"),
    "integration": ("test_scenarios.py", "test_cli.py", "test_interruption.py",
                    "test_packaging.py", "test_studies.py", "test_examples.py"),
}
KIND_OF_FILE = {name: kind for kind, names in KINDS.items() for name in names}
#: The scenario tests of the cruise (range) objective: their own worker group.
CRUISE_WORDS = ("max_range", "cruise")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        kind = KIND_OF_FILE.get(name)
        if kind is None:
            raise pytest.UsageError(f"{name}: add it to one of the kinds in tests/conftest.py")
        item.add_marker(getattr(pytest.mark, kind))
        group = name
        if name == "test_scenarios.py":
            group += "::cruise" if any(w in item.nodeid for w in CRUISE_WORDS) else "::climb"
        item.add_marker(pytest.mark.xdist_group(group))
