"""Side-by-side runs of a benchmark against another version of the packages.

A benchmark that compares itself with another checkout runs its own measurement again in a
fresh process with that checkout's packages first on ``PYTHONPATH`` (the benchmark's
``--json`` mode prints the measurement), alternating with this checkout's, so that the
machine's load falls on both alike (:func:`alternated`).
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure_in(path, script, *args):
    """The JSON ``script --json ARGS`` prints in a fresh process with ``path`` first."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(path), str(ROOT)]))
    done = subprocess.run(
        [sys.executable, str(script), *map(str, args), "--json"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout)


def alternated(other, script, rounds, *args):
    """``rounds`` measurements of each version: {"this": [...], "other": [...]}.

    Each version runs first in every other round: the first process of a pair ran slower
    (measured: 0.80-0.96x for the same code, in that order only).
    """
    runs = {"this": [], "other": []}
    for k in range(rounds):
        for name in ("this", "other") if k % 2 == 0 else ("other", "this"):
            runs[name].append(measure_in(ROOT if name == "this" else other, script, *args))
    return runs


def repeats_and_against(measure, repeats=5):
    """The command line of a benchmark measured in-process: ``--repeats``, ``--against DIR``.

    With the hidden ``--json`` (a run by :func:`measure_in`) it prints ``measure(repeats)``
    as JSON and returns None; otherwise the parsed arguments.
    """
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=repeats)
    parser.add_argument("--against", help="folder with another version's fitting package")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.json:
        print(json.dumps(measure(args.repeats)))
        return None
    return args
