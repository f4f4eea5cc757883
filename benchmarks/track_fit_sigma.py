"""Precision of the delta^2 coefficients from tracked foreshortened-disc footage.

    .venv/bin/python benchmarks/track_fit_sigma.py [--seeds 2] [--draws 3] [--seconds 3]

For each seed: the Table-1 release (seed-table1-sim, from alpha = beta = 28 deg) is rendered
as flat-disc footage (synth's ray-traced discs, default film defects) and tracked; the
angles with the tracker's sigma are fitted (``fitting.fit``, default noise handling: the
sigma column as relative weights, each channel's scale from the residuals). The same
motion's exact angles (the exposure's mean, what the film records), at the same samples,
are then fitted twice more, with synthetic white noise (``--draws`` draws each, the std
averaged):

* "reported": noise of the tracker's reported sigma at every sample, that sigma as the
  weights: what the fit would give if the tracker's errors were exactly as it says;
* "ideal": noise of the tracker's measured RMS error per axis at every sample, equal
  weights: the tracker's real noise level with no weighting of frames.

Printed: the standard error of Cma2, Cmq2, Cnb2, Cnr2 from the tracked footage over each
reference (target: tracked / reported <= 1.2, "no precision lost to a wrong sigma"), and
the tracked fit's error in units of its own standard error.
"""

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from track_realism import make_rig, truth_of

import fitting
from synth import TABLE1_SIMULATION, scenario
from synth._defects import defects_preset
from synth._output import render
from tracking._geometry import load_geometry
from tracking._track import track

DELTA2 = ("Cma2", "Cmq2", "Cnb2", "Cnr2")
TRUE = np.array([TABLE1_SIMULATION[c] for c in DELTA2])


def fit_std(t, alpha, beta, sigma_alpha, sigma_beta, rig):
    record = fitting.record_from_arrays(
        t, alpha, beta, sigma_alpha=sigma_alpha, sigma_beta=sigma_beta, name="film"
    )
    result = fitting.fit(record, rig)
    if not result:
        raise RuntimeError(f"fit failed: {result.message}")
    return result


def run_seed(seed, seconds, draws, tmp):
    motion = scenario("seed-table1-sim", duration=seconds)
    defects = defects_preset("default")
    folder = tmp / f"film_{seed}"
    t0 = time.perf_counter()
    render(motion, folder, rig=make_rig(True), defects=defects, seed=seed)
    t_render = time.perf_counter() - t0
    result = track(folder, load_geometry(folder / "rig.toml"))
    rig = fitting.load_rig(folder / "rig.toml")
    truth = truth_of(folder, motion, defects.exposure)
    shutil.rmtree(folder / "frames", ignore_errors=True)
    ok = result.tracked
    t = result.t_s[ok]
    ref = np.array([truth[int(k)] for k in result.frame[ok]])
    sa, sb = result.sigma_alpha[ok], result.sigma_beta[ok]
    tracked = fit_std(t, result.alpha[ok], result.beta[ok], sa, sb, rig)
    err = np.column_stack([result.alpha[ok], result.beta[ok]]) - ref
    rms = np.sqrt(np.mean(err**2, axis=0))
    rng = np.random.default_rng(1000 + seed)
    reported, ideal = [], []
    for _ in range(draws):
        noise = rng.standard_normal((len(t), 2))
        fit_r = fit_std(t, ref[:, 0] + sa * noise[:, 0], ref[:, 1] + sb * noise[:, 1], sa, sb, rig)
        reported.append([fit_r.coefficients_std[c] for c in DELTA2])
        noise = rng.standard_normal((len(t), 2))
        ones = np.ones(len(t))
        fit_i = fit_std(
            t,
            ref[:, 0] + rms[0] * noise[:, 0],
            ref[:, 1] + rms[1] * noise[:, 1],
            rms[0] * ones,
            rms[1] * ones,
            rig,
        )
        ideal.append([fit_i.coefficients_std[c] for c in DELTA2])
    return {
        "seed": seed,
        "frames": int(ok.sum()),
        "render_s": t_render,
        "rms_deg": np.degrees(rms),
        "tracked": np.array([tracked.coefficients_std[c] for c in DELTA2]),
        "values": np.array([tracked.coefficients_values[c] for c in DELTA2]),
        "reported": np.mean(reported, axis=0),
        "ideal": np.mean(ideal, axis=0),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="track_fit_sigma_"))
    rows = []
    try:
        print(
            f"Table-1 release, flat discs, default defects: {args.seeds} films of "
            f"{args.seconds} s, {args.draws} noise draws per reference"
        )
        print(f"{'':22s}" + "".join(f"{c:>10s}" for c in DELTA2))
        for seed in range(1, args.seeds + 1):
            row = run_seed(seed, args.seconds, args.draws, tmp)
            rows.append(row)
            print(
                f"seed {seed}: {row['frames']} frames, RMS error {row['rms_deg'][0]:.5f} "
                f"{row['rms_deg'][1]:.5f} deg (render {row['render_s']:.0f} s)"
            )
            print(f"  {'std tracked':20s}" + "".join(f"{v:10.4f}" for v in row["tracked"]))
            print(f"  {'std reported-sigma':20s}" + "".join(f"{v:10.4f}" for v in row["reported"]))
            print(f"  {'std ideal':20s}" + "".join(f"{v:10.4f}" for v in row["ideal"]))
            print(
                f"  {'tracked / reported':20s}"
                + "".join(f"{v:10.2f}" for v in row["tracked"] / row["reported"])
            )
            print(
                f"  {'tracked / ideal':20s}"
                + "".join(f"{v:10.2f}" for v in row["tracked"] / row["ideal"]),
                flush=True,
            )
        tracked = np.mean([r["tracked"] for r in rows], axis=0)
        for name in ("reported", "ideal"):
            ratio = tracked / np.mean([r[name] for r in rows], axis=0)
            print(
                f"mean over seeds, tracked / {name}: "
                + ", ".join(f"{c} {v:.2f}" for c, v in zip(DELTA2, ratio, strict=True))
                + (" (target <= 1.2)" if name == "reported" else "")
            )
        z = np.array([(r["values"] - TRUE) / r["tracked"] for r in rows])
        print(
            "tracked fits' error / own std: "
            + "; ".join(" ".join(f"{v:+.1f}" for v in zz) for zz in z)
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
