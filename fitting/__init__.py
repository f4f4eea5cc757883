"""Equations of motion fitted to measured angles, and what they fail to explain.

The names below load on first use (PEP 562), so that ``fitting.effects``, the effect
registry, can be read without importing the numerical core (numpy, scipy, numba): the
command line lists the vocabulary in its help from there.
"""

import importlib

# exported name -> the module that defines it
_EXPORTS = {
    "ANGLE_UNITS": "fitting._units",
    "COEFFICIENT_NAMES": "fitting._rig",
    "EFFECTS": "fitting.effects",
    "K_NAMES": "fitting._rig",
    "MAX_ANGLE_RAD": "fitting._records",
    "NOISE_MODES": "fitting._estimate",
    "TRENDS": "fitting._terms",
    "Diagnosis": "fitting._diagnosis",
    "FailedFit": "fitting._result",
    "FitResult": "fitting._result",
    "InputError": "fitting._errors",
    "K_to_coefficients": "fitting._rig",
    "Options": "fitting._estimate",
    "Plan": "fitting._plan",
    "Record": "fitting._records",
    "Release": "fitting._plan",
    "Rig": "fitting._rig",
    "Schedule": "fitting._plan",
    "accelerations": "fitting._model",
    "build_model": "fitting._model",
    "coefficients_to_K": "fitting._rig",
    "default_rig": "fitting._rig",
    "diagnose": "fitting._diagnose",
    "effect_sizes": "fitting._effect_sizes",
    "fit": "fitting._estimate",
    "fit_table": "fitting._tables",
    "format_estimate": "fitting._tables",
    "load_record": "fitting._records",
    "load_rig": "fitting._rig",
    "plan": "fitting._plan",
    "plot_coefficient_curve": "fitting._plots",
    "plot_correlation": "fitting._plots",
    "plot_lissajous": "fitting._plots",
    "plot_plan": "fitting._plan",
    "plot_residual_spectrum": "fitting._plots",
    "plot_residuals": "fitting._plots",
    "plot_time_history": "fitting._plots",
    "polynomial_scale": "fitting._units",
    "predict": "fitting._plan",
    "provenance": "fitting._provenance",
    "read_csv_table": "fitting._records",
    "record_csv": "fitting._records",
    "record_from_arrays": "fitting._records",
    "rig_from_dict": "fitting._rig",
    "write_report": "fitting._report",
}

__all__ = [
    "ANGLE_UNITS",
    "COEFFICIENT_NAMES",
    "EFFECTS",
    "K_NAMES",
    "MAX_ANGLE_RAD",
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
    "polynomial_scale",
    "predict",
    "provenance",
    "read_csv_table",
    "record_csv",
    "record_from_arrays",
    "rig_from_dict",
    "write_report",
]


def __getattr__(name):
    """Load an exported name (or an implementation module) on first use."""
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    elif name.startswith("_") and not name.startswith("__"):
        try:
            value = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
