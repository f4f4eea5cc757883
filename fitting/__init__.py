"""Equations of motion fitted to measured angles, and what they fail to explain."""

from fitting._diagnose import Diagnosis, diagnose
from fitting._errors import InputError
from fitting._estimate import NOISE_MODES, Options, fit
from fitting._model import accelerations, build_model
from fitting._plan import Plan, Release, Schedule, plan, plot_plan, predict
from fitting._plots import (
    plot_coefficient_curve,
    plot_correlation,
    plot_lissajous,
    plot_residual_spectrum,
    plot_residuals,
    plot_time_history,
)
from fitting._records import Record, load_record, read_csv_table, record_csv, record_from_arrays
from fitting._report import effect_sizes, write_report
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
    "EFFECTS",
    "K_NAMES",
    "NOISE_MODES",
    "TRENDS",
    "Diagnosis",
    "FailedFit",
    "FitResult",
    "InputError",
    "K_to_coefficients",
    "Options",
    "Plan",
    "Record",
    "Release",
    "Rig",
    "Schedule",
    "accelerations",
    "build_model",
    "coefficients_to_K",
    "default_rig",
    "diagnose",
    "effect_sizes",
    "fit",
    "fit_table",
    "format_estimate",
    "load_record",
    "load_rig",
    "plan",
    "plot_coefficient_curve",
    "plot_correlation",
    "plot_lissajous",
    "plot_plan",
    "plot_residual_spectrum",
    "plot_residuals",
    "plot_time_history",
    "predict",
    "provenance",
    "read_csv_table",
    "record_csv",
    "record_from_arrays",
    "rig_from_dict",
    "write_report",
]
