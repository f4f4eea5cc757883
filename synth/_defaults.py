"""The numbers synth flies unless told otherwise.

The Note's Table 1, the seed release and each vocabulary effect's default magnitude.
"""

import math

import fitting

#: The Note's Table 1: the simulation inputs and the experimental fit.
TABLE1_SIMULATION = {
    "Cma0": -60.0,
    "Cma2": 0.1,
    "Cmq0": -1500.0,
    "Cmq2": -2.5,
    "Cnb0": 40.0,
    "Cnb2": 0.05,
    "Cnr0": -1500.0,
    "Cnr2": 7.0,
}
TABLE1_EXPERIMENTAL = {
    "Cma0": -57.2,
    "Cma2": 0.03,
    "Cmq0": -2120.0,
    "Cmq2": 3.1,
    "Cnb0": 33.2,
    "Cnb2": -0.01,
    "Cnr0": -1620.0,
    "Cnr2": 1.8,
}

#: Release used by the scenarios: alpha = beta = 28 deg (delta ~ 40 deg), from rest.
SEED_RELEASE = (math.radians(28.0), 0.0, math.radians(28.0), 0.0)
SEED_DURATION = 3.0

#: Default magnitude of each vocabulary effect in its scenario (see docs/synth.md): each
#: effect's ``default`` in the registry, ``fitting.effects``.
EFFECT_DEFAULTS = {name: dict(effect.default) for name, effect in fitting.EFFECTS.items()}
