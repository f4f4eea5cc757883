"""``stabfit batch CAMPAIGN --rig R --out OUTDIR [--scheduler ADDRESS] [--workers N] [--force]``."""

import sys

from stabfit._checks import add_film_arguments, add_frame_rate, pipeline_options
from stabfit._kernels import announce, start_warming, stop_warming


def register(sub):
    """Add the ``batch`` sub-command."""
    p = sub.add_parser(
        "batch",
        help="run the pipeline on every film of a campaign",
        description="Every folder and every video, .cine or .mraw file in CAMPAIGN is a run; "
        "each goes through track, fit, diagnose and report into OUTDIR/<run>/ (see stabfit "
        "run), in parallel on local processes or on a Dask cluster, and OUTDIR/summary.csv "
        "gets one row per run. A broken run is a failed row and never stops the others; a "
        "rerun skips runs whose inputs are unchanged and whose outputs are complete.",
    )
    add_film_arguments(p, "campaign", "CAMPAIGN", "folder of runs",
                       "rig.toml shared by the runs", "OUTDIR", "output folder")  # fmt: skip
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask distributed scheduler, e.g. tcp://10.0.0.5:8786 (the workers must see "
        "CAMPAIGN, the rig and OUTDIR at the same paths)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local processes (default 1, never slower; more help with 4+ cores and many runs, "
        "see docs/pipeline.md); ignored with --scheduler",
    )
    add_frame_rate(p)
    p.add_argument(
        "--combine",
        action="store_true",
        help="also fit all runs with results together into OUTDIR/_combined/ (each run at "
        "its own rig.toml's tunnel condition, else the campaign's rig; the coefficients refer "
        "to the first run's rig)",
    )
    p.add_argument("--force", action="store_true", help="redo runs whose outputs exist")
    p.set_defaults(handler=run)


#: The coefficients printed per run (all eight, with sigma, are in summary.csv).
PRINTED = ("Cma0", "Cmq0", "Cnb0", "Cnr0")


def print_coefficients(rows):
    """Print the linear coefficients of every run with results, value and Cramér-Rao 1σ."""
    import fitting

    done = [r for r in rows if r.get("status") in ("ok", "flagged") and r.get("Cma0")]
    if not done:
        return
    width = max(len(r["run"]) for r in done) + 2
    print(f"\n{'run':<{width}}" + "".join(f"{c + ' [1/rad]':>22}" for c in PRINTED)
          + "  effects")  # fmt: skip
    for r in done:
        cells = []
        for c in PRINTED:
            value, sigma = fitting.format_estimate(float(r[c]), float(r[f"{c}_sigma"] or "nan"))
            cells.append(f"{value + ' ± ' + sigma:>22}")
        print(f"{r['run']:<{width}}" + "".join(cells) + f"  {r.get('effects') or '-'}")
    print("(1σ: Cramér-Rao bound; all coefficients with their σ in summary.csv)")


def run(args):
    """Run the campaign, write summary.csv; exit 0, or 3 when any run failed."""
    from stabfit._cmd_run import check_rig, quiet_console
    from stabfit._pipeline import discover, run_campaign
    from tracking import InputError

    quiet_console()
    if args.workers is not None and args.workers < 1:  # before the header announces them
        raise InputError(f"--workers: expected a positive integer, got {args.workers}")
    check_rig(args.rig)
    entries = discover(args.campaign, exclude=(args.out, args.rig))
    runs = sum(1 for _, _, reason in entries if reason is None)
    # run_campaign's default is one local process (docs/pipeline.md)
    where = f"on {args.scheduler}" if args.scheduler else f"on {args.workers or 1} "
    where += "" if args.scheduler else "local process(es)"
    print(f"batch: {runs} run(s) in {args.campaign} {where}; a line as each one finishes "
          "(tracking takes seconds per hundred frames)", flush=True)  # fmt: skip
    # the runs in this process: fitting's kernels compile in a second process while the
    # first run tracks (and compiles the tracker's); worker processes compile their own
    here = not args.scheduler and (args.workers or 1) == 1
    if not args.scheduler:  # a scheduler's workers compile (and cache) their own kernels
        announce("batch", parallel=here)
    elif args.combine:
        announce("fit")  # the combined fit runs here
    warmer = start_warming("fitting") if here and runs else None
    try:
        return _batch(args, entries, run_campaign)
    finally:
        stop_warming(warmer)


def _batch(args, entries, run_campaign):
    from stabfit._progress import bar

    done = [0]

    with bar("batch", len(entries) + bool(args.combine), unit="run") as advance:

        def report(row, total):
            done[0] += 1
            what = "unchanged, skipped" if row.get("skipped") else row["status"]
            text = row["verdict"] if row["status"] in ("ok", "flagged") else row["message"]
            line = f"[{done[0]}/{total}] {row['run']}: {what}: {text}"
            if advance is None:
                print(line, flush=True)
            else:
                from tqdm import tqdm

                tqdm.write(line)
                advance(1)

        outcome = run_campaign(
            args.campaign, args.rig, args.out, scheduler=args.scheduler, combine=args.combine,
            on_row=report, **pipeline_options(args),
        )  # fmt: skip
    print_coefficients(outcome.rows)
    counts = outcome.counts()
    text = ", ".join(f"{v} {k}" for k, v in counts.items() if v)
    skipped = sum(1 for r in outcome.rows if r.get("skipped"))
    print(
        f"{len(outcome.rows)} entries: {text}"
        + (f" ({skipped} unchanged, skipped)" if skipped else "")
        + f"; summary {outcome.summary}"
        + ("" if outcome.summary_written else " (unchanged)")
        + f" in {outcome.seconds:.1f} s"
    )
    if counts.get("failed") or counts.get("exists"):
        print(
            "stabfit batch: some runs have no results; see the message column of the summary",
            file=sys.stderr,
        )
        return 3
    return 0
