"""A campaign: every run of a folder through the pipeline, resumably, and summary.csv."""

import contextlib
import time
from pathlib import Path

from stabfit._combine import COMBINED, combine_runs, run_rig
from stabfit._discover import CLASH, discover
from stabfit._executors import connect_scheduler, run_dask, run_local
from stabfit._interrupt import commit
from stabfit._run_folder import (
    COLUMNS,
    MANIFEST,
    STATUSES,
    confined,
    failed_row,
    ignored_row,
    unchanged_row,
)
from stabfit_common import OutputExists, clean_stale, output_lock

SUMMARY = "summary.csv"


class CampaignOutcome:
    """What :func:`run_campaign` did.

    Attributes
    ----------
    rows : list of dict
        One summary row per campaign entry (and the combined fit last, when asked for).
    summary : pathlib.Path
    summary_written : bool
        False when summary.csv already held exactly these rows.
    seconds : float
    """

    def __init__(self, rows, summary, summary_written, seconds):
        self.rows = rows
        self.summary = summary
        self.summary_written = summary_written
        self.seconds = seconds

    def counts(self):
        """Number of rows of each status."""
        return {s: sum(1 for r in self.rows if r["status"] == s) for s in STATUSES}


def summary_csv(rows):
    """summary.csv text: a header of :data:`COLUMNS` and one row each."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    return buf.getvalue()


def _check_outdir_placement(outdir, campaign, rig):
    """OUTDIR may sit in CAMPAIGN (it is then no entry) but not be, hold or lie in a run."""
    from stabfit_common import check_not_input, check_writable

    check_writable(outdir, True, kind="folder")
    check_not_input([outdir], [rig])
    out = Path(outdir).resolve()
    if out == campaign.resolve() or campaign.resolve().is_relative_to(out):
        raise OutputExists(f"{outdir}: is or contains the campaign {campaign}; use another --out")
    if out.is_relative_to(campaign.resolve()) and out.parent != campaign.resolve():
        raise OutputExists(f"{outdir}: lies inside a run of the campaign; choose another --out")


def _check_outdir(outdir):
    """OUTDIR is new (its parent exists) or an earlier batch's output; returns it absolute."""
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise OutputExists(f"{outdir}: exists and is not a folder; choose another --out")
    if outdir.is_dir():
        children = [p for p in outdir.iterdir() if not p.name.startswith(".")]
        ours = (outdir / SUMMARY).is_file() or any((p / MANIFEST).is_file() for p in children)
        if children and not ours:
            raise OutputExists(
                f"{outdir}: exists and is not a stabfit batch output; choose a new --out folder"
            )
    elif not outdir.absolute().parent.is_dir():
        raise OutputExists(f"{outdir}: folder {outdir.absolute().parent} does not exist")
    return outdir.absolute()


def run_campaign(campaign, rig, outdir, *, scheduler=None, workers=None, frame_rate=None,
                 force=False, combine=False, on_row=None):  # fmt: skip
    """Run every run of a campaign through the pipeline and write the summary.

    Parameters
    ----------
    campaign : path-like
        Folder whose subfolders and film files are the runs (:func:`discover`).
    rig : path-like
        rig.toml shared by the runs.
    outdir : path-like
        Created if missing (its parent must exist); run folders are ``outdir/<run>/`` and
        the summary is ``outdir/summary.csv``.
    scheduler : str, optional
        Address of a Dask distributed scheduler; the runs then go to its workers (which must
        see the same paths). Default: local processes.
    workers : int, optional
        Local processes (default 1; more pays only with spare cores, docs/pipeline.md).
    frame_rate : float, optional
    force : bool
        Redo runs whose folders exist.
    combine : bool
        Also fit all runs with results together into ``outdir/_combined/``.
    on_row : callable, optional
        ``on_row(row, total)`` as each entry finishes (for the command line).

    Returns
    -------
    CampaignOutcome
    """
    from tracking import InputError

    started = time.perf_counter()
    if workers is None:
        # one process: a run's tracking, fit and numpy calls already use more than one core,
        # so two workers on a 2-core machine were slower than one (docs/pipeline.md)
        workers = 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers: expected a positive integer, got {workers!r}")
    campaign, rig = Path(campaign).absolute(), Path(rig).absolute()
    _check_outdir_placement(outdir, campaign, rig)
    entries = discover(campaign, exclude=(outdir, rig))
    if not entries:
        raise InputError(f"{campaign}: holds no runs (no folders, no film files); check the path")
    with contextlib.ExitStack() as stack:
        # connect first: an unreachable scheduler is one line and no OUTDIR
        client = stack.enter_context(connect_scheduler(scheduler)) if scheduler else None
        stack.enter_context(output_lock(outdir))
        clean_stale(outdir)
        outdir = _check_outdir(outdir)
        return _campaign(entries, rig, outdir, client, workers, frame_rate, force, combine,
                         on_row, started)  # fmt: skip


def _campaign(entries, rig, outdir, client, workers, frame_rate, force, combine, on_row, started):
    total = len(entries) + bool(combine)
    rows, rigs_of = {}, {}

    def done(name, row):
        rows[name] = row
        if on_row is not None:
            on_row(row, total)

    def on_result(task, row):
        row["source"] = Path(task[0]).name
        done(task[4], row)

    try:
        # from here an interruption leaves a summary of what finished (made with OUTDIR, so
        # that an OUTDIR is never left without one)
        outdir.mkdir(exist_ok=True)
        tasks = []
        for name, path, reason in entries:
            relative = path.name
            if reason is not None and reason.startswith(CLASH):
                done(name, failed_row(name, relative, reason, ""))
                continue
            if reason is not None:
                done(name, {**ignored_row(name, relative, reason), "skipped": False, "output": ""})
                continue
            try:
                out = confined(outdir, name)
            except OutputExists as exc:
                done(name, failed_row(name, relative, str(exc), outdir / name))
                continue
            own_rig = rigs_of[name] = run_rig(path, rig)
            task = (str(path), str(own_rig), str(out), force, name, frame_rate)
            stored = None
            if not force:
                stored = unchanged_row(path, own_rig, out, name=name, frame_rate=frame_rate)
            if stored is not None:
                on_result(task, stored)
            else:
                tasks.append(task)

        if client is not None:
            run_dask(tasks, client, on_result)
        else:
            run_local(tasks, workers, on_result)
    except KeyboardInterrupt:
        # what finished is kept and summarised; the rest is redone by the next batch
        if outdir.is_dir():
            with commit():
                _write_summary(outdir, [rows[name] for name, _, _ in entries if name in rows])
        raise
    ordered = [rows[name] for name, _, _ in entries]
    if combine:
        runs = [r["run"] for r in ordered if r["status"] in ("ok", "flagged")]
        angles = [outdir / run / "angles.csv" for run in runs]
        rigs = [rigs_of.get(run, rig) for run in runs]
        row = combine_runs(angles, rigs, confined(outdir, COMBINED), force=force)
        done(COMBINED, row)
        ordered.append(row)
    path, written = _write_summary(outdir, ordered)
    return CampaignOutcome(ordered, path, written, time.perf_counter() - started)


def _write_summary(outdir, rows):
    """Write summary.csv unless it already holds exactly ``rows``; returns (path, written)."""
    from stabfit_common import write_text_atomic

    text = summary_csv(rows)
    path = outdir / SUMMARY
    try:
        unchanged = path.read_text(encoding="utf-8") == text
    except (OSError, UnicodeDecodeError):
        unchanged = False
    if not unchanged:
        write_text_atomic(path, text, force=True)
    return path, not unchanged
