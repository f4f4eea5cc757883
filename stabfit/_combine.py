"""The combined fit of several runs of a campaign (``stabfit batch --combine``)."""

import dataclasses
import hashlib
import json
import logging
from pathlib import Path

import numpy as np

from stabfit._inputs import diagnosis_dict
from stabfit._kernels import wait_warming
from stabfit._run_folder import (
    build_run_folder,
    empty_row,
    file_digest,
    fit_columns,
    rig_hash,
    stabfit_version,
    write_output,
)

logger = logging.getLogger("stabfit.pipeline")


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
    if not distinct:  # no run with results: the row says so (work's refusal)
        rig, rig_sha = "", hashlib.sha256(b"").hexdigest()
    elif len(distinct) == 1:
        rig, rig_sha = distinct[0], rig_hash(distinct[0])
    else:
        # the identity covers every run's rig, in the runs' order
        digests = b"".join(bytes.fromhex(rig_hash(r)) for r in rigs)
        rig, rig_sha = distinct[0], hashlib.sha256(digests).hexdigest()
    names = " ".join(f.parent.name for f in files)
    row = empty_row(outdir.name, f"{len(files)} runs" + (f": {names}" if files else ""))
    h = hashlib.sha256()
    for f in files:
        h.update(f"{f.parent.name}\0".encode() + bytes.fromhex(file_digest(f)))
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
        wait_warming("fitting")  # a batch's second process compiling them, if any
        diagnosis = fitting.diagnose(records, [loaded[r] for r in rigs])
        label = str(rig) if len(distinct) == 1 else [str(r) for r in rigs]
        about = fitting.provenance(records, sources=[str(f) for f in files], rig=label)
        write_output(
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
        write_output(
            folder,
            "fit.json",
            json.dumps(final.to_dict(provenance=about), indent=2, allow_nan=False) + "\n",
            written,
        )
        row.update(effects=" ".join(diagnosis.effects), verdict=diagnosis.summary)
        samples = sum(len(r) for r in records)
        tracked = sum(int(np.isfinite(r.alpha).sum()) for r in records)
        row.update(frames=str(samples), tracked=str(tracked), flagged=str(samples - tracked))
        fit_columns(row, final)
        before = {p.name for p in Path(folder).iterdir()}
        write_report(diagnosis, folder, provenance=about)
        written.extend(sorted({p.name for p in Path(folder).iterdir()} - before))
        row["status"] = "ok"
        logger.info("combined: %s", diagnosis.summary)
        if progress is not None:
            progress("combined", diagnosis.summary)

    about = rig if len(distinct) == 1 else "; ".join(str(r) for r in rigs)
    return build_run_folder(outdir, identity, row, force, work, rig=about)
