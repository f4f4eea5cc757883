"""The size of each named effect, in physical terms and against what it competes with.

Along the final model's predicted motion, an effect's contribution to alpha'' or beta'' is
set against the aerodynamic damping or restoring moment of the axis it acts on (the report's
"Named effects" section, docs/report.md).
"""

import numpy as np

from fitting._tables import max_delta
from fitting.effects import AXIS_NAMES, EFFECTS

# What each effect competes with: the aerodynamic damping or stiffness moment of the axis it
# acts on (friction and velocity-squared damping dissipate, as the aerodynamic damping does;
# the others add to or against the restoring moment).
_COMPETES = {
    "coulomb_friction": "damping",
    "quadratic_damping": "damping",
    "asymmetric_stiffness": "stiffness",
    "cross_coupling": "stiffness",
    "periodic_forcing": "stiffness",
    "dynamic_pressure_drift": "aerodynamic",
}


_TERMS = {
    "damping": (("K1", "K2"), ("K6", "K7")),
    "stiffness": (("K3", "K4"), ("K8", "K9")),
    "aerodynamic": (("K1", "K2", "K3", "K4"), ("K6", "K7", "K8", "K9")),
}


_MOMENT = {"damping": "aerodynamic damping moment", "stiffness": "aerodynamic restoring moment",
           "aerodynamic": "aerodynamic moment"}  # fmt: skip


def _axes_of(effect):
    if effect.endswith("_pitch") or effect.endswith("pitch_from_yaw"):
        return (0,)
    if effect.endswith("_yaw") or effect.endswith("yaw_from_pitch"):
        return (1,)
    return (0, 1)


def _state(result, record):
    """[alpha, alpha_dot, beta, beta_dot] along the final model's prediction [rad, rad/s]."""
    t = result.times[record]
    y = result.predicted[record]
    rates = np.gradient(y, t, axis=0)
    return np.column_stack([y[:, 0], rates[:, 0], y[:, 1], rates[:, 1]])


def effect_sizes(result):
    """Each named effect's size in physical terms and as a share of what it competes with.

    Along the final model's predicted motion of every record, the effect's contribution to
    alpha'' or beta'' (the model with and without the effect's parameters) is compared with
    the aerodynamic moment it competes with: the damping moment for friction and
    velocity-squared damping, the restoring moment for stiffness, coupling and forcing terms,
    all aerodynamic terms for a drifting dynamic pressure. Moments are the accelerations times
    the axis' moment of inertia. A camera roll (``axis_misalignment``) is sized by the angle
    it mixes from one axis into the other, a drifting zero by the angle it adds.

    Parameters
    ----------
    result : FitResult
        The final model's fit.

    Returns
    -------
    list of dict
        One per effect and axis: ``effect``, ``axis`` ("pitch"/"yaw"), ``peak_torque`` and
        ``competing_peak_torque`` [rig torque unit], ``share_pct`` [%] (peak over peak),
        ``competes_with`` (text), ``unit``; for a camera roll ``peak_angle_deg`` instead, and
        for a readout term (a drifting zero) ``peak_angle_deg`` with ``angle_is`` "offset".
    """
    from fitting._model import accelerations

    if not result or not result.effects:
        return []
    rig = result.rig
    inertia = (rig.Iy, rig.Iz)
    values = dict(zip(result.names, result.values, strict=True))
    sizes = []
    for effect in result.effects:
        if effect == "axis_misalignment":
            phi = values.get("axis_misalignment.phi", 0.0)
            peak = max_delta(result)
            sizes.append({"effect": effect, "axis": "both", "competes_with": "the measured angle",
                          "peak_angle_deg": float(np.degrees(abs(phi) * peak)),
                          "share_pct": float(100.0 * abs(np.sin(phi))), "unit": "deg"})  # fmt: skip
            continue
        readout = EFFECTS[effect].readout if effect in EFFECTS else ()
        for term in readout:
            # a readout term (a drifting zero) is sized by the angle it adds to the record by
            # the end of the longest record, against the recorded angle's peak
            span = max(float(t[-1] - t[0]) for t in result.times)
            peak = abs(float(values.get(term.parameter, 0.0))) * span**term.power
            recorded = max(float(np.nanmax(np.abs(y[:, term.axis]))) for y in result.predicted)
            sizes.append({"effect": effect, "axis": AXIS_NAMES[term.axis],
                          "competes_with": "the measured angle",
                          "peak_angle_deg": float(np.degrees(peak)), "angle_is": "offset",
                          "share_pct": 100.0 * peak / recorded if recorded > 0 else None,
                          "unit": "deg"})  # fmt: skip
        if readout:
            continue
        own = [n for n in result.names if n.startswith(effect + ".")]
        kind = next((v for k, v in _COMPETES.items() if effect.startswith(k)), "aerodynamic")
        for axis in _axes_of(effect):
            peak_effect = peak_aero = 0.0
            for r in range(len(result.times)):
                t = result.times[r] - result.times[r][0]
                x = _state(result, r)
                if not np.all(np.isfinite(x)):
                    continue
                # each record at its own tunnel condition (a campaign's records differ)
                own_values = dict(zip(result.names, result.record_values(r), strict=True))
                without = {**own_values, **dict.fromkeys(own, 0.0)}
                full = accelerations(t[:, None], x, own_values, result.effects)
                less = accelerations(t[:, None], x, without, result.effects)
                terms = {k: 0.0 for k in ("K1", "K3", "K6", "K8")}
                terms.update({k: own_values[k] for k in _TERMS[kind][axis]})
                aero = accelerations(t[:, None], x, terms, ())
                peak_effect = max(peak_effect, float(np.max(np.abs(full - less)[:, axis])))
                peak_aero = max(peak_aero, float(np.max(np.abs(aero[:, axis]))))
            sizes.append(
                {
                    "effect": effect,
                    "axis": ("pitch", "yaw")[axis],
                    "peak_acceleration_rad_s2": peak_effect,
                    "peak_torque": peak_effect * inertia[axis],
                    "competes_with": _MOMENT[kind],
                    "competing_peak_torque": peak_aero * inertia[axis],
                    "share_pct": 100.0 * peak_effect / peak_aero if peak_aero > 0 else None,
                    "unit": rig.units["torque"],
                }
            )
    return sizes
