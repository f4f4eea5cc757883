"""A reading zero that creeps during the run: measured alpha += d t (or beta).

The camera or the mirror creeping on its mount, or the gimbal's zero drifting as it warms,
moves the zero of a recorded angle at a steady rate over a run of seconds. It changes the
record, not the motion: the model oscillates about its trim while the recorded angle it
settles to walks away, which no term of the equations of motion can mimic (their trim K5,
K10 is constant). t counts from each record's first sample.
"""

import math

from fitting.effects._declare import Detection, Effect, Parameter, Reading, Readout

RANK = 80
# benchmarks/diagnose_detection.py thresholds --seeds 10 (docs/diagnosis.md), per axis
_MEASURED = ((1e-4, 0.3, 2e-4, 1.0), (1e-4, 0.2, 2e-4, 1.0))

EFFECTS = tuple(
    Effect(
        f"zero_drift_{suffix}",
        (
            Parameter(
                f"zero_drift_{suffix}.d", "rad/s", f"drift rate of the recorded {angle}'s zero"
            ),
        ),  # fmt: skip
        kind="output",
        readout=(Readout(f"zero_drift_{suffix}.d", axis, 1),),
        description=f"the zero of the recorded {angle} creeping at a steady rate ({suffix}): "
        "camera or mirror creeping on its mount, thermal drift of the gimbal's zero",
        # 0.06 deg/s: 0.17 deg over a 3 s run, 5x the detection threshold
        default={f"zero_drift_{suffix}.d": 1e-3},
        readings={
            f"zero_drift_{suffix}.d": Reading("zero drift", lambda rig: 180.0 / math.pi, "deg/s")
        },
        # a zero creeping by more than ~0.17 deg/s (half a degree over a run) is a loose
        # mirror or camera: a rig to fix, not a record to diagnose
        detection=Detection(
            grid_top=1.6e-3, measured=_MEASURED[axis], first=2e-4, ceiling=3e-3
        ),  # fmt: skip
    )
    for axis, suffix, angle in ((0, "pitch", "alpha"), (1, "yaw", "beta"))
)
