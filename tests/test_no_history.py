"""What a user reads says what is true now: no issue numbers and no before/after story in
the README, the docs, any ``--help``, the scenarios' descriptions or any string the
packages print. History lives in CHANGELOG.md (not checked)."""

from __future__ import annotations

import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Phrases of a diary: an issue's number, and the words that narrate a change.
HISTORY = re.compile(
    r"\bissues?\s*#?\d+|\bbefore issue\b|\bused to\b|\bpreviously\b|"
    r"\bformerly\b|\bbefore/after\b|\b(this|that) (morning|afternoon|evening)\b|"
    r"\bthe (old|earlier) (plant|thruster|tether|solver|configuration|version)\b|"
    r"\bnot re-?run\b|\bwas not rerun\b|\b(since|until) 2026-\d\d-\d\d\b", re.I)


def _hits(text: str) -> list[str]:
    return [f"{n}: {line.strip()}" for n, line in enumerate(text.splitlines(), 1)
            if HISTORY.search(line)]


PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
         *sorted((ROOT / "tests" / "data" / "help").glob("*.txt"))]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_page_a_user_reads_tells_no_history(page):
    assert _hits(page.read_text()) == []


def _strings(path: Path) -> str:
    """Every string literal of a module (docstrings and messages), one per line."""
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
        if tok.type == tokenize.STRING:
            out.append(" ".join(tok.string.split()))
    return "\n".join(out)


MODULES = sorted(p for pkg in ("cosim", "regulator", "plant", "task", "paramspec")
                 for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("module", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_what_the_program_says_tells_no_history(module):
    """Messages, docstrings (help(), the FMUs' descriptions) and the scenarios' texts."""
    assert _hits(_strings(module)) == []


def test_the_check_finds_what_it_is_for():
    for diary in ("the plant before issue 13", "issue 15's target", "it used to crash",
                  "3.75x that morning", "measured on the old thruster", "not re-run since"):
        assert _hits(diary), diary
    for fine in ("checked before anything is written", "the issue of a step",
                 "a process that no longer runs",
                 "each run's JSON says where its CSV ends"):
        assert not _hits(fine), fine
