"""Named truth motions (docs/synth.md).

The Note's Table 1 releases, the null and still motions, and each vocabulary effect at its
default magnitude.
"""

import numpy as np

from synth._defaults import EFFECT_DEFAULTS, SEED_DURATION, TABLE1_EXPERIMENTAL, TABLE1_SIMULATION
from synth._errors import InputError
from synth._motion import Motion, motion_from_arrays
from synth._simulate import sample_times, simulate


def scenario_names():
    """Names accepted by :func:`scenario`."""
    import fitting

    return ("seed-table1-sim", "seed-experimental", "null", "still", *sorted(fitting.EFFECTS))


def scenario(name, rig=None, frame_rate=250.0, duration=SEED_DURATION, effects=None):
    """A named truth motion (docs/synth.md).

    Parameters
    ----------
    name : str
        "seed-table1-sim" (Table 1's simulation inputs, released from alpha = beta = 28 deg
        at rest), "seed-experimental" (Table 1's experimental fit, same release), "null"
        (the null hypothesis of the effect scenarios: the seed-table1-sim motion with no
        effect, under its own name), "still" (the model held at zero incidence: the noise
        floor), or an effect name of the vocabulary in docs/contracts.md (seed-table1-sim
        plus that effect at its :data:`EFFECT_DEFAULTS` magnitude).
    rig : fitting.Rig, optional
        Rig physics (default: the seed rig).
    frame_rate : float
        [frames/s]
    duration : float
        [s]
    effects : mapping, optional
        More effects for a simulated scenario (as for :func:`simulate`); they override the
        scenario's own magnitudes.

    Returns
    -------
    Motion
    """
    import fitting

    def run(coefficients, own):
        merged = dict(own)
        for key, value in (effects or {}).items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        return simulate(
            coefficients,
            rig=rig,
            frame_rate=frame_rate,
            duration=duration,
            effects=merged or None,
            source=name,
        )

    if name in ("seed-table1-sim", "null"):
        return run(TABLE1_SIMULATION, {})
    if name == "seed-experimental":
        return run(TABLE1_EXPERIMENTAL, {})
    if name == "still":
        if effects:
            raise InputError("scenario still holds the model still; effects do not apply to it")
        t, frame_rate, duration = sample_times(
            frame_rate, duration, "scenario",
            "scenario still: duration {duration} s gives fewer than 2 frames",
        )  # fmt: skip
        n = len(t)
        zero = np.zeros(n)
        motion = motion_from_arrays(t, zero, zero, zero, zero, name)
        return Motion(
            t=motion.t,
            states=motion.states,
            source=name,
            settings={
                "kind": "still",
                "frame_rate": frame_rate,
                "duration": duration,
                "n_samples": n,
            },
            _evaluate=motion._evaluate,
        )
    if name in fitting.EFFECTS:
        return run(TABLE1_SIMULATION, {name: dict(EFFECT_DEFAULTS[name])})
    raise InputError(f"unknown scenario {name!r}; choose from {', '.join(scenario_names())}")
