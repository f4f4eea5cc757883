"""Campaign throughput: runs per minute through ``stabfit batch`` with 1 and 2 local worker
processes and through a Dask scheduler with two worker processes on loopback.

    .venv/bin/python benchmarks/batch_scale.py [--runs 6] [--frames 750] [--footage DIR]

Renders one Table-1 release with the default film defects (640x480 8-bit PNG, synth) and
links it into a campaign of --runs runs (hard links: the runs hash, track, fit, diagnose and
report the same frames, so every configuration does identical work). Each configuration
runs the whole campaign into a fresh OUTDIR (track + fit + diagnose + report per run, as
``stabfit batch``); the Dask cluster is started before its clock starts. Last, a rerun of
the finished campaign, which skips every run (content hashes only).
"""

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path


def render_footage(out, n_frames):
    from synth import scenario
    from synth._defects import defects_preset
    from synth._output import render

    defects = defects_preset("default").replace(dropped=0.0, duplicated=0.0)
    render(scenario("seed-table1-sim", duration=n_frames / 250.0), out, defects=defects, seed=1)


def make_campaign(root, footage, runs):
    campaign = root / "campaign"
    campaign.mkdir()
    for i in range(runs):
        shutil.copytree(footage / "frames", campaign / f"run_{i:02d}" / "frames",
                        copy_function=os.link)  # fmt: skip
    return campaign


def timed(label, campaign, rig, out, **kwargs):
    from stabfit._pipeline import run_campaign

    started = time.perf_counter()
    outcome = run_campaign(campaign, rig, out, **kwargs)
    seconds = time.perf_counter() - started
    counts = outcome.counts()
    assert counts["ok"] + counts["flagged"] == len(outcome.rows), counts
    skipped = sum(1 for r in outcome.rows if r.get("skipped"))
    n = len(outcome.rows)
    print(f"{label:<34}{n:>5}{seconds:>10.1f}{60 * n / seconds:>12.1f}{skipped:>9}", flush=True)
    return seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--frames", type=int, default=750)
    parser.add_argument("--footage", type=Path, help="reuse this synth output folder")
    args = parser.parse_args()

    from distributed import LocalCluster

    with tempfile.TemporaryDirectory(prefix="stabfit-batch-") as tmp:
        root = Path(tmp)
        footage = args.footage
        if footage is None:
            footage = root / "footage"
            t0 = time.perf_counter()
            render_footage(footage, args.frames)
            print(f"rendered {args.frames} frames in {time.perf_counter() - t0:.1f} s")
        rig = footage / "rig.toml"
        campaign = make_campaign(root, footage, args.runs)
        print(f"campaign: {args.runs} runs of {args.frames} frames (640x480 PNG), {os.cpu_count()} "
              f"cores, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
        print(f"{'configuration':<34}{'runs':>5}{'seconds':>10}{'runs/min':>12}{'skipped':>9}")
        timed("local, 1 worker (in-process)", campaign, rig, root / "out1", workers=1)
        timed("local, 2 worker processes", campaign, rig, root / "out2", workers=2)
        t0 = time.perf_counter()
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster:  # fmt: skip
            start = time.perf_counter() - t0
            timed("Dask loopback, 2 worker processes", campaign, rig, root / "out3",
                  scheduler=cluster.scheduler_address)  # fmt: skip
        print(f"(Dask cluster start-up, not counted: {start:.1f} s)")
        timed("rerun, unchanged (1 worker)", campaign, rig, root / "out1", workers=1)


if __name__ == "__main__":
    main()
