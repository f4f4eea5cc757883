"""What the records can support before the diagnosis searches (docs/diagnosis.md).

Each axis is judged on its own: an axis that is not measured, not excited above the noise,
whose stiffness is not pinned or that holds too few cycles of its mode is not judged. A
tracker's occasional wild sample is set aside, and the records' sigma columns give the
systematic measurement error that residual structure must exceed.
"""

from dataclasses import replace

import numpy as np
from scipy import ndimage

from fitting._records import AXES
from fitting._residual_tests import modal_frequencies

MIN_CYCLES = 3.0
# An axis is judged when its motion stands this many noise levels above the noise (peak
# angle over the residual RMS) and its stiffness is pinned to this relative bound.
EXCITATION_SNR = 20.0
STIFFNESS_REL_STD = 0.05

# A sample further than this many robust standard deviations from the baseline is set aside
# (Gaussian noise puts one sample in ~2 million there).
OUTLIER_Z = 5.0
OUTLIER_WINDOW = 7

# Records with sigma columns come from a tracker whose systematic error (bias that follows the
# pose) can reach a fraction of its per-frame random error: residual structure smaller than
# this fraction of the median sigma is within the measurement's own error budget.
BIAS_FRACTION = 0.5
_STIFFNESS = {0: "K3", 1: "K8"}


def axes_status(baseline, records):
    """Per axis: measured, judged, and why not (the verdict covers the judged ones)."""
    measured = np.any([r.measured_axes for r in records], axis=0)
    values = dict(zip(baseline.names, baseline.values, strict=True))
    stds = dict(zip(baseline.names, baseline.std, strict=True))
    modal = modal_frequencies(baseline)
    out = {}
    for axis, name in enumerate(AXES):
        duration = _measured_span(records, axis)
        entry = {"measured": bool(measured[axis]), "judged": False, "reason": None,
                 "frequency_hz": None, "cycles": None, "motion_over_noise": None}  # fmt: skip
        if not measured[axis]:
            entry["reason"] = "not measured (a one-axis release)"
            out[name] = entry
            continue
        peak = max(
            float(np.nanmax(np.abs(r.measured[:, axis]))) for r in records if r.measured_axes[axis]
        )
        noise = float(baseline.residual_rms[axis])
        snr = peak / noise if noise > 0 else np.inf
        f = modal["pitch" if axis == 0 else "yaw"]
        k = _STIFFNESS[axis]
        rel = abs(stds[k] / values[k]) if values[k] != 0 and np.isfinite(stds[k]) else np.inf
        entry.update({"frequency_hz": f if np.isfinite(f) else None,
                      "cycles": duration * f if np.isfinite(f) else None,
                      "motion_over_noise": snr})  # fmt: skip
        if snr < EXCITATION_SNR:
            entry["reason"] = (
                f"not excited: its motion peaks at {snr:.0f}x the noise "
                f"(at least {EXCITATION_SNR:.0f}x needed)"
            )
        elif not np.isfinite(f) or rel > STIFFNESS_REL_STD:
            entry["reason"] = (
                "its own oscillation is not identified (the stiffness is not pinned: the axis "
                "moves mostly as the other axis drives it)"
            )
        elif duration * f < MIN_CYCLES:
            entry["reason"] = (
                f"the record holds {duration * f:.1f} cycles of its mode; at least "
                f"{MIN_CYCLES:.0f} are needed to tell a missing effect from the baseline"
            )
        else:
            entry["judged"] = True
        out[name] = entry
    return out


def _measured_span(records, axis):
    """Longest time [s] from the first to the last measured sample of ``axis`` in a record.

    Lost rows at either end are not motion the fit saw: counted, 325 trailing lost frames
    doubled a 1.2 s record's cycles and had it judged.
    """
    spans = [0.0]
    for r in records:
        seen = np.flatnonzero(np.isfinite(r.measured[:, axis])) if r.measured_axes[axis] else []
        if len(seen):
            spans.append(float(r.t[seen[-1]] - r.t[seen[0]]))
    return max(spans)


def set_outliers_aside(baseline, records):
    """Records with isolated wild samples set aside (NaN), and how many.

    A sample is wild when its residual stands more than OUTLIER_Z robust standard deviations
    (1.4826 MAD, of the residual over the record's sigma column) from the running median of
    its neighbours (OUTLIER_WINDOW samples): a missing effect leaves a smooth misfit that
    the running median follows, a tracker's wrong frame does not.
    """
    out, count = [], 0
    for record, res in zip(records, baseline.residuals, strict=True):
        measured = record.measured.copy()
        for c in range(2):
            v = res[:, c]
            ok = np.isfinite(v)
            if ok.sum() < 4 * OUTLIER_WINDOW:
                continue
            scale = record.sigma[:, c] if record.sigma is not None else np.ones(len(v))
            z = np.interp(record.t, record.t[ok], v[ok] / scale[ok])
            # scipy.signal.medfilt's zero-padded running median (bit for bit; importing
            # scipy.signal took ~0.6 s of a command-line diagnosis)
            local = z - ndimage.median_filter(z, OUTLIER_WINDOW, mode="constant")
            mad = 1.4826 * np.median(np.abs(local[ok] - np.median(local[ok])))
            if not mad > 0:
                continue
            bad = ok & (np.abs(local) > OUTLIER_Z * mad)
            measured[bad, c] = np.nan
            count += int(bad.sum())
        out.append(replace(record, alpha=measured[:, 0], beta=measured[:, 1]))
    return out, count


def measurement_budget(records):
    """Systematic measurement error the records' sigma columns allow [rad], or None."""
    sigmas = [
        r.sigma[np.isfinite(r.measured) & r.measured_axes[None, :]]
        for r in records
        if r.sigma is not None
    ]
    if len(sigmas) < len(records) or not sum(len(s) for s in sigmas):
        return None
    return float(BIAS_FRACTION * np.median(np.concatenate(sigmas)))
