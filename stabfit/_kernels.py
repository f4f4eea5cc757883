"""Is a numba compile ahead? Say so instead of pausing in silence.

The kernels (``@numba.njit(cache=True)``) compile at their first call and numba keeps the
machine code in each package's ``__pycache__`` (``<module>.<kernel>-<line>.pyXY.nbi`` index
and ``.nbc`` data), so only the first run after an install or an edit pays for it. Before a
command runs, :func:`pending` looks for those index files without importing numba or the
packages: a kernel module without any index file (a fresh install) will compile. Kernels that
only some films call (a scratch on the film) and numba's own staleness rules (an edited
source) can still compile unannounced; those cost a second or two, not the whole compile.
"""

import os
import re
import sys
from pathlib import Path

#: Kernel modules each command calls, and roughly how long their first compile takes on a
#: 2-core machine [s] (measured with an empty cache, see docs/pipeline.md).
MODULES = {
    "tracking": (("tracking", "_detect"), ("tracking", "_register"), ("tracking", "_pose")),
    "fitting": (("fitting", "_integrate"),),
    "synth": (("synth", "_render"),),
}
SECONDS = {"tracking": 12, "fitting": 4, "synth": 3}
COMMANDS = {
    "track": ("tracking",),
    "run": ("tracking", "fitting"),
    "batch": ("tracking", "fitting"),
    "demo": ("synth", "tracking", "fitting"),
    "fit": ("fitting",),
    "diagnose": ("fitting",),
    "synth": ("synth",),
}
_KERNEL = re.compile(r"^@numba\.njit\(cache=True\)\s*$", re.M)


def _root(package):
    here = Path(__file__).resolve().parent.parent / package
    return here if here.is_dir() else None


def _stale(package, module):
    root = _root(package)
    if root is None:
        return False
    source = root / f"{module}.py"
    try:
        if not _KERNEL.search(source.read_text(encoding="utf-8")):
            return False
    except OSError:
        return False
    tag = f".py{sys.version_info.major}{sys.version_info.minor}.nbi"
    try:
        index = [
            p
            for p in (root / "__pycache__").iterdir()
            if p.name.startswith(f"{module}.") and p.name.endswith(tag)
        ]
    except OSError:
        index = []
    return not index


def pending(command):
    """Seconds of kernel compilation ``command`` is about to spend (0: all cached).

    Unknown when ``NUMBA_CACHE_DIR`` moves the cache or numba is off (0 then).
    """
    if os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return 0
    groups = COMMANDS.get(command, ())
    return sum(SECONDS[g] for g in groups if any(_stale(p, m) for p, m in MODULES[g]))


def announce(command):
    """Tell the user on stderr when ``command`` is about to compile kernels (command line)."""
    seconds = pending(command)
    if seconds:
        print(
            f"compiling numerical kernels once, ~{seconds} s (cached for later runs) ...",
            file=sys.stderr,
            flush=True,
        )
