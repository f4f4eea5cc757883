"""A restoring moment not odd in angle: alpha'' += a alpha |alpha|."""

from fitting.effects._declare import ABSLIN, Detection, Effect, Parameter, Reading, Term, stiffness

RANK = 30
_MEASURED = ((10.0, 0.8, 20.0, 1.0), (5.0, 0.3, 10.0, 0.9))
# the reading: pitch Cm_alpha|alpha|; yaw Cn_beta|beta|, whose moment enters beta'' negated
_LABEL = ("Cm_alpha|alpha|", "Cn_beta|beta|")
_SIGN = (1.0, -1.0)

EFFECTS = tuple(
    Effect(
        name=f"asymmetric_stiffness_{suffix}",
        parameters=(
            Parameter(
                f"asymmetric_stiffness_{suffix}.a",
                "1/(s^2 rad)",
                "restoring moment not odd in angle",
                f"{suffix}_stiffness",
            ),
        ),  # fmt: skip
        terms=(Term(f"asymmetric_stiffness_{suffix}.a", axis, ABSLIN, 2 * axis, 1.0),),
        description=f"restoring moment not odd in angle ({suffix})",
        default={f"asymmetric_stiffness_{suffix}.a": 30.0},
        readings={
            f"asymmetric_stiffness_{suffix}.a": Reading(
                _LABEL[axis], lambda rig, axis=axis: _SIGN[axis] / stiffness(rig, axis), "1/rad"
            )
        },
        # above ~100 1/(s^2 rad) it outweighs the yaw stiffness (K8 ~ -120 1/s^2) at 35 deg:
        # the model would not oscillate about zero at all
        detection=Detection(grid_top=20.0, measured=_MEASURED[axis], first=10.0, ceiling=100.0),
    )
    for axis, suffix in enumerate(("pitch", "yaw"))
)
