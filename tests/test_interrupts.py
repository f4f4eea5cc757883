"""Ctrl-C, kill and a second writer against real `stabfit` processes.

Each test starts the command line as a child process on short synth films (0.8 s) and
signals it at random points (seeded): an interruption is never a committed failure, leaves
no temporary folder and no worker process, a batch keeps summary.csv of what finished, and
of two writers of one --out exactly one wins.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_pipeline import render_run

pytestmark = pytest.mark.slow

TRIES = 20


@pytest.fixture(scope="module")
def films(tmp_path_factory):
    root = tmp_path_factory.mktemp("interrupt_films")
    camp = root / "campaign"
    camp.mkdir()
    for k, seed in enumerate((3, 4)):
        render_run(camp / f"film_{k}", 0.8, seed)
    return camp, camp / "film_0" / "rig.toml"


def _start(*args, group=False):
    """The command line as a child; ``group``: in a process group of its own, as a
    terminal's foreground job (so that a Ctrl-C can be sent to it and its workers only)."""
    return subprocess.Popen(
        [sys.executable, "-m", "stabfit", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=group,
    )


def _finish(proc, timeout=300):
    # a guard against a hang, not a speed check: a 2-worker batch of these films takes ~10 s
    # alone and took over 120 s on 2 cores shared with three other test suites
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _children(pid):
    """Pids of the live processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def _alive(pids):
    alive = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    return alive


def _wait_gone(pids, seconds):
    deadline = time.monotonic() + seconds
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return _alive(pids)


def _temporaries(folder):
    return [p.name for p in Path(folder).iterdir() if p.name.startswith(".")]


def _status(run_folder):
    return json.loads((Path(run_folder) / "manifest.json").read_text())["row"]["status"]


def _interrupted(proc, begun, span, outcomes):
    """Finish a command signalled mid-run: its code and stderr, and the span to aim at next."""
    code, _, err = _finish(proc)
    outcomes.append(code)
    if code == 0:  # the machine got faster (a shared one): aim the next signals inside
        span = min(span, time.monotonic() - begun)
    assert "Traceback" not in err, err
    assert code in (0, 130), (code, err)
    return code, err, span


def test_sigint_at_random_points_of_run(films, tmp_path):
    camp, rig = films
    film = camp / "film_0"
    started = time.monotonic()
    code, _, err = _finish(_start("run", film, "--rig", rig, "--out", tmp_path / "whole"))
    span = time.monotonic() - started
    assert code == 0 and _status(tmp_path / "whole") == "ok", err
    complete = (tmp_path / "whole" / "manifest.json").read_bytes()
    rng = np.random.default_rng(14)
    outcomes = []
    for k in range(TRIES):
        out = tmp_path / f"out_{k}"
        force = k % 2 == 1  # every other try replaces a complete run with --force
        if force:
            shutil.copytree(tmp_path / "whole", out, symlinks=True)
        proc = _start("run", film, "--rig", rig, "--out", out, *(["--force"] if force else []))
        begun = time.monotonic()
        time.sleep(rng.uniform(0.3, span))
        proc.send_signal(signal.SIGINT)
        code, err, span = _interrupted(proc, begun, span, outcomes)
        if code == 130:
            assert err.strip().splitlines()[-1].startswith("stabfit run: interrupted"), err
        if code == 0 or force:
            # never a failure committed; an interrupted --force keeps the old complete run
            assert _status(out) == "ok"
            if code == 130:
                assert (out / "manifest.json").read_bytes() == complete
        else:
            assert not out.exists()
        assert _temporaries(tmp_path) == [], (k, _temporaries(tmp_path))
    assert outcomes.count(130) >= TRIES // 2, outcomes  # the signals landed mid-run


def test_sigint_at_random_points_of_a_two_worker_batch(films, tmp_path):
    camp, rig = films
    started = time.monotonic()
    args = ("batch", camp, "--rig", rig, "--workers", "2", "--out")
    code, _, err = _finish(_start(*args, tmp_path / "whole"))
    span = time.monotonic() - started
    assert code == 0, err
    rng = np.random.default_rng(1414)
    outcomes = []
    for k in range(TRIES):
        out = tmp_path / f"out_{k}"
        proc = _start(*args, out)
        begun = time.monotonic()
        time.sleep(rng.uniform(0.3, span))
        workers = _children(proc.pid)
        proc.send_signal(signal.SIGINT)
        workers += _children(proc.pid)
        code, err, span = _interrupted(proc, begun, span, outcomes)
        assert _wait_gone(workers, 5.0) == [], "worker processes left behind"
        if out.exists():
            rows = (out / "summary.csv").read_text().splitlines()[1:]
            statuses = {line.split(",")[2] for line in rows}
            assert statuses <= {"ok"}, rows  # finished runs only: no interruption recorded
            assert _temporaries(out) == [], _temporaries(out)
            if code == 0:
                assert len(rows) == 2
    assert outcomes.count(130) >= TRIES // 2, outcomes
    # the next batch into an interrupted folder finishes the rest and leaves no temporaries
    out = tmp_path / f"out_{outcomes.index(130)}"
    code, _, err = _finish(_start(*args, out))
    assert code == 0, err
    assert _temporaries(out) == []


def test_ctrl_c_at_random_points_of_a_two_worker_track(films, tmp_path):
    """Ctrl-C reaches the whole process group: parent and workers (importing, or tracking).
    The workers leave the decision to the parent, which stops them: one line, no traceback,
    no angles.csv, no worker left."""
    camp, rig = films
    film = camp / "film_0" / "frames"
    args = ("track", film, "--rig", rig, "--workers", "2", "--quiet", "--out")
    started = time.monotonic()
    code, _, err = _finish(_start(*args, tmp_path / "whole.csv"))
    span = time.monotonic() - started
    assert code == 0, err
    rng = np.random.default_rng(2718)
    outcomes = []
    for k in range(TRIES // 2):
        out = tmp_path / f"angles_{k}.csv"
        proc = _start(*args, out, group=True)
        begun = time.monotonic()
        time.sleep(rng.uniform(0.3, span))
        workers = _children(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)
        workers += _children(proc.pid)
        code, err, span = _interrupted(proc, begun, span, outcomes)
        assert _wait_gone(workers, 5.0) == [], "worker processes left behind"
        if code == 130:
            assert err.strip().splitlines() == [
                "stabfit track: interrupted (SIGINT); nothing was written"
            ], err
            assert not out.exists()
        assert _temporaries(tmp_path) == [], (k, _temporaries(tmp_path))
    assert outcomes.count(130) >= TRIES // 4, outcomes


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_workers_exit_when_the_batch_is_killed(films, tmp_path, how):
    """SIGKILL: the workers notice their parent is gone; SIGTERM: the batch stops them."""
    camp, rig = films
    proc = _start("batch", camp, "--rig", rig, "--workers", "2", "--out", tmp_path / "out")
    deadline = time.monotonic() + 60
    workers = []
    while time.monotonic() < deadline:
        workers = [
            pid
            for pid in _children(proc.pid)
            if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
        ]
        if len(workers) == 2:
            break
        time.sleep(0.1)
    assert len(workers) == 2, "the batch never started its two workers"
    time.sleep(1.0)  # inside their runs
    proc.send_signal(how)
    code, _, err = _finish(proc)
    assert _wait_gone(workers, 10.0) == []
    if how == signal.SIGTERM:  # honoured like Ctrl-C: one line, what finished summarised
        assert code == 128 + signal.SIGTERM and "Traceback" not in err, (code, err)
        assert (tmp_path / "out" / "summary.csv").exists()
        assert _temporaries(tmp_path / "out") == [], _temporaries(tmp_path / "out")


def test_two_writers_of_one_out(films, tmp_path):
    camp, rig = films
    out = tmp_path / "out"
    procs = [_start("run", camp / f"film_{k}", "--rig", rig, "--out", out) for k in (0, 1)]
    results = [_finish(p) for p in procs]
    codes = sorted(code for code, _, _ in results)
    assert codes == [0, 2], results
    winner = next(k for k, (code, _, _) in enumerate(results) if code == 0)
    loser_err = results[1 - winner][2]
    assert loser_err.count("\n") == 1, loser_err
    assert "being written by pid" in loser_err or "holds results of other inputs" in loser_err
    source = json.loads((out / "manifest.json").read_text())["source"]
    assert source.endswith(f"film_{winner}")
    assert _temporaries(tmp_path) == []


def _ignore_sigterm():
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a worker deaf to SIGTERM: inside a kernel


def _hold(started):
    Path(started).touch()
    time.sleep(60.0)


def test_stopping_a_pool_waits_for_its_manager_thread(tmp_path, monkeypatch):
    """The pool's manager thread holds the last references to its queues and releases their
    semaphores as it ends: ``stop_pool`` returns only after it. (It once looked for the
    thread after ``shutdown(wait=False)``, which forgets it, and never waited: an exit right
    after a Ctrl-C could cut a release short, and multiprocessing's resource tracker then
    printed "leaked semaphore objects" under the one-line message.)"""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures import process as futures_process

    from stabfit_common import stop_pool

    slow_end = futures_process._ExecutorManagerThread.join_executor_internals

    def join_slowly(self):  # the thread's last step, made slow as on a loaded machine
        time.sleep(1.0)
        slow_end(self)

    monkeypatch.setattr(
        futures_process._ExecutorManagerThread, "join_executor_internals", join_slowly
    )
    pool = ProcessPoolExecutor(1, multiprocessing.get_context("spawn"))
    pool.submit(_hold, tmp_path / "started")
    deadline = time.monotonic() + 120  # a guard against a hang: the worker must start
    while not (tmp_path / "started").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    manager = pool._executor_manager_thread
    stop_pool(pool, 5.0)
    assert not manager.is_alive()


def test_a_worker_killed_after_the_grace_leaves_no_temporaries(tmp_path, monkeypatch):
    # A worker inside a compiled kernel (or a numba compile) cannot run its SIGTERM handler;
    # once the grace is over it is killed before it can remove its temporary folder and
    # lock file: the batch removes them for it.
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import stabfit._executors as executors
    from stabfit_common import lock_path, make_temp_folder

    monkeypatch.setattr(executors, "STOP_GRACE", 0.5)
    out, other = tmp_path / "film_1", tmp_path / "film_10"
    pool = ProcessPoolExecutor(1, multiprocessing.get_context("spawn"), _ignore_sigterm)
    pool.submit(_hold, tmp_path / "started")
    deadline = time.monotonic() + 120  # a guard against a hang: the worker must start
    while not (tmp_path / "started").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = list(pool._processes)
    # what the killed run left (its lock released by the kernel), and another output's
    make_temp_folder(out.absolute())
    lock_path(out).write_text("pid 1\n")
    make_temp_folder(other.absolute())
    started = time.monotonic()
    executors._stop_pool(pool, [out])
    assert time.monotonic() - started < 30  # a guard against a hang, not a speed check
    assert _alive(workers) == []
    assert (tmp_path / "started").exists()
    assert [n for n in _temporaries(tmp_path) if ".film_1." in n] == []
    assert len([n for n in _temporaries(tmp_path) if ".film_10." in n]) == 1  # not its own
