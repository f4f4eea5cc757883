"""``stabfit demo OUTDIR``: film a seed-like run with a hidden effect, then the whole pipeline.

The footage is what ``stabfit synth --scenario quadratic_damping_pitch`` renders: the Note's
Table-1 simulation inputs on the seed rig, released at rest from alpha = beta = 28 deg,
3 s at 250 frames/s, 640 x 480, with the default film defects (grain, blur, vignetting,
flicker, jitter, dust, scratches, dropped and duplicated frames) and velocity-squared
damping of the pitch bearing (c = 0.1 1/rad, about a fifth of the linear damping at the peak
rate) hidden in the motion. Frames are numbered by camera slot, so a dropped frame is a gap
in time and a duplicated one a flagged row.
"""

import json
import sys
import time
from pathlib import Path

#: The hidden effect and its magnitude (synth's default for this scenario).
EFFECT = "quadratic_damping_pitch"
PARAMETER = "quadratic_damping_pitch.c"
MAGNITUDE = 0.1  # [1/rad]
DURATION = 3.0  # [s]


def register(sub):
    """Add the ``demo`` sub-command."""
    p = sub.add_parser(
        "demo",
        help="film a seed-like run with a hidden effect and put it through the pipeline",
        description="Render 3 s of mirror-view footage of a Table-1 release on the seed rig "
        "with default film defects and a hidden effect (velocity-squared pitch damping), then "
        "track, fit, diagnose and report it, and compare the estimates with the truth. "
        "OUTDIR gets footage/ (frames, truth.csv, rig.toml, meta.json), run/ (angles.csv, "
        "fit.json, diagnosis.json, report.html, run.log) and truth_vs_estimate.csv.",
    )
    p.add_argument("outdir", metavar="OUTDIR", help="output folder (must not exist)")
    p.add_argument("--seed", type=int, default=0, help="film-defect seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing OUTDIR")
    p.set_defaults(handler=run)


def format_estimate(value, std):
    """Value and sigma as text, the value's digits following sigma (fitting.format_estimate)."""
    import fitting

    return fitting.format_estimate(value, std)


def _cumulative(advance):
    """A ``progress(done)`` callback (frames done so far) for a bar that takes increments."""
    if advance is None:
        return None
    last = [0]

    def progress(done):
        advance(done - last[0])
        last[0] = done

    return progress


def _say(text):
    print(text, flush=True)


def _table(truth, baseline, final, effect_estimate):
    """Rows (name, truth, baseline (v, s) or None, diagnosed (v, s) or None)."""
    rows = []
    for name, value in truth.items():
        rows.append((name, value, baseline.get(name), final.get(name)))
    rows.append((PARAMETER, MAGNITUDE, None, effect_estimate))
    return rows


def _coefficients(fit):
    return {k: (v["value"], v["std"]) for k, v in (fit or {}).get("coefficients", {}).items()}


def run(args):
    """Render, run the pipeline, print the verdict and the truth-vs-estimate table."""
    from stabfit_common import check_writable, output_lock

    check_writable(args.outdir, args.force, kind="folder")
    with output_lock(args.outdir):
        return _demo(args)


def _demo(args):
    import shutil
    import tempfile

    from stabfit._kernels import start_warming, stop_warming

    # compile fitting's kernels in a second process from the start, the tracker's as soon as
    # there are frames to track (see _warm_tracking); this process renders meanwhile
    warmers = {"fitting": start_warming("fitting")}
    scratch = Path(tempfile.mkdtemp(prefix="stabfit-demo-"))
    try:
        return _demo_run(args, warmers, scratch)
    finally:
        for process in warmers.values():
            stop_warming(process)
        shutil.rmtree(scratch, ignore_errors=True)


#: Frames the second process tracks to compile the tracker's kernels.
WARM_FRAMES = 8


def _warm_tracking(motion, rig, defects, seed, warmers, folder):
    """Render the film's first frames in memory and have a second process track them.

    Compiling the tracker's kernels (the longest compile) then overlaps the rendering; the
    first frames are rendered here, so synth's own kernels are compiled (and cached) by this
    process alone before the second one starts.
    """
    import numpy as np

    from stabfit._kernels import pending_group, start_warming
    from synth import Appearance, Renderer, iter_frames

    if not pending_group("tracking"):
        return
    geometry = rig.geometry
    geometry = geometry.replace(camera=geometry.camera.replace(frame_rate=motion.frame_rate))
    renderer = Renderer(geometry, rig.shape, Appearance(), defects, 8)
    frames = []
    for image, _, copies in iter_frames(motion, renderer, seed):
        if copies and image is not None:
            frames.append(image)
        if len(frames) == WARM_FRAMES:
            break
    path = Path(folder) / "warm_frames.npy"
    np.save(path, np.stack(frames))
    warmers["tracking"] = start_warming("tracking", str(path))


def _demo_run(args, warmers, scratch):
    import shutil

    from stabfit._cmd_run import print_final_model, quiet_console
    from stabfit._kernels import announce
    from stabfit._pipeline import run_one
    from stabfit._progress import bar
    from stabfit_common import atomic_directory, write_text_atomic
    from synth import TABLE1_SIMULATION, defects_preset, render, resolve_rig, scenario

    quiet_console()
    announce("demo")
    rig = resolve_rig(None)
    started = time.perf_counter()
    out = Path(args.outdir)
    _say("synth: simulating the release ...")
    motion = scenario(
        "seed-table1-sim",
        rig=rig.physics,
        frame_rate=rig.geometry.camera.frame_rate,
        duration=DURATION,
        effects={EFFECT: MAGNITUDE},
    )
    defects = defects_preset("default")
    _warm_tracking(motion, rig, defects, args.seed, warmers, scratch)
    _say(
        f"synth: rendering {len(motion.t)} frames of 640x480 footage, Table-1 release from "
        "28 deg, default film defects, a hidden effect ..."
    )
    t0 = time.perf_counter()
    # the footage is built atomically and then stays where the run reads it, so every path
    # the run records (run.log, manifest.json, the angles.csv header) exists afterwards
    with atomic_directory(out, args.force) as tmp, bar("synth", len(motion.t)) as frames:
        summary = render(
            motion,
            tmp / "footage",
            rig=rig,
            defects=defects,
            seed=args.seed,
            progress=_cumulative(frames),
            extra_meta={"stabfit demo": {"hidden_effect": {PARAMETER: MAGNITUDE}}},
        )
    _say(f"synth: {summary.n_files} frames written in {time.perf_counter() - t0:.1f} s")

    def progress(stage, text):
        # (the pipeline waits for the second processes' compiles before it calls a kernel)
        if stage == "open":
            _say(f"track: reading {text} ...")
        else:
            _say(f"{stage}: {text}")
        if stage == "track":
            _say("diagnose: fitting the baseline and testing the effect vocabulary ...")

    footage = out / "footage"
    try:
        with bar("track", summary.n_files) as frames:
            row = run_one(footage, footage / "rig.toml", out / "run", name="demo",
                          progress=progress, track_progress=frames)  # fmt: skip
        if row["status"] not in ("ok", "flagged"):
            print(f"stabfit demo: error: {row['message']}", file=sys.stderr)
            # keep what was made (footage, log) under OUTDIR for a look
            status = 3
        else:
            status = 0
        fit = diagnosis = None
        if (out / "run" / "fit.json").is_file():
            fit = json.loads((out / "run" / "fit.json").read_text())
            diagnosis = json.loads((out / "run" / "diagnosis.json").read_text())
        baseline = _coefficients(diagnosis.get("baseline") if diagnosis else None)
        final = _coefficients(fit)
        effect = None
        if fit and PARAMETER in fit.get("parameters", {}):
            p = fit["parameters"][PARAMETER]
            effect = (p["value"], p["std"])
        rows = _table(TABLE1_SIMULATION, baseline, final, effect)
        lines = ["name,truth,baseline,baseline_sigma,diagnosed,diagnosed_sigma"]
        for name, truth, b, f in rows:
            cells = [*(b or ("", "")), *(f or ("", ""))]
            lines.append(
                ",".join([name, repr(truth), *(repr(c) if c != "" else "" for c in cells)])
            )
        write_text_atomic(out / "truth_vs_estimate.csv", "\n".join(lines) + "\n")
    except BaseException:
        # interrupted or broken half-way: a demo folder without its run is no demo
        shutil.rmtree(out, ignore_errors=True)
        raise

    _say("")
    _say(f"hidden effect: {EFFECT}, c = {MAGNITUDE} 1/rad")
    _say(f"verdict: {row['verdict'] or row['message']}")
    named = EFFECT in row["effects"].split()
    _say(
        "the diagnosis named the hidden effect"
        if named and row["effects"] == EFFECT
        else "the diagnosis named " + (row["effects"] or "nothing") + f", not (only) {EFFECT}"
    )
    if final:
        print_final_model(out / "run")
        _say("")
        _say("against the truth (1σ: Cramér-Rao bound; error/σ of the diagnosed model):")
        _say(f"{'':<27}{'truth':>9}{'baseline model':>24}{'diagnosed model':>24}{'error/σ':>9}")
        for name, truth, b, f in rows:
            bt = " ± ".join(format_estimate(*b)) if b else "-"
            ft = " ± ".join(format_estimate(*f)) if f else "not named"
            z = f"{(f[0] - truth) / f[1]:+.1f}" if f and f[1] > 0 else ""
            _say(f"{name:<27}{truth:>9.4g}{bt:>24}{ft:>24}{z:>9}")
    _say("")
    _say(f"wrote {out}/: footage/, run/ (report: {out}/run/report.html), truth_vs_estimate.csv")
    _say(f"demo took {time.perf_counter() - started:.0f} s")
    return status
