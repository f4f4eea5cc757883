"""Long records: load time, peak memory and fit time from 20 000 to 2 000 000 samples.

A 3 s Table-1 release (alpha = beta = 20 deg at rest, seed rig, 0.01 deg white noise) sampled
so that it holds N samples, written as angles.csv; then, each in a fresh process (so the
peak resident memory is that step's): `fitting.load_record` alone, and `stabfit fit` on
the file (with a time limit). Issue 14 asks for memory proportional to the record (not
1 KB per sample) and fit time proportional to its length; this measures where it stands.

    .venv/bin/python benchmarks/record_scale.py [--samples 20000 200000 2000000]
                                                 [--fit-limit 120] [--load-only]
"""

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fitting  # noqa: E402
from conftest import PHYSICS_RIG_TOML, TABLE1, reference_motion  # noqa: E402

# Peak memory is the child's own VmHWM (/proc/self/status, Linux): ru_maxrss is not, since
# Linux carries it across fork and exec, so it would start at this process's size.
HWM = """
def hwm_mb():
    with open("/proc/self/status") as f:
        return next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM")) / 1024
"""

LOAD = (
    HWM
    + """
import sys, time
import fitting
base = hwm_mb()
t = time.perf_counter()
r = fitting.load_record(sys.argv[1])
print(time.perf_counter() - t, hwm_mb(), base, len(r))
"""
)

# The reference, side by side: the same file read the way the loader did before it streamed
# (the whole text, the csv module's rows, a Python float per cell), in the same kind of
# process.
CSV_MODULE = (
    HWM
    + """
import csv, io, sys, time
import numpy as np
import fitting
base = hwm_mb()
t = time.perf_counter()
with open(sys.argv[1], encoding="utf-8") as f:
    text = f.read()
lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
rows = list(csv.reader(io.StringIO("\\n".join(lines))))
columns = [np.array([float(row[k]) for row in rows[1:]]) for k in range(len(rows[0]))]
print(time.perf_counter() - t, hwm_mb(), base, len(columns[0]))
"""
)


def write_record(path, n):
    t = np.linspace(0.0, 3.0, n)
    x = reference_motion(TABLE1, t, np.radians([20.0, 0.0, 20.0, 0.0]))
    rng = np.random.default_rng(n)
    noise = np.radians(0.01)
    record = fitting.record_from_arrays(
        t, x[:, 0] + rng.normal(0, noise, n), x[:, 2] + rng.normal(0, noise, n)
    )
    path.write_text(fitting.record_csv(record), encoding="utf-8")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, nargs="+", default=[20_000, 200_000, 2_000_000])
    parser.add_argument("--fit-limit", type=float, default=120.0, help="seconds per fit")
    parser.add_argument("--load-only", action="store_true", help="measure the loading alone")
    args = parser.parse_args(argv)
    # load peak: the loading process's own peak RSS (VmHWM); record B/sample: that peak less
    # its peak before the load (Python, numpy, scipy, numba imported), per sample; then the
    # same two for the csv-module reference
    print(f"{'samples':>10}{'file MB':>9}{'load s':>8}{'load peak MB':>13}{'import MB':>10}"
          f"{'record B/sample':>16}{'csv-module s':>13}{'B/sample':>9}"
          f"{'fit s':>9}  fit")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        rig = Path(tmp) / "rig.toml"
        rig.write_text(PHYSICS_RIG_TOML, encoding="utf-8")
        for n in args.samples:
            path = Path(tmp) / f"angles_{n}.csv"
            write_record(path, n)
            out = subprocess.run(
                [sys.executable, "-c", LOAD, str(path)], capture_output=True, text=True
            )
            seconds, peak, base, _ = map(float, out.stdout.split())
            per_sample = (peak - base) * 2**20 / n
            ref = subprocess.run(
                [sys.executable, "-c", CSV_MODULE, str(path)], capture_output=True, text=True
            ).stdout.split()
            ref_s, ref_per_sample = float(ref[0]), (float(ref[1]) - float(ref[2])) * 2**20 / n
            row = (
                f"{n:>10}{path.stat().st_size / 1e6:>9.1f}{float(seconds):>8.2f}{peak:>13.0f}"
                f"{base:>10.0f}{per_sample:>16.0f}{ref_s:>13.2f}{ref_per_sample:>9.0f}"
            )
            if args.load_only:
                print(row, flush=True)
                continue
            started = time.perf_counter()
            fit = Path(tmp) / f"fit_{n}.json"
            try:
                done = subprocess.run(
                    [sys.executable, "-m", "stabfit", "fit", str(path), "--rig", str(rig),
                     "--out", str(fit)], capture_output=True, text=True, timeout=args.fit_limit,
                )  # fmt: skip
                fit_s = f"{time.perf_counter() - started:.1f}"
                what = "converged" if done.returncode == 0 else done.stderr.strip()[-80:]
            except subprocess.TimeoutExpired:
                fit_s, what = f">{args.fit_limit:g}", "not finished"
            print(f"{row}{fit_s:>9}  {what}", flush=True)


if __name__ == "__main__":
    main()
