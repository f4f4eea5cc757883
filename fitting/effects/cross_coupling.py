"""Aerodynamic cross-coupling: one axis's angle and rate in the other's acceleration."""

from fitting.effects._declare import (
    ALPHA,
    ALPHA_DOT,
    BETA,
    BETA_DOT,
    LIN,
    Detection,
    Effect,
    Parameter,
    Reading,
    Term,
    damping,
    stiffness,
)

RANK = 40

_P = "cross_coupling_pitch_from_yaw"
_Y = "cross_coupling_yaw_from_pitch"

EFFECTS = (
    Effect(
        _P,
        (
            Parameter(f"{_P}.k_beta", "1/s^2", "alpha'' per beta", "pitch_stiffness"),
            Parameter(f"{_P}.k_r", "1/s", "alpha'' per beta_dot", "pitch_damping"),
        ),
        (Term(f"{_P}.k_beta", 0, LIN, BETA), Term(f"{_P}.k_r", 0, LIN, BETA_DOT)),
        description="aerodynamic cross-coupling into pitch",
        default={f"{_P}.k_beta": 5.0, f"{_P}.k_r": 0.2},
        readings={
            f"{_P}.k_beta": Reading("Cm_beta", lambda rig: 1 / stiffness(rig, 0), "1/rad"),
            f"{_P}.k_r": Reading("Cm_r", lambda rig: -1 / damping(rig, 0), "1/rad"),
        },
        detection=Detection(grid_top=4.0, measured=(0.5, 0.8, 1.0, 1.0), first=1.0),
    ),
    Effect(
        _Y,
        (
            Parameter(f"{_Y}.k_alpha", "1/s^2", "beta'' per alpha", "yaw_stiffness"),
            Parameter(f"{_Y}.k_q", "1/s", "beta'' per alpha_dot", "yaw_damping"),
        ),
        (Term(f"{_Y}.k_alpha", 1, LIN, ALPHA), Term(f"{_Y}.k_q", 1, LIN, ALPHA_DOT)),
        description="aerodynamic cross-coupling into yaw",
        default={f"{_Y}.k_alpha": 5.0, f"{_Y}.k_q": 0.2},
        # yaw moments enter beta'' negated (as Cnb does in K8)
        readings={
            f"{_Y}.k_alpha": Reading("Cn_alpha", lambda rig: -1 / stiffness(rig, 1), "1/rad"),
            f"{_Y}.k_q": Reading("Cn_q", lambda rig: -1 / damping(rig, 1), "1/rad"),
        },
        detection=Detection(grid_top=4.0, measured=(0.5, 0.6, 1.0, 1.0), first=0.5),
    ),
)
