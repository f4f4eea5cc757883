"""Frames decoded ahead of their use, by a background thread, while the caller works on one.

Decoding (``cv2.imdecode``, file reads, numpy copies) releases the GIL, so with a second
core the decoding of the next frames overlaps the tracking of the current one: a film is
tracked at the slower of the two rates rather than at their sum.
"""

import os
import queue
import threading

from tracking._src_base import log_flagged

#: Frames read ahead of the one in use at most: enough to even out the decode times of
#: successive frames, few enough that the memory stays that of a handful of frames
DEPTH = 4
#: Cores this process may run on
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
#: Processes sharing those cores (this one included; see :func:`share_cores`)
_SHARING = {"processes": 1}


def share_cores(processes):
    """Say that ``processes`` processes (this one among them) work on this machine's cores.

    A pool's worker process calls it: when the processes leave no core spare, the frames are
    read in the tracking thread (measured: a 2-worker batch on 2 cores took 16 % longer with
    each worker reading ahead).
    """
    _SHARING["processes"] = max(int(processes), 1)


def _spare_core():
    """Whether a core is left for the reading thread (on none, the thread only costs)."""
    return CORES > _SHARING["processes"]


def read_ahead(source, indices, depth=DEPTH):
    """Yield ``source.read(i)`` for every ``i`` of ``indices``, in order, read ahead.

    One background thread reads the frames ahead of the caller (at most ``depth`` decoded
    and waiting, and one being read). The source is never read from two threads at once
    (a video decodes sequentially): the caller must not read it until the generator is
    done. An exception a read raises is raised here, at that frame's place in the order.
    The warning for a flagged frame is logged when the frame is yielded, by the caller's
    thread (a run folder's log keeps only the records of the thread that runs it).

    Closing the generator (``contextlib.closing``: a ``for`` loop that an exception leaves
    does not close it) stops the thread and waits for the read in progress, so that the
    source can be closed right after; this is what ends the thread when the caller stops
    early, on an error or a ``KeyboardInterrupt``. A source whose frames cost next to
    nothing to decode (``source.reads_ahead`` false: frames in memory, an 8-bit .mraw),
    or a process confined to one core, is read in
    the caller's thread, as are all frames of a process that shares the cores with as many
    others as there are cores (:func:`share_cores`).

    Parameters
    ----------
    source : FrameSource
    indices : iterable of int
        Frame positions, in the order wanted; iterated by the reading thread, as it goes
        (a film's worth of positions is never held at once).
    depth : int
        Frames read ahead at most (at least 1).

    Yields
    ------
    Frame
    """
    if not (source.reads_ahead and _spare_core()):
        for i in indices:
            yield source.read(i)
        return
    slots = queue.Queue(maxsize=max(int(depth), 1))
    stop = threading.Event()

    def reader():
        try:
            for i in indices:
                if stop.is_set():
                    return
                slots.put((source._read_unlogged(i), None))
        except BaseException as exc:  # raised again in the caller, at this frame
            slots.put((None, exc))
            return
        if not stop.is_set():
            slots.put((None, None))  # the end

    thread = threading.Thread(target=reader, name="frame read-ahead", daemon=True)
    thread.start()
    try:
        while True:
            frame, exc = slots.get()
            if exc is not None:
                raise exc
            if frame is None:
                return
            if frame.error is not None:
                log_flagged(frame)
            yield frame
    finally:
        stop.set()
        # the reader looks at the event before every read and before the end, so after this
        # at most one put of its is still to come, and emptying the queue makes room for it
        while True:
            try:
                slots.get_nowait()
            except queue.Empty:
                break
        thread.join()
