"""Scenario script: minimum time to climb to the target altitude, TP and DTP (DP's time is fixed by its flight path) compared.

Run ``python -m uav_pyomo.scenarios.min_time [--problem P] [--out DIR] [uav-pyomo run options]``: the
command line's ``uav-pyomo run --objective min-time --compare`` (or ``--problem P`` alone), with its
results folder defaulting to ``results/min_time``. Exit codes as the command line's. This module is
an entry point, the top of the layers: it parses through the command line's parser.
"""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    from uav_pyomo.cli import objective_script

    return objective_script("min-time", argv)


if __name__ == "__main__":
    sys.exit(main())
