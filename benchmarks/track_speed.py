"""Tracking speed: frames/s end to end beside the decode-only rate, in one run.

    .venv/bin/python benchmarks/track_speed.py [--frames 750] [--workers 2] [--footage DIR]
    .venv/bin/python benchmarks/track_speed.py --against TREE [--frames 400] [--rounds 3] [--discs]

Renders (or reuses, with --footage) a synth folder of the Table-1 motion with default
defects: 640x480 8-bit PNG frames. Then, in one run:

1. decode only: every frame read through ``tracking.open_source`` (what the tracker reads);
2. end to end: ``tracking.track`` on the same folder, with 1 and with N worker processes;
3. uncompressed sources: the same frames from memory, from an 8-bit Photron .mraw (raw
   pixels behind a .cih header, as a high-speed camera writes them) and from a BMP folder;
4. memory: the peak of Python allocations (tracemalloc) tracking the first third of the
   folder and the whole of it; flat means the whole run needs no more than its third.

Targets (issue 4): end to end >= 70 % of the decode-only rate; >= 1000 frames/s from an
uncompressed source; peak memory flat as the run grows.

``--against TREE`` compares this tree's tracker with another checkout's (e.g. ``git archive
REV | tar -x -C TREE``) on the same frames in memory: each round tracks them once with
each tree's code in its own process (alternating, so that the machine's load falls on both
alike; the first round also fills each tree's numba cache and is not counted), and the best
round of each is compared. ``--discs`` uses flat-disc footage instead of the seed rig's
beads.
"""

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import cv2
import numpy as np

from tracking._geometry import load_geometry
from tracking._sources import open_source
from tracking._track import ArraySource, track


def render_footage(out, n_frames):
    from synth import scenario
    from synth._output import render

    render(scenario("seed-table1-sim", duration=n_frames / 250.0), out, defects="default", seed=1)


def write_mraw(stem, images, rate):
    """An 8-bit Photron recording: the .cih text header and the raw frames."""
    n, h, w = images.shape
    stem.with_suffix(".cih").write_text(
        "#Camera Information Header\n"
        f"Record Rate(fps) : {rate:g}\nTotal Frame : {n}\nStart Frame : 0\nSave Step : 1\n"
        f"Image Width : {w}\nImage Height : {h}\nColor Type : Mono\nColor Bit : 8\n"
        "File Format : MRaw\nEffectiveBit Depth : 8\nEffectiveBit Side : Lower\n\n"
        "#Other section\nNot Use : \nEND\n"
    )
    images.astype(np.uint8).tofile(stem.with_suffix(".mraw"))
    return stem.with_suffix(".mraw")


def decode_rate(path, rate):
    t0 = time.perf_counter()
    with open_source(path, frame_rate=rate) as src:
        n = 0
        for i in range(src.n_frames):
            if src.read(i).ok:
                n += 1
    return n / (time.perf_counter() - t0), n


def track_rate(source, geometry, workers):
    t0 = time.perf_counter()
    result = track(source, geometry, workers=workers)
    return len(result) / (time.perf_counter() - t0), result


def peak_memory(source, geometry, stop):
    tracemalloc.start()
    track(source, geometry, stop=stop)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


_TIMED = """
import sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from tracking._geometry import load_geometry
import tracking._track
from tracking._track import ArraySource, track
assert tracking._track.__file__.startswith(sys.argv[1]), tracking._track.__file__
images = np.load(sys.argv[2])
geometry = load_geometry(sys.argv[3])
source = ArraySource(images, geometry.camera.frame_rate)
track(source, geometry, stop=5)
t0 = time.perf_counter()
result = track(source, geometry)
print(len(result) / (time.perf_counter() - t0), int(result.tracked.sum()))
"""


def against(tree, n_frames, rounds, discs):
    """Frames/s of this tree's tracker and of ``tree``'s, alternated, on the same frames."""
    from dataclasses import replace

    from synth import scenario
    from synth._output import render
    from synth._rigfile import seed_rig
    from tracking._seed_rig import with_disc_marks

    here = Path(__file__).resolve().parents[1]
    tmp = Path(tempfile.mkdtemp(prefix="track_speed_ab_"))
    try:
        rig = seed_rig()
        if discs:
            rig = replace(rig, geometry=with_disc_marks(rig.geometry))
        footage = tmp / "footage"
        motion = scenario("seed-table1-sim", duration=n_frames / 250.0)
        render(motion, footage, rig=rig, defects="default", seed=1)
        geometry = load_geometry(footage / "rig.toml")
        with open_source(footage / "frames", frame_rate=geometry.camera.frame_rate) as src:
            images = np.stack([src.read(i).image for i in range(src.n_frames)])
        np.save(tmp / "frames.npy", images)
        trees = {"this tree": here, "other": Path(tree).resolve()}
        rates = {k: [] for k in trees}
        kind = "flat-disc" if discs else "bead"
        print(f"{len(images)} frames of {kind} footage in memory, {rounds} rounds + 1 warm-up")
        for r in range(rounds + 1):
            line = []
            for name, root in trees.items():
                out = subprocess.run(
                    [sys.executable, "-c", _TIMED, str(root), str(tmp / "frames.npy"),
                     str(footage / "rig.toml")],
                    check=True, capture_output=True, text=True, cwd=root,
                )  # fmt: skip
                rate, tracked = out.stdout.split()
                if r:
                    rates[name].append(float(rate))
                line.append(f"{name} {float(rate):6.0f} frames/s ({tracked} tracked)")
            print(("warm-up: " if not r else f"round {r}: ") + ", ".join(line), flush=True)
        best = {k: max(v) for k, v in rates.items()}
        print(
            f"best: this tree {best['this tree']:.0f}, other ({tree}) {best['other']:.0f} "
            f"frames/s; ratio {best['this tree'] / best['other']:.2f} (target >= 0.8)"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=750)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--footage", type=Path, help="reuse (or keep) the synth folder here")
    ap.add_argument("--against", type=Path, help="another checkout to compare with")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--discs", action="store_true", help="--against: flat-disc footage")
    args = ap.parse_args()
    if args.against is not None:
        against(args.against, args.frames, args.rounds, args.discs)
        return

    tmp = Path(tempfile.mkdtemp(prefix="track_speed_"))
    try:
        footage = args.footage or tmp / "footage"
        if not (footage / "frames").is_dir():
            print(f"rendering {args.frames} frames to {footage} ...", flush=True)
            render_footage(footage, args.frames)
        geometry = load_geometry(footage / "rig.toml")
        rate = geometry.camera.frame_rate
        frames = footage / "frames"
        # warm-up: numba's compiled kernels load from the cache, OpenCV initialises
        track(footage, geometry, stop=5)

        dec, n = decode_rate(frames, rate)
        e2e1, res1 = track_rate(footage, geometry, 1)
        e2eN, resN = track_rate(footage, geometry, args.workers)
        same = all(
            np.array_equal(getattr(res1, k), getattr(resN, k))
            for k in ("alpha", "beta", "sigma_alpha", "sigma_beta", "quality")
        )

        with open_source(frames, frame_rate=rate) as src:
            images = np.stack([src.read(i).image for i in range(src.n_frames)])
        mem1, _ = track_rate(ArraySource(images, rate), geometry, 1)
        mraw = write_mraw(tmp / "rec", images, rate)
        mraw_dec, _ = decode_rate(mraw, rate)
        mraw1, _ = track_rate(mraw, geometry, 1)
        mrawN, _ = track_rate(mraw, geometry, args.workers)
        bmp = tmp / "bmp"
        bmp.mkdir()
        for i, img in enumerate(images):
            cv2.imwrite(str(bmp / f"frame{i:05d}.bmp"), img)
        bmp_dec, _ = decode_rate(bmp, rate)
        bmp1, _ = track_rate(bmp, geometry, 1)
        del images

        third = peak_memory(footage, geometry, n // 3)
        whole = peak_memory(footage, geometry, None)

        print(f"\n{n} frames of 640x480 8-bit PNG ({res1.summary()})")
        print(f"  decode only                       {dec:8.0f} frames/s")
        print(f"  end to end, 1 process             {e2e1:8.0f} frames/s  ({e2e1 / dec:5.0%})")
        print(
            f"  end to end, {args.workers} workers             {e2eN:8.0f} frames/s  "
            f"({e2eN / dec:5.0%})  identical to 1 process: {same}"
        )
        print("uncompressed sources")
        print(f"  frames in memory, 1 process       {mem1:8.0f} frames/s")
        print(f"  8-bit .mraw: decode only          {mraw_dec:8.0f} frames/s")
        print(f"  8-bit .mraw, 1 process            {mraw1:8.0f} frames/s")
        print(f"  8-bit .mraw, {args.workers} workers            {mrawN:8.0f} frames/s")
        print(f"  BMP folder: decode only           {bmp_dec:8.0f} frames/s")
        print(f"  BMP folder, 1 process             {bmp1:8.0f} frames/s")
        print("peak Python memory (tracemalloc)")
        print(f"  first {n // 3} frames                 {third / 1e6:8.1f} MB")
        print(f"  all {n} frames                   {whole / 1e6:8.1f} MB")
        best = max(e2e1, e2eN)
        unc = max(mraw1, mrawN)
        flat = whole <= third * 1.1 + 1e6

        def verdict(ok):
            return "PASS" if ok else "FAIL"

        print("\ntargets")
        print(
            f"  end to end >= 70 % of decode:     {best / dec:5.0%}  {verdict(best >= 0.7 * dec)}"
        )
        print(f"  .mraw >= 1000 frames/s:           {unc:5.0f}  {verdict(unc >= 1000)}")
        print(f"  peak memory flat:                 {whole / third:5.2f}x  {verdict(flat)}")
    finally:
        if args.footage is None:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            shutil.rmtree(tmp / "bmp", ignore_errors=True)


if __name__ == "__main__":
    main()
