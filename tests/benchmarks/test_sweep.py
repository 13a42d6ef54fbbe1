"""The slot sweep's report: figures from the committed H100 pass, a pass made here by the
real batch benchmark, the markdown block kept single, and bad input named."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
H100_S8 = ROOT / "benchmarks" / "results" / "2026-12-13-slot-sweep-paper-s8-h100.json"


def _sweep(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "benchmarks/sweep.py", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_the_committed_h100_pass_and_its_reference_designs(tmp_path):
    out = tmp_path / "sweep.json"
    r = _sweep(str(H100_S8), "--json", str(out))
    assert r.returncode == 0, r.stderr
    [p] = json.loads(out.read_text())["passes"]
    raw = json.loads(H100_S8.read_text())
    assert p["card"] == "NVIDIA H100 80GB HBM3" and p["slots"] == 8 and p["presets"] == ["paper"]
    assert (
        p["planned"] == 32
        and p["finished"] == len(raw["results"])
        and p["calls"] == len(raw["calls"])
    )
    wall = sum(c["wall_s"] for c in raw["calls"])
    assert p["wall_s"] == round(wall, 1)
    assert p["gpu_s_per_design"] == round(wall / sum(c["jobs"] for c in raw["calls"]), 1)
    assert p["complete"] is (p["finished"] == 32)
    fast = sum(1 for row in raw["results"] if row["compile_s"] < 20)
    assert (
        p["cached_jobs"] == fast and fast >= 1
    )  # sampled-16 is sampled-3: its programs were cached
    reference = json.loads(
        (ROOT / "benchmarks" / "results" / "2026-12-13-reference-sac-paper-h100.json").read_text()
    )["trainings"]
    refs = {e["design"]: e for e in p["reference_designs"]}
    assert set(refs) == set(reference)
    for name, e in refs.items():
        lo, hi = min(reference[name]), max(reference[name])
        assert e["reference_range"] == [lo, hi] and e["inside"] is (lo <= e["fitness"] <= hi)
        assert e["same_card"] is True
    assert "| NVIDIA H100 80GB HBM3 | paper | 8 |" in r.stdout


def test_a_pass_made_by_the_batch_benchmark_here(tmp_path):
    bench = tmp_path / "cpu-s2.json"
    made = subprocess.run(
        [sys.executable, "benchmarks/gpu_design.py", "--panel", "--controller", "mppi", "--presets", "smoke",
         "--slots", "2", "--designs", "sampled-1,robogrammar-flat", "--out", str(bench)],
        cwd=ROOT, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr[-2000:]
    out = tmp_path / "sweep.json"
    r = _sweep(str(bench), "--json", str(out))
    assert r.returncode == 0, r.stderr
    [p] = json.loads(out.read_text())["passes"]
    assert p["card"] == "cpu" and p["slots"] == 2 and p["planned"] == 2 and p["finished"] == 2
    assert p["complete"] and p["calls"] == 1 and p["cut_calls"] == 0 and p["gpu_s_per_design"] > 0
    [flat] = p["reference_designs"]
    assert (
        flat["design"] == "robogrammar-flat" and flat["same_card"] is False
    )  # the range is an H100's
    assert "range from another card" in r.stdout


def test_the_markdown_block_is_appended_once_then_replaced(tmp_path):
    md = tmp_path / "benchmarks.md"
    md.write_text("# Benchmarks\n\nearlier text\n")
    for _ in range(2):
        r = _sweep(str(H100_S8), "--write", str(md))
        assert r.returncode == 0, r.stderr
    text = md.read_text()
    assert text.startswith("# Benchmarks\n\nearlier text\n")
    assert (
        text.count("<!-- slot-sweep:begin -->") == 1 and text.count("<!-- slot-sweep:end -->") == 1
    )
    assert text.count("| NVIDIA H100 80GB HBM3 | paper | 8 |") == 1
    md.write_text(text + "\nlater text\n")
    assert _sweep(str(H100_S8), "--write", str(md)).returncode == 0
    assert md.read_text().endswith("later text\n") and md.read_text().count("slot-sweep:begin") == 1


def test_bad_input_is_named_and_nothing_is_overwritten(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    r = _sweep(str(bad))
    assert r.returncode == 2 and f"pass file {bad}: not JSON" in r.stderr
    mixed = json.loads(H100_S8.read_text())
    mixed["calls"][0]["slots"] = 4
    two = tmp_path / "mixed.json"
    two.write_text(json.dumps(mixed))
    r = _sweep(str(two))
    assert r.returncode == 2 and "different slot counts [4, 8]" in r.stderr
    md = tmp_path / "half.md"
    md.write_text("text\n<!-- slot-sweep:begin -->\nno end marker\n")
    before = md.read_text()
    r = _sweep(str(H100_S8), "--write", str(md))
    assert r.returncode == 2 and "only one of the markers" in r.stderr and md.read_text() == before
    r = _sweep(str(H100_S8), "--reference", str(tmp_path / "missing.json"))
    assert r.returncode == 2 and "reference file" in r.stderr and "cannot be read" in r.stderr


def test_the_committed_tables_are_built_from_the_committed_passes():
    """The slot-sweep table and the cost headline of docs/benchmarks.md are the passes'."""
    from benchmarks import sweep

    reference = sweep.load_reference(sweep.REFERENCE_FILE)
    passes = [sweep.summarize(f, reference) for f in sweep.default_passes()]
    assert {p["slots"] for p in passes} == {1, 2, 4, 8}
    doc = (ROOT / "docs" / "benchmarks.md").read_text()
    run = (
        "run: python benchmarks/sweep.py --write docs/benchmarks.md "
        "--json benchmarks/results/2026-12-23-slot-sweep-summary-h100-h200.json"
    )
    for begin, end, table in (
        (sweep.BEGIN, sweep.END, sweep.markdown(passes, sweep._shown(sweep.REFERENCE_FILE))),
        (sweep.HEADLINE_BEGIN, sweep.HEADLINE_END, sweep.headline(passes)),
    ):
        committed = doc.partition(begin)[2].partition(end)[0].lstrip("\n")
        assert committed == table, run
    assert (
        "| NVIDIA H100 80GB HBM3 | paper | 4 | 32 of 32 | **41.0** | 11.0× less | 4.5× less |"
        in doc
    )


def test_the_cost_headline_is_written_only_where_its_markers_are(tmp_path):
    md = tmp_path / "benchmarks.md"
    md.write_text("# Benchmarks\n")
    assert _sweep(str(H100_S8), "--write", str(md)).returncode == 0
    assert "cost-headline" not in md.read_text()
    md.write_text("# Benchmarks\n<!-- cost-headline:begin -->\nold\n<!-- cost-headline:end -->\n")
    assert _sweep(str(H100_S8), "--write", str(md)).returncode == 0
    text = md.read_text()
    assert (
        "old" not in text and "| NVIDIA H100 80GB HBM3 | paper | 8 | 32 of 32 | **41.3** |" in text
    )
