"""The first `stabfit run` and `stabfit batch` after an install: the kernels' compile included.

    .venv/bin/python benchmarks/first_run.py [--against REV] [--duration 1.6]

Copies this checkout's packages (or REV's, ``git archive``) into a scratch folder without any
``__pycache__``, so no numba kernel has a cache, renders a Table-1 film of DURATION seconds
(default defects) and a campaign of two such films, and times ``python -m stabfit run`` on
the film and then ``stabfit batch`` on the campaign (one local process, the default), each
with that copy first on ``PYTHONPATH`` and the caches emptied before each. ``--against``
times REV's copy the same way in the same run, alternating, for a side by side. Prints the
wall and CPU (user + system of the whole process tree) of each and the compile time each
announced.
"""

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fitting", "tracking", "synth", "stabfit_common", "stabfit")
ANNOUNCED = re.compile(r"compiling numerical kernels once, ~(\d+) s")


def _copy(rev, folder):
    """The packages of REV (None: this checkout as it is on disk) in ``folder``."""
    folder.mkdir(parents=True)
    if rev is None:
        for package in PACKAGES:
            shutil.copytree(ROOT / package, folder / package,
                            ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
        return
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, *PACKAGES],
                             check=True, capture_output=True).stdout  # fmt: skip
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)


def _cold(tree):
    for cache in tree.glob("*/__pycache__"):
        shutil.rmtree(cache)


def _timed(argv, tree, cwd):
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("NUMBA_CACHE_DIR", None)  # the caches beside the sources, as installed
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode != 0:
        sys.exit(f"{' '.join(argv)}: exit {done.returncode}\n{done.stderr[-2000:]}")
    said = ANNOUNCED.search(done.stderr)
    return wall, cpu, int(said.group(1)) if said else None


def _films(folder, duration):
    """A film and a two-film campaign, rendered with this checkout's synth."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_pipeline import render_run

    film = render_run(folder / "film", duration, 3)
    campaign = folder / "campaign"
    campaign.mkdir()
    for k, seed in enumerate((4, 5)):
        render_run(campaign / f"film_{k}", duration, seed)
    return film, campaign


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="REV", help="another revision, side by side")
    parser.add_argument("--duration", type=float, default=1.6, help="film length [s]")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        film, campaign = _films(scratch, args.duration)
        trees = {"this checkout": scratch / "this"}
        _copy(None, trees["this checkout"])
        if args.against:
            trees[args.against] = scratch / "against"
            _copy(args.against, trees[args.against])
        python = [sys.executable, "-m", "stabfit"]
        rows = []
        for what in ("run", "batch"):
            for name, tree in trees.items():
                _cold(tree)
                out = scratch / f"out_{what}_{len(rows)}"
                if what == "run":
                    command = [*python, "run", str(film / "frames"), "--rig",
                               str(film / "rig.toml"), "--out", str(out)]  # fmt: skip
                else:
                    command = [*python, "batch", str(campaign), "--rig",
                               str(film / "rig.toml"), "--out", str(out)]  # fmt: skip
                rows.append((what, name, *_timed(command, tree, scratch)))
    frames = int(round(args.duration * 250))
    print(f"first run after an install ({frames}-frame film; the batch: two such films)")
    print(f"{'command':<8} {'packages':<16} {'wall [s]':>9} {'CPU [s]':>8}  announced")
    for what, name, wall, cpu, said in rows:
        note = f"~{said} s" if said is not None else "-"
        print(f"{what:<8} {name:<16} {wall:9.1f} {cpu:8.1f}  {note}")


if __name__ == "__main__":
    main()
