"""Cold compile of the numba kernels: CPU seconds per group, this tree against another.

    .venv/bin/python benchmarks/compile_time.py [--against TREE] [--rounds 2]

Each measurement is a fresh process with an empty ``NUMBA_CACHE_DIR`` (nothing compiled
before), as on a fresh install. ``tracking``: a 40-frame film of the seed rig with default
defects, and the same with flat disc marks, rendered in memory (synth's kernels compile
here, counted apart) and tracked. ``fitting``: the Table-1 release fitted, then a
diagnosis of a release with dry friction in pitch (every kernel a diagnosis calls: the
smooth and the stick-slip integrations, the local rates, the coloured-residual sums).
numba's compile events give the CPU of the outermost compiles (a callee compiled inside its
caller counted once); a group is the top-level package of the compiled function.

``--against TREE`` measures another checkout (its packages first on ``PYTHONPATH``) in the
same run, alternating with this one, and prints the medians side by side with their ratio.
"""

import argparse
import collections
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The groups each job measures (the fitting job's synth simulates its records: not counted).
JOBS = {"tracking": ("synth", "tracking"), "fitting": ("fitting",)}


def _measure(job):
    """In a child process: run ``job`` and return the outermost compile CPU per group."""
    from numba.core import event

    per_group = collections.Counter()
    stack = []

    class Listener(event.Listener):
        def on_start(self, e):
            stack.append(time.process_time())

        def on_end(self, e):
            spent = time.process_time() - stack.pop()
            if not stack:
                module = e.data["dispatcher"].py_func.__module__
                per_group[module.split(".")[0]] += spent

    event.register("numba:compile", Listener())
    sys.path.insert(0, str(ROOT / "tests"))
    import numpy as np

    if job == "tracking":
        import synth
        import tracking

        rig = synth.seed_rig()
        motion = synth.scenario("seed-table1-sim", duration=40 / 250.0)
        for geometry in (rig.geometry, tracking.with_disc_marks(rig.geometry)):
            renderer = synth.Renderer(geometry, rig.shape, defects=synth.defects_preset("default"))
            frames = [im for im, _, _ in synth.iter_frames(motion, renderer, 1) if im is not None]
            tracking.track(np.stack(frames), geometry, frame_rate=geometry.camera.frame_rate)
    else:
        import fitting
        from conftest import TABLE1, hidden_record, noisy_record, reference_motion

        rig = fitting.default_rig()
        t = np.arange(750) / 250.0
        X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
        fitting.fit(noisy_record(t, X, np.radians(0.03), seed=1), rig)
        fitting.diagnose(hidden_record({"coulomb_friction_pitch": 0.2}, 0), rig)
    return dict(per_group)


def _child(tree, job):
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env["PYTHONPATH"] = os.pathsep.join([str(tree), str(ROOT), env.get("PYTHONPATH", "")])
        done = subprocess.run(
            [sys.executable, __file__, "--child", job],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--against", help="another checkout to measure side by side")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(_measure(args.child)))
        return 0
    trees = {"this": ROOT} | ({"other": Path(args.against).resolve()} if args.against else {})
    seconds = {name: collections.defaultdict(list) for name in trees}
    for _ in range(args.rounds):
        for job, groups in JOBS.items():
            for name, tree in trees.items():
                measured = _child(tree, job)
                for group in groups:
                    seconds[name][group].append(measured.get(group, 0.0))
    head = f"{'group':10}{'this [s]':>10}"
    print(head + (f"{'other [s]':>11}{'other/this':>12}" if args.against else ""))
    for group in (g for groups in JOBS.values() for g in groups):
        mine = statistics.median(seconds["this"][group] or [0.0])
        row = f"{group:10}{mine:>10.1f}"
        if args.against:
            theirs = statistics.median(seconds["other"][group] or [0.0])
            row += f"{theirs:>11.1f}{theirs / mine if mine else float('nan'):>11.2f}x"
        print(row)
    print(f"(medians of {args.rounds} cold processes a group; CPU of the outermost compiles)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
