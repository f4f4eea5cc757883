"""The first-run compile: what the command line announces, and the second process it waits for.

A fresh install compiles the numba kernels at their first call. ``stabfit run``, a batch on
this process and the demo compile fitting's kernels in a second process while they track
(and so compile the tracker's), and wait for it before their first fitting kernel; the
announcement gives the longer of the two compiles, not their sum.
"""

import subprocess
import sys
import time

import pytest

from stabfit import _kernels


@pytest.fixture
def stale(monkeypatch):
    """Make the named groups' kernel modules look uncompiled (the others cached)."""
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)

    def make(*groups):
        modules = {m for g in groups for m in _kernels.MODULES[g]}
        monkeypatch.setattr(_kernels, "_stale", lambda *package_module: package_module in modules)

    return make


def test_a_fresh_run_announces_the_longer_compile_not_the_sum(stale):
    stale("tracking", "fitting")
    seconds = _kernels.SECONDS
    assert _kernels.pending("run") == max(seconds["tracking"], seconds["fitting"])
    assert _kernels.pending("batch") == max(seconds["tracking"], seconds["fitting"])
    # a batch on worker processes: each compiles what it calls, one group after the other
    assert _kernels.pending("batch", parallel=False) == seconds["tracking"] + seconds["fitting"]
    assert _kernels.pending("track") == seconds["tracking"]
    assert _kernels.pending("fit") == seconds["fitting"]


def test_only_what_is_not_cached_is_announced(stale):
    stale("fitting")
    assert _kernels.pending("run") == _kernels.SECONDS["fitting"]
    assert _kernels.pending("track") == 0
    stale()
    assert _kernels.pending("run") == 0
    assert _kernels.start_warming("fitting") is None  # nothing to compile: no process


def test_the_pipeline_waits_for_the_second_process_and_only_once(monkeypatch):
    """``wait_warming`` returns when the group's second process has ended; without one, at
    once; ``stop_warming`` ends it and forgets it."""
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.6)"])
    monkeypatch.setitem(_kernels._WARMING, "fitting", sleeper)
    started = time.monotonic()
    _kernels.wait_warming("fitting")
    assert sleeper.poll() == 0
    assert time.monotonic() - started > 0.3  # it did wait (the sleeper started just before)
    assert "fitting" not in _kernels._WARMING
    started = time.monotonic()
    _kernels.wait_warming("fitting")  # nothing left to wait for
    _kernels.wait_warming("tracking")
    assert time.monotonic() - started < 0.2

    long = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    monkeypatch.setitem(_kernels._WARMING, "fitting", long)
    _kernels.stop_warming(long)
    assert long.poll() is not None and "fitting" not in _kernels._WARMING
