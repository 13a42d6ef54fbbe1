"""The torque-era headline table of docs/results.md is built from its sections' data files."""

import re
from pathlib import Path

from benchmarks import headline_tables
from benchmarks.tables import committed

ROOT = Path(__file__).resolve().parents[2]


def test_the_committed_headline_is_built_from_its_files():
    doc = (ROOT / "docs" / "results.md").read_text()
    index = (ROOT / "benchmarks" / "results" / "README.md").read_text()
    (block,) = headline_tables.blocks()
    text = committed(doc, block)
    assert text == block.text, "run: python benchmarks/headline_tables.py --write docs/results.md"
    assert doc.index(block.begin) < doc.index("## What did not work")  # the answer first
    for name in re.findall(r"\.\./benchmarks/results/([^)]+)\)", text):
        assert (ROOT / "benchmarks" / "results" / name).is_file() and name in index, name
    for anchor in headline_tables.SECTIONS.values():  # each link opens a heading
        assert f"]({anchor})" in text


def test_the_higher_mean_is_bold_and_the_interval_is_students_t():
    theirs, ours = [0.01, 0.02, 0.03], [0.0, 0.01]
    assert headline_tables._pair(theirs, ours, ", CPU") == [
        "**0.020 ± 0.025** (3)",
        "0.005 ± 0.064 (2, CPU)",
    ]
