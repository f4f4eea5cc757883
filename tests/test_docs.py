"""A clone without anything beside it can read its own contracts: links and names resolve."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

import fitting

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# Markdown links [text](target) whose target is a file of the repository (not a web page).
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)\s]*)?\)")


def _anchors(path):
    """GitHub-style anchors of the headings of a Markdown file."""
    out = set()
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            title = re.sub(r"[^\w\- ]", "", title)
            out.add(title.replace(" ", "-"))
    return out


def _prose(path):
    """The text of a Markdown file without its code blocks (where brackets are maths)."""
    keep, fenced = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and not line.startswith("    "):
            keep.append(line)
    return "\n".join(keep)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_resolves_inside_the_repository(doc):
    text = _prose(doc)
    for target, anchor in LINK.findall(text):
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        path = (doc.parent / target).resolve()
        assert path.is_file(), f"{doc.name}: link to {target} does not exist"
        assert ROOT in path.parents, f"{doc.name}: link to {target} leaves the repository"
        if anchor:
            assert anchor[1:] in _anchors(path), f"{doc.name}: no heading {anchor} in {target}"


def _repository_texts():
    """Docs, package sources and help texts users get (tests may name the data folder)."""
    files = list(DOCS)
    for package in ("fitting", "tracking", "synth", "stabfit"):
        files += sorted((ROOT / package).glob("*.py"))
    return files


def test_docs_and_messages_never_point_outside_the_repository():
    # the design notes the project started from are not shipped; the docs carry what users need
    for path in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))):
        text = path.read_text(encoding="utf-8")
        assert "DESIGN.md" not in text and "../shared" not in text, path.name
    for path in (ROOT / "stabfit").glob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "DESIGN.md" not in text and "../shared" not in text, path.name


def test_contracts_page_names_every_effect_with_its_parameters():
    text = (ROOT / "docs" / "contracts.md").read_text(encoding="utf-8")
    for name, effect in fitting.EFFECTS.items():
        stem = re.sub(r"_(pitch|yaw)$", "", name)
        assert name in text or f"`{stem}_pitch` / `_yaw`" in text, name
        for parameter in effect.parameters:
            symbol = parameter.name.split(".", 1)[1]
            assert symbol in text, f"{parameter.name} missing from docs/contracts.md"


def test_help_reads_the_vocabulary_from_the_registry_without_numerical_imports():
    # the help lists the registry's names; reading them must not load numpy, scipy or numba
    code = (
        "import sys\nfrom stabfit._help import effect_names\nprint(effect_names())\n"
        "print(','.join(m for m in ('numpy', 'scipy', 'numba') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    names, heavy = out.stdout.splitlines()
    assert names.split(", ") == sorted(fitting.EFFECTS)
    assert heavy == ""


@pytest.mark.parametrize("command", ["synth", "fit"])
def test_help_lists_the_effect_names(command):
    out = subprocess.run(
        [sys.executable, "-m", "stabfit", command, "--help"],
        capture_output=True,
        text=True,
        check=True,
        env={"COLUMNS": "400", "PATH": ""},
    ).stdout
    for name in fitting.EFFECTS:
        assert name in out, f"stabfit {command} --help does not list {name}"
    assert "docs/contracts.md" in out


def _rows(path):
    """The table rows of a Markdown page: first cell (backticks dropped) -> the whole row."""
    out = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("| "):
            out.setdefault(line.split("|")[1].strip().replace("`", ""), []).append(line)
    return out


def test_vocabulary_tables_follow_the_registry():
    # every effect of the registry has its row in the vocabulary tables (its parameters
    # named), its scenario in synth's table, and its minimum detectable magnitude, as the
    # registry declares it, in the diagnosis page's measured table
    diagnosis = _rows(ROOT / "docs" / "diagnosis.md")
    scenarios = _rows(ROOT / "docs" / "synth.md")
    for name, effect in fitting.EFFECTS.items():
        stem = re.sub(r"_(pitch|yaw)$", "", name)
        keys = (name, f"{stem}_pitch / _yaw")
        vocabulary = [row for key in keys for row in diagnosis.get(key, [])]
        assert vocabulary, f"docs/diagnosis.md has no vocabulary row for {name}"
        for parameter in effect.parameters:
            symbol = parameter.name.split(".", 1)[1]
            assert any(symbol in row for row in vocabulary), (name, symbol)
        assert any(key in scenarios for key in keys), f"docs/synth.md has no scenario {name}"
        measured = [row for row in diagnosis.get(name, []) if "minimum" not in row]
        threshold = f"{effect.detection.threshold:g}"
        assert any(row.split("|")[3].strip().startswith(threshold) for row in measured), (
            f"docs/diagnosis.md: {name}'s minimum detectable magnitude is not {threshold}"
        )
