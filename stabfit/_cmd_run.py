"""``stabfit run SOURCE --rig R --out OUTDIR [--workers N] [--frame-rate FPS] [--force]``."""

import logging
import sys
from pathlib import Path

from stabfit._checks import add_film_arguments, add_frame_rate, pipeline_options
from stabfit._kernels import announce, start_warming, stop_warming
from stabfit_common import OutputExists, check_input_path, check_not_input, check_writable


def register(sub):
    """Add the ``run`` sub-command."""
    p = sub.add_parser(
        "run",
        help="track, fit, diagnose and report one film",
        description="The whole pipeline on one film: read alpha and beta off every frame, fit "
        "the Note's equations, diagnose what they miss and write the report. OUTDIR (built "
        "atomically) gets angles.csv, diagnosis.json, fit.json (the diagnosed model's fit), "
        "report.html with its figures, run.log and manifest.json. Rerunning on unchanged "
        "inputs does nothing.",
    )
    add_film_arguments(p, "source", "SOURCE", "the film (folder, video, .cine, .mraw)",
                       "rig.toml (physics and geometry)", "OUTDIR", "output folder")  # fmt: skip
    p.add_argument("--workers", type=int, default=1, metavar="N", help="tracking processes")
    add_frame_rate(p)
    p.add_argument("--force", action="store_true", help="replace an existing OUTDIR")
    p.set_defaults(handler=run)


def quiet_console():
    """Keep the console at the level the user chose while run logs record INFO lines."""
    root = logging.getLogger()
    for handler in root.handlers:
        if handler.level == logging.NOTSET:
            handler.setLevel(root.level)


def check_rig(rig):
    """Read the rig's physics and geometry once, so a bad rig is one line before any work."""
    import fitting
    from stabfit._checks import check_rig_file
    from tracking import load_geometry

    check_rig_file(rig)
    fitting.load_rig(rig)
    load_geometry(rig)


def print_final_model(folder):
    """Print the coefficient table of a run folder's fit.json (nothing when it has none)."""
    import json

    import fitting

    path = Path(folder) / "fit.json"
    if not path.is_file():
        return
    fit = json.loads(path.read_text(encoding="utf-8"))
    model = " + ".join(["baseline", *fit.get("model", {}).get("effects", [])])
    print(f"\nfinal model: {model} ({fit.get('iterations')} iterations)")
    print(fitting.fit_table(fit))


def run(args):
    """Run the pipeline; exit 0 with results, 3 when the run failed (its log is kept)."""
    from stabfit import _interrupt
    from stabfit._checks import InputError, check_frame_names
    from stabfit._pipeline import run_one
    from stabfit._progress import bar

    if args.workers < 1:
        raise InputError(f"--workers: expected a positive integer, got {args.workers}")
    if not Path(args.source).exists():
        raise FileNotFoundError(2, "no such film (file or folder)", args.source)
    check_input_path(args.source, "film")
    check_frame_names(args.source)
    check_not_input([args.out], [args.source, args.rig])
    check_writable(args.out, True, kind="folder")  # a bad path is one line before any work
    quiet_console()
    check_rig(args.rig)
    announce("run")
    # a fresh install: fitting's kernels compile in a second process while this one tracks
    # (and compiles the tracker's); the diagnosis waits for them (see stabfit._kernels)
    warmer = start_warming("fitting")

    def progress(stage, text):
        print(f"{stage}: {text}", file=sys.stderr, flush=True)

    try:
        with bar("track", None) as frames:
            row = run_one(
                args.source, args.rig, args.out, progress=progress, track_progress=frames,
                **pipeline_options(args),
            )  # fmt: skip
    except _interrupt.Interrupted as exc:
        row = getattr(exc, "published", None)
        if row is None:
            raise
    finally:
        stop_warming(warmer)
    # the run is published (or failed, its log kept): a late Ctrl-C changes nothing now
    _interrupt.finishing()
    status = row["status"]
    if status == "exists":
        raise OutputExists(row["message"])
    if row["skipped"]:
        print(f"{args.out}: inputs unchanged and outputs complete; nothing to do")
        verb = "results in"
    else:
        verb = "wrote"
    if status == "failed":
        print(
            f"stabfit run: error: {row['message']} (log: {row['output']}/run.log)",
            file=sys.stderr,
        )
        return 3
    print(row["verdict"])
    print_final_model(row["output"])
    if row["flags"]:
        print(f"flagged frames: {row['flags']} (see angles.csv)")
    print(f"{verb} {row['output']}/: angles.csv, fit.json, diagnosis.json, report.html")
    return 0
