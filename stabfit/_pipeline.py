"""The pipeline of ``stabfit run``, ``batch`` and ``demo``: its stages, and their public names.

One stage a module, in the order a campaign goes through them:

``_discover``    which entries of a campaign folder are runs, and each run's folder name
``_campaign``    every run of a campaign, resumably, and ``summary.csv`` (:func:`run_campaign`)
``_executors``   where the runs execute: this process, local processes, or a Dask cluster
``_run_one``     one film through track, fit, diagnose and report (:func:`run_one`)
``_run_folder``  the run folder: input identity, run.log, manifest.json, atomic (re)build
``_combine``     the combined fit of several runs (``--combine``)

The command line and the tests import from here.
"""

from stabfit._campaign import SUMMARY, CampaignOutcome, run_campaign, summary_csv
from stabfit._combine import COMBINED, RUN_RIG, combine_runs, run_rig
from stabfit._discover import CLASH, discover, run_name
from stabfit._executors import SCHEDULER_TIMEOUT, STOP_GRACE
from stabfit._run_folder import (
    COEFFICIENTS,
    COLUMNS,
    LOG,
    LOGGERS,
    MANIFEST,
    MAX_NAME,
    OUTPUTS,
    SCHEMA,
    STATUSES,
    confined,
    ignored_row,
    input_files,
    input_hash,
    is_complete,
    read_manifest,
    rig_hash,
    safe_name,
    stabfit_version,
    unchanged_row,
)
from stabfit._run_one import angles_record, run_one

__all__ = [
    "CLASH",
    "COEFFICIENTS",
    "COLUMNS",
    "COMBINED",
    "LOG",
    "LOGGERS",
    "MANIFEST",
    "MAX_NAME",
    "OUTPUTS",
    "RUN_RIG",
    "SCHEDULER_TIMEOUT",
    "SCHEMA",
    "STATUSES",
    "STOP_GRACE",
    "SUMMARY",
    "CampaignOutcome",
    "angles_record",
    "combine_runs",
    "confined",
    "discover",
    "ignored_row",
    "input_files",
    "input_hash",
    "is_complete",
    "read_manifest",
    "rig_hash",
    "run_campaign",
    "run_name",
    "run_one",
    "run_rig",
    "safe_name",
    "stabfit_version",
    "summary_csv",
    "unchanged_row",
]
