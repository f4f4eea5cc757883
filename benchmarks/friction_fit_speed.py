"""Friction fit speed: exact stick-slip friction against the baseline fit, same record (issue 10).

    .venv/bin/python benchmarks/friction_fit_speed.py [--repeats 15]

Records (3 s at 250 frames/s, Table-1 coefficients, 0.03 deg white noise, truth by synth's
DOP853 with exact stick-slip):

- strong dry friction with a long final stick: F = 1.0 rad/s^2 in pitch from
  alpha = 25, beta = -25 deg, and F = 1.5 rad/s^2 in yaw from alpha = -25, beta = 25 deg;
- no friction at all (the seed release, alpha = beta = 28 deg): the friction fit then
  locates an event at every velocity reversal of its axis.

On each record the baseline fit and the fit with the friction effect run side by side in
one process from the automatic start (median of the repeats, after a warm-up that compiles
the kernels). Also shown: one integration with sensitivities (the kernel alone) of each
model on its plan. Target: friction fit <= 3x the baseline fit on the same record.
"""

import argparse
import statistics
import sys
import time

import numpy as np

import fitting
import synth

TARGET_RATIO = 3.0
NOISE = np.radians(0.03)
CASES = {
    "F 1.0 pitch, long stick": ("coulomb_friction_pitch", 1.0, [25.0, 0.0, -25.0, 0.0]),
    "F 1.5 yaw, long stick": ("coulomb_friction_yaw", 1.5, [-25.0, 0.0, 25.0, 0.0]),
    "no friction (F -> 0 pitch)": ("coulomb_friction_pitch", 0.0, [28.0, 0.0, 28.0, 0.0]),
}


def record_for(name, F, release, seed):
    effects = {name: {"F": F}} if F > 0 else None
    motion = synth.simulate(synth.TABLE1_SIMULATION, initial=np.radians(release), effects=effects)
    rng = np.random.default_rng(seed)
    n = len(motion.t)
    return fitting.record_from_arrays(
        motion.t, motion.alpha + rng.normal(0.0, NOISE, n), motion.beta + rng.normal(0.0, NOISE, n)
    )


def median_time(function, repeats):
    times, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
    return statistics.median(times), result


def kernel_time(result, repeats):
    """Median wall time [ms] of one integration with sensitivities on the fit's own plan."""
    t, x0, plan = result.times[0], result.initial_conditions[0], result.plans[0]
    seconds, _ = median_time(
        lambda: result.model.simulate(t, result.values, x0, plan, sens=True), repeats * 10
    )
    return seconds * 1e3


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    rig = fitting.default_rig()
    warm = record_for("coulomb_friction_pitch", 1.0, [25.0, 0.0, -25.0, 0.0], 0)
    fitting.fit(warm, rig)  # compile (numba caches to disk) and warm up
    fitting.fit(warm, rig, ["coulomb_friction_pitch"])
    worst = 0.0
    print(f"{'record':30}{'baseline':>12}{'friction':>12}{'ratio':>8}{'kernel b/f [ms]':>18}"
          f"{'F fitted':>20}{'iters b/f':>11}")  # fmt: skip
    for seed, (label, (name, F, release)) in enumerate(CASES.items(), start=1):
        record = record_for(name, F, release, seed)
        base_s, base = median_time(lambda record=record: fitting.fit(record, rig), args.repeats)
        fric_s, fric = median_time(
            lambda record=record, name=name: fitting.fit(record, rig, [name]), args.repeats
        )
        ratio = fric_s / base_s
        worst = max(worst, ratio)
        value, std = fric.parameters[f"{name}.F"]
        kernels = f"{kernel_time(base, args.repeats):.2f}/{kernel_time(fric, args.repeats):.2f}"
        ok = "" if fric else " (not converged)"
        print(f"{label:30}{base_s * 1e3:>10.1f}ms{fric_s * 1e3:>10.1f}ms{ratio:>8.2f}"
              f"{kernels:>18}{f'{value:.4f} ± {std:.4f}':>20}"
              f"{f'{base.iterations}/{fric.iterations}':>11}{ok}")  # fmt: skip
    print(f"largest friction/baseline ratio {worst:.2f} (target <= {TARGET_RATIO:.0f})")
    print("PASS" if worst <= TARGET_RATIO else "FAIL")
    return 0 if worst <= TARGET_RATIO else 1


if __name__ == "__main__":
    sys.exit(main())
