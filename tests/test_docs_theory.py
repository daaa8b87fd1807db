"""The theory pages the code cites exist, and docs/theory/index.md lists every page."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
THEORY = ROOT / "docs" / "theory"
CITATION = re.compile(r"docs/theory/([\w.-]*)")
PAGE = re.compile(r"[\w-]+\.md")


def _citations() -> dict[str, list[str]]:
    """Cited names after ``docs/theory/`` in the vlab package -> where (file:line)."""
    cited: dict[str, list[str]] = {}
    for path in sorted((ROOT / "vlab").rglob("*")):
        if not path.is_file() or path.suffix not in {".py", ".toml", ".md", ".txt"}:
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for m in CITATION.finditer(line):
                name = m.group(1).rstrip(".")  # a citation may end a sentence
                cited.setdefault(name, []).append(f"{path.relative_to(ROOT)}:{n}")
    return cited


def _pages() -> set[str]:
    return {p.name for p in THEORY.glob("*.md")}


def test_every_cited_theory_page_exists():
    cited = _citations()
    assert cited, "no docs/theory/ citation found in vlab/: the check would be vacuous"
    malformed = {name: where for name, where in cited.items() if not PAGE.fullmatch(name)}
    assert not malformed, f"citations of docs/theory/ that name no .md page: {malformed}"
    missing = {name: where for name, where in cited.items() if name not in _pages()}
    assert not missing, f"cited theory pages that do not exist: {missing}"


def test_index_lists_every_page():
    index = (THEORY / "index.md").read_text(encoding="utf-8")
    linked = set(re.findall(r"\]\(([^)#\s]+)", index))
    pages = _pages() - {"index.md"}
    assert pages, "docs/theory has no pages besides index.md"
    unlisted = sorted(pages - linked)
    assert not unlisted, f"docs/theory/index.md does not link: {unlisted}"
    dangling = sorted(t for t in linked if not (THEORY / t).is_file())
    assert not dangling, f"docs/theory/index.md links to missing pages: {dangling}"
