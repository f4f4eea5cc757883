"""Which entries of a campaign folder are runs, and the run folder name of each."""

import hashlib
import re
from pathlib import Path

from stabfit._run_folder import MAX_NAME, safe_name
from stabfit_common import (
    FILM_SUFFIXES,
    IMAGE_FORMATS,
    PHOTRON_SUFFIXES,
    VIDEO_SUFFIXES,
    resolved_path,
)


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
    skip = {resolved_path(p) for p in exclude}
    entries = sorted(
        (
            p
            for p in campaign.iterdir()
            if not p.name.startswith(".") and resolved_path(p) not in skip
        ),  # fmt: skip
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
