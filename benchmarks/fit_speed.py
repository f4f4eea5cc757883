"""Fit speed: our output-error fit against scipy least_squares over solve_ivp.

    .venv/bin/python benchmarks/fit_speed.py [--repeats 30]
    .venv/bin/python benchmarks/fit_speed.py --against DIR [--rounds 4] [--repeats 30]

The Table-1 record of issue 2: 3 s at 250 frames/s from alpha = beta = 28 deg, both axes,
0.03 deg noise, 14 unknowns (K1..K10 and four initial conditions), from the automatic start.
The comparison is scipy.optimize.least_squares (trust-region, 2-point finite-difference
Jacobian) over scipy.integrate.solve_ivp (RK45, rtol 1e-9, atol 1e-12) started from the same
guess, timed in the same run. Accuracy is the largest |estimate - truth| / sigma over the
eight coefficients (sigma from our fit's Cramer-Rao bound).

Each repeat fits a fresh copy of the record (nothing cached from the last fit but the
Savitzky-Golay kernels of its window). Times are wall and CPU (``time.process_time``) of
this process: on a shared machine the wall time counts the other jobs too, so the target is
checked on both and the ratio to scipy on the same clock. Ours are timed in two blocks of
``--repeats`` fits, before and after scipy's (the medians over both): the machine's speed
drifts by up to 2x over seconds, and scipy's fit takes seconds.

``--against DIR`` times another version of ``fitting`` on the same record instead of scipy:
DIR holds its ``fitting`` and ``stabfit_common`` packages (e.g. ``git archive REV fitting
stabfit_common | tar -x -C DIR``). Each round fits the record ``--repeats`` times in a
fresh process of each version (DIR or this checkout first on ``PYTHONPATH``), alternating so
that the machine's load falls on both alike; the table gives each version's median CPU time
over all rounds, their ratio, and both fits' SRSQ and accuracy.
"""

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from _versions import alternated  # noqa: E402

import fitting  # noqa: E402
from conftest import TABLE1, noisy_record, reference_motion  # noqa: E402
from fitting._estimate import initial_guess  # noqa: E402

TARGET_MS = 5.0
TARGET_RATIO = 500.0


def scipy_fit(record, p0):
    """least_squares over solve_ivp(RK45); p0 = K1..K10 then the four initial conditions."""
    t = record.t
    z = np.concatenate([record.alpha, record.beta])

    def rhs(_, x, K):
        a, ad, b, bd = x
        d2 = a * a + b * b
        return (
            ad,
            (K[0] + K[1] * d2) * ad + (K[2] + K[3] * d2) * a + K[4],
            bd,
            (K[5] + K[6] * d2) * bd + (K[7] + K[8] * d2) * b + K[9],
        )

    def residual(p):
        sol = solve_ivp(rhs, (t[0], t[-1]), p[10:], t_eval=t, args=(p[:10],), rtol=1e-9,
                        atol=1e-12)  # fmt: skip
        if not sol.success or sol.y.shape[1] != len(t):
            return np.full(2 * len(t), 1e3)
        return np.concatenate([sol.y[0], sol.y[2]]) - z

    started = time.perf_counter()
    result = least_squares(residual, p0, jac="2-point", x_scale="jac", method="trf")
    return result, time.perf_counter() - started


def coefficient_errors(K, rig, std):
    values, _ = fitting.K_to_coefficients(dict(zip(fitting.K_NAMES, K, strict=True)), rig)
    return max(abs(values[c] - TABLE1[c]) / std[c] for c in TABLE1)


def table1_record():
    t = np.arange(750) / 250.0
    X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
    return noisy_record(t, X, np.radians(0.03), seed=2026)


def time_fits(record, rig, repeats):
    """Wall and CPU seconds of ``repeats`` fits of fresh copies of the record, and the last."""
    fitting.fit(record, rig)  # compile (numba caches to disk) and warm up
    times, cpu = [], []
    for _ in range(repeats):
        fresh = fitting.record_from_arrays(record.t, record.alpha, record.beta)
        started, started_cpu = time.perf_counter(), time.process_time()
        ours = fitting.fit(fresh, rig)
        times.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    assert ours.success, ours.message
    return times, cpu, ours


def side_by_side(other, rounds, repeats):
    runs = alternated(other, __file__, rounds, "--repeats", repeats)
    print(f"Table-1 record, {rounds} alternated rounds of {repeats} fits in fresh processes")
    print(f"{'':28}{'CPU [ms]':>10}{'SRSQ [rad^2]':>16}{'max |C - truth|/sigma':>23}")
    cpu = {}
    for name, label in (("this", "this checkout"), ("other", str(other))):
        cpu[name] = statistics.median(c for r in runs[name] for c in r["cpu"]) * 1e3
        last = runs[name][-1]
        print(f"{label[-28:]:28}{cpu[name]:>10.2f}{last['srsq']:>16.9e}{last['error']:>23.3f}")
    print(f"other / this: {cpu['other'] / cpu['this']:.3f}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--against", help="folder with another version's fitting package")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.against:
        side_by_side(Path(args.against).resolve(), args.rounds, args.repeats)
        return 0
    rig = fitting.default_rig()
    record = table1_record()
    times, cpu, ours = time_fits(record, rig, args.repeats)
    if args.json:
        error = coefficient_errors(ours.values[:10], rig, ours.coefficients_std)
        print(json.dumps({"cpu": cpu, "srsq": float(ours.srsq), "error": error}))
        return 0
    ours_ms = statistics.median(times) * 1e3
    ours_cpu_ms = statistics.median(cpu) * 1e3
    std = ours.coefficients_std
    ours_err = coefficient_errors(ours.values[:10], rig, std)

    _, p0 = initial_guess(record)
    started_cpu = time.process_time()
    theirs, theirs_s = scipy_fit(record, p0)
    theirs_cpu = time.process_time() - started_cpu
    # ours again after scipy's seconds: the machine's speed drifts by up to 2x over seconds,
    # and the medians of both blocks then see what scipy's fit saw
    after, after_cpu, _ = time_fits(record, rig, args.repeats)
    ours_ms = statistics.median(times + after) * 1e3
    ours_cpu_ms = statistics.median(cpu + after_cpu) * 1e3
    theirs_err = coefficient_errors(theirs.x[:10], rig, std)
    ratio = theirs_s * 1e3 / ours_ms
    ratio_cpu = theirs_cpu * 1e3 / ours_cpu_ms

    print("Table-1 record: 750 samples x 2 axes, 14 unknowns, automatic start")
    print(f"{'':34}{'stabfit':>14}{'scipy':>14}")
    print(f"{'wall [ms] (ours: median of 2 x ' + str(args.repeats) + ')':34}{ours_ms:>14.2f}"
          f"{theirs_s * 1e3:>14.0f}")  # fmt: skip
    print(f"{'CPU [ms]':34}{ours_cpu_ms:>14.2f}{theirs_cpu * 1e3:>14.0f}")
    print(f"{'iterations / function evaluations':34}{ours.iterations:>14d}{theirs.nfev:>14d}")
    print(f"{'max |C - truth| / sigma':34}{ours_err:>14.3f}{theirs_err:>14.3f}")
    print(f"{'SRSQ [rad^2]':34}{ours.srsq:>14.6e}{2 * theirs.cost:>14.6e}")
    print(f"speed-up: {ratio:.0f}x wall, {ratio_cpu:.0f}x CPU (target >= {TARGET_RATIO:.0f}x); "
          f"time {ours_ms:.2f} ms wall, {ours_cpu_ms:.2f} ms CPU "
          f"(target <= {TARGET_MS:.0f} ms)")  # fmt: skip
    ok = ours_ms <= TARGET_MS and ratio >= TARGET_RATIO and ours_err <= theirs_err + 1e-3
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
