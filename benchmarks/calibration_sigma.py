"""Are the rig calibration's sigmas honest when the intrinsics come from `calibrate camera`?

For each seed: chessboard views rendered through the true rig's camera (synth's
``board_views``), ``calibrate_camera`` on them (intrinsics with their covariance), then
``calibrate_rig`` on wind-off frames of a perturbed rig (the rig of tests/test_calibrate_rig.py:
camera turned 1 deg and moved ~5 mm, zeros 0.2 / -0.15 deg, pivot ~1 mm off, marks ~0.5 mm off,
drawn afresh for each seed) starting from the seed rig, with those intrinsics and the marks'
prior sd set to the spread they were drawn from. The error of each zero, camera pose and
pivot coordinate over its reported std is collected; honest sigmas give |error|/std with an
RMS near 1 (the issue asks for [0.7, 1.4] over >= 20 seeds; the RMS of n such values has a
sampling spread of about 1/sqrt(2n), printed with it). Side by side, in the same run: the
same calibration with the intrinsics taken as exact (their covariance left out).

    .venv/bin/python benchmarks/calibration_sigma.py [--seeds 20] [--views 12] [--jobs 2]
"""

import argparse
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_calibrate_rig import TRAIN_DEG, write_rigs  # noqa: E402

from synth._calibration_footage import CHESSBOARD, board_views, write_calibration_footage  # noqa: E402
from synth._defects import defects_preset  # noqa: E402
from tracking import calibrate_rig  # noqa: E402
from tracking._calibrate import BoardSpec, calibrate_camera  # noqa: E402

#: The spread the perturbed rig draws each mark coordinate from [ft] (~0.5 mm per mark): the
#: marks' prior sd, so that the prior the adjustment assumes is the one the truth came from.
MARK_SIGMA = 0.0016 / np.sqrt(3)

GROUPS = {
    "zero": ["zero_alpha", "zero_beta"],
    "rvec": ["rvec[0]", "rvec[1]", "rvec[2]"],
    "tvec": ["tvec[0]", "tvec[1]", "tvec[2]"],
    "pivot": ["pivot[0]", "pivot[1]", "pivot[2]"],
}


def _truth_values(truth):
    cam = truth.camera
    out = {"zero_alpha": truth.zero_alpha, "zero_beta": truth.zero_beta}
    out.update({f"rvec[{k}]": cam.rvec[k] for k in range(3)})
    out.update({f"tvec[{k}]": cam.tvec[k] for k in range(3)})
    out.update({f"pivot[{k}]": truth.pivot[k] for k in range(3)})
    return out


def one_seed(seed, views, root, compare=True):
    rng = np.random.default_rng(20261212 + seed)  # a rig drawn afresh for every seed
    truth = write_rigs(root, rng)
    defects = defects_preset("default").replace(exposure=0.0, dropped=0.0, duplicated=0.0)
    write_calibration_footage(
        root / "cal", rig=root / "truth_rig.toml", n_views=1, wind_off_deg=TRAIN_DEG,
        defects=defects, seed=seed, force=True,
    )  # fmt: skip
    spec = CHESSBOARD
    images = [v.image for v in board_views(truth.camera, spec, views, seed=10_000 + seed)]
    board = BoardSpec.chessboard(*spec["size"], spec["square"])
    camera = calibrate_camera(images, board, mirrored=truth.camera.mirrored)
    (root / "camera.toml").write_text(camera.to_toml(), encoding="utf-8")
    values = _truth_values(truth)
    z = {}
    variants = [("with", {}), ("without", {"intrinsics_covariance": np.zeros((9, 9))})]
    for label, kwargs in variants[: 1 + bool(compare)]:
        cal = calibrate_rig(
            root / "cal" / "wind_off", root / "seed_rig.toml", root / "cal" / "wind_off" /
            "truth.csv", camera=root / "camera.toml", mark_sigma=MARK_SIGMA, **kwargs,
        )  # fmt: skip
        p = cal.parameters
        z[label] = {n: (p[n]["value"] - values[n]) / p[n]["std"] for n in values}
    return z


def _seed_job(job):
    seed, views, compare = job
    with tempfile.TemporaryDirectory() as tmp:
        return seed, one_seed(seed, views, Path(tmp), compare)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--views", type=int, default=12, help="chessboard views per seed")
    parser.add_argument("--jobs", type=int, default=1, help="seeds calibrated at once")
    parser.add_argument(
        "--compare", type=int, default=None, help="seeds also calibrated with exact intrinsics"
    )
    args = parser.parse_args(argv)
    started = time.perf_counter()
    collected = {"with": [], "without": []}
    compare = args.seeds if args.compare is None else args.compare
    jobs = [(seed, args.views, seed < compare) for seed in range(args.seeds)]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        for seed, z in pool.imap_unordered(_seed_job, jobs):
            for label in z:
                collected[label].append(z[label])
            line = "  ".join(
                f"{g} " + " ".join(f"{z['with'][n]:+.2f}" for n in names)
                for g, names in GROUPS.items()
            )
            print(f"seed {seed}: |err|/std {line}", flush=True)
    print(f"\n{args.seeds} seeds, {args.views} chessboard views each, {args.jobs} at once, "
          f"{time.perf_counter() - started:.0f} s")  # fmt: skip
    print(f"{'group':<8}{'values':>7}{'RMS |err|/std (intrinsics re-estimated)':>42}"
          f"{f'(intrinsics exact, {compare} seeds)':>32}")  # fmt: skip
    for group, names in GROUPS.items():
        count = len(names) * args.seeds
        rms = {
            label: float(np.sqrt(np.mean([[zz[n] ** 2 for n in names] for zz in rows])))
            for label, rows in collected.items()
        }
        # sampling sd of the RMS of `count` unit normals, relative: 1 / sqrt(2 count)
        within = f"{rms['with']:.2f} +- {rms['with'] / np.sqrt(2 * count):.2f}"
        print(f"{group:<8}{count:>7}{within:>42}{rms['without']:>32.2f}")


if __name__ == "__main__":
    main()
