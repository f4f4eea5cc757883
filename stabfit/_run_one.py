"""One film through the whole chain: track, fit, diagnose, report, into one run folder.

:func:`run_one` is shared by ``stabfit run``, ``stabfit batch`` and ``stabfit demo``; the
folder it fills is built by :mod:`stabfit._run_folder`. :func:`open_film`, which times the
film and names where its rate came from, is ``stabfit track``'s too. Nothing here prints;
progress goes to ``logging`` (logger ``stabfit.pipeline``) and to an optional callback for
the command line.
"""

import json
import logging
import time
import traceback
from pathlib import Path

import numpy as np

from stabfit._inputs import diagnosis_dict
from stabfit._kernels import wait_warming
from stabfit._run_folder import (
    build_run_folder,
    empty_row,
    fit_columns,
    one_line,
    run_identity,
    stabfit_version,
    write_output,
)
from stabfit_common import escape_line

logger = logging.getLogger("stabfit.pipeline")


def _flags(result):
    counts = {k: v for k, v in result.counts().items() if v and k != "ok"}
    return counts, "; ".join(f"{v} {k}" for k, v in counts.items())


def _first_flagged(result, limit=3, without_angles=False):
    bad = ~result.tracked if without_angles else result.quality != "ok"
    rows = np.flatnonzero(bad)[:limit]
    parts = []
    for i in rows:
        why = result.messages[i]
        parts.append(
            f"frame {int(result.frame[i])} {result.quality[i]}" + (f" ({why})" if why else "")
        )
    return "; ".join(parts)


def angles_record(result, name="angles"):
    """The angles.csv record of a tracking result (flagged rows keep their empty angles)."""
    import fitting

    return fitting.Record(
        t=result.t_s,
        alpha=result.alpha,
        beta=result.beta,
        sigma_alpha=result.sigma_alpha,
        sigma_beta=result.sigma_beta,
        quality=result.quality,
        frame=result.frame,
        name=name,
    )


def open_film(source, geometry, frame_rate=None):
    """Open a film timed as the command line promises, its summary naming the rate's origin.

    Parameters
    ----------
    source : path-like
        The film (see :func:`tracking.open_source`).
    geometry : tracking.RigGeometry
        The rig's geometry; its ``[camera] frame_rate`` times the film without ``frame_rate``.
    frame_rate : float, optional
        [frames/s] of ``--frame-rate``.

    Returns
    -------
    tracking.FrameSource
        Its ``time_source`` (angles.csv's header, run.log) says whether the frames are timed
        by the rig, ``--frame-rate`` or the file's own header.
    """
    from tracking import open_source

    if frame_rate is not None:
        return open_source(source, frame_rate, rate_source="--frame-rate option")
    return open_source(source, geometry.camera.frame_rate, rate_source="rig's [camera] frame_rate")


def _process(source, rig, folder, row, frame_rate, workers, progress, written,
             track_progress=None):  # fmt: skip
    """Track, fit, diagnose and report into ``folder``; fills ``row``; raises on failure."""
    import fitting
    from fitting import write_report
    from tracking import load_geometry, track

    def stage(name, text):
        logger.info("%s: %s", name, text)
        if progress is not None:
            progress(name, text)

    from stabfit._checks import check_frame_names

    check_frame_names(source)
    geometry = load_geometry(rig)
    physics = fitting.load_rig(rig)
    started = time.perf_counter()
    with open_film(source, geometry, frame_rate) as film:
        stage("open", film.summary())
        wait_warming("tracking")  # a second process compiling the tracker's kernels (demo)
        result = track(film, geometry, workers=workers, progress=track_progress)
    counts, flags = _flags(result)
    row.update(frames=str(len(result)), tracked=str(int(result.tracked.sum())))
    missing = int((~result.tracked).sum())  # flagged rows: frames without angles
    row.update(flagged=str(missing), flags=flags)
    record = angles_record(result, row["run"])
    comments = [
        f"stabfit run: {escape_line(result.source)}",
        f"rig: {escape_line(rig)}",
        escape_line(result.summary()),
        "quality: ok | partial (fewer marks) | unregistered (jitter not removed) | "
        "lost | unreadable | duplicate (empty angles for the last three)",
    ]
    write_output(folder, "angles.csv", fitting.record_csv(record, comments), written)
    stage("track", f"{result.summary()} in {time.perf_counter() - started:.1f} s")
    if counts:
        logger.info("flagged frames: %s; first: %s", flags, _first_flagged(result))
    if not result.tracked.any():
        raise fitting.InputError(
            f"{source}: no frame could be tracked ({flags}); check the film and the rig's marks"
        )

    started = time.perf_counter()
    wait_warming("fitting")  # fitting's kernels compiled meanwhile in a second process
    diagnosis = fitting.diagnose(record, physics)
    about = fitting.provenance([record], sources=[str(source)], rig=str(rig))
    about["flagged_frames"] = {record.name: missing}
    write_output(
        folder,
        "diagnosis.json",
        json.dumps(diagnosis_dict(diagnosis, about), indent=2, allow_nan=False) + "\n",
        written,
    )
    baseline = diagnosis.baseline
    if not baseline:
        raise fitting.FailedFit(f"the baseline fit did not converge: {baseline.message}")
    final = diagnosis.extended if diagnosis.judged and diagnosis.effects else baseline
    text = json.dumps(final.to_dict(provenance=about), indent=2, allow_nan=False) + "\n"
    write_output(folder, "fit.json", text, written)
    stage("diagnose", f"{diagnosis.summary} ({time.perf_counter() - started:.1f} s)")
    row.update(effects=" ".join(diagnosis.effects), verdict=diagnosis.summary)
    fit_columns(row, final)

    row["status"] = "flagged" if missing else "ok"
    notes = []
    if missing:
        notes.append(f"frames without angles: {_first_flagged(result, without_angles=True)}")
    started = time.perf_counter()
    before = {p.name for p in Path(folder).iterdir()}
    try:
        write_report(diagnosis, folder, provenance=about)
    except Exception as exc:  # the results stand without their presentation
        notes.append(f"report not written: {one_line(exc)}")
        logger.info("report failed:\n%s", traceback.format_exc())
    else:
        stage("report", f"report.html in {time.perf_counter() - started:.1f} s")
    written.extend(sorted({p.name for p in Path(folder).iterdir()} - before))
    row["message"] = "; ".join(notes)
    return diagnosis


def run_one(source, rig, outdir, *, force=False, name=None, frame_rate=None, workers=1,
            progress=None, track_progress=None):  # fmt: skip
    """Run one film through tracking, fitting, diagnosis and the report.

    Parameters
    ----------
    source : path-like
        The film (see :func:`tracking.open_source`).
    rig : path-like
        rig.toml with the physics and the geometry tables.
    outdir : path-like
        The run's output folder; its parent must exist. Built atomically.
    force : bool
        Replace an existing ``outdir`` even when it is complete and its inputs unchanged,
        or when it holds something else.
    name : str, optional
        The run's name in its summary row (default: the folder name of ``outdir``).
    frame_rate : float, optional
        [frames/s] for films without timing (default: the rig's ``[camera] frame_rate``).
    workers : int
        Tracking processes for this run.
    progress : callable, optional
        ``progress(stage, text)`` after each stage (for the command line).
    track_progress : callable, optional
        Called with the number of frames just tracked (for a progress bar).

    Returns
    -------
    dict
        The summary row (keys :data:`COLUMNS`), plus ``"skipped"`` (True when the run was
        unchanged and nothing was done) and ``"output"`` (the run folder). Failures are
        rows with ``status`` "failed" and a one-line ``message``; this function raises only
        for a missing parent folder of ``outdir``.
    """
    outdir = Path(outdir)
    name = name or outdir.name
    row = empty_row(name, source)
    try:
        identity = run_identity(source, rig, frame_rate)
    except OSError as exc:
        # an unreadable film is a result too (failed, with the reason), recorded under an
        # identity that a rerun reproduces as long as the film stays unreadable
        row.update(status="failed", message=one_line(exc))
        identity = {"unreadable": row["message"], "stabfit": stabfit_version()}

    def work(folder, written):
        logger.info("run %s: source %s, rig %s, stabfit %s", name, source, rig,
                    stabfit_version())  # fmt: skip
        if "unreadable" in identity:
            return
        logger.info("input sha256 %s, rig sha256 %s", identity["input_sha256"],
                    identity["rig_sha256"])  # fmt: skip
        _process(source, rig, folder, row, frame_rate, workers, progress, written,
                 track_progress)  # fmt: skip

    return build_run_folder(outdir, identity, row, force, work, source=source, rig=rig)
