"""Frames read ahead in a background thread: the same frames, errors and results as reading them
in turn, one reader at a time, and no thread left behind."""

import logging
import signal
import threading
import time
from contextlib import closing

import cv2
import numpy as np
import pytest

from tracking import _read_ahead
from tracking._read_ahead import DEPTH, read_ahead
from tracking._sources import open_source
from tracking._src_array import ArraySource
from tracking._src_base import FrameSource
from tracking._track import TrackOptions, _run_range, track
from tracking._tracker import fiducial_gradients

THREAD = "frame read-ahead"


@pytest.fixture(autouse=True)
def _two_cores(monkeypatch):
    """Read ahead whatever the machine's cores (on one it would read in the caller)."""
    monkeypatch.setattr("tracking._read_ahead.CORES", 2)
    monkeypatch.setitem(_read_ahead._SHARING, "processes", 1)


def _alive():
    return [t for t in threading.enumerate() if t.name == THREAD]


def _noise_frames(n, shape=(24, 32), seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, *shape), dtype=np.uint8)


def _png_folder(path, images, damaged=()):
    path.mkdir()
    for i, image in enumerate(images):
        cv2.imwrite(str(path / f"frame{i:05d}.png"), image)
    for i in damaged:
        (path / f"frame{i:05d}.png").write_bytes(b"\x89PNG\r\n\x1a\n not an image")
    return path


class _Probe(ArraySource):
    """Frames in memory read as a decoding source would be, recording who read what when."""

    reads_ahead = True

    def __init__(self, frames, delay=0.0, fail_at=None):
        super().__init__(frames, 100.0)
        self.delay, self.fail_at = delay, fail_at
        self.readers, self.decoded = [], []
        self.consumed = 0
        self._busy = threading.Lock()

    def _decode(self, index):
        if not self._busy.acquire(blocking=False):
            raise AssertionError("two threads read the source at once")
        try:
            self.readers.append(threading.current_thread().name)
            self.decoded.append((index, self.consumed))
            time.sleep(self.delay)
            if index == self.fail_at:
                raise RuntimeError(f"decoder crashed at frame {index}")
            return super()._decode(index)
        finally:
            self._busy.release()


def test_read_ahead_yields_what_read_gives_in_order(tmp_path, caplog):
    images = _noise_frames(12)
    folder = _png_folder(tmp_path / "frames", images, damaged=[5])
    order = [0, 1, 2, 3, 4, 5, 6, 11, 7, 8, 10]
    with open_source(folder, frame_rate=50.0) as src:
        want = [src.read(i) for i in order]
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="tracking.sources"):
            with closing(read_ahead(src, order)) as reads:
                got = list(reads)
    assert not want[5].ok and want[5].error and "frame00005" in want[5].error
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert (a.index, a.number, a.time_s, a.error) == (b.index, b.number, b.time_s, b.error)
        assert (a.image is None) == (b.image is None)
        if b.image is not None:
            assert a.image.dtype == b.image.dtype and np.array_equal(a.image, b.image)
            assert np.array_equal(a.image, images[b.index])
    # the flagged frame's warning, once, from the caller's thread (a run log keeps only that)
    flagged = [r for r in caplog.records if "flagged frame 5" in r.getMessage()]
    assert len(flagged) == 1 and flagged[0].thread == threading.get_ident()
    assert not _alive()


def test_one_reader_at_most_depth_ahead():
    src = _Probe(_noise_frames(30), delay=0.001)
    with closing(read_ahead(src, range(30))) as reads:
        for frame in reads:
            time.sleep(0.002)  # the consumer is the slower: the reader runs ahead to its bound
            src.consumed += 1
            assert frame.ok
    assert set(src.readers) == {THREAD}
    ahead = [index - consumed for index, consumed in src.decoded]
    # DEPTH waiting in the queue, one more in the reader's hands
    assert max(ahead) == DEPTH + 1
    # frames in memory are read in the caller's thread
    mem = ArraySource(_noise_frames(5), 100.0)
    assert not mem.reads_ahead
    assert [f.index for f in read_ahead(mem, range(5))] == list(range(5)) and not _alive()


def test_8bit_mraw_is_not_read_ahead_and_12bit_is(tmp_path):
    from test_sources import write_mraw

    frames = _noise_frames(6).astype(np.uint16)
    write_mraw(tmp_path / "r8", frames, color_bit=8, effective=8)
    write_mraw(tmp_path / "r12", frames * 16, color_bit=12)
    with open_source(tmp_path / "r8.mraw") as r8, open_source(tmp_path / "r12.mraw") as r12:
        assert not r8.reads_ahead and r12.reads_ahead
        for src, want in ((r8, frames), (r12, frames * 16)):
            got = list(read_ahead(src, range(6)))
            assert [f.index for f in got] == list(range(6))
            assert all(np.array_equal(f.image, want[f.index]) for f in got)


def test_reader_exception_surfaces_at_its_frame():
    src = _Probe(_noise_frames(20), fail_at=7)
    seen = []
    with pytest.raises(RuntimeError, match=r"^decoder crashed at frame 7$"):
        with closing(read_ahead(src, range(20))) as reads:
            for frame in reads:
                seen.append(frame.index)
    assert seen == list(range(7))
    assert not _alive()
    # a read error the source raises (not a flagged frame) keeps its type too
    src = _Probe(_noise_frames(4))
    with pytest.raises(IndexError, match="frame index 9 outside 0..3"):
        list(read_ahead(src, [0, 1, 9, 2]))


def test_closing_early_leaves_no_thread():
    src = _Probe(_noise_frames(50), delay=0.02)
    reads = read_ahead(src, range(50))
    assert next(reads).index == 0 and next(reads).index == 1
    assert len(_alive()) == 1
    reads.close()
    assert not _alive()
    assert len(src.decoded) < 10  # stopped, not read to the end
    # an exception in the consumer's loop
    src = _Probe(_noise_frames(50), delay=0.02)
    with pytest.raises(ValueError, match="the caller fails"):
        with closing(read_ahead(src, range(50))) as reads:
            for frame in reads:
                if frame.index == 3:
                    raise ValueError("the caller fails")
    assert not _alive()
    # the source can be closed right after, and is not read again
    n = len(src.decoded)
    src.close()
    time.sleep(0.05)
    assert len(src.decoded) == n


def test_interrupt_while_waiting_for_a_frame_ends_promptly():
    src = _Probe(_noise_frames(50), delay=0.2)

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, interrupt)
    t0 = time.perf_counter()
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)  # while the consumer waits for frame 1
        with pytest.raises(KeyboardInterrupt):
            with closing(read_ahead(src, range(50))) as reads:
                for _ in reads:
                    pass
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert time.perf_counter() - t0 < 1.0  # the read in progress, not the film
    assert not _alive()
    assert len(src.decoded) <= 3


COLUMNS = (
    "index", "frame", "t_s", "alpha", "beta", "sigma_alpha", "sigma_beta", "quality",
    "n_marks", "chi2", "marks", "used", "fiducials", "registration",
)  # fmt: skip


@pytest.fixture(scope="module")
def synth_film(tmp_path_factory):
    """A 90-frame synth film as PNG files (two damaged), and its rig."""
    import synth

    rig = synth.seed_rig()
    motion = synth.scenario("seed-table1-sim", duration=90 / 250.0)
    renderer = synth.Renderer(rig.geometry, rig.shape, defects=synth.defects_preset("default"))
    images = [im for im, _, _ in synth.iter_frames(motion, renderer, 1) if im is not None]
    # one damaged frame among those the gradient pass reads, one in the tracking pass's
    folder = _png_folder(tmp_path_factory.mktemp("film") / "frames", images, damaged=[20, 75])
    return folder, rig.geometry


def _spied(monkeypatch, reads_ahead):
    """Read with or without the thread; returns the names of the threads that decoded."""
    readers = []
    plain = FrameSource._read_unlogged

    def spy(self, index):
        readers.append(threading.current_thread().name)
        return plain(self, index)

    monkeypatch.setattr(FrameSource, "reads_ahead", reads_ahead)
    monkeypatch.setattr(FrameSource, "_read_unlogged", spy)
    return readers


def test_tracking_with_read_ahead_is_bit_identical(synth_film, monkeypatch):
    folder, geometry = synth_film
    rate = geometry.camera.frame_rate
    results, ranges = {}, {}
    for ahead in (False, True):
        readers = _spied(monkeypatch, ahead)
        results[ahead] = track(folder, geometry)
        # a worker's range: the warm-up frames before it, no frames kept
        with open_source(folder, frame_rate=rate) as src:
            grads = fiducial_gradients(src, geometry, TrackOptions(), 0, src.n_frames)
            ranges[ahead] = _run_range(
                src, geometry, TrackOptions(), 40, 90, warm_up=8, fid_gradients=grads
            )
        assert set(readers) == ({THREAD} if ahead else {threading.current_thread().name})
        assert not _alive()
    a, b = results[True], results[False]
    assert len(a) == 90 and a.counts()["unreadable"] == 2 and a.counts()["ok"] > 80
    for name in COLUMNS:
        assert _same(getattr(a, name), getattr(b, name)), name
        assert _same(ranges[True][name], ranges[False][name]), name
    assert a.messages == b.messages and ranges[True]["messages"] == ranges[False]["messages"]


def _same(x, y):
    """Equal arrays, NaN where NaN, of the same dtype."""
    nan = np.issubdtype(x.dtype, np.floating)
    return x.dtype == y.dtype and np.array_equal(x, y, equal_nan=nan)


def test_processes_that_share_every_core_read_in_the_tracking_thread(tmp_path, monkeypatch):
    folder = tmp_path / "frames"
    _png_folder(folder, _noise_frames(6))
    readers = _spied(monkeypatch, True)
    for processes, thread in ((2, threading.current_thread().name), (1, THREAD)):
        _read_ahead.share_cores(processes)  # two workers on the two cores; then one
        readers.clear()
        with open_source(folder, frame_rate=100.0) as src:
            with closing(read_ahead(src, range(6))) as reads:
                assert [f.index for f in reads] == list(range(6))
        assert set(readers) == {thread}, processes


def test_one_process_decodes_every_frame_once(synth_film, monkeypatch, caplog):
    """The gradient pass's frames, flagged ones included, serve the tracking pass too."""
    folder, geometry = synth_film
    readers = _spied(monkeypatch, True)
    with caplog.at_level(logging.WARNING, logger="tracking"):
        result = track(folder, geometry)
    assert len(result) == 90 and len(readers) == 90  # 90 frames, 90 decodes
    for index in (20, 75):  # damaged: in the gradient pass's frames, and after them
        warned = [r for r in caplog.records if f"flagged frame {index}:" in r.getMessage()]
        assert len(warned) == 1, (index, [r.getMessage() for r in warned])
