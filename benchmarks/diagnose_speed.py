"""Diagnosis speed: a full diagnosis of a 750-sample record, in-process (issue 6).

    .venv/bin/python benchmarks/diagnose_speed.py [--repeats 5]

Records: Table-1 coefficients, a random 20-35 deg release, 0.03 deg noise, 3 s at 250
frames/s; without an effect, with dry friction in pitch (and strong friction in yaw, with
long stick phases), with cross-coupling into yaw, and with a 9 Hz forcing in pitch.
Target: <= 0.3 s each (issue 11; median of the repeats, after a warm-up that compiles the
kernels), wall time, with the CPU time of the process beside it (the machine is shared).
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
from conftest import hidden_record  # noqa: E402

TARGET_S = 0.3
CASES = {
    "no effect": {},
    "coulomb_friction_pitch 0.2": {"coulomb_friction_pitch": 0.2},
    "coulomb_friction_yaw 1.0 (long sticks)": {"coulomb_friction_yaw": 1.0},
    "cross_coupling_yaw_from_pitch 2": {"cross_coupling_yaw_from_pitch": 2.0},
    "periodic_forcing_pitch 3 rad/s^2, 9 Hz": {"periodic_forcing_pitch": 3.0},
}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rig = fitting.default_rig()
    fitting.diagnose(hidden_record({"coulomb_friction_pitch": 0.2}, 0), rig)  # warm-up
    worst = 0.0
    print(f"{'record':36}{'wall [s]':>12}{'CPU [s]':>10}{'verdict':>40}")
    for label, effects in CASES.items():
        record = hidden_record(effects, 42)
        times, cpu = [], []
        for _ in range(args.repeats):
            started, started_cpu = time.perf_counter(), time.process_time()
            d = fitting.diagnose(record, rig)
            times.append(time.perf_counter() - started)
            cpu.append(time.process_time() - started_cpu)
        median = statistics.median(times)
        worst = max(worst, median)
        print(f"{label:36}{median:>12.3f}{statistics.median(cpu):>10.3f}"
              f"{', '.join(d.effects) or '(none)':>40}")  # fmt: skip
    print(f"slowest median {worst:.3f} s (target <= {TARGET_S:g} s)")
    print("PASS" if worst <= TARGET_S else "FAIL")
    return 0 if worst <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
