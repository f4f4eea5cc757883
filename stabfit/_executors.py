"""Where a campaign's runs execute: in this process, on local processes, or on Dask.

Each executor calls ``on_result(task, row)`` as a run finishes; a worker that dies takes
only its own runs (they become failed rows), and an interruption stops every worker.
"""

import contextlib
import os
import signal

from stabfit._interrupt import commit, in_task, requested, stop, worker_init
from stabfit._run_folder import failed_row, one_line
from stabfit._run_one import run_one
from stabfit_common import OutputExists, clean_stale, output_lock, starting_workers, stop_pool


def _task(args):
    source, rig, out, force, name, frame_rate = args
    with in_task():
        return run_one(source, rig, out, force=force, name=name, frame_rate=frame_rate)


def _worker_start(parent, processes):
    """Initializer of a local worker process.

    Its signals (``worker_init``), and the cores it shares with its ``processes`` siblings
    (``tracking.share_cores``).
    """
    from tracking import share_cores

    worker_init(parent)
    share_cores(processes)


def run_local(tasks, workers, on_result):
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            on_result(task, _task(task))
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    processes = min(workers, len(tasks))
    # the pool starts processes (its queues' resource tracker, then a worker per submitted
    # run): none is left half started by a signal
    with starting_workers():
        pool = ProcessPoolExecutor(
            max_workers=processes,
            mp_context=ctx,
            initializer=_worker_start,
            initargs=(os.getpid(), processes),
        )
    try:
        with starting_workers():
            futures = {pool.submit(_task, task): task for task in tasks}
        for future in as_completed(futures):
            task = futures[future]
            try:
                row = future.result()
            except KeyboardInterrupt:  # a worker told to stop: so are we
                raise stop(requested() or signal.SIGTERM) from None
            except Exception as exc:  # a worker process that died takes only its runs
                row = failed_row(
                    task[4], task[0], f"worker process failed: {one_line(exc)}", task[2]
                )
            on_result(task, row)
    except BaseException:
        _stop_pool(pool, [task[2] for task in tasks])
        raise
    pool.shutdown()


#: Seconds a worker gets to clean up its run after SIGTERM before it is killed.
STOP_GRACE = 5.0


def _stop_pool(pool, outs=()):
    """Drop queued runs and end the worker processes (SIGTERM, then SIGKILL).

    A worker still inside a compiled kernel (or a numba compile) when the grace runs out
    is killed before it can remove its run's temporary folder and lock file; those of the
    run folders ``outs`` are then removed here, where no live writer holds their lock.
    """
    with commit():  # a second Ctrl-C must not leave workers behind
        killed = stop_pool(pool, STOP_GRACE)
        if killed:
            for out in outs:
                with contextlib.suppress(OutputExists, OSError), output_lock(out):
                    clean_stale(out)


#: How long to try reaching a Dask scheduler.
SCHEDULER_TIMEOUT = "15s"


def connect_scheduler(scheduler):
    """A Dask client of the scheduler at ``scheduler``; one clear line when unreachable."""
    from tracking import InputError

    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        msg = "--scheduler needs dask[distributed]: pip install 'dask[distributed]'"
        raise InputError(msg) from None
    try:
        return Client(scheduler, timeout=SCHEDULER_TIMEOUT)
    except (OSError, ValueError, TypeError) as exc:
        raise InputError(
            f"--scheduler {scheduler}: cannot connect ({one_line(exc)}); check the address"
        ) from None


def run_dask(tasks, client, on_result):
    from distributed import as_completed

    futures = client.map(_task, tasks, pure=False)
    index = {f.key: task for f, task in zip(futures, tasks, strict=True)}
    try:
        for future in as_completed(futures):
            task = index[future.key]
            try:
                row = future.result()
            except Exception as exc:  # a lost worker takes only its runs
                row = failed_row(task[4], task[0], f"Dask task failed: {one_line(exc)}", task[2])
            on_result(task, row)
    except BaseException:
        with commit(), contextlib.suppress(Exception):
            client.cancel(futures)  # queued runs do not start after we stopped
        raise
