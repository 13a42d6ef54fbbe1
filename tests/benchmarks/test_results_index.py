"""benchmarks/results/README.md indexes every measured data file: each file there has a
row, and each row names files that are there."""

import fnmatch
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results"
NAME = re.compile(r"`([^`/ ]+\.[a-z]+(?:\.gz)?)`")


def _indexed() -> list[str]:
    """The names (or `*` patterns) in the first column of the index's table."""
    names = []
    for line in (RESULTS / "README.md").read_text().splitlines():
        if line.startswith("| `"):
            names += NAME.findall(line.split(" | ")[0])
    return names


def _files() -> list[str]:
    return sorted(p.name for p in RESULTS.iterdir() if p.is_file() and p.name != "README.md")


def test_every_data_file_has_a_row_in_the_index():
    indexed = _indexed()
    missing = [f for f in _files() if not any(fnmatch.fnmatchcase(f, n) for n in indexed)]
    assert not missing, f"add a row to benchmarks/results/README.md for: {missing}"


def test_every_name_in_the_index_is_a_file():
    files = _files()
    absent = [n for n in _indexed() if not fnmatch.filter(files, n)]
    assert not absent, f"benchmarks/results/README.md names files that are not there: {absent}"


def test_data_files_are_named_by_date_what_and_card():
    bad = [
        f
        for f in _files()
        if not re.fullmatch(r"\d{4}-\d\d-\d\d-[a-z0-9-]+-(cpu|h100|h200)(-h200)?\.[a-z.]+", f)
    ]
    assert not bad, f"name these <date>-<what>-<card or cpu>.<ext>: {bad}"


def test_no_data_file_is_left_under_docs():
    docs = ROOT / "docs"
    left = [
        str(p.relative_to(docs))
        for p in docs.rglob("*")
        if p.is_file() and p.suffix not in (".md", ".png", ".svg")
    ]
    assert not left, f"measured data belongs in benchmarks/results/: {left}"


FEEDS = re.compile(r"`(docs/[a-z-]+\.md)`((?:, \"[^\"]+\")*)")


def test_every_section_the_index_says_a_file_feeds_is_in_that_doc():
    """A row's "feeds" names a doc and the sections of it (quoted) that read the file: each
    quoted name opens a heading of that doc (so a renamed section breaks the index here)."""
    wrong = []
    for line in (RESULTS / "README.md").read_text().splitlines():
        if not line.startswith("| `"):
            continue
        feeds = line.rsplit(" | ", 1)[-1]
        for doc, sections in FEEDS.findall(feeds):
            path = ROOT / doc
            if not path.is_file():
                wrong.append(f"{doc}: no such doc")
                continue
            headings = [h.lstrip("#").strip() for h in path.read_text().splitlines()
                        if h.startswith("#")]  # fmt: skip
            for section in re.findall(r"\"([^\"]+)\"", sections):
                if not any(h.startswith(section) for h in headings):
                    wrong.append(f'{doc}, "{section}"')
    assert not wrong, f"benchmarks/results/README.md names sections that are not there: {wrong}"
