"""Fit speed: our output-error fit against scipy least_squares over solve_ivp.

    .venv/bin/python benchmarks/fit_speed.py [--repeats 30]

The Table-1 record of issue 2: 3 s at 250 frames/s from alpha = beta = 28 deg, both axes,
0.03 deg noise, 14 unknowns (K1..K10 and four initial conditions), from the automatic start.
The comparison is scipy.optimize.least_squares (trust-region, 2-point finite-difference
Jacobian) over scipy.integrate.solve_ivp (RK45, rtol 1e-9, atol 1e-12) started from the same
guess, timed in the same run. Accuracy is the largest |estimate - truth| / sigma over the
eight coefficients (sigma from our fit's Cramer-Rao bound).

Each repeat fits a fresh copy of the record (nothing cached from the last fit but the
Savitzky-Golay kernels of its window). Times are wall and CPU (``time.process_time``) of
this process: on a shared machine the wall time counts the other jobs too, so the target is
checked on both and the ratio to scipy on the same clock.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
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


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    rig = fitting.default_rig()
    t = np.arange(750) / 250.0
    X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
    record = noisy_record(t, X, np.radians(0.03), seed=2026)
    fitting.fit(record, rig)  # compile (numba caches to disk) and warm up
    times, cpu = [], []
    for _ in range(args.repeats):
        fresh = fitting.record_from_arrays(record.t, record.alpha, record.beta)
        started, started_cpu = time.perf_counter(), time.process_time()
        ours = fitting.fit(fresh, rig)
        times.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    assert ours.success, ours.message
    ours_ms = statistics.median(times) * 1e3
    ours_cpu_ms = statistics.median(cpu) * 1e3
    std = ours.coefficients_std
    ours_err = coefficient_errors(ours.values[:10], rig, std)

    _, p0 = initial_guess(record)
    started_cpu = time.process_time()
    theirs, theirs_s = scipy_fit(record, p0)
    theirs_cpu = time.process_time() - started_cpu
    theirs_err = coefficient_errors(theirs.x[:10], rig, std)
    ratio = theirs_s * 1e3 / ours_ms
    ratio_cpu = theirs_cpu * 1e3 / ours_cpu_ms

    print("Table-1 record: 750 samples x 2 axes, 14 unknowns, automatic start")
    print(f"{'':34}{'stabfit':>14}{'scipy':>14}")
    print(f"{'wall [ms] (ours: median of ' + str(args.repeats) + ')':34}{ours_ms:>14.2f}"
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
