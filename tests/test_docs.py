"""Every document the code cites is in the repository: `docs/<name>.md` references in the sources,
tests, benchmarks, README and docs name files that exist, the design contracts (WIRE, LOG, THEORY,
PERFORMANCE, ARCHITECTURE) are cited from docs/ and never from outside the repository, and a
cited section of a contract (a THEORY number, a PERFORMANCE rule, a quoted section name) is one
the contract has. A clone must never cite a missing contract again (issue 24 item 5)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {".venv", "venv", "logs", "build", "dist", "__pycache__", "node_modules"}
CONTRACTS = ("WIRE", "LOG", "THEORY", "PERFORMANCE", "ARCHITECTURE")


def _sources() -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.startswith(".")
                       and not d.endswith(".egg-info")]
        out += [Path(dirpath) / f for f in filenames if f.endswith((".py", ".md", ".toml"))]
    return sorted(out)


SOURCES = _sources()
TEXTS = {p: p.read_text(encoding="utf-8", errors="replace") for p in SOURCES}
DOC_REF = re.compile(r"(?<![\w./-])docs/([\w./-]+?\.md)\b")
BARE_CONTRACT = re.compile(r"(?<![\w/.-])(" + "|".join(CONTRACTS) + r")\.md\b")


def _rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def _flat(text: str) -> str:
    """Comment markers and line breaks out, so a citation wrapped over lines reads as one."""
    return re.sub(r"\s*\n\s*(#\s*)?", " ", text)


def _headings(name: str) -> list[str]:
    text = (ROOT / "docs" / f"{name}.md").read_text(encoding="utf-8")
    return [ln.lstrip("#").strip().lower() for ln in text.splitlines() if ln.startswith("#")]


def test_the_scan_sees_the_sources():
    names = {_rel(p) for p in SOURCES}
    assert "README.md" in names and "pyproject.toml" in names
    assert "wire/wire.py" in names and "docs/DEVNOTES.md" in names
    assert not any(n.startswith(".venv") for n in names)


def test_every_cited_docs_file_exists():
    missing = []
    cited = set()
    for p, text in TEXTS.items():
        for m in DOC_REF.finditer(text):
            cited.add(m.group(1))
            if not (ROOT / "docs" / m.group(1)).is_file():
                missing.append(f"{_rel(p)}: docs/{m.group(1)}")
    assert not missing, "cited but not in the repository:\n" + "\n".join(sorted(set(missing)))
    # the contracts are among what the code cites
    assert {f"{c}.md" for c in CONTRACTS} <= cited


@pytest.mark.parametrize("name", CONTRACTS)
def test_each_contract_is_in_docs(name):
    p = ROOT / "docs" / f"{name}.md"
    assert p.is_file(), f"docs/{name}.md is cited by the code and must exist"
    assert len(p.read_text(encoding="utf-8").splitlines()) > 20


OUTSIDE = "shared" + "/design"      # the brief's folder beside the repository (split: not a citation)


def test_no_citation_points_outside_the_repository():
    bad = [f"{_rel(p)}:{i}: {ln.strip()}" for p, text in TEXTS.items()
           for i, ln in enumerate(text.splitlines(), 1) if OUTSIDE in ln]
    assert not bad, "\n".join(bad)


def test_bare_contract_names_exist_in_docs():
    # "WIRE.md" without the docs/ prefix (a section name such as "Where PX4's code corrects
    # WIRE.md", a printed label) still means the file in docs/
    names = {m.group(1) for text in TEXTS.values() for m in BARE_CONTRACT.finditer(text)}
    assert names <= set(CONTRACTS)
    for n in names:
        assert (ROOT / "docs" / f"{n}.md").is_file()


def _theory_sections() -> set[str]:
    secs = set()
    for h in _headings("THEORY"):
        m = re.match(r"(\d+(?:\.\d+)?)\.?\s", h)
        if m:
            secs.add(m.group(1))
    return secs


def test_cited_theory_sections_exist():
    secs = _theory_sections()
    assert {"0", "2.4", "3.4", "8.1", "9", "10"} <= secs
    bad = []
    # "docs/THEORY.md 2.4", "docs/THEORY.md sections 5-8", and the short form "THEORY 8.1"
    cite = re.compile(r"(?:docs/THEORY\.md,?|\bTHEORY) (?:sections? |item )?(\d+(?:\.\d+)?)"
                      r"(?:\s*-\s*(\d+(?:\.\d+)?))?")
    for p, text in TEXTS.items():
        for m in cite.finditer(_flat(text)):
            for s in filter(None, m.groups()):
                if s not in secs:
                    bad.append(f"{_rel(p)}: docs/THEORY.md {s}")
    assert not bad, "\n".join(bad)


def test_cited_performance_rules_exist():
    text = (ROOT / "docs" / "PERFORMANCE.md").read_text(encoding="utf-8")
    rules = {int(m.group(1)) for m in re.finditer(r"^(\d+)\. \*\*", text, re.M)}
    assert rules == set(range(1, len(rules) + 1)) and len(rules) >= 6
    bad = []
    cite = re.compile(r"docs/PERFORMANCE\.md,? (?:rules? )?(\d+)(?:\s*-\s*(\d+))?")
    for p, t in TEXTS.items():
        for m in cite.finditer(_flat(t)):
            for r in filter(None, m.groups()):
                if int(r) not in rules:
                    bad.append(f"{_rel(p)}: docs/PERFORMANCE.md rule {r}")
    assert not bad, "\n".join(bad)


def test_cited_contract_sections_exist():
    # docs/WIRE.md "Commands", docs/WIRE.md ("Security"), docs/ARCHITECTURE.md "Layers", ...
    cite = re.compile(r'docs/(WIRE|LOG|ARCHITECTURE|PERFORMANCE)\.md \(?"([^"]+)"')
    heads = {n: _headings(n) for n in ("WIRE", "LOG", "ARCHITECTURE", "PERFORMANCE")}
    bad, seen = [], 0
    for p, text in TEXTS.items():
        for m in cite.finditer(_flat(text)):
            seen += 1
            want = m.group(2).strip().lower().rstrip(".")
            if not any(want in h for h in heads[m.group(1)]):
                bad.append(f"{_rel(p)}: docs/{m.group(1)}.md \"{m.group(2)}\"")
    assert seen >= 3
    assert not bad, "cited sections the contract does not have:\n" + "\n".join(bad)


def test_cited_devnotes_sections_exist():
    # DEVNOTES "wire/", docs/DEVNOTES.md "Where PX4's code corrects WIRE.md", ... (a section
    # renamed or dropped must take its citations with it)
    cite = re.compile(r'(?:docs/DEVNOTES\.md|DEVNOTES),? (?:section )?\(?"([^"]+)"')
    heads = _headings("DEVNOTES")
    bad, seen = [], 0
    for p, text in TEXTS.items():
        for m in cite.finditer(_flat(text)):
            seen += 1
            want = m.group(1).strip().lower().rstrip(".")
            if not any(want in h for h in heads):
                bad.append(f"{_rel(p)}: DEVNOTES \"{m.group(1)}\"")
    assert seen >= 20
    assert not bad, "cited DEVNOTES sections that do not exist:\n" + "\n".join(sorted(set(bad)))
