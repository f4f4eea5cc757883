"""Dry bearing friction: alpha'' += -F sign(alpha'), integrated exactly (stick-slip)."""

from fitting.effects._declare import TANH, Detection, bearing_effects

RANK = 10
# benchmarks/diagnose_detection.py thresholds --seeds 10 (docs/diagnosis.md), per axis
_MEASURED = ((0.0125, 0.7, 0.025, 1.0), (0.00625, 0.2, 0.0125, 1.0))

EFFECTS = bearing_effects(
    "coulomb_friction", "F", TANH, "rad/s^2", "dry bearing friction",
    ("friction torque", "{torque}"),
    # 8x the diagnosis's detection threshold (docs/diagnosis.md); no stick within 3 s
    0.1,
    tuple(Detection(grid_top=0.8, measured=m, first=0.0125) for m in _MEASURED),
)  # fmt: skip
