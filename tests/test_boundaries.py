"""The packages' boundaries: imports run one way and cross only through public names.

stabfit (the command line) -> synth -> tracking, fitting -> stabfit_common. A package never
imports one above it, nor another package's underscore modules: a name two packages need is
exported by its owner's ``__init__``.
"""

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# What each package may import of the others (itself always).
ALLOWED = {
    "stabfit_common": set(),
    "fitting": {"stabfit_common"},
    "tracking": {"stabfit_common"},
    "synth": {"fitting", "tracking", "stabfit_common"},
    "stabfit": {"fitting", "tracking", "synth", "stabfit_common"},
}


def imports(path):
    """(line, module) of every import in a file, at any depth (lazy ones too)."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name


def crossings(package):
    for path in sorted((ROOT / package).glob("*.py")):
        for line, module in imports(path):
            top, *rest = module.split(".")
            if top in ALLOWED and top != package:
                yield f"{path.relative_to(ROOT)}:{line}", top, rest


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_run_one_way(package):
    upward = [f"{where} imports {top}" for where, top, _ in crossings(package)
              if top not in ALLOWED[package]]  # fmt: skip
    assert not upward


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_package_reaches_into_another_ones_private_modules(package):
    private = [f"{where} imports {top}.{'.'.join(rest)}" for where, top, rest in crossings(package)
               if rest and rest[0].startswith("_")]  # fmt: skip
    assert not private


def test_the_check_sees_a_private_import(tmp_path, monkeypatch):
    # the test can fail: a lazy private import inside a function is found
    (tmp_path / "synth").mkdir()
    (tmp_path / "synth" / "x.py").write_text("def f():\n    from tracking._track import track\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert [top for _, top, rest in crossings("synth")] == ["tracking"]
