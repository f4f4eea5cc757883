"""Fit cost against the size of the work: frame rate, number of releases, record length.

    .venv/bin/python benchmarks/fit_scale.py [rates|releases|long|all] [--rounds 5]
                                             [--long-samples 20000 200000 2000000]

``rates``: the Table-1 release (3 s from alpha = beta = 28 deg, 0.03 deg white noise) at
250, 1000, 4000, 16 000 and 50 000 frames/s. ``releases``: combined fits of 1, 2, 4, 8 and
16 random 20-35 deg releases at 250 frames/s (Table-1 coefficients, 0.03 deg). Each fit from
the automatic start; every coefficient must lie within 3 sigma of the truth (the fit's own
Cramer-Rao bound, 3 sigma as in the accuracy tests), and the time per sample must stay
constant within a factor 1.5 across each series (issue 11). ``long``: a 3 s release sampled
to 20 000 ... 2 000 000 samples (0.01 deg noise, as benchmarks/record_scale.py), each fitted
in a fresh process: fit time and the fit's peak memory (tracemalloc: every numpy buffer the
fit allocates, above the record itself), to show time and memory proportional to length.

Times are CPU seconds of the process (``time.process_time``; the machine is shared and wall
time then measures the other jobs too) and wall seconds beside them: medians over
``--rounds`` interleaved rounds, each of which fits every case of the series (a short one
several times for ~50 ms; the machine's speed drifts by up to 2x over seconds, and
interleaved, a drift falls on every case alike).
The truth is DOP853 at rtol 1e-13 (tests/conftest.py), independent of the fit's RK4.
"""

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
from conftest import TABLE1, noisy_record, random_release, reference_motion  # noqa: E402

RATES = (250, 1000, 4000, 16_000, 50_000)
RELEASES = (1, 2, 4, 8, 16)
TARGET_SPREAD = 1.5  # largest / smallest time per sample within a series
TARGET_SIGMA = 3.0
ROUND_SECONDS = 0.05  # a case's share of a round: short fits repeated up to this long

LONG = """
import json, sys, time, tracemalloc
sys.path.insert(0, sys.argv[2])
import numpy as np
import fitting
from conftest import TABLE1, reference_motion
n = int(sys.argv[1])
t = np.linspace(0.0, 3.0, n)
x = reference_motion(TABLE1, t, np.radians([20.0, 0.0, 20.0, 0.0]))
rng = np.random.default_rng(n)
noise = np.radians(0.01)
record = fitting.record_from_arrays(t, x[:, 0] + rng.normal(0, noise, n),
                                    x[:, 2] + rng.normal(0, noise, n))
del x
rig = fitting.default_rig()
fitting.fit(record, rig, max_iterations=1)  # compile and warm up outside the figures
iterations = []
tracemalloc.start()
cpu, wall = time.process_time(), time.perf_counter()
result = fitting.fit(record, rig, progress=lambda i, cost: iterations.append(time.perf_counter()))
cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
peak = tracemalloc.get_traced_memory()[1]
err = max(abs(result.coefficients_values[c] - TABLE1[c]) / result.coefficients_std[c]
          for c in TABLE1) if result else float("nan")
print(json.dumps({"cpu": cpu, "wall": wall, "peak": peak, "ok": bool(result),
                  "iterations": result.iterations, "progress_calls": len(iterations),
                  "err": err, "message": result.message}))
"""


def timed_fit(records, rig):
    """CPU and wall seconds of fitting ``records`` afresh, and the result."""
    # fresh record objects: nothing cached from an earlier fit (the smoothing is cached per
    # record object)
    fresh = [fitting.record_from_arrays(r.t, r.alpha, r.beta, name=r.name) for r in records]
    c, w = time.process_time(), time.perf_counter()
    result = fitting.fit(fresh, rig)
    return time.process_time() - c, time.perf_counter() - w, result


def series(cases, rig, rounds):
    """Rows (key, samples, result, CPU, wall) of each case, medians over interleaved rounds.

    Each round fits every case in order (a short one a few times, ~ROUND_SECONDS, its
    median the round's value): the machine's speed drifts over seconds (other jobs, its
    clock), and a drift then falls on every case alike instead of on the cases fitted
    during it.
    """
    times = {key: ([], []) for key, _ in cases}
    results, fits = {}, {}
    for key, records in cases:  # a first pass: how many fits make ~50 ms of a case
        cpu, _, _ = timed_fit(records, rig)
        fits[key] = max(1, int(ROUND_SECONDS / max(cpu, 1e-6)))
    for _ in range(rounds):
        for key, records in cases:
            # a short case fitted a few times in a row: a round's value is their median
            cpu, wall = [], []
            for _ in range(fits[key]):
                c, w, results[key] = timed_fit(records, rig)
                cpu.append(c)
                wall.append(w)
            times[key][0].append(statistics.median(cpu))
            times[key][1].append(statistics.median(wall))
    return [
        (key, sum(len(r) for r in records), results[key], statistics.median(times[key][0]),
         statistics.median(times[key][1]))
        for key, records in cases
    ]  # fmt: skip


def worst_sigma(result):
    if not result:
        return float("nan")
    return max(
        abs(result.coefficients_values[c] - TABLE1[c]) / result.coefficients_std[c] for c in TABLE1
    )


def table(rows, label):
    print(f"{label:>10}{'samples':>10}{'iter':>6}{'CPU s':>9}{'wall s':>9}"
          f"{'CPU us/sample':>15}{'max |C-truth|/sigma':>21}")  # fmt: skip
    for key, n, result, cpu, wall in rows:
        print(f"{key:>10}{n:>10}{result.iterations:>6}{cpu:>9.3f}{wall:>9.3f}"
              f"{cpu / n * 1e6:>15.2f}{worst_sigma(result):>21.2f}")  # fmt: skip
    per = [cpu / n for _, n, _, cpu, _ in rows]
    spread = max(per) / min(per)
    converged = all(bool(r) and worst_sigma(r) <= TARGET_SIGMA for _, _, r, _, _ in rows)
    print(f"time per sample, largest / smallest: {spread:.2f} (target <= {TARGET_SPREAD}); "
          f"all converged within {TARGET_SIGMA:g} sigma: {converged}")  # fmt: skip
    return spread <= TARGET_SPREAD and converged


def rates(rig, rounds):
    cases = []
    for rate in RATES:
        t = np.arange(int(3 * rate)) / rate
        X = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
        cases.append((f"{rate}/s", [noisy_record(t, X, np.radians(0.03), seed=2026)]))
    return table(series(cases, rig, rounds), "rate")


def releases(rig, rounds):
    rng = np.random.default_rng(11)
    t = np.arange(750) / 250.0
    pool = []
    for i in range(max(RELEASES)):
        X = reference_motion(TABLE1, t, random_release(rng))
        pool.append(noisy_record(t, X, np.radians(0.03), seed=100 + i, name=f"r{i}"))
    return table(series([(f"{k} rec", pool[:k]) for k in RELEASES], rig, rounds), "releases")


def long(samples):
    tests = str(Path(__file__).resolve().parents[1] / "tests")
    header = ("samples", "iter", "progress", "CPU s", "wall s", "CPU us/sample", "fit peak MB",
              "B/sample", "|C-truth|/sigma")  # fmt: skip
    widths = (10, 6, 9, 9, 9, 15, 12, 10, 17)
    print("".join(f"{h:>{w}}" for h, w in zip(header, widths, strict=True)))
    per = []
    for n in samples:
        out = subprocess.run([sys.executable, "-c", LONG, str(n), tests], capture_output=True,
                             text=True)  # fmt: skip
        if out.returncode != 0:
            print(f"{n:>10}  failed: {out.stderr.strip().splitlines()[-1]}")
            return False
        r = json.loads(out.stdout.strip().splitlines()[-1])
        per.append(r["cpu"] / n)
        print(f"{n:>10}{r['iterations']:>6}{r['progress_calls']:>9}{r['cpu']:>9.2f}"
              f"{r['wall']:>9.2f}{r['cpu'] / n * 1e6:>15.2f}{r['peak'] / 2**20:>12.1f}"
              f"{r['peak'] / n:>10.0f}{r['err']:>17.2f}", flush=True)  # fmt: skip
    spread = max(per) / min(per)
    print(f"time per sample, largest / smallest: {spread:.2f} (target <= {TARGET_SPREAD})")
    return spread <= TARGET_SPREAD


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", nargs="?", default="all", choices=("rates", "releases", "long",
                                                                   "all"))  # fmt: skip
    parser.add_argument("--rounds", type=int, default=5,
                        help="interleaved rounds of every case (medians)")  # fmt: skip
    parser.add_argument("--long-samples", type=int, nargs="+",
                        default=[20_000, 200_000, 2_000_000])  # fmt: skip
    args = parser.parse_args(argv)
    rig = fitting.default_rig()
    t = np.arange(750) / 250.0
    warm = noisy_record(t, reference_motion(TABLE1, t, np.radians([28.0, 0, 28.0, 0])), 5e-4, 1)
    fitting.fit(warm, rig)  # compile (numba caches to disk) and warm up
    ok = True
    if args.part in ("rates", "all"):
        ok &= rates(rig, args.rounds)
    if args.part in ("releases", "all"):
        ok &= releases(rig, args.rounds)
    if args.part in ("long", "all"):
        ok &= long(args.long_samples)
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
