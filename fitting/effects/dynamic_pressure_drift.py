"""The tunnel's dynamic pressure drifting during the run: the aerodynamic terms x (1 + r t)."""

from fitting.effects._declare import Detection, Effect, Parameter, Reading

RANK = 50

EFFECTS = (
    Effect(
        "dynamic_pressure_drift",
        (Parameter("dynamic_pressure_drift.r", "1/s", "relative drift rate of Q"),),
        kind="drift",
        description="tunnel dynamic pressure drifting during the run",
        default={"dynamic_pressure_drift.r": 0.02},
        readings={
            "dynamic_pressure_drift.r": Reading("dynamic-pressure drift", lambda rig: 100.0, "%/s")
        },
        # a tunnel drifting by more than 5 %/s is not a record to diagnose but a rig to fix
        detection=Detection(
            grid_top=0.02, measured=(0.005, 0.8, 0.01, 1.0), first=0.005, ceiling=0.05
        ),  # fmt: skip
    ),
)
