"""Study descriptions shipped with the package: TOML files read by
:func:`uav_pyomo.scenarios.study_description.load_study` (e.g. ``uav-pyomo run --study
dtp_min_energy``)."""

from __future__ import annotations

import importlib.resources
from pathlib import Path


def shipped_studies() -> dict[str, Path]:
    """The shipped descriptions (``uav_pyomo/studies/*.toml``) by name (their file stem)."""
    folder = Path(str(importlib.resources.files("uav_pyomo.studies")))
    return {path.stem: path for path in sorted(folder.glob("*.toml"))}
