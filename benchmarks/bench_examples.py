"""Examples benchmark: the level-flight minimum-energy study (issue 26) at its stated setting.

CI runs ``examples/level_flight_min_energy.py`` at its coarse setting (tests/test_examples.py);
this script runs it at the setting the study states (wing 5 x 21 nodes, 20 elements) and, with
``--coarse``, at the CI setting too, and prints one row per setting: the certified optimum's
energy, IPOPT's iterations and the seconds of build and initialization, solve and the whole run
(the example's own timings; the example prints its certificate and re-simulation as it goes).

Run: python benchmarks/bench_examples.py [--coarse]
"""

import argparse
import importlib.util
import sys
from pathlib import Path

import pandas as pd

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "level_flight_min_energy.py"


def load_example():
    """The example as a module (registered in ``sys.modules``, as a script run is)."""
    spec = importlib.util.spec_from_file_location("example_level_flight_min_energy", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def run(example, setting: str, resolution: dict) -> dict:
    scenario, results, _, timings = example.main(**resolution)
    return {"setting": setting, "wing_mesh": "x".join(map(str, resolution["wing_mesh"])),
            "nfe": resolution["nfe"], "energy_J": scenario.objective_value(),
            "iterations": results.solver.iterations,
            "build_and_initialization_s": timings["build_and_initialization"],
            "solve_s": timings["solve"], "total_s": timings["total"]}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coarse", action="store_true", help="also the CI setting")
    example = load_example()
    settings = [("stated", example.STATED)] + ([("coarse", example.COARSE)] if parser.parse_args().coarse else [])
    rows = [run(example, name, resolution) for name, resolution in settings]
    print(pd.DataFrame(rows).to_string(index=False, float_format=lambda x: f"{x:.6g}"))
