"""Signals against a real run of the command line (a subprocess): SIGINT or SIGTERM stops IPOPT at
the end of its iteration and writes a flagged folder (exit 130 / 143); a second signal aborts at
once without a traceback; a signal during initialization leaves a flagged record and no partial
folder. The run is the trajectory problem on a coarse wing (2 x 7 nodes) and grid (4 elements):
11 IPOPT iterations to its optimum, so a signal at the second iteration stops it early."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.slow

ITERATION_LINE = re.compile(r"^\s+(\d+)[ r] ")
RUN = ["-m", "uav_pyomo.cli", "run", "--problem", "tp", "--objective", "min-energy",
       "--mesh", "2", "7", "--nfe", "4"]


def run_until(out, when, signals, timeout=300):
    """Run the command line into ``out``; send ``signals`` once a printed line satisfies
    ``when``, 0.2 s apart (signals arriving together are delivered once); return (exit code,
    stdout lines, stderr)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    process = subprocess.Popen([sys.executable, *RUN, "--out", str(out)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    sent = False
    for line in process.stdout:
        lines.append(line.rstrip("\n"))
        if not sent and when(line):
            for number, signum in enumerate(signals):
                if number:
                    time.sleep(0.2)
                process.send_signal(signum)
            sent = True
    code = process.wait(timeout=timeout)
    assert sent, "the run ended before the signal could be sent:\n" + "\n".join(lines)
    return code, lines, process.stderr.read()


def at_iteration(number):
    return lambda line: (match := ITERATION_LINE.match(line)) is not None \
        and int(match.group(1)) == number


def test_sigint_during_ipopt_stops_after_the_iteration_and_writes_a_flagged_folder(tmp_path):
    out = tmp_path / "run"
    code, lines, err = run_until(out, at_iteration(2), [signal.SIGINT])
    assert code == 130, err
    assert "Traceback" not in err and "SIGINT received" in err
    iterations = [int(m.group(1)) for line in lines if (m := ITERATION_LINE.match(line))]
    assert max(iterations) <= 3  # stopped at the end of the iteration it was in, not later
    summary = json.loads((out / "summary.json").read_text())
    status = summary["status"]
    assert status["outcome"] == "interrupted" and status["signal"] == "SIGINT"
    assert not status["optimal"] and status["termination_condition"] == "userInterrupt"
    assert "kkt" not in summary  # no certificate of an interrupted iterate
    history = (out / "ipopt_history.csv").read_text().splitlines()
    assert len(history) - 1 == max(iterations) + 1  # every iteration done is in the history
    assert (out / "trajectory.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_second_signal_aborts_at_once_without_a_traceback(tmp_path):
    out = tmp_path / "run"
    code, _, err = run_until(out, at_iteration(1), [signal.SIGINT, signal.SIGINT])
    assert code == 130
    assert "Traceback" not in err and "aborted" in err


def test_sigterm_during_initialization_writes_a_flagged_record_and_no_partial_folder(tmp_path):
    out = tmp_path / "run"
    code, _, err = run_until(out, lambda line: "TP min_energy: polar " in line, [signal.SIGTERM])
    assert code == 143, err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"]["outcome"] == "interrupted"
    assert summary["status"]["signal"] == "SIGTERM"
    assert summary["status"]["stage"] in ("initialization", "polar trajectory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
