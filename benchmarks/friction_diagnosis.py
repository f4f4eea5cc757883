"""Strong dry friction with long stick phases: is it named alone? (issue 10, item 1)

    .venv/bin/python benchmarks/friction_diagnosis.py [--seeds 10]

For F = 0.4, 0.8, 1.0 and 1.5 rad/s^2 (30-120x the detection threshold) in each axis, the
fraction of seeded records (Table-1 coefficients, a random 20-35 deg release, 0.03 deg
white noise, 3 s at 250 frames/s, truth by synth's exact stick-slip) whose diagnosis names
exactly that effect, and the fraction that also reports structure left in the residuals.
Target: in every case >= 90 % of the seeds named alone with white residuals.
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
from conftest import hidden_record  # noqa: E402

MAGNITUDES = (0.4, 0.8, 1.0, 1.5)
TARGET = 0.9


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    rig = fitting.default_rig()
    worst = 1.0
    print(f"{'effect':26}{'F':>6}{'named alone':>14}{'structure left':>16}{'median [s]':>12}")
    for name in ("coulomb_friction_pitch", "coulomb_friction_yaw"):
        for F in MAGNITUDES:
            alone = left = clean = 0
            times = []
            for seed in range(args.seeds):
                record = hidden_record({name: F}, 3000 + seed)
                started = time.perf_counter()
                d = fitting.diagnose(record, rig)
                times.append(time.perf_counter() - started)
                alone += d.effects == (name,)
                left += not d.remaining["white"]
                clean += d.effects == (name,) and d.remaining["white"]
            median = sorted(times)[len(times) // 2]
            worst = min(worst, clean / args.seeds)
            print(f"{name:26}{F:>6.1f}{alone / args.seeds:>14.0%}{left / args.seeds:>16.0%}"
                  f"{median:>12.2f}",
                  flush=True)  # fmt: skip
    print("PASS" if worst >= TARGET else "FAIL")
    return 0 if worst >= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
