"""Is a numba compile ahead? Say so instead of pausing in silence.

The kernels (``@numba.njit(cache=True)``) compile at their first call and numba keeps the
machine code (``<module>.<kernel>-<line>.pyXY.nbi`` index and ``.nbc`` data files), so only
the first run after an install or an edit pays for it. numba keeps them in the first of
these that it can write (:func:`_cache_dir`): the directory ``NUMBA_CACHE_DIR`` names, the
package's own ``__pycache__``, or the user's cache directory (an install the user cannot
write to). Before a command runs, :func:`pending` reads those index files without importing
numba or the packages: a kernel module will compile when none of its index files carries
the key its sources give now (``stabfit_common.key_caches``: the hash of the module and of
every module it imports, and numba's version), so a fresh install and an update that
changed any of them are announced alike. Kernels that only some films call (a scratch on
the film) can still compile unannounced; those cost a second or two, not the whole compile.
"""

import ast
import functools
import hashlib
import io
import os
import pickle
import re
import subprocess
import sys
import tempfile
import tokenize
from pathlib import Path

from stabfit_common import kernel_stamp, keyed_modules

#: Kernel modules each command calls, and roughly how long their first compile takes on a
#: 2-core machine [s] (CPU time of numba's compile events with an empty cache,
#: benchmarks/compile_time.py, see docs/pipeline.md).
MODULES = {
    "tracking": (
        ("tracking", "_spot_fit"),
        ("tracking", "_spot_model"),
        ("tracking", "_register"),
        ("tracking", "_pose"),
        ("tracking", "_disc_images"),
        ("tracking", "_small_linalg"),
    ),
    "fitting": (("fitting", "_rk4"), ("fitting", "_integrate")),
    "synth": (("synth", "_raster"),),
}
SECONDS = {"tracking": 19, "fitting": 16, "synth": 4}
#: Commands that compile these groups in parallel, each in its own process (the demo; a run
#: and a batch in this process compile fitting's kernels in a second process while they
#: track, and so compile the tracker's).
PARALLEL = {
    "demo": ("tracking", "fitting"),
    "run": ("tracking", "fitting"),
    "batch": ("tracking", "fitting"),
}
COMMANDS = {
    "track": ("tracking",),
    "run": ("tracking", "fitting"),
    "batch": ("tracking", "fitting"),
    "demo": ("synth", "tracking", "fitting"),
    "fit": ("fitting",),
    "diagnose": ("fitting",),
    "synth": ("synth",),
}
_KERNEL = re.compile(r"^@numba\.njit\(cache=True[,)]", re.M)
#: the module-level call that keys a kernel module's cache (its arguments: _keyed_names)
_KEYED = re.compile(r"^key_caches\(", re.M)
_IGNORED = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT}


@functools.cache
def _root(package):
    # the path as imported, not resolved: numba names a cache after the directory that way
    here = Path(os.path.abspath(Path(__file__).parent.parent / package))
    return here if here.is_dir() else None


def _cache_dir(root):
    """The directory numba keeps the kernels of the package at ``root`` in, or None.

    numba's locators in their order, each taken when it can be written (numba's own test:
    the directory made, a temporary file made in it): ``NUMBA_CACHE_DIR``, the package's
    ``__pycache__``, the user's cache directory. Outside the package, the directory is named
    after the package's: ``<name>_<sha1 of its absolute path>``. None: a platform whose user
    cache directory this does not know.
    """
    chosen = os.environ.get("NUMBA_CACHE_DIR")
    if chosen and _writable(moved := Path(chosen) / _subpath(root)):
        return moved
    in_tree = root / "__pycache__"
    if _writable(in_tree):
        return in_tree
    user = _user_cache()
    return None if user is None else user / _subpath(root)


def _subpath(root):
    return f"{root.name}_{hashlib.sha1(str(root).encode()).hexdigest()}"


def _writable(directory):
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
    except OSError:
        return False
    return True


def _user_cache():
    """The user-wide cache directory of numba (its ``appdirs.user_cache_dir("numba")``)."""
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA")
        return Path(base) / "numba" / "Cache" if base else None
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "numba"
    # numba's reading: an empty XDG_CACHE_HOME is the current directory, not the default
    return Path(os.environ.get("XDG_CACHE_HOME", str(Path.home() / ".cache"))) / "numba"


def _stale(package, module):
    """Whether ``package.module`` has cached kernels that its next call will compile."""
    root = _root(package)
    if root is None:
        return False
    source = root / f"{module}.py"
    try:
        text = source.read_text(encoding="utf-8")
    except OSError:
        return False
    if not _KERNEL.search(text):
        return False
    cache = _cache_dir(root)
    if cache is None:
        return False  # unknown: numba's own rules, unannounced
    tag = f".py{sys.version_info.major}{sys.version_info.minor}.nbi"
    try:
        index = [
            p for p in cache.iterdir() if p.name.startswith(f"{module}.") and p.name.endswith(tag)
        ]
    except OSError:
        index = []
    if not index:
        return True
    key = _current_key(package, module, text)
    if key is None:
        return False  # not keyed by stabfit: numba's own rules, unannounced
    found = [_index_key(path) for path in index]
    if key in found:
        return False  # compiled from these sources
    # an index this cannot read (another numba's format) is left to numba, unannounced; one
    # among readable ones is a leftover that numba never rewrites, and does not count
    return any(f is not None for f in found)


def _module_file(name):
    """The source file of project module ``name`` beside this checkout, or None."""
    root = _root(name.split(".")[0])
    if root is None:
        return None
    path = root.joinpath(*name.split(".")[1:])
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    return path if path.is_file() else None


def _current_key(package, module, text):
    """(numba version, stamp) the kernels of ``package.module`` get from the sources now."""
    keyed = _KEYED.search(text)
    version = _numba_version()
    if keyed is None or version is None:
        return None
    names = _keyed_names(text[keyed.start() :])
    if names is None:
        return None
    modules = keyed_modules(f"{package}.{module}", names)
    files = [_module_file(name) for name in modules]
    if None in files:
        return None
    return version, kernel_stamp(zip(modules, files, strict=True))


def _keyed_names(call):
    """The module names of the ``key_caches(globals(), "pkg.mod", ...)`` call ``call`` opens.

    None when its arguments are not globals() and plain strings. Read with the tokenizer,
    so that comments, quotes of either kind and line breaks inside the call do not matter.
    """
    names, depth, rest = [], 0, []
    try:
        for token in tokenize.generate_tokens(io.StringIO(call).readline):
            if token.type == tokenize.OP and token.string in "([{":
                depth += 1
            elif token.type == tokenize.OP and token.string in ")]}":
                depth -= 1
                if depth == 0:
                    break
            elif depth == 1 and token.type == tokenize.STRING:
                names.append(ast.literal_eval(token.string))
            elif depth >= 1 and token.type not in _IGNORED:
                rest.append(token.string)
    except (tokenize.TokenError, SyntaxError, ValueError):
        return None
    # what is left between the parentheses: globals() and the commas (one may trail)
    given = "".join(rest)
    return (
        names
        if given in ("globals" + "," * len(names), "globals" + "," * (len(names) + 1))
        else None
    )


@functools.cache
def _numba_version():
    from importlib import metadata

    try:
        return metadata.version("numba")
    except metadata.PackageNotFoundError:
        return None


class _Anything:
    """Whatever an index's pickle builds besides its key (numba's types): nothing."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass


class _KeyReader(pickle.Unpickler):
    def find_class(self, module, name):
        return _Anything


def _index_key(path):
    """(numba version, stamp) a numba index file was written with, or None if unreadable.

    numba writes its version, then (stamp, overloads): both are read with every class or
    function the file names replaced by a placeholder, so numba is not imported and no code
    of the file runs.
    """
    try:
        with open(path, "rb") as f:
            version = _KeyReader(f).load()
            stamp, _ = _KeyReader(io.BytesIO(f.read())).load()
    except Exception:  # noqa: BLE001 - any unreadable index: leave it to numba
        return None
    return version, stamp


def pending(command, parallel=True):
    """Seconds of kernel compilation ``command`` is about to spend (0: all cached).

    The groups of ``PARALLEL[command]`` compile at once, in two processes, unless
    ``parallel`` is False. 0 when numba is off (``NUMBA_DISABLE_JIT``).
    """
    groups = [g for g in COMMANDS.get(command, ()) if pending_group(g)]
    together = PARALLEL.get(command, ()) if parallel else ()
    side = [SECONDS[g] for g in groups if g in together]
    return sum(SECONDS[g] for g in groups if g not in together) + max(side, default=0)


def announce(command, parallel=True):
    """Tell the user on stderr when ``command`` is about to compile kernels (command line).

    ``parallel`` False: the groups compile one after the other (a batch on worker processes,
    each compiling what it calls).
    """
    seconds = pending(command, parallel)
    if seconds:
        print(
            f"compiling numerical kernels once, ~{seconds} s (cached for later runs) ...",
            file=sys.stderr,
            flush=True,
        )


#: group -> the second process compiling its kernels (start_warming), until waited for.
_WARMING = {}


def start_warming(group, *arguments):
    """Compile ``group``'s kernels in a second process; None when they are cached already.

    numba's ``cache=True`` writes the second process's machine code where this one loads it
    at its first call. Its cache writes each file atomically (a temporary file renamed), but
    two processes compiling *different* signatures of one kernel at once can both claim the
    same data file; so this process must not call the group's kernels until the second one
    is done: the pipeline calls :func:`wait_warming` before its first call of each group.

    Parameters
    ----------
    group : {"tracking", "fitting"}
    *arguments : str
        For "tracking", the path of an ``.npy`` stack of frames (N, H, W) to track.
    """
    if not pending_group(group):
        return None
    process = subprocess.Popen(
        [sys.executable, "-m", "stabfit._kernels", group, *arguments],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _WARMING[group] = process
    return process


def wait_warming(group):
    """Before this process's first call of ``group``'s kernels: let their compile finish.

    Nothing to wait for (no :func:`start_warming` of the group, or already waited): returns
    at once.
    """
    process = _WARMING.pop(group, None)
    if process is not None:
        process.wait()  # a failed warm-up costs only time: the first call compiles instead


def stop_warming(process):
    """End a warming process early (an interrupted or failed command)."""
    for group, running in list(_WARMING.items()):
        if running is process:
            del _WARMING[group]
    if process is not None and process.poll() is None:
        process.kill()
        process.wait()


def pending_group(group):
    """Whether ``group``'s kernel modules lack a cache (see :func:`pending`)."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return False
    return any(_stale(p, m) for p, m in MODULES[group])


def _warm_tracking(frames_path):
    """Track a few frames: compiles every kernel the tracker calls on such a film."""
    import numpy as np

    from synth import resolve_rig
    from tracking import track

    frames = np.load(frames_path)
    geometry = resolve_rig(None).geometry
    track(frames, geometry, frame_rate=geometry.camera.frame_rate)


def _warm_fitting():
    """Diagnose a short noisy Table-1 release with a hidden effect (every fitting kernel)."""
    import numpy as np

    from fitting import diagnose, record_from_arrays
    from synth import resolve_rig, scenario

    rig = resolve_rig(None)
    motion = scenario(
        "seed-table1-sim",
        rig=rig.physics,
        frame_rate=rig.geometry.camera.frame_rate,
        duration=1.0,
        effects={"quadratic_damping_pitch": 0.1},
    )
    rng = np.random.default_rng(0)
    sigma = np.full(len(motion.t), np.radians(0.001))
    alpha = motion.states[:, 0] + rng.normal(0.0, sigma)
    beta = motion.states[:, 2] + rng.normal(0.0, sigma)
    diagnose(record_from_arrays(motion.t, alpha, beta, sigma, sigma), rig.physics)


if __name__ == "__main__":
    if sys.argv[1] == "tracking":
        _warm_tracking(sys.argv[2])
    else:
        _warm_fitting()
