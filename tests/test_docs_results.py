"""The manual and the results area keep their places: measurements live in benchmarks/results/
(each file listed in its index), docs/ holds no result files, every relative link resolves, and
no page, docstring or test tells the project's history by issue, item or session numbers."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted(RESULTS.glob("*.md"))]


def _anchors(page: Path) -> set[str]:
    """GitHub's heading anchors of a Markdown page."""
    out = set()
    for line in page.read_text().splitlines():
        if line.startswith("#"):
            out.add(re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-"))
    return out


def test_docs_hold_no_result_files():
    assert not sorted(p.name for p in (ROOT / "docs").glob("*.json"))


def test_every_result_file_is_in_the_index():
    index = (RESULTS / "README.md").read_text()
    missing = [p.name for p in RESULTS.iterdir() if p.name != "README.md" and f"]({p.name})" not in index]
    assert not missing, missing


def test_relative_links_resolve():
    bad = []
    for page in PAGES:
        for link in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if link.startswith(("http://", "https://", "mailto:")):
                continue
            path, _, anchor = link.partition("#")
            target = (page.parent / path).resolve() if path else page
            if not target.exists() or (anchor and target.suffix == ".md" and anchor not in _anchors(target)):
                bad.append(f"{page.relative_to(ROOT)}: {link}")
    assert not bad, bad


def test_no_history_by_numbers():
    pattern = re.compile(r"\b(issues?|items?|sessions?)\s+\d+\b|\bthis session\b", re.IGNORECASE)
    files = [*PAGES, *(ROOT / "pifhands").rglob("*.py"),
             *(ROOT / "tests").glob("*.py"), *(ROOT / "benchmarks").glob("*.py")]
    hits = [f"{f.relative_to(ROOT)}:{n}: {line.strip()[:100]}" for f in files
            for n, line in enumerate(f.read_text().splitlines(), 1) if pattern.search(line)]
    assert not hits, hits
