"""Camera or mirror rolled about the view axis: measured (alpha, beta) = R(phi) (alpha, beta).

A change of the record, not of the motion.
"""

import math

from fitting.effects._declare import Detection, Effect, Parameter, Reading

RANK = 70

EFFECTS = (
    Effect(
        "axis_misalignment",
        (Parameter("axis_misalignment.phi", "rad", "camera/mirror roll about the view"),),
        kind="output",
        rotation=True,
        description="measured (alpha, beta) rotated by phi",
        default={"axis_misalignment.phi": 0.02},
        readings={
            "axis_misalignment.phi": Reading("camera roll", lambda rig: 180.0 / math.pi, "deg")
        },
        # a camera rolled by more than ~6 deg is not a record to diagnose but a rig to fix
        detection=Detection(
            grid_top=0.01, measured=(0.01, 0.7, 0.02, 1.0), first=0.01, ceiling=0.1
        ),  # fmt: skip
    ),
)
