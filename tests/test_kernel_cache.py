"""numba's kernel cache follows every module a kernel is made from (stabfit_common.key_caches).

numba keys a cached kernel to its own source file alone: a kernel calling a kernel of
another module kept the other's old machine code after that module changed (a ``git pull``
into an editable install). The first test is that round trip on a two-module package, the
second checks that every kernel module of the project names all it imports.
"""

import ast
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import numba
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fitting", "tracking", "synth", "stabfit_common", "stabfit")
#: a cached kernel: decorated, or a plain function compiled by assignment
KERNEL = re.compile(r"^(@|\w+ = )numba\.njit\(cache=True", re.M)

CALLEE = """
import numba

OFFSET = {offset}


@numba.njit(cache=True)
def shifted(x):
    return x + OFFSET
"""

CALLER = """
import numba

from kpk.callee import shifted
from stabfit_common import key_caches


@numba.njit(cache=True)
def doubled(x):
    return 2.0 * shifted(x)


key_caches(globals(), "kpk.callee")
"""

PROBE = "from kpk.caller import doubled; print(doubled(1.0), doubled.stats.cache_hits)"


def _run(folder, cache):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_DISABLE_JIT="0")
    env["PYTHONPATH"] = os.pathsep.join([str(folder), str(ROOT)])
    done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                          text=True, check=True, cwd=folder)  # fmt: skip
    value, hits = done.stdout.split(None, 1)
    return float(value), sum(int(n) for n in hits.replace("{", " ").replace("}", " ").split()
                             if n.isdigit())  # fmt: skip


def test_a_kernel_compiles_afresh_when_a_kernel_it_calls_in_another_module_changes(tmp_path):
    package = tmp_path / "kpk"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "caller.py").write_text(CALLER)
    (package / "callee.py").write_text(CALLEE.format(offset=1.0))
    cache = tmp_path / "cache"
    assert _run(tmp_path, cache) == (4.0, 0)  # compiled: 2 (1 + 1)
    # nothing changed: the keyed cache serves the next process (the key is stable)
    assert _run(tmp_path, cache) == (4.0, 1)
    (package / "callee.py").write_text(CALLEE.format(offset=100.0))
    # numba's own key (caller.py's text, unchanged) would serve 4.0 from the cache here
    assert _run(tmp_path, cache) == (202.0, 0)
    assert _run(tmp_path, cache) == (202.0, 1)


def _project_imports(path):
    """The project modules a module imports at its top level (the key_caches helper aside)."""
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "stabfit_common" and [a.name for a in node.names] == ["key_caches"]:
                continue
            if node.module.split(".")[0] in PACKAGES:
                names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.split(".")[0] in PACKAGES)
    return names


def _keyed_to(path):
    """The module names of a module's top-level ``key_caches(globals(), ...)`` call, or None."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        call = node.value if isinstance(node, ast.Expr) else None
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "key_caches":
            return {a.value for a in call.args[1:]}
    return None


def test_every_kernel_module_keys_its_cache_to_every_module_it_is_made_from():
    from stabfit import _kernels

    kernel_modules = [
        path
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        if KERNEL.search(path.read_text(encoding="utf-8"))
    ]
    assert len(kernel_modules) >= 9
    for path in kernel_modules:
        closure, todo = set(), list(_project_imports(path))
        while todo:
            name = todo.pop()
            if name not in closure:
                closure.add(name)
                todo.extend(_project_imports(_kernels._module_file(name)))
        keyed = _keyed_to(path)
        where = path.relative_to(ROOT)
        assert keyed is not None, f"{where} has cached kernels but no key_caches call"
        assert keyed == closure, (
            f"{where}: key_caches names {sorted(keyed)}, imports {sorted(closure)}"
        )


def test_the_compile_announcement_sees_a_cache_its_sources_no_longer_give(tmp_path, monkeypatch):
    """After an update of a module the kernels are made from, the compile is announced."""
    from stabfit import _kernels

    package = tmp_path / "kpk"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "caller.py").write_text(CALLER)
    (package / "callee.py").write_text(CALLEE.format(offset=1.0))
    monkeypatch.setattr(_kernels, "_root", lambda name: tmp_path / name)
    assert _kernels._stale("kpk", "caller")  # a fresh install: no index file at all
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # in the tree
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(ROOT)])
    subprocess.run([sys.executable, "-c", PROBE], env=env, check=True, capture_output=True)
    assert list((package / "__pycache__").glob("caller.doubled-*.nbi"))
    assert not _kernels._stale("kpk", "caller")  # compiled from these sources
    (package / "callee.py").write_text(CALLEE.format(offset=100.0))
    assert _kernels._stale("kpk", "caller")  # the index is there, but of the old callee
    # an unreadable leftover beside it (numba never rewrites an index of an old line) does
    # not hide the update
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    (package / "__pycache__" / f"caller.doubled-1.{tag}.nbi").write_bytes(b"not a pickle")
    assert _kernels._stale("kpk", "caller")
    subprocess.run([sys.executable, "-c", PROBE], env=env, check=True, capture_output=True)
    assert not _kernels._stale("kpk", "caller")


@pytest.mark.skipif(sys.platform != "linux", reason="the user cache directory of Linux")
@pytest.mark.parametrize("where", ["NUMBA_CACHE_DIR", "NUMBA_CACHE_DIR unwritable", "user cache"])
def test_the_announcement_reads_the_cache_where_numba_keeps_it(where, tmp_path, monkeypatch):
    """The announcer reads the cache where numba keeps it: NUMBA_CACHE_DIR, the package's
    own __pycache__ when that directory cannot be made, the user's cache directory when the
    package cannot be written; a cache read elsewhere would be announced as a compile on
    every run (or an update missed)."""
    from stabfit import _kernels

    package = tmp_path / "kpk"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "caller.py").write_text(CALLER)
    (package / "callee.py").write_text(CALLEE.format(offset=1.0))
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(ROOT)])
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    if where == "NUMBA_CACHE_DIR":
        env[where] = str(tmp_path / "moved")
        monkeypatch.setenv(where, env[where])
    elif where == "NUMBA_CACHE_DIR unwritable":
        # a directory that cannot be made: numba keeps the cache in the package instead
        (tmp_path / "moved").write_text("")
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "moved")
        monkeypatch.setenv("NUMBA_CACHE_DIR", env["NUMBA_CACHE_DIR"])
    else:
        # a __pycache__ that cannot be a directory: the package is not writable to numba
        # (what a read-only install is, for any user, root included)
        (package / "__pycache__").write_text("")
        env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
        monkeypatch.setenv("XDG_CACHE_HOME", env["XDG_CACHE_HOME"])
    monkeypatch.setattr(_kernels, "_root", lambda name: tmp_path / name)
    assert _kernels._stale("kpk", "caller")  # nothing compiled yet
    subprocess.run([sys.executable, "-c", PROBE], env=env, check=True, capture_output=True)
    kept = {"NUMBA_CACHE_DIR": "moved", "NUMBA_CACHE_DIR unwritable": "kpk", "user cache": "xdg"}
    written = list((tmp_path / kept[where]).rglob("*.nbi"))
    assert any(p.name.startswith("caller.doubled-") for p in written)  # numba wrote it there
    assert not _kernels._stale("kpk", "caller")  # and the announcer reads it there
    (package / "callee.py").write_text(CALLEE.format(offset=100.0))
    assert _kernels._stale("kpk", "caller")  # an update is seen there too


def test_the_announcer_knows_every_kernel_module_and_reads_its_key():
    """stabfit._kernels lists every kernel module and rebuilds the key each one's call gives."""
    from stabfit import _kernels

    listed = {f"{p}/{m}.py" for group in _kernels.MODULES.values() for p, m in group}
    found = {
        str(path.relative_to(ROOT))
        for package in PACKAGES
        for path in (ROOT / package).rglob("*.py")
        if KERNEL.search(path.read_text(encoding="utf-8"))
    }
    assert found == listed
    for group in _kernels.MODULES.values():
        for package, module in group:
            text = (ROOT / package / f"{module}.py").read_text(encoding="utf-8")
            key = _kernels._current_key(package, module, text)
            # the key numba will find in the index of each kernel the module defines
            loaded = importlib.import_module(f"{package}.{module}")
            stamps = {
                value._cache._cache_file._source_stamp
                for value in vars(loaded).values()
                if isinstance(value, numba.core.dispatcher.Dispatcher)
                and value.py_func.__module__ == loaded.__name__
            }
            assert key is not None, f"{package}/{module}.py: its key_caches call is not read"
            assert stamps == {key[1]} and key[0] == numba.__version__, f"{package}/{module}.py"
