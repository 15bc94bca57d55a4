"""Import time of the package and of the command line, each in a fresh interpreter.

Usage: ``python benchmarks/bench_imports.py [--repeat 5]``; prints the median wall time of
``import uav_pyomo``, ``import uav_pyomo.cli`` and, for comparison, the modelling stack
(``pyomo.environ``, ``casadi``, ``cyipopt``) that they load lazily.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys

MODULES = ("uav_pyomo", "uav_pyomo.cli", "pyomo.environ", "casadi", "cyipopt", "uav_pyomo.solver")


def import_seconds(module: str) -> float:
    code = f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)"
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                check=True).stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    for module in MODULES:
        times = [import_seconds(module) for _ in range(args.repeat)]
        print(f"{module:<18} {statistics.median(times):6.3f} s (median of {args.repeat})")


if __name__ == "__main__":
    main()
