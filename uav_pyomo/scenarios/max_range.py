"""Scenario script: maximum range of a level cruise on the energy budget, DP, TP and DTP compared.

Run ``python -m uav_pyomo.scenarios.max_range [--problem P] [--out DIR] [uav-pyomo run options]``: the
command line's ``uav-pyomo run --objective max-range --compare`` (or ``--problem P`` alone), with its
results folder defaulting to ``results/max_range``. Exit codes as the command line's. This module is
an entry point, the top of the layers: it parses through the command line's parser.
"""

from __future__ import annotations

import sys


def main(argv=None) -> int:
    from uav_pyomo.cli import objective_script

    return objective_script("max-range", argv)


if __name__ == "__main__":
    sys.exit(main())
