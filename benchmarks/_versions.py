"""Side-by-side runs of a benchmark against another version of the packages.

A benchmark that compares itself with another checkout runs its own measurement again in a
fresh process with that checkout's packages first on ``PYTHONPATH`` (the benchmark's
``--json`` mode prints the measurement), alternating with this checkout's, so that the
machine's load falls on both alike.
"""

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
