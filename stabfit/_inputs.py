"""Angle records named as the user knows them, and the provenance block of their results."""

from pathlib import Path


def record_names(paths):
    """A distinct, recognisable name per angles file.

    The file's stem (``run3`` for ``run3.csv``) when the stems differ; files that share a stem
    (``run3/angles.csv`` and ``run4/angles.csv``, as ``stabfit run`` writes them) are named by
    their folder (``run3``, ``run4``), then by the path if even that repeats.

    Parameters
    ----------
    paths : sequence of path-like

    Returns
    -------
    list of str
    """
    paths = [Path(p) for p in paths]
    stems = [p.stem for p in paths]
    names = []
    for p, stem in zip(paths, stems, strict=True):
        if stems.count(stem) == 1:
            names.append(stem)
        else:
            names.append(p.absolute().parent.name or stem)
    if len(set(names)) < len(names):
        names = [str(Path(p).with_suffix("")) for p in paths]
    return names


#: Files at least this large (some 300 000 samples, a few seconds' reading) show a bar.
PROGRESS_BYTES = 20 << 20


def load_records(paths):
    """Read angles.csv files (``fitting.load_record``) under the names of :func:`record_names`.

    A long file's reading drives a progress bar on a terminal (:mod:`stabfit._progress`).
    """
    import dataclasses

    import fitting
    from stabfit._progress import bar

    records = []
    for p in paths:
        try:
            size = Path(p).stat().st_size
        except OSError:
            size = 0  # load_record names what is wrong with the path
        if size < PROGRESS_BYTES:
            records.append(fitting.load_record(p))
            continue
        with bar(f"read {Path(p).name}", size, unit="B", scale=True) as update:
            records.append(fitting.load_record(p, progress=update))
    return [
        dataclasses.replace(r, name=n) for r, n in zip(records, record_names(paths), strict=True)
    ]


def diagnosis_dict(diagnosis, provenance):
    """diagnosis.json: ``Diagnosis.to_dict()`` with ``provenance`` on it and on both fits.

    Parameters
    ----------
    diagnosis : fitting.Diagnosis
    provenance : dict
        From ``fitting.provenance``.
    """
    out = diagnosis.to_dict()
    out["provenance"] = provenance
    for key in ("baseline", "extended_fit"):
        if isinstance(out.get(key), dict) and "provenance" in out[key]:
            out[key]["provenance"] = provenance
    return out
