"""Equations of motion fitted to measured angles, and what they fail to explain."""

from fitting._diagnose import Diagnosis, diagnose
from fitting._errors import InputError
from fitting._estimate import NOISE_MODES, Options, fit
from fitting._model import accelerations, build_model
from fitting._plan import Plan, Release, Schedule, plan, plot_plan, predict
from fitting._records import Record, load_record, record_csv, record_from_arrays
from fitting._report import write_report
from fitting._result import FailedFit, FitResult, fit_table, format_estimate, provenance
from fitting._rig import (
    COEFFICIENT_NAMES,
    K_NAMES,
    K_to_coefficients,
    Rig,
    coefficients_to_K,
    default_rig,
    load_rig,
    rig_from_dict,
)
from fitting._terms import EFFECTS, TRENDS

__all__ = [
    "COEFFICIENT_NAMES",
    "Diagnosis",
    "EFFECTS",
    "FailedFit",
    "FitResult",
    "InputError",
    "K_NAMES",
    "NOISE_MODES",
    "K_to_coefficients",
    "Options",
    "Plan",
    "Record",
    "Release",
    "Rig",
    "Schedule",
    "TRENDS",
    "accelerations",
    "build_model",
    "coefficients_to_K",
    "default_rig",
    "diagnose",
    "fit",
    "fit_table",
    "format_estimate",
    "load_record",
    "load_rig",
    "plan",
    "plot_plan",
    "predict",
    "provenance",
    "record_csv",
    "record_from_arrays",
    "rig_from_dict",
    "write_report",
]
