"""Diagnosis speed: a full diagnosis of a 750-sample record, in-process (issue 6).

    .venv/bin/python benchmarks/diagnose_speed.py [--repeats 5] [--against DIR]

Records: Table-1 coefficients, a random 20-35 deg release, 0.03 deg noise, 3 s at 250
frames/s; without an effect, with dry friction in pitch (and strong friction in yaw, with
long stick phases), with cross-coupling into yaw, and with a 9 Hz forcing in pitch.
Target: <= 0.3 s each (issue 11; median of the repeats, after a warm-up that compiles the
kernels), wall time, with the CPU time of the process beside it (the machine is shared).

``--against DIR`` also times another version of ``fitting`` side by side in the same run:
DIR holds its ``fitting`` and ``stabfit_common`` packages (e.g. ``git archive main fitting
stabfit_common | tar -x -C DIR``). Each version runs in its own process with DIR (or this
checkout) first on ``PYTHONPATH``, alternating, twice; the table gives each version's
median CPU time per record over both rounds and the ratio.
"""

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from _versions import alternated, repeats_and_against  # noqa: E402

TARGET_S = 0.3
CASES = {
    "no effect": {},
    "coulomb_friction_pitch 0.2": {"coulomb_friction_pitch": 0.2},
    "coulomb_friction_yaw 1.0 (long sticks)": {"coulomb_friction_yaw": 1.0},
    "cross_coupling_yaw_from_pitch 2": {"cross_coupling_yaw_from_pitch": 2.0},
    "periodic_forcing_pitch 3 rad/s^2, 9 Hz": {"periodic_forcing_pitch": 3.0},
}


def measure(repeats):
    """Per case: wall and CPU times of every repeat [s], and the effects named."""
    import fitting
    from conftest import hidden_record

    rig = fitting.default_rig()
    fitting.diagnose(hidden_record({"coulomb_friction_pitch": 0.2}, 0), rig)  # warm-up
    records = {label: hidden_record(effects, 42) for label, effects in CASES.items()}
    out = {label: {"wall": [], "cpu": [], "named": []} for label in CASES}
    # the repeats in rounds over the cases: the machine's speed drifts over seconds, and a
    # drift then falls on every case alike
    for _ in range(repeats):
        for label, record in records.items():
            started, started_cpu = time.perf_counter(), time.process_time()
            d = fitting.diagnose(record, rig)
            out[label]["wall"].append(time.perf_counter() - started)
            out[label]["cpu"].append(time.process_time() - started_cpu)
            out[label]["named"] = list(d.effects)
    return out


def side_by_side(other, repeats):
    runs = alternated(other, __file__, 2, "--repeats", repeats)
    head = f"{'record':40}{'CPU this [s]':>14}{'CPU other [s]':>15}{'other/this':>12}"
    print(f"{head}  named (this; other)")
    for label in CASES:
        mine = statistics.median(c for r in runs["this"] for c in r[label]["cpu"])
        theirs = statistics.median(c for r in runs["other"] for c in r[label]["cpu"])
        names = (
            f"{', '.join(runs['this'][0][label]['named']) or '(none)'}; "
            f"{', '.join(runs['other'][0][label]['named']) or '(none)'}"
        )
        print(f"{label:40}{mine:>14.3f}{theirs:>15.3f}{theirs / mine:>11.2f}x  {names}")


def main():
    args = repeats_and_against(measure)
    if args is None:
        return 0
    results = measure(args.repeats)
    worst = 0.0
    print(f"{'record':40}{'wall [s]':>10}{'CPU [s]':>10}  verdict")
    for label, r in results.items():
        median = statistics.median(r["wall"])
        worst = max(worst, median)
        print(f"{label:40}{median:>10.3f}{statistics.median(r['cpu']):>10.3f}  "
              f"{', '.join(r['named']) or '(none)'}")  # fmt: skip
    if args.against:
        side_by_side(Path(args.against).resolve(), args.repeats)
    print(f"slowest median {worst:.3f} s wall (target <= {TARGET_S:g} s)")
    print("PASS" if worst <= TARGET_S else "FAIL")
    return 0 if worst <= TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
