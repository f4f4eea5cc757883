"""Rendering speed of synth at 640 x 480 with the default film defects.

Usage: .venv/bin/python benchmarks/render_speed.py [N_FRAMES]

Prints frames/s of the renderer (frames made in memory: motion blur, defects, 8-bit
quantisation) against the target of 100 frames/s, and of the whole ``synth.render`` call
(the same plus PNG or uncompressed-TIFF files on a writer thread and the output folder).
The machine's other load shows in the numbers: PNG encoding alone is ~5 ms a frame.
"""

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from synth import scenario  # noqa: E402
from synth._defects import defects_preset  # noqa: E402
from synth._output import iter_frames, render  # noqa: E402
from synth._render import Renderer  # noqa: E402
from synth._rigfile import seed_rig  # noqa: E402

TARGET = 100.0


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    rig = seed_rig()
    motion = scenario("seed-table1-sim", duration=n / 250.0)
    renderer = Renderer(rig.geometry, rig.shape, defects=defects_preset("default"))
    for _ in iter_frames(scenario("seed-table1-sim", duration=0.02), renderer, 0):
        pass  # compile the numba kernels outside the timing
    renderer = Renderer(rig.geometry, rig.shape, defects=defects_preset("default"))
    start = time.perf_counter()
    count = sum(1 for image, _, _ in iter_frames(motion, renderer, 0) if image is not None)
    elapsed = time.perf_counter() - start
    fps = count / elapsed
    verdict = "meets" if fps >= TARGET else "MISSES"
    print(f"render (in memory): {fps:.0f} frames/s over {count} frames at 640x480, default "
          f"defects; target {TARGET:.0f} frames/s: {verdict}")  # fmt: skip
    for image_format in ("png", "tiff"):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            summary = render(
                motion, Path(tmp) / "out", rig=rig, defects="default", seed=0,
                image_format=image_format,
            )  # fmt: skip
            elapsed = time.perf_counter() - start
        print(f"render to a {image_format.upper()} folder: {summary.n_files / elapsed:.0f} "
              f"frames/s ({summary.n_files} 8-bit files; encoding on a writer thread)")  # fmt: skip
    return 0 if fps >= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
