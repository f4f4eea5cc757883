"""Campaigns across tunnel conditions (issue 13): pooled speeds and the Q-variation trend.

    .venv/bin/python benchmarks/campaign.py two-speeds [--seeds 40]
    .venv/bin/python benchmarks/campaign.py trend [--seeds 40] [--candidates trends|all]

two-speeds: one release at 40 ft/s and one at 60 ft/s (the seed rig's model, Table-1
coefficients, random 20-35 deg releases, 0.03 deg white noise, 3 s at 250 frames/s) per seed,
fitted together with a rig each and each alone with its own rig. Prints, per coefficient, the
fraction of combined estimates within 3 sigma of Table 1, the observed scatter over the mean
reported sigma, and the combined sigma over the smaller of the two single-speed sigmas (all
measured in this one run); then the noise-free combined fit's largest relative error.
trend: the same campaigns diagnosed, once with coefficients that do not change between the
speeds (any trend named is a false alarm) and once with Cmq0 10 % larger at 60 ft/s (the
Cmq trend should be named). ``--candidates trends`` searches the four trends alone (the
single-record vocabulary's own false-alarm rate is benchmarks/diagnose_detection.py's);
``all`` searches the whole vocabulary.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import fitting  # noqa: E402
import synth  # noqa: E402
from conftest import NOISE_003, TABLE1, random_release  # noqa: E402

SPEEDS = (40.0, 60.0)  # ft/s


def rig_at(speed):
    return fitting.rig_from_dict(
        {
            "units": {"system": "imperial"},
            "flow": {"speed": speed, "density": 0.002377},
            "model": {"reference_length": 1.0 / 12.0, "Iy": 5.1e-4, "Iz": 4.5e-4},
        }
    )


def campaign(seed, change=None, noise=NOISE_003):
    """Two records (40 and 60 ft/s) and their rigs; ``change``: coefficients at 60 ft/s."""
    rng = np.random.default_rng(seed)
    rigs = [rig_at(u) for u in SPEEDS]
    records = []
    for i, rig in enumerate(rigs):
        coefficients = dict(TABLE1) if (i == 0 or change is None) else dict(TABLE1, **change)
        initial = random_release(rng)
        m = synth.simulate(coefficients, rig=rig, initial=initial, duration=3.0)
        n = len(m.t)
        records.append(
            fitting.record_from_arrays(
                m.t,
                m.alpha + rng.normal(0.0, noise, n),
                m.beta + rng.normal(0.0, noise, n),
                name=f"u{rig.speed:.0f}",
            )
        )
    return records, rigs


def two_speeds(seeds):
    names = fitting.COEFFICIENT_NAMES
    combined, sig, ratio = [], [], []
    started = time.perf_counter()
    for s in range(seeds):
        records, rigs = campaign(7000 + s)
        both = fitting.fit(records, rigs)
        alone = [fitting.fit([r], g) for r, g in zip(records, rigs, strict=True)]
        if not both or not all(alone):
            print(f"  seed {7000 + s}: a fit failed", flush=True)
            continue
        combined.append([both.coefficients[c][0] for c in names])
        sig.append([both.coefficients[c][1] for c in names])
        ratio.append(
            [both.coefficients[c][1] / min(a.coefficients[c][1] for a in alone) for c in names]
        )
    combined, sig, ratio = map(np.array, (combined, sig, ratio))
    truth = np.array([TABLE1[c] for c in names])
    within = np.mean(np.abs(combined - truth) < 3 * sig, axis=0)
    scatter = combined.std(axis=0, ddof=1) / sig.mean(axis=0)
    print(f"{len(combined)} campaigns (40 + 60 ft/s), {time.perf_counter() - started:.0f} s")
    print(f"{'coefficient':12s} {'within 3σ':>10s} {'scatter/σ':>10s} {'σ both/best alone':>18s}")
    for i, c in enumerate(names):
        print(f"{c:12s} {within[i]:10.0%} {scatter[i]:10.2f} {np.median(ratio[:, i]):18.2f}")
    worst = 0.0
    for label, release in (("28 deg in both axes", np.radians([28.0, 0.0, 28.0, 0.0])),
                           ("seed 7000's random releases", None)):  # fmt: skip
        if release is None:
            records, rigs = campaign(7000, noise=0.0)
        else:
            rigs = [rig_at(u) for u in SPEEDS]
            records = []
            for rig in rigs:
                m = synth.simulate(TABLE1, rig=rig, initial=release, duration=3.0)
                records.append(fitting.record_from_arrays(m.t, m.alpha, m.beta,
                                                          name=f"u{rig.speed:.0f}"))  # fmt: skip
        exact = fitting.fit(records, rigs)
        errors = {c: abs(exact.coefficients[c][0] / TABLE1[c] - 1) for c in names}
        c = max(errors, key=errors.get)
        print(f"noise-free combined fit, {label}: largest relative error {errors[c]:.1e} ({c}); "
              "target 1e-6")  # fmt: skip
        worst = errors[c] if release is not None else worst
    return bool(np.all(within >= 0.9) and np.all(np.median(ratio, axis=0) < 1) and worst < 1e-6)


def trend(seeds, candidates):
    pool = list(fitting.TRENDS) if candidates == "trends" else None
    false, hits, times = [], 0, []
    for s in range(seeds):
        records, rigs = campaign(8000 + s)
        started = time.perf_counter()
        d = fitting.diagnose(records, rigs, candidates=pool)
        times.append(time.perf_counter() - started)
        named = [e for e in d.effects if e in fitting.TRENDS]
        if named:
            false.append((8000 + s, d.effects))
        changed, rigs = campaign(8000 + s, {"Cmq0": 1.1 * TABLE1["Cmq0"]})
        found = fitting.diagnose(changed, rigs, candidates=pool)
        hits += "cmq_varies_with_q" in found.effects
        times.append(time.perf_counter() - started - times[-1])
        reading = found.readings.get("cmq_varies_with_q.b", {})
        above = reading.get("times_threshold") or 0
        print(f"  seed {8000 + s}: unchanged {d.effects or '-'}; Cmq0 +10 % "
              f"{found.effects or '-'} ({above:.0f}x threshold)", flush=True)  # fmt: skip
    rate = len(false) / seeds
    print(f"candidates {candidates}: a trend named in {len(false)} of {seeds} unchanged campaigns "
          f"({rate:.1%}; target <= 5 %); cmq_varies_with_q named in {hits} of {seeds} campaigns "
          f"whose Cmq0 changes 10 % ({hits / seeds:.0%}); median diagnosis "
          f"{np.median(times):.1f} s")  # fmt: skip
    return rate <= 0.05 and hits == seeds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    a = sub.add_parser("two-speeds")
    a.add_argument("--seeds", type=int, default=40)
    b = sub.add_parser("trend")
    b.add_argument("--seeds", type=int, default=40)
    b.add_argument("--candidates", choices=("trends", "all"), default="trends")
    args = parser.parse_args()
    ok = two_speeds(args.seeds) if args.what == "two-speeds" else trend(args.seeds, args.candidates)
    print(f"targets: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
