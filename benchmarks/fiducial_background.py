"""A static fiducial on a shaded wall: how the background gradient pulls its centre.

    .venv/bin/python benchmarks/fiducial_background.py [--draws 600] [--condition no-surround]

Renders one frame of the seed rig's flat-disc footage with no defects at 16 bits (the
`track_realism.py` condition named, default: marks and fiducials painted with no surround),
then gives it ``--draws`` independent draws of synth's grain (0.015 of full scale) at 8 bits,
as a static fiducial sees in every frame of a film. Each fiducial is fitted three ways:

- plain: the spot fit as one frame does it (a gradient refitted only when that frame shows
  it significantly);
- held: the background gradient held fixed at the value the noise-free 16-bit frame gives
  (what `tracking.track` measures over 64 frames and holds);
- free: the gradient fitted in every frame.

For each it prints the mean centre error over the draws (against the noise-free frame's
fit, the fiducial's own image ellipse centre) in standard errors, and the scatter. A mean
many standard errors off is a bias that does not average out over a film, and the
registration turns it into a bias of every angle.
"""

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import track_realism as tr  # noqa: E402

from synth import scenario  # noqa: E402
from synth._output import render  # noqa: E402
from tracking import TrackOptions  # noqa: E402
from tracking._detect import fit_spots  # noqa: E402
from tracking._geometry import load_geometry  # noqa: E402
from tracking._tracker import Tracker  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=600)
    ap.add_argument("--condition", default="no-surround", choices=sorted(tr.CONDITIONS))
    ap.add_argument("--grain", type=float, default=0.015)
    args = ap.parse_args()
    appearance, _, discs = tr.CONDITIONS[args.condition]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "still"
        render(
            scenario("still", duration=0.02),
            folder,
            rig=tr.make_rig(discs),
            defects="none",
            appearance=appearance,
            seed=1,
            bit_depth=16,
        )
        geometry = load_geometry(folder / "rig.toml")
        frame = cv2.imread(str(sorted(folder.glob("**/*.png"))[0]), cv2.IMREAD_UNCHANGED)
    tracker = Tracker(geometry, TrackOptions(), 255.0)
    m = tracker.m
    radii = np.linalg.det(tracker.fid_shapes) ** 0.25
    polarity = tracker.polarity[m:]
    detect = TrackOptions().detect

    def fit(image, full, **kw):
        return fit_spots(
            image, tracker.nominal_fids, radii, polarity, full, detect,
            shapes=tracker.fid_shapes, **kw,
        )  # fmt: skip

    exact = fit(frame, 65535.0, fit_gradients=True)
    held_at = exact.gradients * 255.0 / 65535.0  # [8-bit grey levels / px]
    ideal = frame.astype(float) * 255.0 / 65535.0
    rng = np.random.default_rng(0)
    errs = {"plain": [], "held": [], "free": []}
    for _ in range(args.draws):
        level = ideal / 255.0
        noisy = ideal + 255.0 * args.grain * np.sqrt((level + 0.05) / 1.05) * rng.normal(
            size=ideal.shape
        )
        im8 = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        errs["plain"].append(fit(im8, 255.0).centres - exact.centres)
        errs["held"].append(fit(im8, 255.0, gradients=held_at).centres - exact.centres)
        errs["free"].append(fit(im8, 255.0, fit_gradients=True).centres - exact.centres)
    print(
        f"{args.condition}: {len(radii)} fiducials, {args.draws} draws of grain {args.grain}; "
        "mean centre error [px] (in standard errors) and scatter [px]"
    )
    worst = {}
    for k in range(len(radii)):
        g = held_at[k]
        line = [f"fiducial {k} (gradient {g[0]:+.3f}, {g[1]:+.3f} grey/px):"]
        for name, e in errs.items():
            e = np.array(e)[:, k]
            mean, sd = np.nanmean(e, axis=0), np.nanstd(e, axis=0)
            z = np.abs(mean) / (sd / np.sqrt(np.sum(np.isfinite(e[:, 0]))))
            worst[name] = max(worst.get(name, 0.0), float(np.max(z)))
            line.append(
                f"{name} {mean[0]:+.4f} {mean[1]:+.4f} ({z[0]:.1f}, {z[1]:.1f}) sd {sd.mean():.4f}"
            )
        print("  " + "  ".join(line))
    print(
        "largest |mean| in standard errors: "
        + ", ".join(f"{name} {z:.1f}" for name, z in worst.items())
    )


if __name__ == "__main__":
    main()
