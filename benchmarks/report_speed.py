"""Report speed: writing the diagnosis report of one 750-sample record, in-process.

    .venv/bin/python benchmarks/report_speed.py [--repeats 5] [--against DIR]

The record: Table-1 coefficients, a random 20-35 deg release, 0.03 deg noise, 3 s at 250
frames/s, with dry friction in pitch (a judged diagnosis: every figure of the report, with
the baseline and the extended model). Each repeat writes ``report.html`` and its PNG figures
into a fresh folder; the figures are timed apart from the whole (wall and CPU time, medians
of the repeats after one report that imports and warms matplotlib). ``stabfit run`` writes
one such report per film.

``--against DIR`` also times another version side by side in the same run: DIR holds its
``fitting`` and ``stabfit_common`` packages (e.g. ``git archive main fitting stabfit_common |
tar -x -C DIR``). Each version runs in its own process with DIR (or this checkout) first on
``PYTHONPATH``, alternating, twice; the table gives each version's median CPU time.
"""

import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from _versions import alternated, repeats_and_against  # noqa: E402


def measure(repeats):
    """Wall and CPU time [s] of every repeat, for the whole report and its figures alone."""
    import fitting
    from conftest import hidden_record
    from fitting import _html, _report

    diagnosis = fitting.diagnose(hidden_record({"coulomb_friction_pitch": 0.2}, 42),
                                 fitting.default_rig())  # fmt: skip
    figures = {"cpu": 0.0, "wall": 0.0}
    png = _html.png

    def timed_png(fig):
        started, started_cpu = time.perf_counter(), time.process_time()
        try:
            return png(fig)
        finally:
            figures["wall"] += time.perf_counter() - started
            figures["cpu"] += time.process_time() - started_cpu

    _report.png = timed_png
    out = {"wall": [], "cpu": [], "figures_wall": [], "figures_cpu": [], "files": 0}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats + 1):
            folder = Path(tmp) / str(k)
            folder.mkdir()
            figures.update(cpu=0.0, wall=0.0)
            started, started_cpu = time.perf_counter(), time.process_time()
            fitting.write_report(diagnosis, folder)
            if k == 0:
                continue  # the warm-up: matplotlib's imports and font cache
            out["wall"].append(time.perf_counter() - started)
            out["cpu"].append(time.process_time() - started_cpu)
            out["figures_wall"].append(figures["wall"])
            out["figures_cpu"].append(figures["cpu"])
            out["files"] = len(list(folder.glob("*.png")))
    return out


def main():
    args = repeats_and_against(measure)
    if args is None:
        return 0
    r = measure(args.repeats)
    print(f"report of a judged diagnosis ({r['files']} figures), medians of {args.repeats}")
    print(f"{'':12}{'wall [s]':>10}{'CPU [s]':>10}")
    print(f"{'whole':12}{statistics.median(r['wall']):>10.3f}{statistics.median(r['cpu']):>10.3f}")
    print(f"{'figures':12}{statistics.median(r['figures_wall']):>10.3f}"
          f"{statistics.median(r['figures_cpu']):>10.3f}")  # fmt: skip
    if args.against:
        runs = alternated(Path(args.against).resolve(), __file__, 2, "--repeats", args.repeats)
        print(f"{'CPU [s]':12}{'this':>10}{'other':>10}{'other/this':>12}")
        for key, label in (("cpu", "whole"), ("figures_cpu", "figures")):
            mine = statistics.median(c for run in runs["this"] for c in run[key])
            theirs = statistics.median(c for run in runs["other"] for c in run[key])
            print(f"{label:12}{mine:>10.3f}{theirs:>10.3f}{theirs / mine:>11.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
