"""Section polars from airfoil data (issue 18 item 1): the shipped fits against NeuralFoil points,
the Pyomo block against its numpy twin, the stall constraint at an optimum, and the fitting tool on
an analytic polar (NeuralFoil is not needed to run these tests)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyomo.environ as pyo
import pytest
from pyomo.util.check_units import assert_units_consistent

import uav_pyomo  # noqa: F401  (registers SolverFactory("cyipopt_casadi"))
from uav_pyomo.airfoils import fit_polars
from uav_pyomo.blocks.section_polar import (build_section_polar, load_section_polar,
                                            section_cd_numpy, section_cl_max_numpy,
                                            section_cl_min_numpy)
from uav_pyomo.config import ConfigError
from uav_pyomo.solver import assert_kkt

ROOT = Path(__file__).resolve().parents[1]
AIRFOILS = ("sd7037", "naca0009")


def polar(name, **options):
    return load_section_polar(ROOT / "data" / "airfoils" / f"{name}.toml", **options)


def neuralfoil_samples(name):
    """NeuralFoil points off the fit grid, written once by the command stored in the file."""
    return json.loads((ROOT / "tests" / "data" / f"neuralfoil_samples_{name}.json").read_text())


@pytest.mark.parametrize("name", AIRFOILS)
def test_fit_reproduces_neuralfoil_samples_within_the_stored_fit_error(name):
    config = polar(name)
    samples = neuralfoil_samples(name)["samples"]
    cl = np.array([s["cl"] for s in samples])
    cd = np.array([s["cd"] for s in samples])
    reynolds = np.array([s["reynolds"] for s in samples])
    assert len(samples) >= 20
    assert np.all((reynolds >= config.reynolds_range[0]) & (reynolds <= config.reynolds_range[1]))

    error = section_cd_numpy(config, cl, reynolds) - cd
    assert np.max(np.abs(error)) <= config.fit_error.profile_drag_max_abs
    assert np.max(np.abs(error / cd)) <= config.fit_error.profile_drag_max_rel
    # The samples lie on NeuralFoil's attached branch: inside the fitted limits up to their error.
    assert np.all(cl <= section_cl_max_numpy(config, reynolds) + config.fit_error.cl_max_max_abs)
    assert np.all(cl >= section_cl_min_numpy(config, reynolds) - config.fit_error.cl_min_max_abs)


@pytest.mark.parametrize("name", AIRFOILS)
def test_cl_max_increases_with_reynolds_number_over_the_envelope(name):
    config = polar(name)
    cl_max = section_cl_max_numpy(config, np.geomspace(*config.reynolds_range, 200))
    assert np.all(np.diff(cl_max) > 0.0)
    # Low-Reynolds-number sections of this class stall between cl 0.7 and 1.6 (UIUC low-speed tests).
    assert 0.7 < cl_max[0] < cl_max[-1] < 1.6


def test_symmetric_tail_section_has_even_drag_and_mirrored_stall_limits():
    config = polar("naca0009")
    reynolds = np.geomspace(*config.reynolds_range, 7)[:, None]
    cl = np.linspace(0.0, 0.8, 9)[None, :]
    np.testing.assert_allclose(section_cd_numpy(config, -cl, reynolds),
                               section_cd_numpy(config, cl, reynolds), rtol=1e-12)
    np.testing.assert_allclose(section_cl_min_numpy(config, reynolds),
                               -section_cl_max_numpy(config, reynolds), rtol=1e-12)


def polar_model(config, points):
    """Free cl and Re per (condition, strip) point, valued at ``points`` {index: (cl, Re)}."""
    model = pyo.ConcreteModel()
    model.points = pyo.Set(initialize=list(points), dimen=2)
    model.section = pyo.Block()
    build_section_polar(model.section, model.points, config)
    for index, (cl, reynolds) in points.items():
        model.section.sectional_cl[index].value = cl
        model.section.reynolds_number[index].value = reynolds
    return model


@pytest.mark.parametrize("name", AIRFOILS)
def test_pyomo_expressions_equal_the_numpy_twin_with_consistent_units(name):
    config = polar(name)
    rng = np.random.default_rng(7)
    reynolds = np.exp(rng.uniform(*np.log(config.reynolds_range), 12))
    fraction = rng.uniform(0.0, 1.0, 12)
    cl = (section_cl_min_numpy(config, reynolds)
          + fraction * (section_cl_max_numpy(config, reynolds) - section_cl_min_numpy(config, reynolds)))
    points = {(c, j): (cl[3 * c + j], reynolds[3 * c + j]) for c in range(4) for j in range(3)}
    model = polar_model(config, points)
    assert_units_consistent(model)
    assert all(v.get_units() is not None for v in model.component_objects(pyo.Var, descend_into=True))
    assert all(c.doc for c in model.component_objects(pyo.Constraint, descend_into=True))

    block = model.section
    for index, (cl_k, reynolds_k) in points.items():
        assert pyo.value(block.cl_max[index]) == pytest.approx(
            section_cl_max_numpy(config, reynolds_k), rel=1e-12)
        assert pyo.value(block.cl_min[index]) == pytest.approx(
            section_cl_min_numpy(config, reynolds_k), rel=1e-12)
        assert pyo.value(block.profile_drag_coefficient[index]) == pytest.approx(
            section_cd_numpy(config, cl_k, reynolds_k), rel=1e-12)
        assert pyo.value(block.stall_margin[index].body) <= pyo.value(block.stall_margin[index].upper)


def test_inputs_from_other_components_become_expressions_of_them():
    config = polar("sd7037")
    model = pyo.ConcreteModel()
    model.conditions = pyo.Set(initialize=["launch", "cruise"])
    model.cl = pyo.Var(model.conditions, initialize=0.8, units=pyo.units.dimensionless)
    model.reynolds = pyo.Param(model.conditions, initialize={"launch": 1.2e5, "cruise": 2.5e5},
                               units=pyo.units.dimensionless)
    model.section = pyo.Block()
    build_section_polar(model.section, model.conditions, config, sectional_cl=model.cl,
                        reynolds_number=model.reynolds)
    assert not list(model.section.component_objects(pyo.Var))
    assert_units_consistent(model)
    assert pyo.value(model.section.profile_drag_coefficient["cruise"]) == pytest.approx(
        section_cd_numpy(config, 0.8, 2.5e5), rel=1e-12)


def test_stall_constraint_is_active_when_lift_is_maximised():
    """Maximise the sectional cl at three points: two at fixed Re, one with Re free up to 6e5."""
    margin = 0.05
    config = polar("sd7037", stall_margin=margin)
    fixed = {(0, 0): 1.0e5, (0, 1): 3.0e5}
    model = polar_model(config, {**{k: (0.5, re) for k, re in fixed.items()}, (1, 0): (0.5, 2e5)})
    section = model.section
    for index, reynolds in fixed.items():
        section.reynolds_number[index].fix(reynolds)
    section.reynolds_number[1, 0].setlb(5e4)
    section.reynolds_number[1, 0].setub(6e5)
    model.lift = pyo.Objective(expr=sum(section.sectional_cl.values()), sense=pyo.maximize)
    model.dual = pyo.Suffix(direction=pyo.Suffix.IMPORT)

    results = pyo.SolverFactory("cyipopt_casadi").solve(model, options={"tol": 1e-10})
    assert pyo.check_optimal_termination(results)
    assert_kkt(model, results)

    expected = {**fixed, (1, 0): 6e5}
    for index, reynolds in expected.items():
        assert pyo.value(section.reynolds_number[index]) == pytest.approx(reynolds, rel=1e-8)
        cl_max = section_cl_max_numpy(config, reynolds)
        assert pyo.value(section.sectional_cl[index]) == pytest.approx(cl_max - margin, abs=1e-8)
        # Active: one more unit of cl_max buys one unit of objective.
        assert abs(model.dual[section.stall_margin[index]]) == pytest.approx(1.0, rel=1e-6)
        assert abs(model.dual[section.negative_stall_margin[index]]) < 1e-8


def write_bad_copy(tmp_path, name, old, new):
    text = (ROOT / "data" / "airfoils" / f"{name}.toml").read_text()
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new))
    return path


def test_loader_names_the_bad_field(tmp_path):
    missing = write_bad_copy(tmp_path, "sd7037", "cl_max_coefficients =", "cl_max_coefficientz =")
    with pytest.raises(ConfigError, match=r"sd7037\.toml: fit\.cl_max_coefficients"):
        load_section_polar(missing)
    inverted = write_bad_copy(tmp_path, "sd7037", "cl_max_coefficients = [1.",
                              "cl_max_coefficients = [-1.")
    with pytest.raises(ConfigError, match=r"fit\.cl_min_coefficients.*below cl_max"):
        load_section_polar(inverted)
    with pytest.raises(ConfigError, match=r"stall_margin.*allowed range \[0, 0\.5\]"):
        polar("sd7037", stall_margin=0.7)


def test_envelope_reynolds_numbers_match_isa_table_values():
    """Kinematic viscosity from the ISA tables: 1.4607e-5 m^2/s at sea level, 1.8628e-5 at 3000 m."""
    low, high = fit_polars.ReynoldsEnvelope().reynolds_range()
    assert low == pytest.approx(0.1 * 8.0 / 1.8628e-5, rel=2e-3)
    assert high == pytest.approx(0.4 * 30.0 / 1.4607e-5, rel=2e-3)
    assert fit_polars.round_outward(low, high) == (40000.0, 900000.0)


def test_fitting_tool_recovers_an_analytic_polar_and_round_trips_through_toml(tmp_path):
    """A symmetric section with cl = cl_max(Re) sin(pi alpha / (2 alpha_stall)) and a polynomial cd:
    the fit must return the generating coefficients, and the TOML must load back to the same model."""
    options = fit_polars.FitOptions(alpha_range_deg=(-20.0, 20.0), reynolds_count=9,
                                    drag_cl_degree=2, drag_log_reynolds_degree=1)
    alpha = options.alpha_grid_deg()
    reynolds = np.geomspace(5e4, 5e5, options.reynolds_count)
    x = np.log10(reynolds)[:, None] - options.log10_reynolds_reference
    cl_max = 1.0 + 0.1 * x
    cl = cl_max * np.sin(math.pi * alpha[None, :] / 24.0)  # stalls at +-12 deg
    beyond_stall = np.abs(alpha[None, :]) > 12.0
    cd = 0.008 - 0.002 * x + 0.02 * cl**2 + np.where(beyond_stall, 0.05, 0.0)
    sweep = fit_polars.PolarSweep(alpha, reynolds, cl, cd, np.zeros_like(cl), np.ones_like(cl))
    fit = fit_polars.fit_section_polar(sweep, options, symmetric=True)

    np.testing.assert_allclose(fit.cl_max, [1.0, 0.1, 0.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(fit.profile_drag, [[0.008, -0.002], [0.0, 0.0], [0.02, 0.0]], atol=1e-10)
    assert fit.errors["profile_drag"]["max_rel"] < 1e-8

    geometry = fit_polars.AirfoilGeometry("analytic", 0.09, 0.3, 0.09, 0.0)
    path = tmp_path / "analytic.toml"
    fit_polars.write_fit_toml(path, fit, geometry, "test", "test", fit_polars.ReynoldsEnvelope(),
                              options, "python -m uav_pyomo.airfoils.fit_polars ...", {})
    config = load_section_polar(path)
    assert config.reynolds_range == pytest.approx((5e4, 5e5))
    assert section_cd_numpy(config, 0.5, 2e5) == pytest.approx(
        0.008 - 0.002 * (math.log10(2e5) - 5.5) + 0.02 * 0.25, rel=1e-8)


def test_package_imports_neither_neuralfoil_nor_aerosandbox():
    code = ("import sys, uav_pyomo.airfoils.fit_polars, uav_pyomo.blocks.section_polar; "
            "print(sorted({'neuralfoil', 'aerosandbox'} & set(sys.modules)))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


@pytest.mark.parametrize("name", AIRFOILS)
def test_stored_command_regenerates_the_shipped_fit(name, tmp_path):
    """Only where the optional NeuralFoil is installed: the TOML's command reproduces its fit."""
    pytest.importorskip("neuralfoil")
    import shlex
    import tomllib

    shipped_path = ROOT / "data" / "airfoils" / f"{name}.toml"
    shipped = tomllib.loads(shipped_path.read_text())
    arguments = shlex.split(shipped["generation"]["command"])[3:]  # after "python -m <module>"
    arguments[arguments.index("--out") + 1] = str(tmp_path / f"{name}.toml")
    assert fit_polars.main(arguments) == 0
    regenerated = tomllib.loads((tmp_path / f"{name}.toml").read_text())
    assert regenerated["fit"] == shipped["fit"]
    assert regenerated["fit_error"] == shipped["fit_error"]
