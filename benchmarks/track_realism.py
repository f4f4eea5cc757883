"""Tracking accuracy on footage drawn as the camera really sees the marks, per condition.

    .venv/bin/python benchmarks/track_realism.py [--seconds 0.8] [--seeds 3] [--conditions a,b]
    .venv/bin/python benchmarks/track_realism.py null-films OUTDIR [--seeds 40] [--keep-films]
    .venv/bin/python benchmarks/track_realism.py null-retrack OUTDIR    # kept films, tracked anew
    .venv/bin/python benchmarks/track_realism.py null-diagnose OUTDIR   # false-alarm count

The marks are flat discs facing downstream (foreshortened ellipses at incidence, ray-traced
by synth over sub-pixels and integrated over each pixel; the tracker fits its own blurred
spot model); the motion is the Table-1 release from alpha = beta = 28 deg (total incidence
~40 deg), default film defects unless stated. Each condition pools --seeds films of the
first --seconds of the release (the largest incidences, so that every 10 deg band has
frames). Those films spend only their first ~16 frames at 30-40 deg, all near the release
pose; for the per-band figures of the flat-disc conditions, --band-seeds x 8 short
releases at rest from 39 deg of total incidence in 8 directions (15 frames each, all at
30-40 deg) give that band independent frames, and each band's sigma / RMS comes with its
5-95 % sampling interval. The truth is the exposure's mean angle (what a motion-blurred
picture shows). For each condition it prints the share of frames tracked, the RMS error,
the bias (mean error, with its standard error from the films' means, and the
angle-proportional part: the slope of the error on the angle times 40 deg), the median
reported sigma over the RMS error, and for the flat-disc conditions the same per 10 deg
band of total incidence together with the RMS error over the Cramer-Rao bound of the marks
(blurred ellipses approximated by blurred circles of the same area; jitter a nuisance).

``null-films`` renders N seeds of the `null` motion (no effect) as flat-disc footage with
the default defects, tracks each and writes OUTDIR/seed_<k>/angles.csv (with truth.csv and
rig.toml) for the diagnosis; ``--keep-films`` keeps the frames (OUTDIR/seed_<k>/film, ~0.2
GB a seed) so that ``null-retrack`` can track them again after a tracker change without
rendering. ``null-diagnose`` runs ``fitting.diagnose`` on every seed and counts the seeds
with a named effect.
"""

import argparse
import csv
import json
import math
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from synth import TABLE1_SIMULATION, scenario, simulate
from synth._output import render
from synth._rigfile import seed_rig
from synth._scene import Appearance
from tracking._geometry import load_geometry
from tracking._pose import angle_crb, spot_information
from tracking._seed_rig import with_disc_marks
from tracking._track import track

#: name -> (appearance, defect changes from the default preset, flat discs?)
CONDITIONS = {
    "disc": (Appearance(), {}, True),
    "disc-noise-free": (Appearance(), "none", True),
    "gauss-0.35": (Appearance(psf_sigma=0.35), {"defocus": 0.0}, True),
    "gauss-0.7": (Appearance(psf_sigma=0.7), {"defocus": 0.0}, True),
    "gauss-1.5": (Appearance(psf_sigma=1.5), {"defocus": 0.0}, True),
    "defocus-disc": (Appearance(psf="defocus", psf_radius=1.2), {"defocus": 0.0}, True),
    "motion-blur": (Appearance(), {"exposure": 3e-3}, True),
    "no-surround": (Appearance(surround_ratio=0.0), {}, True),
    "bead": (Appearance(), {}, False),
}


def make_rig(discs):
    rig = seed_rig()
    return replace(rig, geometry=with_disc_marks(rig.geometry)) if discs else rig


def defects_of(changes):
    if changes == "none":
        return "none"
    from synth._defects import defects_preset

    return defects_preset("default").replace(**changes)


def truth_of(folder, motion, exposure):
    """Truth by frame number: the angles the film records, i.e. the mean over the exposure.

    With a shutter open for ``exposure`` the picture is the average of the sub-exposures
    synth drew, so the marks sit at the exposure's mean angle, not at its middle's (they
    differ by the motion's curvature, ~(omega T)^2 / 24 of the angle: 0.002 deg at 40 deg
    for a 3 ms shutter). That is what tracking can recover and what is scored.
    """
    from synth._output import _exposure_times

    with open(folder / "truth.csv") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    out = {}
    for r in rows:
        if not r["frame"]:
            continue
        n = int(r["sub_exposures"] or 1)
        if exposure and n > 1:
            states = motion.evaluate(_exposure_times(float(r["t_s"]), exposure, n))
            out[int(r["frame"])] = (float(states[:, 0].mean()), float(states[:, 2].mean()))
        else:
            out[int(r["frame"])] = (float(r["alpha_rad"]), float(r["beta_rad"]))
    return out


def crb_rms(folder, geometry, angles):
    """RMS Cramer-Rao bound [rad] of (alpha, beta) for synth's noise model (see above)."""
    meta = json.loads((folder / "meta.json").read_text())
    ap, de = meta["appearance"], meta["defects"]
    full = 255.0
    if ap["psf"] == "gaussian":
        optics = ap["psf_sigma"] ** 2
    else:
        optics = ap["psf_radius"] ** 2 / 4  # variance of a uniform disc per axis
    blur = math.sqrt(optics + 1 / 12 + de["defocus"] ** 2)
    cam = geometry.camera
    cx, cy = (cam.width - 1) / 2, (cam.height - 1) / 2
    dark = ap["mark_dark"] if ap["surround_ratio"] > 0 else ap["background"]

    def info(px, radii):
        r2 = ((px[:, 0] - cx) ** 2 + (px[:, 1] - cy) ** 2) / (cx**2 + cy**2)
        vig = 1 - de["vignetting"] * r2
        out = []
        for k in range(len(px)):
            b = dark * full * vig[k]
            a = (ap["mark_light"] - dark) * full * vig[k]
            sd = max(full * de["grain"] * math.sqrt((b / full + 0.05) / 1.05), 1e-3)
            out.append(spot_information(radii[k], blur, a, b, sd, full, 0.05))
        return np.array(out)

    fc, fs, _ = geometry.fiducial_images()
    fid_info = info(fc, np.linalg.det(fs) ** 0.25)
    var = []
    for alpha, beta in angles:
        c, s, _ = geometry.mark_images(alpha, beta)
        var.append(
            np.diag(angle_crb(geometry, alpha, beta, info(c, np.linalg.det(s) ** 0.25), fid_info))
        )
    return np.sqrt(np.mean(var, axis=0))


def stats(err, sigma):
    rms = float(np.sqrt(np.mean(err**2)))
    ratio = float(np.median(sigma) / rms) if rms > 0 else float("nan")
    return rms, float(np.mean(err)), ratio


#: Directions [deg] of the band films' releases (atan2(beta, alpha)), at rest at 39 deg of
#: total incidence; in their 0.06 s (15 frames) the incidence falls to 30-32 deg
BAND_DIRECTIONS = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
BAND_INCIDENCE = 39.0
BAND_SECONDS = 0.06


def band_motion(direction_deg):
    """A release at rest at ``BAND_INCIDENCE`` of total incidence in a direction."""
    d = math.radians(BAND_INCIDENCE)
    a0 = math.degrees(d) * math.cos(math.radians(direction_deg))
    b0 = math.degrees(d) * math.sin(math.radians(direction_deg))
    return simulate(
        TABLE1_SIMULATION,
        initial=(math.radians(a0), 0.0, math.radians(b0), 0.0),
        duration=BAND_SECONDS,
        source=f"release at ({a0:.1f}, {b0:.1f}) deg",
    )


def film(name, motion, seed, tmp, discs, defects, appearance):
    """Render and track one film; returns per-frame columns and the counts."""
    exposure = 0.0 if defects == "none" else defects.exposure
    folder = tmp / f"{name}_{seed}"
    t0 = time.perf_counter()
    render(motion, folder, rig=make_rig(discs), defects=defects, appearance=appearance, seed=seed)
    t_render = time.perf_counter() - t0
    geometry = load_geometry(folder / "rig.toml")
    t0 = time.perf_counter()
    result = track(folder, geometry)
    t_track = time.perf_counter() - t0
    truth = truth_of(folder, motion, exposure)
    ref = np.array([truth.get(int(k), (np.nan, np.nan)) for k in result.frame])
    ok = result.tracked & np.isfinite(ref[:, 0])
    cols = {
        "ea": (result.alpha - ref[:, 0])[ok],
        "eb": (result.beta - ref[:, 1])[ok],
        "sa": result.sigma_alpha[ok],
        "sb": result.sigma_beta[ok],
        "a": ref[ok, 0],
        "b": ref[ok, 1],
    }
    counts = {
        "frames": len(result),
        "tracked": int(result.tracked.sum()),
        "partial": int(np.sum(result.quality == "partial")),
        "render_s": t_render,
        "track_s": t_track,
    }
    return cols, counts, folder, geometry


def band_ratio_interval(e, s, film_id, rng, n_boot=2000):
    """5-95 % sampling interval of the median sigma / RMS of one band.

    Resampling whole films (a film's frames share its noise draws' film-wide parts, if
    any) when the band has frames from 8 films or more; with fewer, a bootstrap over films
    says little, and the interval is the one of independent frames (the RMS of n frames
    scatters by 1 / sqrt(2 n); the errors of successive frames correlate by -0.03 at the
    release pose, measured over 30 films).
    """
    films = np.unique(film_id)
    if len(films) < 8:
        ratio = stats(e, s)[2]
        half = 1.645 / math.sqrt(2 * len(e))
        return (ratio / (1 + half), ratio / (1 - half))
    groups = [np.flatnonzero(film_id == f) for f in films]
    out = []
    for _ in range(n_boot):
        pick = np.concatenate([groups[k] for k in rng.integers(0, len(groups), len(groups))])
        out.append(stats(e[pick], s[pick])[2])
    return tuple(float(v) for v in np.percentile(out, [5, 95]))


def run_condition(name, seconds, seeds, tmp, band_seeds=()):
    """Render and track ``seeds`` films of a condition; the frames are pooled.

    For flat-disc conditions, ``band_seeds`` x :data:`BAND_DIRECTIONS` short releases at
    rest from 39 deg of total incidence add independent frames at 30-40 deg (where the
    Table-1 films spend only their first ~16 frames, all at one pose): they enter the
    per-band figures only, not the overall ones.
    """
    appearance, changes, discs = CONDITIONS[name]
    motion = scenario("seed-table1-sim", duration=seconds)
    defects = defects_of(changes)
    keys = ("ea", "eb", "sa", "sb", "a", "b")
    cols = {k: [] for k in keys}
    band_cols = {k: [] for k in (*keys, "film")}
    totals = {"frames": 0, "tracked": 0, "partial": 0, "render_s": 0.0, "track_s": 0.0}
    crb_parts = []
    films = [(motion, seed, True) for seed in seeds]
    if discs:
        films += [
            (band_motion(direction), 100 * (k + 1) + j, False)
            for k in band_seeds
            for j, direction in enumerate(BAND_DIRECTIONS)
        ]
    for n_film, (mot, seed, main) in enumerate(films):
        part, counts, folder, geometry = film(name, mot, seed, tmp, discs, defects, appearance)
        shutil.rmtree(folder / "frames", ignore_errors=True)
        for k in totals:
            totals[k] += counts[k] if main or k.endswith("_s") else 0
        for k in keys:
            if main:
                cols[k].append(part[k])
            band_cols[k].append(part[k])
        band_cols["film"].append(np.full(len(part["ea"]), n_film))
        if discs and not crb_parts:
            crb_parts.append((folder, geometry))
    ea, eb, sa, sb, a_true, b_true = (np.concatenate(cols[k]) for k in keys)
    row = {"name": name, **totals, "tracked": totals["tracked"] / totals["frames"]}
    for axis, e, s, x, key in (("alpha", ea, sa, a_true, "ea"), ("beta", eb, sb, b_true, "eb")):
        rms, bias, ratio = stats(e, s)
        slope = float(np.polyfit(x, e, 1)[0])
        # the bias's standard error from the films' own means: each film's fiducials carry
        # a static error of their own, which frames of one film do not average out
        means = [float(np.mean(c)) for c in cols[key] if len(c)]
        se = float(np.std(means, ddof=1) / math.sqrt(len(means))) if len(means) > 2 else math.nan
        row[axis] = {
            "rms_deg": math.degrees(rms),
            "bias_deg": math.degrees(bias),
            "bias_se_deg": math.degrees(se),
            "max_deg": math.degrees(float(np.max(np.abs(e)))),
            "prop_bias_deg": math.degrees(slope * math.radians(40.0)),
            "sigma_ratio": ratio,
        }
    if discs:
        folder, geometry = crb_parts[0]
        ea, eb, sa, sb, a_true, b_true, film_id = (
            np.concatenate(band_cols[k]) for k in (*keys, "film")
        )
        delta = np.degrees(np.hypot(a_true, b_true))
        rng = np.random.default_rng(0)
        bands = []
        for lo in range(0, 40, 10):
            pick = (delta >= lo) & (delta < lo + 10)
            if pick.sum() < 10:
                continue
            ra = stats(ea[pick], sa[pick])
            rb = stats(eb[pick], sb[pick])
            crb = crb_rms(folder, geometry, np.column_stack([a_true, b_true])[pick][::8])
            bands.append(
                {
                    "band": f"{lo}-{lo + 10}",
                    "n": int(pick.sum()),
                    "films": len(np.unique(film_id[pick])),
                    "rms_deg": (math.degrees(ra[0]), math.degrees(rb[0])),
                    "bias_deg": (math.degrees(ra[1]), math.degrees(rb[1])),
                    "sigma_ratio": (ra[2], rb[2]),
                    "sigma_ratio_90": (
                        band_ratio_interval(ea[pick], sa[pick], film_id[pick], rng),
                        band_ratio_interval(eb[pick], sb[pick], film_id[pick], rng),
                    ),
                    "rms_over_crb": (ra[0] / crb[0], rb[0] / crb[1]),
                }
            )
        row["bands"] = bands
    return row


def print_row(row):
    a, b = row["alpha"], row["beta"]
    print(
        f"{row['name']:16s} {100 * row['tracked']:6.1f} %  partial {row['partial']:3d}  "
        f"RMS {a['rms_deg']:.5f} {b['rms_deg']:.5f}  bias {a['bias_deg']:+.5f} {b['bias_deg']:+.5f}"
        f" (se {a['bias_se_deg']:.5f} {b['bias_se_deg']:.5f})"
        f"  prop {a['prop_bias_deg']:+.5f} {b['prop_bias_deg']:+.5f}  "
        f"max {a['max_deg']:.4f} {b['max_deg']:.4f}  "
        f"sigma/RMS {a['sigma_ratio']:.2f} {b['sigma_ratio']:.2f}   "
        f"(render {row['render_s']:.0f} s, track {row['track_s']:.1f} s)",
        flush=True,
    )
    for band in row.get("bands", []):
        print(
            f"    delta {band['band']:>5s} deg (n {band['n']:4d}, {band['films']:2d} films): RMS "
            f"{band['rms_deg'][0]:.5f} {band['rms_deg'][1]:.5f}  bias {band['bias_deg'][0]:+.5f} "
            f"{band['bias_deg'][1]:+.5f}  sigma/RMS {band['sigma_ratio'][0]:.2f} "
            f"{band['sigma_ratio'][1]:.2f} (5-95 %: {band['sigma_ratio_90'][0][0]:.2f}-"
            f"{band['sigma_ratio_90'][0][1]:.2f}, {band['sigma_ratio_90'][1][0]:.2f}-"
            f"{band['sigma_ratio_90'][1][1]:.2f})  RMS/CRB {band['rms_over_crb'][0]:.2f} "
            f"{band['rms_over_crb'][1]:.2f}",
            flush=True,
        )


def _write_angles(result, target):
    import fitting

    record = fitting.record_from_arrays(
        result.t_s,
        result.alpha,
        result.beta,
        sigma_alpha=result.sigma_alpha,
        sigma_beta=result.sigma_beta,
    )
    tmp = target / "angles.csv.tmp"
    tmp.write_text(fitting.record_csv(record))
    tmp.replace(target / "angles.csv")


def null_films(out, seeds, seconds, keep_films=False, first=0):
    """Render, track and (with ``keep_films``) keep ``seeds`` films of the null motion."""
    out = Path(out)
    if out.exists():
        print(f"{out}: exists; give a new folder (or --retrack / --diagnose it)", file=sys.stderr)
        sys.exit(2)
    out.mkdir(parents=True)
    rig = make_rig(True)
    for k in range(first, first + seeds):
        target = out / f"seed_{k:03d}"
        tmp = Path(tempfile.mkdtemp(prefix="null_film_"))
        try:
            folder = tmp / "film"
            t0 = time.perf_counter()
            render(scenario("null", duration=seconds), folder, rig=rig, defects="default", seed=k)
            t_render = time.perf_counter() - t0
            result = track(folder, load_geometry(folder / "rig.toml"))
            target.mkdir()
            _write_angles(result, target)
            shutil.copy(folder / "truth.csv", target / "truth.csv")
            shutil.copy(folder / "rig.toml", target / "rig.toml")
            if keep_films:
                shutil.move(str(folder), str(target / "film"))
            print(f"seed {k}: {result.summary()} (render {t_render:.0f} s)", flush=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


def null_retrack(out):
    """Track the kept films of a ``null-films --keep-films`` folder again (new tracker)."""
    for target in sorted(Path(out).glob("seed_*")):
        if not (target / "film").is_dir():
            continue
        result = track(target / "film", load_geometry(target / "rig.toml"))
        _write_angles(result, target)
        print(f"{target.name}: {result.summary()}", flush=True)


def null_diagnose(out):
    """Diagnose every seed's angles.csv; prints the effects named and the false-alarm count."""
    import fitting

    seeds = sorted(p for p in Path(out).glob("seed_*") if (p / "angles.csv").is_file())
    named = 0
    for target in seeds:
        result = fitting.diagnose(target / "angles.csv", target / "rig.toml")
        effects = ", ".join(result.effects) if result.effects else "none"
        named += bool(result.effects)
        print(f"{target.name}: judged {result.judged}, effects {effects}", flush=True)
    n = len(seeds)
    share = 100.0 * (n - named) / n if n else float("nan")
    print(f"no named effect in {n - named} of {n} seeds ({share:.1f} %; target >= 95 %)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "mode",
        nargs="?",
        default="conditions",
        choices=("conditions", "null-films", "null-retrack", "null-diagnose"),
    )
    ap.add_argument("out", nargs="?")
    ap.add_argument("--seconds", type=float, default=0.8)
    ap.add_argument("--seeds", type=int, default=3, help="films per condition (null-films: 40)")
    ap.add_argument(
        "--band-seeds",
        type=int,
        default=2,
        help="flat discs: releases from 39 deg in each of 8 directions, per seed (30-40 deg band)",
    )
    ap.add_argument("--conditions", default=",".join(CONDITIONS))
    ap.add_argument("--keep-films", action="store_true", help="null-films: keep the frames")
    ap.add_argument("--first-seed", type=int, default=0, help="null-films: seeds from this one")
    args = ap.parse_args()
    if args.mode.startswith("null-") and not args.out:
        ap.error(f"{args.mode} needs OUTDIR")
    if args.mode == "null-films":
        seconds = args.seconds if args.seconds != 0.8 else 3.0
        null_films(args.out, args.seeds, seconds, args.keep_films, args.first_seed)
        return
    if args.mode == "null-retrack":
        null_retrack(args.out)
        return
    if args.mode == "null-diagnose":
        null_diagnose(args.out)
        return
    names = [n for n in args.conditions.split(",") if n]
    unknown = [n for n in names if n not in CONDITIONS]
    if unknown:
        ap.error(f"unknown condition {unknown[0]!r}; known: {', '.join(CONDITIONS)}")
    tmp = Path(tempfile.mkdtemp(prefix="track_realism_"))
    try:
        seeds = list(range(1, args.seeds + 1))
        print(f"Table-1 release, {args.seeds} films of {args.seconds} s per condition")
        for name in names:
            band_seeds = list(range(args.band_seeds))
            print_row(run_condition(name, args.seconds, seeds, tmp, band_seeds))
            for leftover in tmp.iterdir():
                shutil.rmtree(leftover, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
