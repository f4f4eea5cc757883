"""One run through the whole pipeline (track, fit, diagnose, report), safely and resumably.

:func:`run_one` is shared by ``stabfit run``, ``stabfit batch`` and ``stabfit demo``. A run's
output folder is built in a temporary sibling and renamed into place only when complete, so
a reader never sees half a run, and it always holds:

``run.log``        every log line of the run (tracking, fitting, the pipeline itself)
``manifest.json``  the input identity (content hash of the film, hash of the rig file,
                   stabfit version, settings), the outputs written with their sizes, and
                   the run's summary row

and, as far as the run got, ``angles.csv``, ``diagnosis.json``, ``fit.json``, ``report.html``
and its figures. A rerun whose inputs hash the same and whose outputs are all present is
skipped: nothing is read beyond the inputs' bytes and nothing is written. A run folder that
holds something else is only replaced with ``force``.

Nothing here prints; progress goes to ``logging`` (logger ``stabfit.pipeline``) and to an
optional callback for the command line.
"""

import contextlib
import dataclasses
import hashlib
import importlib.metadata
import json
import logging
import math
import os
import re
import shutil
import signal
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from stabfit._inputs import diagnosis_dict
from stabfit._interrupt import Interrupted, commit, in_task, is_interrupt, requested, worker_init
from stabfit_common import (
    FILM_SUFFIXES,
    IMAGE_FORMATS,
    PHOTRON_SUFFIXES,
    VIDEO_SUFFIXES,
    OutputExists,
    clean_stale,
    escape_line,
    file_mode,
    make_temp_folder,
    output_lock,
    replace_folder,
)

logger = logging.getLogger("stabfit.pipeline")

SCHEMA = "stabfit.run/1"
MANIFEST = "manifest.json"
LOG = "run.log"
#: Outputs of a run that got all the way through.
OUTPUTS = ("angles.csv", "diagnosis.json", "fit.json", "report.html")
#: Loggers whose records go into a run's run.log.
LOGGERS = ("stabfit", "tracking", "fitting", "synth")
COEFFICIENTS = ("Cma0", "Cma2", "Cmq0", "Cmq2", "Cnb0", "Cnb2", "Cnr0", "Cnr2")
#: Columns of a summary row (summary.csv), in order.
COLUMNS = (
    ("run", "source", "status", "frames", "tracked", "flagged", "flags", "effects", "verdict")
    + tuple(c for name in COEFFICIENTS for c in (name, f"{name}_sigma"))
    + ("effect_parameters", "residual_rms_alpha_rad", "residual_rms_beta_rad", "seconds")
    + ("message",)
)
#: status values: results written (``ok``: every frame has angles, though some may be
#: ``partial`` or ``unregistered``; ``flagged``: some frames have none: lost, unreadable or
#: duplicate rows of angles.csv), no result (``failed``, with the reason), an output folder that
#: may not be replaced without force (``exists``), an entry of a campaign that is not a run
#: (``ignored``).
STATUSES = ("ok", "flagged", "failed", "exists", "ignored")


def stabfit_version():
    """The installed stabfit version ("unknown" when not installed)."""
    try:
        return importlib.metadata.version("stabfit")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


# -- input identity --------------------------------------------------------------------


def _file_digest(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def input_files(source):
    """The files whose bytes make up a film, in a fixed order.

    Parameters
    ----------
    source : path-like
        A folder of frames, a synth output folder (its ``frames/`` are the film), a video,
        ``.cine`` or Photron file (``.mraw`` with its ``.cih``/``.cihx`` header).

    Returns
    -------
    list of pathlib.Path
        Empty for an empty folder or a missing path.
    """
    from tracking import InputError, list_frames

    source = Path(source)
    if source.is_dir():
        folder = source / "frames" if (source / "frames").is_dir() else source
        try:
            files, _ = list_frames(folder)
        except InputError:
            # no frames, or frames the tracker refuses: hash what is there, so that the
            # refusal is not repeated unless the folder changes
            files = sorted(
                p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
            )
        return list(files)
    if source.is_file():
        if source.suffix.lower() in PHOTRON_SUFFIXES:
            return sorted(
                p
                for p in source.parent.iterdir()
                if p.stem == source.stem and p.suffix.lower() in PHOTRON_SUFFIXES and p.is_file()
            )
        return [source]
    return []


def input_hash(source):
    """SHA-256 over the names, sizes and contents of a film's files (hex string)."""
    h = hashlib.sha256()
    for path in input_files(source):
        h.update(f"{path.name}\0{path.stat().st_size}\0".encode())
        h.update(bytes.fromhex(_file_digest(path)))
    return h.hexdigest()


def rig_hash(rig):
    """SHA-256 of the rig file (hex string)."""
    return _file_digest(rig)


# -- names and confinement ----------------------------------------------------------------

_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")
MAX_NAME = 80


def safe_name(name):
    """A run name that is one plain folder name: letters, digits, ``_`` and ``-`` only.

    Everything else (path separators, dots, spaces, non-ASCII) becomes ``_``, so the name
    can never be ``..``, hidden, absolute or nested; over-long names are cut and made
    unique by a short hash of the original.
    """
    text = str(name)
    safe = _UNSAFE.sub("_", text).strip("_-") or "run"
    if len(safe) > MAX_NAME:
        safe = safe[: MAX_NAME - 9] + "-" + hashlib.sha256(text.encode()).hexdigest()[:8]
    return safe


def confined(outdir, name):
    """``outdir / name``, checked to be a direct child of ``outdir`` and no symbolic link.

    Raises
    ------
    OutputExists
        When the path would leave ``outdir``.
    """
    outdir = Path(outdir)
    path = outdir / name
    if (
        Path(name).name != name
        or name in ("", ".", "..")
        or path.is_symlink()
        or path.resolve().parent != outdir.resolve()
    ):
        raise OutputExists(f"{path}: a run folder must be a plain folder inside {outdir}")
    return path


# -- run log ------------------------------------------------------------------------------


class _ThreadFilter(logging.Filter):
    """Keep the records of one thread (Dask runs several tasks per worker process)."""

    def __init__(self):
        super().__init__()
        self.ident = threading.get_ident()

    def filter(self, record):
        return record.thread == self.ident


# Runs open at once in this process (Dask threads), and the logger levels before the first.
_LOG_LOCK = threading.Lock()
_LOG_STATE = {"open": 0, "levels": {}}


@contextlib.contextmanager
def _run_log(path):
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setLevel(logging.INFO)
    handler.setFormatter(
        logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S")
    )
    handler.addFilter(_ThreadFilter())
    loggers = [logging.getLogger(name) for name in LOGGERS]
    with _LOG_LOCK:
        if _LOG_STATE["open"] == 0:
            _LOG_STATE["levels"] = {lg.name: lg.level for lg in loggers}
            for lg in loggers:
                if lg.getEffectiveLevel() > logging.INFO:
                    lg.setLevel(logging.INFO)
        _LOG_STATE["open"] += 1
        for lg in loggers:
            lg.addHandler(handler)
    try:
        yield
    finally:
        with _LOG_LOCK:
            for lg in loggers:
                lg.removeHandler(handler)
            _LOG_STATE["open"] -= 1
            if _LOG_STATE["open"] == 0:
                for lg in loggers:
                    lg.setLevel(_LOG_STATE["levels"].get(lg.name, logging.NOTSET))
        handler.close()


# -- manifest -----------------------------------------------------------------------------


def _identity(source, rig, frame_rate):
    """What a run's results depend on."""
    return {
        "input_sha256": input_hash(source),
        "rig_sha256": rig_hash(rig),
        "stabfit": stabfit_version(),
        "frame_rate": frame_rate,
    }


def read_manifest(folder):
    """The manifest of a run folder, or None when absent or unreadable."""
    try:
        return json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_complete(folder, manifest):
    """Whether every output the manifest lists is present with its recorded size."""
    if not manifest or manifest.get("schema") != SCHEMA:
        return False
    outputs = manifest.get("outputs")
    if not isinstance(outputs, dict) or not outputs:
        return False
    for name, size in outputs.items():
        path = Path(folder) / name
        if Path(name).name != name or not path.is_file() or path.stat().st_size != size:
            return False
    return True


# -- the run ------------------------------------------------------------------------------


def _empty_row(name, source):
    row = dict.fromkeys(COLUMNS, "")
    row.update(run=name, source=str(source))
    return row


def ignored_row(name, source, reason):
    """The summary row of a campaign entry that is not a run."""
    row = _empty_row(name, source)
    row.update(status="ignored", message=reason)
    return row


def _num(value):
    value = float(value)
    return repr(value) if math.isfinite(value) else ""


def _one_line(exc):
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    known = _expected_errors()
    return text if isinstance(exc, known) and text else f"{type(exc).__name__}: {text}"


def _expected_errors():
    import fitting
    from stabfit_common import InputError

    # InputError is the base of every package's own (fitting's, tracking's, synth's, ours)
    return (InputError, fitting.FailedFit, OutputExists, OSError)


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


def _fit_columns(row, result):
    coefficients = result.coefficients
    for name in COEFFICIENTS:
        value, std = coefficients[name]
        row[name] = _num(value)
        row[f"{name}_sigma"] = _num(std)
    effect_params = [
        f"{n}={_num(v)}±{_num(s)}"
        for n, (v, s) in result.parameters.items()
        if "." in n  # effect parameters are named "<effect>.<name>"
    ]
    row["effect_parameters"] = "; ".join(effect_params)
    row["residual_rms_alpha_rad"] = _num(result.residual_rms[0])
    row["residual_rms_beta_rad"] = _num(result.residual_rms[1])


def _write(folder, name, text, written):
    path = Path(folder) / name
    path.write_text(text, encoding="utf-8", newline="")
    os.chmod(path, file_mode())  # the run folder is published as is: modes follow the umask
    written.append(name)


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


def _process(source, rig, folder, row, frame_rate, workers, progress, written,
             track_progress=None):  # fmt: skip
    """Track, fit, diagnose and report into ``folder``; fills ``row``; raises on failure."""
    import fitting
    from fitting import write_report
    from tracking import load_geometry, open_source, track

    def stage(name, text):
        logger.info("%s: %s", name, text)
        if progress is not None:
            progress(name, text)

    from stabfit._checks import check_frame_names

    check_frame_names(source)
    geometry = load_geometry(rig)
    physics = fitting.load_rig(rig)
    rate = frame_rate or geometry.camera.frame_rate
    started = time.perf_counter()
    # FFmpeg would print a line per damaged video frame; those frames are flagged rows
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    with open_source(source, frame_rate=rate) as film:
        if film.time_source == "frame_rate argument":  # say where the rate really came from
            film.time_source = "--frame-rate option" if frame_rate else "rig's [camera] frame_rate"
        stage("open", film.summary())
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
    _write(folder, "angles.csv", fitting.record_csv(record, comments), written)
    stage("track", f"{result.summary()} in {time.perf_counter() - started:.1f} s")
    if counts:
        logger.info("flagged frames: %s; first: %s", flags, _first_flagged(result))
    if not result.tracked.any():
        raise fitting.InputError(
            f"{source}: no frame could be tracked ({flags}); check the film and the rig's marks"
        )

    started = time.perf_counter()
    diagnosis = fitting.diagnose(record, physics)
    about = fitting.provenance([record], sources=[str(source)], rig=str(rig))
    about["flagged_frames"] = {record.name: missing}
    _write(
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
    _write(folder, "fit.json", text, written)
    stage("diagnose", f"{diagnosis.summary} ({time.perf_counter() - started:.1f} s)")
    row.update(effects=" ".join(diagnosis.effects), verdict=diagnosis.summary)
    _fit_columns(row, final)

    row["status"] = "flagged" if missing else "ok"
    notes = []
    if missing:
        notes.append(f"frames without angles: {_first_flagged(result, without_angles=True)}")
    started = time.perf_counter()
    before = {p.name for p in Path(folder).iterdir()}
    try:
        write_report(diagnosis, folder, provenance=about)
    except Exception as exc:  # the results stand without their presentation
        notes.append(f"report not written: {_one_line(exc)}")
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
    row = _empty_row(name, source)
    try:
        identity = _identity(source, rig, frame_rate)
    except OSError as exc:
        # an unreadable film is a result too (failed, with the reason), recorded under an
        # identity that a rerun reproduces as long as the film stays unreadable
        row.update(status="failed", message=_one_line(exc))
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

    return _build(outdir, identity, row, force, work, source=source, rig=rig)


def _stored_row(outdir, identity, manifest, name):
    """The recorded row of an unchanged, complete run folder, or None."""
    if manifest is None or manifest.get("identity") != identity:
        return None
    if not is_complete(outdir, manifest) or not isinstance(manifest.get("row"), dict):
        return None
    logger.info("%s: unchanged since %s; skipped", name, manifest.get("finished"))
    return {**manifest["row"], "run": name, "skipped": True, "output": str(outdir)}


def unchanged_row(source, rig, outdir, *, name=None, frame_rate=None):
    """The recorded row when ``outdir`` holds a complete run of these very inputs, else None.

    Cheap (it hashes the inputs and reads the manifest), so a campaign can skip unchanged
    runs before handing the rest to workers.
    """
    outdir = Path(outdir)
    manifest = read_manifest(outdir)
    if manifest is None:
        return None
    try:
        identity = _identity(source, rig, frame_rate)
    except OSError:
        return None
    return _stored_row(outdir, identity, manifest, name or outdir.name)


def _build(outdir, identity, row, force, work, **about):
    """Skip, refuse or (re)build the output folder of one run; returns its row."""
    extra = {"skipped": False, "output": str(outdir)}
    if not outdir.absolute().parent.is_dir():
        raise OutputExists(f"{outdir}: folder {outdir.absolute().parent} does not exist")
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(output_lock(outdir))
        except OutputExists as exc:  # another writer has it: its results are not ours to touch
            row.update(status="exists", message=str(exc))
            return {**row, **extra}
        clean_stale(outdir)
        return _build_locked(outdir, identity, row, force, work, extra, about)


def _build_locked(outdir, identity, row, force, work, extra, about):
    if outdir.exists() or outdir.is_symlink():
        manifest = read_manifest(outdir)
        stored = None if force else _stored_row(outdir, identity, manifest, row["run"])
        if stored is not None:
            return stored
        if not force:
            why = _why_not_stored(outdir, identity, manifest)
            row.update(status="exists", message=f"{outdir}: {why}; pass --force to replace it")
            return {**row, **extra}
        if outdir.is_symlink() or not outdir.is_dir():
            row.update(status="failed", message=f"{outdir}: not a folder; remove it first")
            return {**row, **extra}

    started = time.perf_counter()
    tmp = make_temp_folder(outdir.absolute())
    written = []
    try:
        with _run_log(tmp / LOG):
            try:
                work(tmp, written)
            except Exception as exc:  # one broken run must never stop the others
                if is_interrupt(exc):  # e.g. Ctrl-C inside a numba kernel: SystemError
                    raise Interrupted(requested() or signal.SIGINT) from exc
                expected = isinstance(exc, _expected_errors())
                row.update(status="failed", message=_one_line(exc))
                logger.info("failed: %s", row["message"])
                if not expected:
                    logger.info("unexpected error:\n%s", traceback.format_exc())
            row["seconds"] = f"{time.perf_counter() - started:.2f}"
            note = f": {row['message']}" if row["message"] else ""
            logger.info("status %s%s", row["status"], note)
        manifest = {
            "schema": SCHEMA,
            "identity": identity,
            **{k: str(v) for k, v in about.items()},
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "outputs": {n: (tmp / n).stat().st_size for n in [LOG, *written]},
            "row": row,
        }
        _write(tmp, MANIFEST, json.dumps(manifest, indent=2) + "\n", [])
        with commit():
            if requested() is not None:  # a signal swallowed on the way (in a __del__)
                raise Interrupted(requested())
            replace_folder(tmp, outdir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {**row, **extra}


def _why_not_stored(outdir, identity, manifest):
    """Why an existing run folder is not taken as the result of these inputs (one phrase)."""
    if manifest is None:
        return "exists and is not a complete stabfit run"
    stored = manifest.get("identity") or {}
    if stored == identity:
        missing = [
            name
            for name, size in (manifest.get("outputs") or {}).items()
            if not (outdir / name).is_file() or (outdir / name).stat().st_size != size
        ]
        return f"is an incomplete run of these inputs ({', '.join(missing)} missing or changed)"
    names = {"input_sha256": "film", "rig_sha256": "rig", "stabfit": "stabfit version"}
    names["frame_rate"] = "--frame-rate"
    changed = [names.get(k, k) for k in sorted(set(stored) | set(identity))
               if stored.get(k) != identity.get(k)]  # fmt: skip
    return f"holds results of other inputs ({', '.join(changed)} changed)"


# -- combined fit of several runs -----------------------------------------------------------

COMBINED = "_combined"


RUN_RIG = "rig.toml"


def run_rig(path, rig):
    """The rig of one campaign run: its folder's own rig.toml, else the campaign's ``rig``.

    A run folder that carries a rig.toml was flown at that rig's tunnel condition (synth's
    footage folders carry theirs); a video file, or a folder without one, takes ``rig``.
    """
    own = Path(path) / RUN_RIG
    return own if Path(path).is_dir() and own.is_file() else Path(rig)


def combine_runs(angle_files, rig, outdir, *, force=False, progress=None):
    """Fit and diagnose several runs together, at one tunnel condition or several.

    The runs share the aerodynamic coefficients; each keeps its own initial conditions
    (and, with a rig per run, its own tunnel condition: the coefficients then refer to the
    first run's rig, see ``fitting.fit``).

    Parameters
    ----------
    angle_files : sequence of path-like
        The runs' angles.csv files.
    rig : path-like or sequence of path-like
        rig.toml of the common condition, or one per angles file.
    outdir : path-like
        Output folder (diagnosis.json, fit.json, report.html, run.log, manifest.json).
    force : bool
        As for :func:`run_one`.
    progress : callable, optional

    Returns
    -------
    dict
        A summary row whose ``source`` lists the runs.
    """
    outdir = Path(outdir)
    files = [Path(f) for f in angle_files]
    rigs = [Path(r) for r in rig] if isinstance(rig, list | tuple) else [Path(rig)] * len(files)
    distinct = list(dict.fromkeys(rigs))
    if len(distinct) == 1:
        rig, rig_sha = distinct[0], rig_hash(distinct[0])
    else:
        # the identity covers every run's rig, in the runs' order
        digests = b"".join(bytes.fromhex(rig_hash(r)) for r in rigs)
        rig, rig_sha = distinct[0], hashlib.sha256(digests).hexdigest()
    row = _empty_row(outdir.name, f"{len(files)} runs: " + " ".join(f.parent.name for f in files))
    h = hashlib.sha256()
    for f in files:
        h.update(f"{f.parent.name}\0".encode() + bytes.fromhex(_file_digest(f)))
    identity = {
        "input_sha256": h.hexdigest(),
        "rig_sha256": rig_sha,
        "stabfit": stabfit_version(),
        "runs": [f.parent.name for f in files],
    }

    def work(folder, written):
        import fitting
        from fitting import write_report

        logger.info("combined fit of %d runs: %s", len(files), ", ".join(identity["runs"]))
        if len(files) < 2:
            raise fitting.InputError("a combined fit needs at least two runs with results")
        records = [dataclasses.replace(fitting.load_record(f), name=f.parent.name) for f in files]
        loaded = {r: fitting.load_rig(r) for r in distinct}
        diagnosis = fitting.diagnose(records, [loaded[r] for r in rigs])
        label = str(rig) if len(distinct) == 1 else [str(r) for r in rigs]
        about = fitting.provenance(records, sources=[str(f) for f in files], rig=label)
        _write(
            folder,
            "diagnosis.json",
            json.dumps(diagnosis_dict(diagnosis, about), indent=2, allow_nan=False) + "\n",
            written,
        )
        if not diagnosis.baseline:
            raise fitting.FailedFit(
                f"the combined baseline fit did not converge: {diagnosis.baseline.message}"
            )
        final = diagnosis.extended if diagnosis.judged and diagnosis.effects else diagnosis.baseline
        _write(
            folder,
            "fit.json",
            json.dumps(final.to_dict(provenance=about), indent=2, allow_nan=False) + "\n",
            written,
        )
        row.update(effects=" ".join(diagnosis.effects), verdict=diagnosis.summary)
        samples = sum(len(r) for r in records)
        tracked = sum(int(np.isfinite(r.alpha).sum()) for r in records)
        row.update(frames=str(samples), tracked=str(tracked), flagged=str(samples - tracked))
        _fit_columns(row, final)
        before = {p.name for p in Path(folder).iterdir()}
        write_report(diagnosis, folder, provenance=about)
        written.extend(sorted({p.name for p in Path(folder).iterdir()} - before))
        row["status"] = "ok"
        logger.info("combined: %s", diagnosis.summary)
        if progress is not None:
            progress("combined", diagnosis.summary)

    about = rig if len(distinct) == 1 else "; ".join(str(r) for r in rigs)
    return _build(outdir, identity, row, force, work, rig=about)


# -- campaigns ----------------------------------------------------------------------------

SUMMARY = "summary.csv"


def _is_run_file(path):

    return path.suffix.lower() in FILM_SUFFIXES + VIDEO_SUFFIXES


def discover(campaign, exclude=()):
    """The entries of a campaign folder: runs, and files that are not films.

    Parameters
    ----------
    campaign : path-like
    exclude : iterable of path-like
        Paths inside the campaign to leave out (the output folder, the rig file).

    Returns
    -------
    list of (name, path, reason)
        In natural order of the entry names; ``name`` is the run's output folder name
        (:func:`run_name`), ``reason`` is None for a run and says why the entry is not one
        otherwise (starting with :data:`CLASH` when two entries would share a run folder).
        Hidden entries are left out; a Photron recording is one
        run however many of its ``.mraw``/``.cih``/``.cihx`` files are present.
    """
    from tracking import InputError, natural_key

    campaign = Path(campaign)
    if not campaign.exists():
        raise FileNotFoundError(2, "no such campaign folder", str(campaign))
    if not campaign.is_dir():
        raise InputError(
            f"{campaign}: a campaign is a folder of runs; for one film use stabfit run"
        )
    skip = {_resolved(p) for p in exclude}
    entries = sorted(
        (p for p in campaign.iterdir() if not p.name.startswith(".") and _resolved(p) not in skip),
        key=lambda p: natural_key(p.name),
    )
    images = [p for p in entries if p.is_file() and p.suffix.lower() in IMAGE_FORMATS]
    if len(images) > 1 and len(images) * 2 > len([p for p in entries if p.is_file()]):
        raise InputError(
            f"{campaign}: holds frame images itself, so it is one run, not a campaign; use "
            "stabfit run, or put each run's frames in a folder of its own"
        )
    photron = {}
    for p in entries:
        if p.is_file() and p.suffix.lower() in PHOTRON_SUFFIXES:
            photron.setdefault(p.stem, []).append(p)
    out = []
    for p in entries:
        reason = None
        if p.is_file() and p.suffix.lower() in PHOTRON_SUFFIXES:
            group = photron[p.stem]
            mraw = [q for q in group if q.suffix.lower() == ".mraw"]
            if p != (mraw[0] if mraw else group[0]):
                continue  # one run per recording
        elif p.is_file() and not _is_run_file(p):
            what = f"'{p.suffix}'" if p.suffix else "no suffix"
            reason = (
                f"not a film ({what}); runs are folders of frames, videos, .cine or .mraw files"
            )
        elif not p.is_file() and not p.is_dir():
            reason = "not a file or folder (a symbolic link loop, a FIFO, a device?)"
        out.append((run_name(p.name if p.is_dir() else p.stem), p, reason))
    by_name = {}
    for name, p, reason in out:
        if reason is None:
            by_name.setdefault(name.lower(), []).append(p.name)
    clashes = {k: v for k, v in by_name.items() if len(v) > 1}
    for i, (name, p, reason) in enumerate(out):
        others = [n for n in clashes.get(name.lower(), ()) if n != p.name]
        if reason is None and others:
            out[i] = (name, p, CLASH + f"{' and '.join(map(repr, others))} would share the "
                      f"run folder {name}; rename one of them")  # fmt: skip
    return out


#: Start of the reason of an entry whose run folder name another entry also gets.
CLASH = "run name clash: this entry and "


def run_name(entry):
    """The run folder name of a campaign entry: its own name if plain, else made plain.

    A name that had to change (:func:`safe_name`) carries a short hash of the original,
    so it depends on the entry alone: entries coming and going never rename another run.
    """
    name = safe_name(entry)
    if name != entry and not re.fullmatch(r".*-[0-9a-f]{8}", name):
        digest = hashlib.sha256(str(entry).encode()).hexdigest()[:8]
        name = f"{name[: MAX_NAME - 9]}-{digest}"
    return name


def _resolved(path):
    try:
        return Path(path).resolve()
    except (OSError, RuntimeError):  # a symbolic link loop
        return Path(path).absolute()


def _task(args):
    source, rig, out, force, name, frame_rate = args
    with in_task():
        return run_one(source, rig, out, force=force, name=name, frame_rate=frame_rate)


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


def _prepare_outdir(outdir):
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
        return outdir
    if not outdir.absolute().parent.is_dir():
        raise OutputExists(f"{outdir}: folder {outdir.absolute().parent} does not exist")
    outdir.mkdir()
    return outdir


def _failed(name, source, message, out):
    row = _empty_row(name, source)
    row.update(status="failed", message=message, skipped=False, output=str(out))
    return row


def _run_local(tasks, workers, on_result):
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            on_result(task, _task(task))
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(tasks)),
        mp_context=ctx,
        initializer=worker_init,
        initargs=(os.getpid(),),
    )
    try:
        futures = {pool.submit(_task, task): task for task in tasks}
        for future in as_completed(futures):
            task = futures[future]
            try:
                row = future.result()
            except KeyboardInterrupt:  # a worker told to stop: so are we
                raise Interrupted(requested() or signal.SIGTERM) from None
            except Exception as exc:  # a worker process that died takes only its runs
                row = _failed(task[4], task[0], f"worker process failed: {_one_line(exc)}", task[2])
            on_result(task, row)
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown()


#: Seconds a worker gets to clean up its run after SIGTERM before it is killed.
STOP_GRACE = 5.0


def _stop_pool(pool):
    """Drop queued runs and end the worker processes (SIGTERM, then SIGKILL)."""
    with commit():  # a second Ctrl-C must not leave workers behind
        processes = list((pool._processes or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            with contextlib.suppress(OSError, ValueError):
                p.terminate()
        deadline = time.monotonic() + STOP_GRACE
        for p in processes:
            with contextlib.suppress(OSError, ValueError, AssertionError):
                p.join(max(0.0, deadline - time.monotonic()))
                if p.is_alive():
                    p.kill()
                    p.join(1.0)
        # The executor's manager thread closes its wake-up pipe on the way out; left
        # running, it races the interpreter's exit hook, which writes to that pipe and
        # prints "Bad file descriptor" on stderr. Wait for it to finish first.
        manager = getattr(pool, "_executor_manager_thread", None)
        if manager is not None:
            manager.join(STOP_GRACE)


#: How long to try reaching a Dask scheduler.
SCHEDULER_TIMEOUT = "15s"


def _connect(scheduler):
    """A Dask client of the scheduler at ``scheduler``; one clear line when unreachable."""
    from tracking import InputError

    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        msg = "--scheduler needs dask[distributed]: pip install 'dask[distributed]'"
        raise InputError(msg) from None
    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT)
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(
            f"--scheduler {scheduler}: cannot connect ({_one_line(exc)}); check the address"
        ) from None


def _run_dask(tasks, client, on_result):
    from distributed import as_completed

    futures = client.map(_task, tasks, pure=False)
    index = {f.key: task for f, task in zip(futures, tasks, strict=True)}
    try:
        for future in as_completed(futures):
            task = index[future.key]
            try:
                row = future.result()
            except Exception as exc:  # a lost worker takes only its runs
                row = _failed(task[4], task[0], f"Dask task failed: {_one_line(exc)}", task[2])
            on_result(task, row)
    except BaseException:
        with commit(), contextlib.suppress(Exception):
            client.cancel(futures)  # queued runs do not start after we stopped
        raise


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
        client = stack.enter_context(_connect(scheduler)) if scheduler else None
        stack.enter_context(output_lock(outdir))
        clean_stale(outdir)
        outdir = _prepare_outdir(outdir).absolute()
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
        # from here an interruption leaves a summary of what finished
        tasks = []
        for name, path, reason in entries:
            relative = path.name
            if reason is not None and reason.startswith(CLASH):
                done(name, _failed(name, relative, reason, ""))
                continue
            if reason is not None:
                done(name, {**ignored_row(name, relative, reason), "skipped": False, "output": ""})
                continue
            try:
                out = confined(outdir, name)
            except OutputExists as exc:
                done(name, _failed(name, relative, str(exc), outdir / name))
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
            _run_dask(tasks, client, on_result)
        else:
            _run_local(tasks, workers, on_result)
    except KeyboardInterrupt:
        # what finished is kept and summarised; the rest is redone by the next batch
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
