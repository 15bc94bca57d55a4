"""The package as a user installs it: every subpackage and the shipped data in the wheel."""

from __future__ import annotations

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_for_the_wheel():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(init.parent.relative_to(ROOT).parts)
             for init in (ROOT / "uav_pyomo").rglob("__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to pyproject's [tool.setuptools] packages"
    assert {"uav_pyomo.data", "uav_pyomo.data.airfoils"} <= listed


def test_the_default_data_is_read_from_the_package():
    from uav_pyomo.config import DATA_FILES, default_data_dir

    assert all((default_data_dir() / name).is_file() for name in DATA_FILES)


@pytest.mark.slow
def test_the_wheel_carries_the_data(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "--quiet", "--wheel-dir", str(tmp_path), str(ROOT)], check=True,
                   capture_output=True)
    (wheel,) = tmp_path.glob("uav_pyomo-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    data = {f"uav_pyomo/data/{name}" for name in
            ("baseline.toml", "propulsion.toml", "materials.toml", "mission.toml",
             "airfoils/sd7037.toml", "airfoils/naca0009.toml")}
    assert data <= names
    assert "uav_pyomo/cli.py" in names and "uav_pyomo/scenarios/run.py" in names


def test_importing_the_package_loads_no_modelling_stack():
    """``import uav_pyomo`` stays light: the heavy modules load where they are first used
    (measured: benchmarks/bench_imports.py)."""
    code = ("import sys, uav_pyomo; "
            "print(sorted(m for m in ('casadi', 'cyipopt', 'pandas', 'pyomo.environ', 'matplotlib')"
            " if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.strip()
    assert loaded == "[]"
