"""`stabfit demo` from a fresh clone with a cold numba cache: stage times, wall and CPU.

    .venv/bin/python benchmarks/demo_clone.py [--rev REV] [--against REV] [--pip]

Clones this repository at REV (default HEAD) into a temporary folder, so no kernel has a
cache, and runs ``python -m stabfit demo OUT`` there: first cold, then again warm. Without
``--pip`` the clone runs on this interpreter with ``PYTHONPATH`` on the clone (the demo part
of the README's command, after pip); ``--pip`` makes the clone its own venv and installs it
as the README says (slower, and the install is timed too). ``--against`` runs the same cold
demo for a second revision in the same run, alternating, for a side by side. CPU is the
user + system time of the demo's whole process tree (its warming processes included).
Target: the cold demo <= 15 s wall.
"""

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 15.0  # [s] wall, the cold demo after pip
ROOT = Path(__file__).resolve().parent.parent
STAGES = {
    "render": re.compile(r"^synth: \d+ frames written in ([\d.]+) s", re.M),
    "track": re.compile(r"^track: .* in ([\d.]+) s$", re.M),
    "diagnose": re.compile(r"^diagnose: .*\(([\d.]+) s\)$", re.M),
    "report": re.compile(r"^report: .* in ([\d.]+) s$", re.M),
}


def _children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def clone(rev, where, pip):
    """A fresh clone of this repository at ``rev``; returns (folder, python, install [s])."""
    folder = Path(where) / f"clone-{rev.replace('/', '_')}"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(folder)], check=True)
    subprocess.run(["git", "-C", str(folder), "checkout", "-q", rev], check=True)
    if not pip:
        return folder, sys.executable, None
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "venv", str(folder / ".venv")], check=True)
    python = str(folder / ".venv" / "bin" / "python")
    subprocess.run([python, "-m", "pip", "install", "-q", "-e", str(folder)], check=True)
    return folder, python, time.perf_counter() - t0


def demo(folder, python, out):
    """Run the demo once; returns a dict of wall, CPU, stage times and whether it named."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = str(folder)
    cpu0, t0 = _children_cpu(), time.perf_counter()
    done = subprocess.run(
        [python, "-m", "stabfit", "demo", str(out)],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
    )
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    text = done.stdout
    stages = {k: float(m.group(1)) if (m := p.search(text)) else None for k, p in STAGES.items()}
    return {
        "wall": wall,
        "cpu": cpu,
        "status": done.returncode,
        "named": "the diagnosis named the hidden effect" in text,
        "announced": "compiling numerical kernels once" in done.stderr,
        "stages": stages,
    }


def _row(label, r):
    s = r["stages"]
    cells = " | ".join("-" if s[k] is None else f"{s[k]:.1f}" for k in STAGES)
    return (
        f"| {label} | {r['wall']:.1f} | {r['cpu']:.1f} | {cells} | "
        f"{'yes' if r['announced'] else 'no'} | {'yes' if r['named'] else 'NO'} |"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", default="HEAD", help="revision to clone (default HEAD)")
    parser.add_argument("--against", help="a second revision, run cold in the same run")
    parser.add_argument("--pip", action="store_true", help="own venv and pip install, timed")
    args = parser.parse_args()
    with open("/proc/loadavg") as f:
        print(f"load average at the start: {f.read().split()[0]}")
    with tempfile.TemporaryDirectory(prefix="stabfit-demo-bench-") as where:
        revs = [args.rev] + ([args.against] if args.against else [])
        clones = {rev: clone(rev, where, args.pip) for rev in revs}
        rows = []
        for rev in revs:  # the cold runs first, one after the other
            folder, python, install = clones[rev]
            if install is not None:
                print(f"{rev}: venv + pip install -e . took {install:.1f} s")
            rows.append((f"{rev} cold", demo(folder, python, Path(where) / f"out-{len(rows)}")))
        folder, python, _ = clones[args.rev]
        rows.append((f"{args.rev} warm", demo(folder, python, Path(where) / "out-warm")))
    with open("/proc/loadavg") as f:
        print(f"load average at the end: {f.read().split()[0]}")
    print("| run | wall [s] | CPU [s] | render | track | diagnose | report | announced | named |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, r in rows:
        print(_row(label, r))
    cold = rows[0][1]
    ok = cold["status"] == 0 and cold["named"] and cold["wall"] <= TARGET
    print(
        f"cold demo {cold['wall']:.1f} s wall, {cold['cpu']:.1f} s CPU (target <= {TARGET:g} s "
        f"wall, the hidden effect named): {'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
