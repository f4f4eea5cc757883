"""Aerodynamic cross-coupling: one axis's angle and rate in the other's acceleration."""

from fitting.effects._declare import (
    ALPHA,
    BETA,
    LIN,
    STATE_NAMES,
    Detection,
    Effect,
    Parameter,
    Reading,
    Term,
    damping,
    stiffness,
)

RANK = 40

# One effect per driven axis: (axis, name, the driving angle, the symbols of its angle and
# rate terms and of their readings, the sign of the angle's reading, the detection figures
# of benchmarks/diagnose_detection.py). Yaw moments enter beta'' negated (as Cnb does in K8).
_SIDES = (
    (0, "cross_coupling_pitch_from_yaw", BETA, "k_beta", "k_r", "Cm_beta", "Cm_r", 1,
     (0.5, 0.8, 1.0, 1.0), 1.0),
    (1, "cross_coupling_yaw_from_pitch", ALPHA, "k_alpha", "k_q", "Cn_alpha", "Cn_q", -1,
     (0.5, 0.6, 1.0, 1.0), 0.5),
)  # fmt: skip
_AXES = ("pitch", "yaw")

EFFECTS = tuple(
    Effect(
        name,
        (
            Parameter(f"{name}.{k_angle}", "1/s^2",
                      f"{STATE_NAMES[2 * axis]}'' per {STATE_NAMES[angle]}",
                      f"{_AXES[axis]}_stiffness"),
            Parameter(f"{name}.{k_rate}", "1/s",
                      f"{STATE_NAMES[2 * axis]}'' per {STATE_NAMES[angle + 1]}",
                      f"{_AXES[axis]}_damping"),
        ),
        (Term(f"{name}.{k_angle}", axis, LIN, angle),
         Term(f"{name}.{k_rate}", axis, LIN, angle + 1)),
        description=f"aerodynamic cross-coupling into {_AXES[axis]}",
        default={f"{name}.{k_angle}": 5.0, f"{name}.{k_rate}": 0.2},
        readings={
            f"{name}.{k_angle}": Reading(
                angle_reading, lambda rig, axis=axis, sign=sign: sign / stiffness(rig, axis),
                "1/rad"),
            f"{name}.{k_rate}": Reading(
                rate_reading, lambda rig, axis=axis: -1 / damping(rig, axis), "1/rad"),
        },
        detection=Detection(grid_top=4.0, measured=measured, first=first),
    )
    for (axis, name, angle, k_angle, k_rate, angle_reading, rate_reading, sign, measured,
         first) in _SIDES
)  # fmt: skip
