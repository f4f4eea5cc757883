"""Rendering speed of flat-disc footage, this tree beside another checkout, in one run.

    .venv/bin/python benchmarks/render_discs_speed.py --against TREE [--frames 40] [--rounds 3]

Each round renders the same frames (the Table-1 release with flat-disc marks, default
defects, seed 1, made in memory by ``synth.iter_frames``) once with each tree's code in
its own process, alternating so that the machine's load falls on both alike; the first
round also fills each tree's numba cache and is not counted. Prints frames/s per round,
the best of each, their ratio, and whether the two trees drew the same frames (the largest
difference in grey levels).
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_TIMED = """
import sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
import synth._output
from synth._defects import defects_preset
from synth import scenario
from synth._output import iter_frames
from synth._render import Renderer
from synth._rigfile import seed_rig
from tracking._seed_rig import with_disc_marks
assert synth._output.__file__.startswith(sys.argv[1]), synth._output.__file__
rig = seed_rig()
geometry = with_disc_marks(rig.geometry)
motion = scenario("seed-table1-sim", duration=int(sys.argv[2]) / 250.0)
renderer = Renderer(geometry, rig.shape, defects=defects_preset("default"))
for _ in iter_frames(scenario("seed-table1-sim", duration=0.02), renderer, 0):
    pass  # numba's kernels compiled or loaded outside the timing
renderer = Renderer(geometry, rig.shape, defects=defects_preset("default"))
t0 = time.perf_counter()
frames = [image for image, _, _ in iter_frames(motion, renderer, 1) if image is not None]
rate = len(frames) / (time.perf_counter() - t0)
np.save(sys.argv[3], np.stack(frames))
print(rate)
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", type=Path, required=True, help="another checkout")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    trees = {"this tree": Path(__file__).resolve().parents[1], "other": args.against.resolve()}
    rates = {k: [] for k in trees}
    with tempfile.TemporaryDirectory(prefix="render_speed_") as tmp:
        print(f"{args.frames} flat-disc frames, default defects, {args.rounds} rounds + warm-up")
        for r in range(args.rounds + 1):
            line = []
            for name, root in trees.items():
                out = Path(tmp) / f"{name.replace(' ', '_')}.npy"
                run = subprocess.run(
                    [sys.executable, "-c", _TIMED, str(root), str(args.frames), str(out)],
                    check=True, capture_output=True, text=True, cwd=root,
                )  # fmt: skip
                rate = float(run.stdout.split()[-1])
                if r:
                    rates[name].append(rate)
                line.append(f"{name} {rate:6.1f} frames/s")
            print(("warm-up: " if not r else f"round {r}: ") + ", ".join(line), flush=True)
        a, b = (np.load(Path(tmp) / f"{n.replace(' ', '_')}.npy") for n in trees)
        diff = int(np.max(np.abs(a.astype(int) - b.astype(int)))) if a.shape == b.shape else -1
    best = {k: max(v) for k, v in rates.items()}
    print(
        f"best: this tree {best['this tree']:.1f}, other ({args.against}) {best['other']:.1f} "
        f"frames/s; ratio {best['this tree'] / best['other']:.2f}; largest difference between "
        f"the trees' frames: {diff} grey levels"
    )


if __name__ == "__main__":
    main()
