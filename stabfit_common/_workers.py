"""Worker processes that a Ctrl-C neither cuts short at their start nor reaches.

Ctrl-C at a terminal sends SIGINT to the whole process group: the parent and every worker
it spawned. A worker must leave the decision to its parent (which stops the workers it
started), yet a spawned child spends its first second importing before any initializer of
its pool runs, and a SIGINT then prints a ``KeyboardInterrupt`` traceback. And a signal
handled in the parent inside ``Process.start``, between the child's launch and the writing
of its start-up data, leaves a child that dies on "EOFError: Ran out of input".

:func:`starting_workers` covers the block that starts workers: SIGINT is blocked in the
starting thread, so the children are born with it blocked (a signal mask survives
``exec``) until their initializer calls :func:`ignore_interrupts`; and an interruption
handler that asks :func:`holding` (the command line's) remembers a signal meanwhile instead
of raising it, and has it raised after the block by the hook it set with
:func:`after_start`. Without such a handler (a library call) a signal only waits for the
block's end when no other thread of the process can take it.
"""

import contextlib
import signal
import threading
import time
from multiprocessing import resource_tracker

_STATE = {"depth": 0, "after": None}
_MASKS = hasattr(signal, "pthread_sigmask")


def holding():
    """Whether a block of :func:`starting_workers` is running (signals wait for its end)."""
    return _STATE["depth"] > 0


def after_start(hook):
    """Call ``hook()`` at the end of every outermost :func:`starting_workers` block.

    The command line's interruption handling sets it (to raise a signal remembered during
    the block) and puts the previous one back with the returned value.
    """
    previous, _STATE["after"] = _STATE["after"], hook
    return previous


@contextlib.contextmanager
def starting_workers():
    """The block that starts worker processes: no signal cuts it short or reaches them early."""
    # (signal masks are POSIX: elsewhere only the handler's holding applies)
    main = threading.current_thread() is threading.main_thread() and _MASKS
    if main:
        # launching multiprocessing's resource tracker unblocks SIGINT and SIGTERM on its
        # way out (it blocks them only for the tracker's own start): launched first
        resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT,)) if main else None
    _STATE["depth"] += 1
    try:
        yield
    finally:
        _STATE["depth"] -= 1
        if old is not None:
            # a SIGINT that waited is delivered here, to a handler still told to hold it
            _STATE["depth"] += 1
            try:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
                _checkpoint()
            finally:
                _STATE["depth"] -= 1
    if _STATE["depth"] == 0 and _STATE["after"] is not None:
        _STATE["after"]()


def _checkpoint():
    """A Python call: the interpreter runs pending signal handlers on entering it."""


def ignore_interrupts():
    """In a worker's initializer: ignore SIGINT from now on and let it through the mask.

    A worker born in :func:`starting_workers` has SIGINT blocked; one that arrived meanwhile
    is discarded here, as are later ones (the parent decides what stops, with SIGTERM).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if _MASKS:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, (signal.SIGINT,))


def stop_pool(pool, grace):
    """Drop a process pool's queued work and end its workers: SIGTERM, then SIGKILL.

    Each worker gets ``grace`` seconds after SIGTERM to exit. Returns whether any had to be
    killed (it could not clean up after itself).
    """
    processes = list((pool._processes or {}).values())
    # taken before the shutdown, which forgets it when it does not wait
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(OSError, ValueError):
            p.terminate()
    deadline = time.monotonic() + grace
    killed = False
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
                killed = True
    # The executor's manager thread closes its wake-up pipe on the way out, and it holds the
    # last references to the pool's queues, whose semaphores it then releases. Left
    # running, it races the interpreter's exit: its exit hook writes to that pipe ("Bad file
    # descriptor" on stderr), and an exit cutting a release short leaves multiprocessing's
    # resource tracker warning of a "leaked semaphore". Wait for it to finish first.
    if manager is not None:
        manager.join(grace)
    return killed
