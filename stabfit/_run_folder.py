"""A run folder: what it holds, what it depends on, and how it is built atomically.

A run's output folder is built in a temporary sibling and renamed into place only when
complete, so a reader never sees half a run, and it always holds:

``run.log``        every log line of the run (tracking, fitting, the pipeline itself)
``manifest.json``  the input identity (content hash of the film, hash of the rig file,
                   stabfit version, settings), the outputs written with their sizes, and
                   the run's summary row

A rerun whose inputs hash the same and whose outputs are all present is skipped: nothing is
read beyond the inputs' bytes and nothing is written. A run folder that holds something else
is only replaced with ``force``. Here: the input identity, plain run names, the run log, the
manifest, the summary row's cells, and :func:`build_run_folder`, which skips, refuses or
(re)builds one folder around the work of :mod:`stabfit._run_one` or :mod:`stabfit._combine`.
"""

import contextlib
import hashlib
import importlib.metadata
import json
import logging
import math
import os
import re
import shutil
import threading
import time
import traceback
from pathlib import Path

from stabfit._interrupt import commit, is_interrupt, published, requested, stop
from stabfit_common import (
    PHOTRON_SUFFIXES,
    OutputExists,
    clean_stale,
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
    + ("polynomial_angle", "effect_parameters")
    + ("residual_rms_alpha_rad", "residual_rms_beta_rad", "seconds", "message")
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


def file_digest(path):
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
    return _film_entries(source)[0]


def _film_entries(source):
    """:func:`input_files` and the film's frame entries that hold no file, from one listing.

    Only a folder has such entries: a dangling link, a folder named like a frame.
    """
    from tracking import InputError, list_frames

    source = Path(source)
    if source.is_dir():
        folder = source / "frames" if (source / "frames").is_dir() else source
        try:
            entries, _ = list_frames(folder, every_entry=True)
        except InputError:
            # no frames, or frames the tracker refuses: hash what is there, so that the
            # refusal is not repeated unless the folder changes
            files = sorted(
                p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
            )
            return files, []
        regular = [p.is_file() for p in entries]
        return (
            [p for p, keep in zip(entries, regular, strict=True) if keep],
            [p for p, keep in zip(entries, regular, strict=True) if not keep],
        )
    if source.is_file():
        if source.suffix.lower() in PHOTRON_SUFFIXES:
            files = sorted(
                p
                for p in source.parent.iterdir()
                if p.stem == source.stem and p.suffix.lower() in PHOTRON_SUFFIXES and p.is_file()
            )
            return files, []
        return [source], []
    return [], []


def input_hash(source):
    """SHA-256 over the names, sizes and contents of a film's files (hex string).

    A frame entry that holds no file (a dangling link, a folder named like a frame) is an
    unreadable row of the film: its name counts too, so that adding one is a change.
    """
    h = hashlib.sha256()
    files, without_file = _film_entries(source)
    for path in files:
        h.update(f"{path.name}\0{path.stat().st_size}\0".encode())
        h.update(bytes.fromhex(file_digest(path)))
    for path in without_file:
        h.update(f"{path.name}\0no file\0".encode())
    return h.hexdigest()


def rig_hash(rig):
    """SHA-256 of the rig file (hex string)."""
    return file_digest(rig)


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


def run_identity(source, rig, frame_rate):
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


def empty_row(name, source):
    row = dict.fromkeys(COLUMNS, "")
    row.update(run=name, source=str(source))
    return row


def ignored_row(name, source, reason):
    """The summary row of a campaign entry that is not a run."""
    row = empty_row(name, source)
    row.update(status="ignored", message=reason)
    return row


def _num(value):
    value = float(value)
    return repr(value) if math.isfinite(value) else ""


def one_line(exc):
    text = " ".join(str(exc).split())
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    known = _expected_errors()
    if isinstance(exc, known) and text:
        return text
    # an unexpected error named with its package (OpenCV's is just "error")
    kind = type(exc)
    name = (
        kind.__qualname__
        if kind.__module__ == "builtins"
        else f"{kind.__module__}.{kind.__qualname__}"
    )
    return f"{name}: {text}"


def _expected_errors():
    import fitting
    from stabfit_common import InputError

    # InputError is the base of every package's own (fitting's, tracking's, synth's, ours)
    return (InputError, fitting.FailedFit, OutputExists, OSError)


def fit_columns(row, result):
    coefficients = result.coefficients
    for name in COEFFICIENTS:
        value, std = coefficients[name]
        row[name] = _num(value)
        row[f"{name}_sigma"] = _num(std)
    # the unit of delta in the *2 columns, the run's rig's: a campaign's runs may differ
    row["polynomial_angle"] = result.rig.polynomial_angle
    effect_params = [
        f"{n}={_num(v)}±{_num(s)}"
        for n, (v, s) in result.parameters.items()
        if "." in n  # effect parameters are named "<effect>.<name>"
    ]
    row["effect_parameters"] = "; ".join(effect_params)
    row["residual_rms_alpha_rad"] = _num(result.residual_rms[0])
    row["residual_rms_beta_rad"] = _num(result.residual_rms[1])


def write_output(folder, name, text, written):
    path = Path(folder) / name
    path.write_text(text, encoding="utf-8", newline="")
    os.chmod(path, file_mode())  # the run folder is published as is: modes follow the umask
    written.append(name)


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
        identity = run_identity(source, rig, frame_rate)
    except OSError:
        return None
    return _stored_row(outdir, identity, manifest, name or outdir.name)


def build_run_folder(outdir, identity, row, force, work, **about):
    """Skip, refuse or (re)build the output folder of one run; returns its row."""
    published(False)  # a new run: signals interrupt again
    if requested() is not None:  # asked to stop after the last run was published
        raise stop()
    extra = {"skipped": False, "output": str(outdir)}
    if not outdir.absolute().parent.is_dir():
        raise OutputExists(f"{outdir}: folder {outdir.absolute().parent} does not exist")
    with contextlib.ExitStack() as stack:
        try:
            with commit():  # taken whole: a signal never leaves a lock file behind
                stack.enter_context(output_lock(outdir))
        except OutputExists as exc:  # another writer has it: its results are not ours to touch
            row.update(status="exists", message=str(exc))
            return {**row, **extra}
        if requested() is not None:  # arrived while the lock was taken: released on the way
            raise stop()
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
    with commit():  # made whole, and removed below whatever lands next
        tmp = make_temp_folder(outdir.absolute())
    written = []
    try:
        if requested() is not None:
            raise stop()
        with _run_log(tmp / LOG):
            try:
                work(tmp, written)
            except Exception as exc:  # one broken run must never stop the others
                if is_interrupt(exc):  # e.g. Ctrl-C inside a numba kernel: SystemError
                    raise stop() from exc
                expected = isinstance(exc, _expected_errors())
                row.update(status="failed", message=one_line(exc))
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
        write_output(tmp, MANIFEST, json.dumps(manifest, indent=2) + "\n", [])
        with commit():
            if requested() is not None:  # a signal swallowed on the way (in a __del__)
                raise stop()
            replace_folder(tmp, outdir)
            published(True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if requested() is not None:
        # asked to stop while the run was being published: it is complete; say so with the
        # interruption, so that a single run ends as done and a campaign stops after it
        done = stop()
        done.published = {**row, **extra}
        raise done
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


def failed_row(name, source, message, out):
    row = empty_row(name, source)
    row.update(status="failed", message=message, skipped=False, output=str(out))
    return row
