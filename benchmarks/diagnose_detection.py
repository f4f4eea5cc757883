"""Detection thresholds and the false-alarm rate of the diagnosis (issue 6).

    .venv/bin/python benchmarks/diagnose_detection.py thresholds [--seeds 10]
    .venv/bin/python benchmarks/diagnose_detection.py false-alarms [--seeds 60]
    .venv/bin/python benchmarks/diagnose_detection.py false-alarms --source default [--seeds 40]
    .venv/bin/python benchmarks/diagnose_detection.py false-alarms --source heavy [--seeds 40]
    .venv/bin/python benchmarks/diagnose_detection.py named-alone --source white|default|heavy \
        [--factors 3,30] [--seeds 2] [--effects a,b]

thresholds: for every effect of the vocabulary, magnitudes on a factor-2 grid; at each, the
fraction of seeded records (Table-1 coefficients, a random 20-35 deg release, 0.03 deg noise,
3 s at 250 frames/s) whose diagnosis names exactly that effect. The minimum detectable
magnitude is the smallest grid value from which on at least 90 % are named.
false-alarms: the fraction of records without any effect in which anything is named;
``--source white`` (default): exact motion plus 0.03 deg white noise; ``--source default`` or
``heavy``: the null motion rendered by synth with those film defects and tracked (the
tracker's angles with their sigma columns, flagged frames as missing samples); ``disc``:
default defects with the marks drawn as flat painted discs, foreshortened and ray-traced.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
from conftest import PRIMARY, hidden_record  # noqa: E402

# Top of each grid: a clearly visible magnitude (parameter units as in fitting.EFFECTS), from
# each effect's declared detection in the registry (fitting.effects).
GRID_TOP = {name: e.detection.grid_top for name, e in fitting.EFFECTS.items()}
LEVELS = 7
DETECTION = 0.9


def thresholds(seeds, only=None, around=False):
    rig = fitting.default_rig()
    rows = []
    for name in only or fitting.EFFECTS:
        grid = GRID_TOP[name] / 2.0 ** np.arange(LEVELS - 1, -1, -1)
        if around:
            # a compact grid about the first version's threshold: 0.5x to 8x
            grid = THRESHOLD[name] * 2.0 ** np.arange(-1, 4)
        rates = []
        for magnitude in grid:
            named = 0
            for seed in range(seeds):
                d = fitting.diagnose(hidden_record({name: magnitude}, 1000 + seed), rig)
                named += d.effects == (name,)
            rates.append(named / seeds)
        ok = np.array(rates) >= DETECTION
        first = next((i for i in range(len(grid)) if ok[i:].all()), None)
        minimum = grid[first] if first is not None else float("nan")
        rows.append((name, minimum, grid, rates))
        unit = fitting.EFFECTS[name].parameters[0].unit
        print(f"{name:32s} {PRIMARY[name]:8s} min detectable {minimum:.4g} {unit}   "
              + " ".join(f"{m:.3g}:{r:.0%}" for m, r in zip(grid, rates, strict=True)),
              flush=True)  # fmt: skip
    return rows


def tracked_null_record(seed, defects):
    """Null motion (random 20-35 deg release) rendered with ``defects`` and tracked."""
    import synth
    from conftest import random_release

    rng = np.random.default_rng(seed)
    motion = synth.simulate(synth.TABLE1_SIMULATION, initial=random_release(rng))
    return tracked_record(motion, seed, defects, key=f"null_{defects}_{seed}")


# The first version's thresholds at 0.03 deg white noise (docs/diagnosis.md): the unit of
# "k x", and the physical ceilings on what named-alone flies (e.g. a camera rolled by more
# than ~6 deg is a rig to fix, not a record to diagnose), both declared in the registry.
THRESHOLD = {name: e.detection.first for name, e in fitting.EFFECTS.items()}
CEILING = {name: e.detection.ceiling for name, e in fitting.EFFECTS.items()
           if e.detection.ceiling is not None}  # fmt: skip


CACHE = None  # a folder keeping tracked records between runs (--cache)


def tracked_record(motion, seed, defects, key=None):
    """A motion rendered with ``defects`` and tracked: (record, rig)."""
    import shutil
    import tempfile

    import synth
    import tracking

    if CACHE is not None and key is not None:
        cached = Path(CACHE) / f"{key}.csv"
        if cached.exists():
            return fitting.load_record(cached), fitting.load_rig(cached.with_suffix(".toml"))

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "film"
        rig = None
        if defects == "disc":
            # flat painted discs seen foreshortened, ray-traced (benchmarks/track_realism.py)
            sys.path.insert(0, str(Path(__file__).resolve().parent))
            from track_realism import make_rig

            rig, defects = make_rig(True), "default"
        synth.render(motion, out, rig=rig, defects=defects, seed=seed, image_format="tiff")
        result = tracking.track(out, out / "rig.toml")
        rig = fitting.load_rig(out / "rig.toml")
        ok = result.tracked
        record = fitting.record_from_arrays(
            result.t_s, np.where(ok, result.alpha, np.nan), np.where(ok, result.beta, np.nan),
            sigma_alpha=np.where(ok, result.sigma_alpha, 1.0),
            sigma_beta=np.where(ok, result.sigma_beta, 1.0), name=f"seed{seed}",
        )  # fmt: skip
        if CACHE is not None and key is not None:
            Path(CACHE).mkdir(parents=True, exist_ok=True)
            (Path(CACHE) / f"{key}.csv").write_text(fitting.record_csv(record))
            shutil.copy(out / "rig.toml", Path(CACHE) / f"{key}.toml")
    return record, rig


def named_alone(seeds, source, factors, only=None):
    """Each effect at k x its documented threshold: how often it is named alone."""
    import synth
    from conftest import effect_spec, random_release

    rig = fitting.default_rig()
    failures = 0
    for name in only or fitting.EFFECTS:
        for factor in factors:
            magnitude = min(THRESHOLD[name] * factor, CEILING.get(name, np.inf))
            hits, verdicts = 0, []
            for seed in range(seeds):
                rng = np.random.default_rng(9000 + 97 * seed + int(factor))
                sign = rng.choice([-1.0, 1.0]) if fitting.EFFECTS[name].signed else 1.0
                spec = {name: effect_spec(name, sign * magnitude)}
                try:
                    motion = synth.simulate(synth.TABLE1_SIMULATION, initial=random_release(rng),
                                            effects=spec)  # fmt: skip
                except synth.InputError as exc:
                    verdicts.append(f"no motion ({exc})")
                    continue
                if source == "white":
                    n = len(motion.t)
                    noise = NOISE
                    record = fitting.record_from_arrays(
                        motion.t, motion.alpha + rng.normal(0.0, noise, n),
                        motion.beta + rng.normal(0.0, noise, n))  # fmt: skip
                else:
                    key = f"{name}_{factor:g}_{source}_{seed}"
                    record, rig = tracked_record(motion, 9000 + seed, source, key=key)
                d = fitting.diagnose(record, rig)
                flagged = d.remaining.get("white") is False and not d.remaining.get(
                    "within_measurement_budget")  # fmt: skip
                alone = d.effects == (name,) and not flagged
                hits += alone
                verdicts.append(",".join(d.effects) + (" +structure" if flagged else ""))
            failures += seeds - hits
            print(f"{source:8s} {name:32s} {factor:5.0f}x ({sign * magnitude:+.4g}) named alone "
                  f"{hits}/{seeds}   " + " | ".join(verdicts), flush=True)  # fmt: skip
    return failures


NOISE = np.radians(0.03)


def false_alarms(seeds, source="white"):
    rig = fitting.default_rig()
    named, remaining, times = [], [], []
    for seed in range(seeds):
        if source == "white":
            record = hidden_record({}, 5000 + seed)
        else:
            record, rig = tracked_null_record(5000 + seed, source)
        started = time.perf_counter()
        d = fitting.diagnose(record, rig)
        times.append(time.perf_counter() - started)
        if d.effects:
            named.append((seed, d.effects))
        if d.remaining.get("white") is False and not d.remaining.get("within_measurement_budget"):
            remaining.append((seed, d.remaining.get("description")))
        print(f"  seed {5000 + seed}: {d.effects or '-'}  {d.remaining.get('description') or ''}",
              flush=True)  # fmt: skip
    rate = len(named) / seeds
    print(f"source {source}: false alarms: {len(named)} of {seeds} null records ({rate:.1%}); "
          f"target <= 5 %; remaining-structure flags {len(remaining)} of {seeds}")  # fmt: skip
    for seed, effects in named:
        print(f"  seed {5000 + seed}: {effects}")
    print(f"median diagnosis time {np.median(times):.2f} s")
    return rate


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("what", choices=("thresholds", "false-alarms", "named-alone"))
    parser.add_argument("--factors", default="3,30", help="named-alone: k x threshold")
    parser.add_argument("--cache", default=None, help="folder keeping tracked records")
    parser.add_argument("--around", action="store_true",
                        help="thresholds: a grid of 0.5x to 8x the first version's")  # fmt: skip
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--source", choices=("white", "default", "heavy", "disc"), default="white")
    parser.add_argument("--effects", default=None, help="comma-separated subset (thresholds)")
    args = parser.parse_args()
    global CACHE
    CACHE = args.cache
    if args.what == "thresholds":
        thresholds(args.seeds or 10, args.effects.split(",") if args.effects else None,
                   args.around)  # fmt: skip
        return 0
    if args.what == "named-alone":
        factors = [float(f) for f in args.factors.split(",")]
        only = args.effects.split(",") if args.effects else None
        return 1 if named_alone(args.seeds or 2, args.source, factors, only) else 0
    seeds = args.seeds or (60 if args.source == "white" else 40)
    return 0 if false_alarms(seeds, args.source) <= 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
