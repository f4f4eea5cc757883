"""``stabfit batch CAMPAIGN --rig R --out OUTDIR [--scheduler ADDRESS] [--workers N] [--force]``."""

import sys

from stabfit._checks import frame_rate
from stabfit._kernels import announce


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
    p.add_argument("campaign", metavar="CAMPAIGN", help="folder of runs")
    p.add_argument("--rig", required=True, metavar="R", help="rig.toml shared by the runs")
    p.add_argument("--out", required=True, metavar="OUTDIR", help="output folder")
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
    p.add_argument(
        "--frame-rate",
        type=frame_rate,
        metavar="FPS",
        help="frame rate for folders and videos (default: the rig's [camera] frame_rate)",
    )
    p.add_argument(
        "--combine",
        action="store_true",
        help="also fit all runs with results together (one tunnel condition: the rig's) into "
        "OUTDIR/_combined/",
    )
    p.add_argument("--force", action="store_true", help="redo runs whose outputs exist")
    p.set_defaults(handler=run)


def run(args):
    """Run the campaign, write summary.csv; exit 0, or 3 when any run failed."""
    from stabfit._cmd_run import check_rig, quiet_console
    from stabfit._pipeline import run_campaign

    quiet_console()
    check_rig(args.rig)
    announce("batch")
    done = [0]

    def report(row, total):
        done[0] += 1
        what = "unchanged, skipped" if row.get("skipped") else row["status"]
        text = row["verdict"] if row["status"] in ("ok", "flagged") else row["message"]
        print(f"[{done[0]}/{total}] {row['run']}: {what}: {text}", flush=True)

    outcome = run_campaign(
        args.campaign,
        args.rig,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        frame_rate=args.frame_rate,
        force=args.force,
        combine=args.combine,
        on_row=report,
    )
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
