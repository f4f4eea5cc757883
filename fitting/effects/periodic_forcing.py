"""A fixed-frequency disturbance: alpha'' += A sin(2 pi f t + phi), f A phi all fitted."""

from fitting.effects._declare import Detection, Effect, Parameter, Reading, inertia

RANK = 60
_MEASURED = ((1.0 / 2, 0.6, 1.0, 1.0), (1.0 / 2, 0.7, 1.0, 1.0))

EFFECTS = tuple(
    Effect(
        f"periodic_forcing_{suffix}",
        (
            Parameter(
                f"periodic_forcing_{suffix}.A",
                "rad/s^2",
                "forcing amplitude",
                f"{suffix}_inertia",
                non_negative=True,
            ),
            Parameter(f"periodic_forcing_{suffix}.f", "Hz", "forcing frequency", non_negative=True),
            Parameter(f"periodic_forcing_{suffix}.phi", "rad", "phase at the start"),
        ),  # fmt: skip
        kind="forcing",
        description=f"a fixed-frequency disturbance ({suffix}): buffet, shedding, "
        "tunnel or sting resonance",
        axis=axis,
        # a 9 Hz buffet: ~0.04 deg of response, well above 0.03 deg white noise over 3 s
        default={
            f"periodic_forcing_{suffix}.A": 2.0,
            f"periodic_forcing_{suffix}.f": 9.0,
            f"periodic_forcing_{suffix}.phi": 0.0,
        },
        readings={
            f"periodic_forcing_{suffix}.A": Reading(
                "forcing moment amplitude", lambda rig, axis=axis: inertia(rig, axis), "{torque}"
            ),
            f"periodic_forcing_{suffix}.f": Reading("forcing frequency", lambda rig: 1.0, "Hz"),
        },
        signed=False,
        # measured with a 9 Hz forcing (between the modes' second and fifth harmonics, as
        # buffet or shedding would be), phase 0.5 rad at the release
        detection=Detection(
            grid_top=2.0,
            measured=_MEASURED[axis],
            first=1.0,
            fixed={f"periodic_forcing_{suffix}.f": 9.0, f"periodic_forcing_{suffix}.phi": 0.5},
        ),
    )
    for axis, suffix in enumerate(("pitch", "yaw"))
)
