"""Dry bearing friction: alpha'' += -F sign(alpha'), integrated exactly (stick-slip)."""

from fitting.effects._declare import TANH, Detection, Effect, Parameter, Reading, Term, inertia

RANK = 10
# benchmarks/diagnose_detection.py thresholds --seeds 10 (docs/diagnosis.md), per axis
_MEASURED = ((0.0125, 0.7, 0.025, 1.0), (0.00625, 0.2, 0.0125, 1.0))

EFFECTS = tuple(
    Effect(
        name=f"coulomb_friction_{suffix}",
        parameters=(
            Parameter(
                f"coulomb_friction_{suffix}.F",
                "rad/s^2",
                "dry bearing friction",
                f"{suffix}_inertia",
                non_negative=True,
            ),
        ),  # fmt: skip
        terms=(Term(f"coulomb_friction_{suffix}.F", axis, TANH, 2 * axis + 1, -1.0),),
        description=f"dry bearing friction ({suffix})",
        # 8x the diagnosis's detection threshold (docs/diagnosis.md); no stick within 3 s
        default={f"coulomb_friction_{suffix}.F": 0.1},
        readings={
            f"coulomb_friction_{suffix}.F": Reading(
                "friction torque", lambda rig, axis=axis: inertia(rig, axis), "{torque}"
            )
        },
        signed=False,
        detection=Detection(grid_top=0.8, measured=_MEASURED[axis], first=0.0125),
    )
    for axis, suffix in enumerate(("pitch", "yaw"))
)
