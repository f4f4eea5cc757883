"""Where a result came from, as fit.json, diagnosis.json and the report state it.

The stabfit version, the time, the data's sources, the rig file and the frames the tracker
flagged (docs/contracts.md).
"""

import importlib.metadata
from datetime import UTC, datetime

import numpy as np


def stabfit_version():
    """The installed stabfit version ("unknown" when not installed)."""
    try:
        return importlib.metadata.version("stabfit")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def provenance(records=(), *, sources=None, rig=None):
    """Where a fit's numbers come from: the ``provenance`` block of fit.json and diagnosis.json.

    Parameters
    ----------
    records : sequence of Record
        The records fitted; their names, and the count of their frames without angles
        (flagged rows of a tracked film: lost, unreadable or duplicate frames).
    sources : sequence of str, optional
        The files or films the records came from, in the same order.
    rig : str or sequence of str, optional
        The rig file, or one per record (records at several tunnel conditions).

    Returns
    -------
    dict
        ``stabfit_version``, ``created_utc`` (ISO 8601), ``records``, ``flagged_frames``
        (record name -> count) and, when given, ``sources`` and ``rig``.
    """
    out = {
        "stabfit_version": stabfit_version(),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "records": [r.name for r in records],
        "flagged_frames": {
            r.name: int(np.sum(~(np.isfinite(r.alpha) | np.isfinite(r.beta)))) for r in records
        },
    }
    if sources is not None:
        out["sources"] = [str(s) for s in sources]
    if isinstance(rig, list | tuple):
        out["rig"] = [str(r) for r in rig]
    elif rig is not None:
        out["rig"] = str(rig)
    return out


def default_provenance(record_names):
    return {
        "stabfit_version": stabfit_version(),
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "records": list(record_names),
    }
