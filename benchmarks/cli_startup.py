"""Start-up of the command line: `stabfit --help`, every `stabfit CMD --help`, `--version`.

Wall time of whole processes, median of --repeat runs each, against `python -c pass` measured
in the same run (the interpreter's own start-up is the floor). The target (issue 11) is
`stabfit --help` <= 0.3 s; the help texts import no numerical package (checked here too).

    .venv/bin/python benchmarks/cli_startup.py [--repeat 10]
"""

import argparse
import statistics
import subprocess
import sys
import time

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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    args = parser.parse_args(argv)
    floor = wall([sys.executable, "-c", "pass"], args.repeat)
    print(f"python -c pass: {floor:.3f} s (median of {args.repeat})")
    for command in COMMANDS:
        t = wall([sys.executable, "-m", "stabfit", *command], args.repeat)
        print(f"stabfit {' '.join(command):<24} {t:.3f} s  ({t - floor:+.3f} s over python)")
    print(f"numerical packages imported by the parser: {heavy_imports() or 'none'}")


if __name__ == "__main__":
    main()
