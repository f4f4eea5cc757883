"""Start-up of the command line: `stabfit --help`, every `stabfit CMD --help`, `--version`.

Wall time of whole processes, median of --repeat runs each, against `python -c pass` measured
in the same run (the interpreter's own start-up is the floor). The target (issue 11) is
`stabfit --help` <= 0.3 s; the help texts import no numerical package (checked here too).

    .venv/bin/python benchmarks/cli_startup.py [--repeat 10] [--against TREE]

Then real commands, ``stabfit fit`` and ``stabfit diagnose`` (no report) of the Table-1
record (750 samples, written as angles.csv with the seed rig's rig.toml): their wall time,
and the share of it the imports take (``python -X importtime``, the packages' cumulative
times). ``--against TREE`` times the same commands with another checkout's packages first
on ``PYTHONPATH`` (e.g. ``git archive
REV fitting tracking synth stabfit_common stabfit | tar -x -C TREE``), alternating run by
run with this one.
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = [
    ["--help"],
    ["--version"],
    *[[c, "--help"] for c in ("demo", "synth", "track", "fit", "diagnose", "run", "batch")],
    ["calibrate", "camera", "--help"],
    ["calibrate", "rig", "--help"],
]
HEAVY = ("numpy", "scipy", "cv2", "numba", "matplotlib", "fitting", "tracking", "synth")


def wall(argv, repeat):
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def heavy_imports():
    code = (
        "import sys\nfrom stabfit.cli import build_parser\nbuild_parser()\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return out.stdout.strip()


def _fit_inputs(folder):
    """The Table-1 record as angles.csv and the seed rig as rig.toml, in ``folder``."""
    sys.path.insert(0, str(ROOT / "tests"))
    import numpy as np

    import fitting
    from conftest import TABLE1, noisy_record, reference_motion
    from synth import resolve_rig

    t = np.arange(750) / 250.0
    x = reference_motion(TABLE1, t, np.radians([28.0, 0.0, 28.0, 0.0]))
    record = noisy_record(t, x, np.radians(0.03), seed=2026)
    angles, rig = Path(folder) / "angles.csv", Path(folder) / "rig.toml"
    angles.write_text(fitting.record_csv(record), encoding="utf-8")
    rig.write_text(resolve_rig(None).to_toml(header=("seed rig",)), encoding="utf-8")
    return angles, rig


def _command(name, folder, angles, rig, *flags):
    out = Path(folder) / f"{name}.json"
    return [sys.executable, *flags, "-m", "stabfit", name, str(angles), "--rig", str(rig),
            "--out", str(out), "--force"]  # fmt: skip


def _environment(tree):
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        )
    return env


def _run_once(command, tree, folder):
    # run from the scratch folder: ``python -m`` puts the working directory first on the
    # path, ahead of PYTHONPATH, and from a checkout that would be the checkout's packages
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=_environment(tree), cwd=folder)  # fmt: skip
    return time.perf_counter() - started


def _import_seconds(command, tree, folder):
    """Cumulative import time of the top-level modules a run imports [s]."""
    out = subprocess.run(command, check=True, capture_output=True, text=True,
                         env=_environment(tree), cwd=folder)  # fmt: skip
    total = 0
    for line in out.stderr.splitlines():
        if line.startswith("import time:") and "self [us]" not in line:
            _, cumulative, name = line[len("import time:") :].split("|")
            if not name.startswith("  "):  # a top-level import (one space after the bar)
                total += int(cumulative)
    return total / 1e6


def real_commands(repeat, against):
    with tempfile.TemporaryDirectory() as folder:
        angles, rig = _fit_inputs(folder)
        for command_name in ("fit", "diagnose"):
            _real_command(command_name, folder, angles, rig, repeat, against)


def _real_command(command_name, folder, angles, rig, repeat, against):
    command = _command(command_name, folder, angles, rig)
    trees = {"this checkout": None} | ({"against": Path(against)} if against else {})
    for tree in trees.values():
        _run_once(command, tree, folder)  # numba's cache loaded once, the disk cache warm
    times = {name: [] for name in trees}
    for _ in range(repeat):
        for name, tree in trees.items():
            times[name].append(_run_once(command, tree, folder))
    timed = _command(command_name, folder, angles, rig, "-X", "importtime")
    print(f"\nstabfit {command_name} of the Table-1 record (750 samples), median of {repeat}:")
    for name, tree in trees.items():
        median = statistics.median(times[name])
        imports = _import_seconds(timed, tree, folder)
        print(f"  {name:<14} {median:.3f} s wall, of which imports ~{imports:.2f} s")
    if against:
        ratio = statistics.median(times["against"]) / statistics.median(times["this checkout"])
        print(f"  against / this checkout: {ratio:.2f}x")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--against", metavar="TREE", help="another checkout's packages")
    args = parser.parse_args(argv)
    floor = wall([sys.executable, "-c", "pass"], args.repeat)
    print(f"python -c pass: {floor:.3f} s (median of {args.repeat})")
    for command in COMMANDS:
        t = wall([sys.executable, "-m", "stabfit", *command], args.repeat)
        print(f"stabfit {' '.join(command):<24} {t:.3f} s  ({t - floor:+.3f} s over python)")
    print(f"numerical packages imported by the parser: {heavy_imports() or 'none'}")
    real_commands(args.repeat, args.against)


if __name__ == "__main__":
    main()
