"""The numbers synth flies unless told otherwise.

The Note's Table 1, the seed release and each vocabulary effect's default magnitude.
"""

import math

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

#: Default magnitude of each vocabulary effect in its scenario (see docs/synth.md).
EFFECT_DEFAULTS = {
    # 8x the diagnosis's detection threshold (docs/diagnosis.md); no stick within 3 s
    "coulomb_friction_pitch": {"coulomb_friction_pitch.F": 0.1},
    "coulomb_friction_yaw": {"coulomb_friction_yaw.F": 0.1},
    "quadratic_damping_pitch": {"quadratic_damping_pitch.c": 0.1},
    "quadratic_damping_yaw": {"quadratic_damping_yaw.c": 0.1},
    "cross_coupling_pitch_from_yaw": {
        "cross_coupling_pitch_from_yaw.k_beta": 5.0,
        "cross_coupling_pitch_from_yaw.k_r": 0.2,
    },
    "cross_coupling_yaw_from_pitch": {
        "cross_coupling_yaw_from_pitch.k_alpha": 5.0,
        "cross_coupling_yaw_from_pitch.k_q": 0.2,
    },
    "asymmetric_stiffness_pitch": {"asymmetric_stiffness_pitch.a": 30.0},
    "asymmetric_stiffness_yaw": {"asymmetric_stiffness_yaw.a": 30.0},
    "dynamic_pressure_drift": {"dynamic_pressure_drift.r": 0.02},
    "axis_misalignment": {"axis_misalignment.phi": 0.02},
    # a 9 Hz buffet: ~0.04 deg of response, well above 0.03 deg white noise over 3 s
    "periodic_forcing_pitch": {
        "periodic_forcing_pitch.A": 2.0,
        "periodic_forcing_pitch.f": 9.0,
        "periodic_forcing_pitch.phi": 0.0,
    },
    "periodic_forcing_yaw": {
        "periodic_forcing_yaw.A": 2.0,
        "periodic_forcing_yaw.f": 9.0,
        "periodic_forcing_yaw.phi": 0.0,
    },
}

# Parameters that are magnitudes of dissipation and must not be negative.
