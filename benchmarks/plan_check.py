"""`stabfit plan` checked (issue 13): predicted bounds against Monte Carlo, thresholds
against the diagnosis benchmark, and the recommended schedule against the Note's.

    .venv/bin/python benchmarks/plan_check.py monte-carlo [--campaigns 100]
    .venv/bin/python benchmarks/plan_check.py thresholds [--draws 20]
    .venv/bin/python benchmarks/plan_check.py thresholds --measure [--seeds 20] [--jobs 2]
    .venv/bin/python benchmarks/plan_check.py recommend

monte-carlo: for three schedules (the Note's one release from 28 deg in both axes; two
combined releases from 35 deg; a single-axis pair from 30 deg at 40 ft/s and another at
60 ft/s), ``--campaigns`` campaigns each are flown by synth (DOP853, Table 1, 0.03 deg white
noise, 250 frames/s), fitted, and the scatter of each coefficient's estimates is compared
with the predicted Cramér-Rao sigma (target: within 25 %).
thresholds: the predicted detection threshold of every single-record effect for the
detection benchmark's records (a random 20-35 deg release in each axis with random signs, 3 s,
0.03 deg: the size that 90 % of such records name is the 90th percentile over ``--draws``
releases of each release's own predicted threshold), against the minimum detectable magnitude
measured by ``benchmarks/diagnose_detection.py thresholds --seeds 10`` (docs/diagnosis.md: the
90 % point log-interpolated between the grid values that bracket it). Target: a factor 1.5.
With ``--measure`` the measured side is not read from that table (a factor-2 grid of 10
seeds, itself uncertain by up to a factor 2) but measured in the same run by the same rule,
on a factor-sqrt(2) grid from 1/2 to 4 x each effect's prediction, ``--seeds`` records a
point (the detection benchmark's records and seeds: ``hidden_record``, seeds 1000 + k).
recommend: the recommended schedule for 3 s of film against the Note's, on the seed rig.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
import synth  # noqa: E402
from conftest import NOISE_003, TABLE1, hidden_record, random_release  # noqa: E402
from fitting._plan import Release, Schedule, note_schedule, plan, predict  # noqa: E402

FRAME_RATE = 250.0


def rig_at(speed):
    return fitting.rig_from_dict(
        {
            "units": {"system": "imperial"},
            "flow": {"speed": speed, "density": 0.002377},
            "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4},
        }
    )


def schedules():
    a35, a30 = np.radians(35.0), np.radians(30.0)
    return [
        ((rig_at(50.0),), note_schedule(3.0)),
        ((rig_at(50.0),), Schedule("2 x combined 35°", (Release(a35, a35, 1.5),) * 2)),
        (
            (rig_at(40.0), rig_at(60.0)),
            Schedule(
                "single-axis 30° at 40 and 60 ft/s",
                (
                    Release(a30, None, 1.5, 0),
                    Release(None, a30, 1.5, 0),
                    Release(a30, None, 1.5, 1),
                    Release(None, a30, 1.5, 1),
                ),
            ),  # fmt: skip
        ),
    ]


def fly(schedule, rigs, rng):
    records, chosen = [], []
    for i, rel in enumerate(schedule.releases):
        rig = rigs[rel.condition]
        x0 = [rel.alpha or 0.0, 0.0, rel.beta or 0.0, 0.0]
        m = synth.simulate(TABLE1, rig=rig, initial=x0, duration=rel.duration,
                           frame_rate=FRAME_RATE)  # fmt: skip
        n = len(m.t)
        alpha = None if rel.alpha is None else m.alpha + rng.normal(0.0, NOISE_003, n)
        beta = None if rel.beta is None else m.beta + rng.normal(0.0, NOISE_003, n)
        records.append(fitting.record_from_arrays(m.t, alpha, beta, name=f"r{i}"))
        chosen.append(rig)
    return records, chosen


def monte_carlo(campaigns):
    names = fitting.COEFFICIENT_NAMES
    worst = 0.0
    for rigs, schedule in schedules():
        started = time.perf_counter()
        predicted = predict(schedule, rigs, TABLE1, NOISE_003, FRAME_RATE)
        rng = np.random.default_rng(31)
        estimates, failed = [], 0
        for _ in range(campaigns):
            records, chosen = fly(schedule, rigs, rng)
            result = fitting.fit(records, chosen)
            if not result:
                failed += 1
                continue
            estimates.append([result.coefficients_values[c] for c in names])
        estimates = np.array(estimates)
        scatter = estimates.std(axis=0, ddof=1)
        print(f"{schedule.name}: {len(estimates)} campaigns fitted ({failed} failed), "
              f"{time.perf_counter() - started:.0f} s")  # fmt: skip
        print(f"  {'coefficient':12s}{'predicted σ':>14s}{'MC scatter':>14s}{'ratio':>8s}")
        for i, c in enumerate(names):
            ratio = scatter[i] / predicted.sigma[c]
            worst = max(worst, abs(ratio - 1))
            print(f"  {c:12s}{predicted.sigma[c]:14.4g}{scatter[i]:14.4g}{ratio:8.3f}")
    print(f"largest |scatter / predicted - 1|: {worst:.1%} (target <= 25 %)")
    return worst <= 0.25


# benchmarks/diagnose_detection.py thresholds --seeds 10, as docs/diagnosis.md lists it and
# the registry (fitting.effects) declares it: effect -> (grid value below the 90 % point, its
# rate, grid value at or above it, its rate)
MEASURED = {name: e.detection.measured for name, e in fitting.EFFECTS.items()}


def measured_point(low, p_low, high, p_high):
    """The 90 % point, log-interpolated in magnitude between two grid values."""
    if p_high <= 0.9:
        return high
    w = (0.9 - p_low) / (p_high - p_low)
    return float(np.exp(np.log(low) + w * (np.log(high) - np.log(low))))


def named_alone(job):
    """1 if the diagnosis of the detection benchmark's record names exactly this effect."""
    name, magnitude, seed = job
    d = fitting.diagnose(hidden_record({name: magnitude}, 1000 + seed), fitting.default_rig())
    return int(d.effects == (name,))


def measured_threshold(name, predicted, seeds, pool_map):
    """The 90 % point by the detection benchmark's rule on a sqrt(2) grid about a prediction.

    The smallest grid value from which on every rate is >= 90 %, log-interpolated with the
    grid value below it (as ``measured_point``); returns (point, grid, rates).
    """
    grid = predicted * 2.0 ** (np.arange(-2, 5) / 2.0)  # 1/2 x to 4 x, factor sqrt(2)
    jobs = [(name, float(m), k) for m in grid for k in range(seeds)]
    hits = np.array(pool_map(named_alone, jobs)).reshape(len(grid), seeds)
    rates = hits.mean(axis=1)
    ok = rates >= 0.9
    first = next((i for i in range(len(grid)) if ok[i:].all()), None)
    if first is None:
        return float("nan"), grid, rates
    if first == 0:
        return float(grid[0]), grid, rates  # at or below the grid's bottom: an upper bound
    return measured_point(grid[first - 1], rates[first - 1], grid[first], rates[first]), grid, rates


def thresholds(draws, measure=False, seeds=20, jobs=1, only=None):
    rig = rig_at(50.0)
    rng = np.random.default_rng(5)
    per = {name: [] for name in MEASURED}
    for _ in range(draws):
        x0 = random_release(rng)
        s = Schedule("benchmark release", (Release(x0[0], x0[2], 3.0),))
        p = predict(s, (rig,), TABLE1, NOISE_003, FRAME_RATE, thresholds=True)
        for name in MEASURED:
            per[name].append(p.thresholds[name])
    if measure:
        return _measured_thresholds({n: per[n] for n in (only or per)}, seeds, jobs)
    print(f"{'effect':32s}{'predicted':>12s}{'measured':>12s}{'ratio':>8s}  grid (rates)")
    worst = 1.0
    for name, grid in MEASURED.items():
        pred = float(np.percentile(per[name], 90))
        meas = measured_point(*grid)
        ratio = pred / meas
        worst = max(worst, ratio, 1 / ratio)
        print(f"{name:32s}{pred:12.4g}{meas:12.4g}{ratio:8.2f}  "
              f"{grid[0]:g}: {grid[1]:.0%}, {grid[2]:g}: {grid[3]:.0%}")  # fmt: skip
    print(f"largest factor against the factor-2 table: {worst:.2f}; that table is itself")
    print("uncertain by up to a factor 2, so the target (<= 1.5) is decided by --measure")
    return None


def _measured_thresholds(per, seeds, jobs):
    import multiprocessing

    pool = multiprocessing.get_context("spawn").Pool(jobs) if jobs > 1 else None
    pool_map = pool.map if pool else lambda f, xs: [f(x) for x in xs]
    print(f"{'effect':32s}{'predicted':>12s}{'measured':>12s}{'ratio':>8s}  grid: rate "
          f"({seeds} records a point, measured in this run)", flush=True)  # fmt: skip
    worst = 1.0
    try:
        for name in per:
            pred = float(np.percentile(per[name], 90))
            meas, grid, rates = measured_threshold(name, pred, seeds, pool_map)
            ratio = pred / meas
            worst = max(worst, ratio, 1 / ratio) if np.isfinite(ratio) else np.inf
            cells = " ".join(f"{m:.3g}:{r:.0%}" for m, r in zip(grid, rates, strict=True))
            print(f"{name:32s}{pred:12.4g}{meas:12.4g}{ratio:8.2f}  {cells}", flush=True)
    finally:
        if pool:
            pool.close()
    print(f"largest factor between predicted and measured: {worst:.2f} (target <= 1.5)")
    return worst <= 1.5


def recommend():
    result = plan(rig_at(50.0), TABLE1, noise=NOISE_003, frame_rate=FRAME_RATE, film_seconds=3.0)
    print(result.report())
    best, note = result.recommended, result.reference
    return all(best.sigma[c] < note.sigma[c] for c in ("Cmq2", "Cnr2"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    sub.add_parser("monte-carlo").add_argument("--campaigns", type=int, default=100)
    th = sub.add_parser("thresholds")
    th.add_argument("--draws", type=int, default=30)
    th.add_argument("--measure", action="store_true", help="measure the thresholds here")
    th.add_argument("--seeds", type=int, default=20, help="--measure: records a grid point")
    th.add_argument("--jobs", type=int, default=1, help="--measure: processes")
    th.add_argument("--only", nargs="+", choices=sorted(MEASURED), metavar="EFFECT",
                    help="--measure: these effects only (default: all)")  # fmt: skip
    sub.add_parser("recommend")
    args = parser.parse_args()
    if args.what == "monte-carlo":
        ok = monte_carlo(args.campaigns)
    elif args.what == "thresholds":
        ok = thresholds(args.draws, args.measure, args.seeds, args.jobs, args.only)
    else:
        ok = recommend()
    if ok is None:
        print("targets: not decided by this comparison (run thresholds --measure)")
    else:
        print(f"targets: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
