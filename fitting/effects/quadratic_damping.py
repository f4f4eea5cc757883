"""Velocity-squared damping of the rig: alpha'' += -c |alpha'| alpha'."""

from fitting.effects._declare import ABSLIN, Detection, Effect, Parameter, Reading, Term, inertia

RANK = 20

EFFECTS = tuple(
    Effect(
        name=f"quadratic_damping_{suffix}",
        parameters=(
            Parameter(
                f"quadratic_damping_{suffix}.c",
                "1/rad",
                "velocity-squared damping of the rig",
                f"{suffix}_inertia",
                non_negative=True,
            ),
        ),  # fmt: skip
        terms=(Term(f"quadratic_damping_{suffix}.c", axis, ABSLIN, 2 * axis + 1, -1.0),),
        description=f"velocity-squared damping of the rig ({suffix})",
        default={f"quadratic_damping_{suffix}.c": 0.1},
        readings={
            f"quadratic_damping_{suffix}.c": Reading(
                "damping torque per rate^2",
                lambda rig, axis=axis: inertia(rig, axis),
                "{torque}/(rad/s)^2",
            )
        },
        signed=False,
        detection=Detection(grid_top=0.2, measured=(0.05, 0.8, 0.1, 1.0), first=0.05),
    )
    for axis, suffix in enumerate(("pitch", "yaw"))
)
