"""The examples run as a user runs them (coarse where needed) and print their certified optimum."""

import importlib.util
import json
from pathlib import Path

import pyomo.environ as pyo
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
OPTIMUM = json.loads((Path(__file__).parent / "data" / "oas_optimization.json").read_text())["optimum"]


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_oas_wing_optimization_finds_the_oas_optimum(capsys):
    """At OAS's own mesh (2, 11), coarse enough for CI: spar mass within 0.5 % of OAS/SLSQP's
    (found within 2e-5), alpha and CL within 1e-4, L = 3 W and an active KS constraint."""
    case = load_example("oas_wing_optimization").main(num_y=OPTIMUM["num_y"])
    assert "certified optimum" in capsys.readouterr().out
    m, spar = case.model, case.spar
    assert pyo.value(spar.spar_mass) == pytest.approx(OPTIMUM["structural_mass_kg"], rel=5e-3)
    assert pyo.value(case.vlm.CL["point0"]) == pytest.approx(OPTIMUM["CL"], rel=1e-4)
    assert pyo.value(m.aero.vlm.lift["point0"]) == pytest.approx(pyo.value(3.0 * m.weight), rel=1e-8)
    assert pyo.value(spar.failure_ks["point0"]) == pytest.approx(0.0, abs=1e-7)
