"""Physical readings of effect parameters: what an engineer would quote.

Each reading is the parameter times a factor from the rig, so its sigma scales the same way.
Signs follow docs/contracts.md: pitch alpha = theta, yaw beta = -psi, so a yaw moment coefficient
enters beta'' with a minus sign (as Cnb does in K8).
"""

import numpy as np


def readings(name, value, std, rig):
    """A physical reading of parameter ``name`` as (label, value, std, unit), or None."""
    q, s, d, u = rig.dynamic_pressure, rig.reference_area, rig.reference_length, rig.speed
    torque = rig.units["torque"]
    stiffness = {"pitch": q * s * d / rig.Iy, "yaw": q * s * d / rig.Iz}
    damping = {"pitch": q * s * d**2 / (2 * u * rig.Iy), "yaw": q * s * d**2 / (2 * u * rig.Iz)}
    inertia = {"pitch": rig.Iy, "yaw": rig.Iz}
    per_q = f"1/rad per {rig.units['force']}/{rig.units['length']}^2"
    table = {
        "coulomb_friction_pitch.F": ("friction torque", inertia["pitch"], torque),
        "coulomb_friction_yaw.F": ("friction torque", inertia["yaw"], torque),
        "quadratic_damping_pitch.c": ("damping torque per rate^2", inertia["pitch"],
                                      f"{torque}/(rad/s)^2"),
        "quadratic_damping_yaw.c": ("damping torque per rate^2", inertia["yaw"],
                                    f"{torque}/(rad/s)^2"),
        "asymmetric_stiffness_pitch.a": ("Cm_alpha|alpha|", 1 / stiffness["pitch"], "1/rad"),
        "asymmetric_stiffness_yaw.a": ("Cn_beta|beta|", -1 / stiffness["yaw"], "1/rad"),
        "cross_coupling_pitch_from_yaw.k_beta": ("Cm_beta", 1 / stiffness["pitch"], "1/rad"),
        "cross_coupling_pitch_from_yaw.k_r": ("Cm_r", -1 / damping["pitch"], "1/rad"),
        "cross_coupling_yaw_from_pitch.k_alpha": ("Cn_alpha", -1 / stiffness["yaw"], "1/rad"),
        "cross_coupling_yaw_from_pitch.k_q": ("Cn_q", -1 / damping["yaw"], "1/rad"),
        "dynamic_pressure_drift.r": ("dynamic-pressure drift", 100.0, "%/s"),
        "axis_misalignment.phi": ("camera roll", 180.0 / np.pi, "deg"),
        "periodic_forcing_pitch.A": ("forcing moment amplitude", inertia["pitch"], torque),
        "periodic_forcing_pitch.f": ("forcing frequency", 1.0, "Hz"),
        "periodic_forcing_yaw.A": ("forcing moment amplitude", inertia["yaw"], torque),
        "periodic_forcing_yaw.f": ("forcing frequency", 1.0, "Hz"),
        # a trend: the coefficient's slope with Q at the reference rig (yaw stiffness: K8
        # carries minus Cnb0)
        "cmq_varies_with_q.b": ("dCmq0/dQ", 1 / damping["pitch"] / q, per_q),
        "cma_varies_with_q.b": ("dCma0/dQ", 1 / stiffness["pitch"] / q, per_q),
        "cnr_varies_with_q.b": ("dCnr0/dQ", 1 / damping["yaw"] / q, per_q),
        "cnb_varies_with_q.b": ("dCnb0/dQ", -1 / stiffness["yaw"] / q, per_q),
    }  # fmt: skip
    if name not in table:
        return None
    label, factor, unit = table[name]
    return label, float(value * factor), float(abs(std * factor)), unit
