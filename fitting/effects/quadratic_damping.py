"""Velocity-squared damping of the rig: alpha'' += -c |alpha'| alpha'."""

from fitting.effects._declare import ABSLIN, Detection, bearing_effects

RANK = 20

EFFECTS = bearing_effects(
    "quadratic_damping", "c", ABSLIN, "1/rad", "velocity-squared damping of the rig",
    ("damping torque per rate^2", "{torque}/(rad/s)^2"),
    0.1,
    (Detection(grid_top=0.2, measured=(0.05, 0.8, 0.1, 1.0), first=0.05),) * 2,
)  # fmt: skip
