"""Detection thresholds and the false-alarm rate of the diagnosis (issue 6).

    .venv/bin/python benchmarks/diagnose_detection.py thresholds [--seeds 10]
    .venv/bin/python benchmarks/diagnose_detection.py false-alarms [--seeds 60]

thresholds: for every effect of the vocabulary, magnitudes on a factor-2 grid; at each, the
fraction of seeded records (Table-1 coefficients, a random 20-35 deg release, 0.03 deg noise,
3 s at 250 frames/s) whose diagnosis names exactly that effect. The minimum detectable
magnitude is the smallest grid value from which on at least 90 % are named.
false-alarms: the fraction of records without any effect in which anything is named.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
from conftest import PRIMARY, hidden_record  # noqa: E402

# Top of each grid: a clearly visible magnitude (parameter units as in fitting.EFFECTS).
GRID_TOP = {
    "coulomb_friction_pitch": 0.8,
    "coulomb_friction_yaw": 0.8,
    "quadratic_damping_pitch": 0.2,
    "quadratic_damping_yaw": 0.2,
    "cross_coupling_pitch_from_yaw": 4.0,
    "cross_coupling_yaw_from_pitch": 4.0,
    "asymmetric_stiffness_pitch": 20.0,
    "asymmetric_stiffness_yaw": 20.0,
    "dynamic_pressure_drift": 0.02,
    "axis_misalignment": 0.01,
}
LEVELS = 7
DETECTION = 0.9


def thresholds(seeds):
    rig = fitting.default_rig()
    rows = []
    for name in fitting.EFFECTS:
        grid = GRID_TOP[name] / 2.0 ** np.arange(LEVELS - 1, -1, -1)
        rates = []
        for magnitude in grid:
            named = 0
            for seed in range(seeds):
                d = fitting.diagnose(hidden_record({name: magnitude}, 1000 + seed), rig)
                named += d.effects == (name,)
            rates.append(named / seeds)
        ok = np.array(rates) >= DETECTION
        first = next((i for i in range(LEVELS) if ok[i:].all()), None)
        minimum = grid[first] if first is not None else float("nan")
        rows.append((name, minimum, grid, rates))
        unit = fitting.EFFECTS[name].parameters[0].unit
        print(f"{name:32s} {PRIMARY[name]:8s} min detectable {minimum:.4g} {unit}   "
              + " ".join(f"{m:.3g}:{r:.0%}" for m, r in zip(grid, rates, strict=True)),
              flush=True)  # fmt: skip
    return rows


def false_alarms(seeds):
    rig = fitting.default_rig()
    named, times = [], []
    for seed in range(seeds):
        started = time.perf_counter()
        d = fitting.diagnose(hidden_record({}, 5000 + seed), rig)
        times.append(time.perf_counter() - started)
        if d.effects:
            named.append((seed, d.effects))
    rate = len(named) / seeds
    print(f"false alarms: {len(named)} of {seeds} null records ({rate:.1%}); target <= 5 %")
    for seed, effects in named:
        print(f"  seed {5000 + seed}: {effects}")
    print(f"median diagnosis time {np.median(times):.2f} s")
    return rate


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("what", choices=("thresholds", "false-alarms"))
    parser.add_argument("--seeds", type=int, default=None)
    args = parser.parse_args()
    if args.what == "thresholds":
        thresholds(args.seeds or 10)
        return 0
    return 0 if false_alarms(args.seeds or 60) <= 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
