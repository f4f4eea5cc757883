"""Ctrl-C and ``kill``: honoured where they land, never mistaken for a failed run.

The command line runs inside :func:`installed`: SIGINT and SIGTERM then raise :class:`Interrupted`
(a ``KeyboardInterrupt``) and are remembered. A signal that lands inside a numba kernel
surfaces as some other exception (``SystemError: CPUDispatcher(...) returned a result with an
exception set``); :func:`is_interrupt` recognises it from the remembered signal or from the
``KeyboardInterrupt`` in its chain, so the pipeline re-raises it instead of recording the run
as failed. :func:`commit` defers the signals for the few renames that publish a result, so an
output is never half replaced. A process stops once: after the first interruption, later signals
(a second Ctrl-C; the second SIGTERM a process pool sends its workers when one of them exits)
are remembered, not raised, so the unwinding that removes what the run made is not cut short.
"""

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time

from stabfit_common import after_start, ignore_interrupts
from stabfit_common import holding as workers_starting

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_STATE = {
    "signum": None,
    "finishing": False,
    "tasks": 0,
    "holding": False,
    "published": False,
    "stopping": False,
}


class Interrupted(KeyboardInterrupt):
    """The process was asked to stop (``signum``: the signal, SIGINT for Ctrl-C)."""

    def __init__(self, signum=signal.SIGINT):
        super().__init__(int(signum))  # args stay the number, so the exception pickles
        self.signum = int(signum)

    def __str__(self):
        return signal.Signals(self.signum).name


def _handler(signum, frame):
    if _STATE["finishing"]:
        return  # the work is done and its exit code decided: a late signal changes nothing
    _STATE["signum"] = signum
    if _STATE["holding"] or _STATE["published"] or _STATE["stopping"] or workers_starting():
        # inside commit(), after it published a run and before the next one starts, while
        # worker processes start (raised after, see _after_start), or while an
        # interruption unwinds: remembered, for the caller to act on at a point of its own
        return
    raise stop(signum)


def stop(signum=None):
    """The :class:`Interrupted` to raise now (``signum``: the remembered signal by default).

    From here on the process is stopping: a later signal is remembered, not raised, so it
    cannot cut short the cleanup the interruption sets off.
    """
    _STATE["stopping"] = True
    return Interrupted(signum or requested() or signal.SIGINT)


def finishing():
    """Mark the work done: signals from now on are ignored, so the exit code stands.

    Ignored by the kernel (``SIG_IGN``), not by a Python handler: interpreter shutdown puts
    Python handlers back to the default, which would make a late Ctrl-C kill the process.
    """
    _STATE["finishing"] = True
    if threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, signal.SIG_IGN)


@contextlib.contextmanager
def installed(restore=True):
    """Make SIGINT and SIGTERM raise :class:`Interrupted` for the block (main thread only).

    With ``restore`` the handlers before are put back after it (the command line called
    inside a test); without, the process is about to exit and they stay (ignoring signals
    once :func:`finishing` was called).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _STATE.update(signum=None, finishing=False, published=False, stopping=False)
    old = {s: signal.signal(s, _handler) for s in SIGNALS}
    old_hook = _quiet_unraisable()
    old_after = after_start(_after_start)
    try:
        yield
    finally:
        finishing()
        if restore:
            after_start(old_after)
            for s, handler in old.items():
                signal.signal(s, handler)
            sys.unraisablehook = old_hook
            _STATE.update(signum=None, finishing=False, published=False, stopping=False)


def _quiet_unraisable():
    """Install :func:`_unraisable` as ``sys.unraisablehook``; return the hook it replaces."""
    old_hook = sys.unraisablehook
    if old_hook is not _unraisable:
        _STATE["unraisablehook"] = old_hook
        sys.unraisablehook = _unraisable
    return old_hook


def _unraisable(unraisable):
    """Keep quiet about an interruption raised where Python cannot raise, and its echoes.

    A signal handler that runs inside a finalizer (``__del__``) or a ctypes callback (llvmlite
    calls one while numba writes its cache) raises there; Python would print "Exception
    ignored" with a traceback and carry on. The signal is remembered (:func:`requested`),
    acted on before a result is published, and sent again a moment later so that it lands
    where it can stop the work. After an interruption, any other exception a finalizer
    raises is dropped too (an object the interruption left half made).
    """
    signum = _STATE["signum"]
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and signum is not None:
        _STATE["stopping"] = False  # swallowed: the signal delivered again must raise
        if not _STATE["finishing"]:
            timer = threading.Timer(_REDELIVER_S, _redeliver, args=(signum,))
            timer.daemon = True
            timer.start()
        return
    if signum is not None:
        # Once interrupted, a finalizer can fail on an object whose construction the
        # interruption cut short (pyparsing's Forward.__del__ reads an attribute its
        # __init__ had not set yet when matplotlib's import was stopped): an echo of the
        # interruption already reported, not news for the user.
        return
    (_STATE.get("unraisablehook") or sys.__unraisablehook__)(unraisable)


_REDELIVER_S = 0.1  # long enough to leave the callback, short against the 5 s stop grace


def _redeliver(signum):
    if not (_STATE["finishing"] or _STATE["stopping"]):  # the code may have stopped meanwhile
        os.kill(os.getpid(), signum)


def leave(code):
    """End an interrupted process now, with ``code``, skipping the interpreter's shutdown.

    By then the run has removed what it made, published nothing half-done and said so on
    stderr. What is left is the shutdown itself, and a signal that cut a native library
    short (numba's dispatcher, an OpenBLAS or llvmlite thread pool) can make it abort
    ("Fatal Python error: PyThreadState_Get ... finalizing", exit -6) after the message was
    printed. Worker processes need nothing from it: they stop on the SIGTERM the campaign
    sent them, or on their parent's death.

    multiprocessing's exit finalizers run first, as at a normal exit: they release the
    named semaphores of the process pools this process made, or multiprocessing's resource
    tracker (a process of its own, outliving this one by a moment) would warn of "leaked
    semaphore objects".
    """
    util = sys.modules.get("multiprocessing.util")
    if util is not None:
        with contextlib.suppress(Exception):
            util._run_finalizers(0)  # what its atexit hook runs at a normal exit
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def requested():
    """The signal number that asked this process to stop, or None."""
    return _STATE["signum"]


def is_interrupt(exc):
    """Whether ``exc`` is, or was caused by, an interruption of this process."""
    if _STATE["signum"] is not None:
        return True
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def exit_code(exc):
    """The shell's exit code for an interruption: 128 + the signal number."""
    return 128 + int(getattr(exc, "signum", None) or requested() or signal.SIGINT)


@contextlib.contextmanager
def commit():
    """Hold SIGINT and SIGTERM back for the block; one that arrived meanwhile is remembered.

    Taken while still held (``sigtimedwait``), not delivered when the block ends: a result
    the block published is then complete, and the caller decides, at a point of its own
    (``requested()``), what the request changes. Delivered on unblocking it would raise
    wherever the next bytecode happens to be, and a run already published would be
    reported interrupted.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # other threads never run Python signal handlers
        return
    # blocked for this thread, and held by the handler too: a process-directed signal can
    # reach another thread (a native library's pool), and Python then runs its handler here
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    holding, _STATE["holding"] = _STATE["holding"], True
    try:
        yield
    finally:
        while SIGNALS[0] in signal.sigpending() or SIGNALS[1] in signal.sigpending():
            taken = signal.sigtimedwait(SIGNALS, 0)
            if taken is None:
                break
            if not _STATE["finishing"]:
                _STATE["signum"] = taken.si_signo
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        _checkpoint()  # a handler tripped from another thread runs here, still held
        _STATE["holding"] = holding


def _after_start():
    """End of a block that started worker processes: raise the signal it held back.

    ``stabfit_common.starting_workers`` covers pool creation and submission (which starts
    the workers): a signal raised inside ``Process.start``, between the child's launch and
    the parent's writing of its start-up data, would leave a child that prints "EOFError:
    Ran out of input" with a traceback. The handler only remembered it (it runs in the main
    thread, between bytecodes, never inside a C call); the interruption is raised here.
    """
    if _STATE["holding"] or _STATE["finishing"] or _STATE["stopping"]:
        return
    if requested() is not None:
        raise stop()


def published(done):
    """Mark a run published (``done``), or a new one started.

    While a run stands published a signal is remembered, not raised: the run is complete,
    and the caller decides what the request changes.
    """
    _STATE["published"] = bool(done)


def _checkpoint():
    """A Python call: the interpreter runs pending signal handlers on entering it."""


def worker_init(parent):
    """Initializer of a campaign's worker processes.

    Ctrl-C goes to the whole process group; the parent decides what stops, so workers ignore
    SIGINT and stop on the SIGTERM the parent sends. A worker whose parent dies (SIGKILL, a
    crash) gets SIGTERM from the kernel (Linux ``PR_SET_PDEATHSIG``) or, elsewhere, notices
    within a second that it was re-parented, and exits.
    """
    ignore_interrupts()  # blocked since its start (stabfit_common.starting_workers)
    signal.signal(signal.SIGTERM, _worker_handler)
    _quiet_unraisable()
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _worker_handler(signum, frame):
    if _STATE["tasks"] == 0:
        os._exit(128 + signum)  # idle: nothing to clean up, and no traceback to print
    _handler(signum, frame)


@contextlib.contextmanager
def in_task():
    """Mark a worker busy with a run: SIGTERM then interrupts the run (which cleans up)."""
    _STATE["tasks"] += 1
    try:
        yield
    finally:
        _STATE["tasks"] -= 1


def _watch_parent(parent):
    while os.getppid() == parent:
        time.sleep(1.0)
    if _STATE["signum"] is None:  # the kernel's SIGTERM has not come (not Linux)
        os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5.0)  # time for the run to clean its temporary folder
    os._exit(1)
