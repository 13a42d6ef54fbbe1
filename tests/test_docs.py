"""The README and docs/ link only to files and sections that exist, so a headline figure
stays two clicks from its command and data file."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    lines = path.read_text().splitlines()
    return {_anchor(line.lstrip("#")) for line in lines if line.startswith("#")}


def _broken(doc: Path) -> list[str]:
    broken = []
    for target in LINK.findall(doc.read_text()):
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        path, _, anchor = target.partition("#")
        file = (doc.parent / path).resolve() if path else doc
        if not file.exists():
            broken.append(target)
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(target)
    return broken


def test_every_link_in_the_docs_reaches_a_file_and_section():
    broken = {doc.name: b for doc in DOCS if (b := _broken(doc))}
    assert not broken, f"links to files or sections that do not exist: {broken}"


def test_the_readme_links_the_headline_sections():
    readme = (ROOT / "README.md").read_text()
    assert "docs/benchmarks.md#what-a-design-costs" in readme
    assert "docs/results.md#do-our-designs-beat-robogrammars" in readme
