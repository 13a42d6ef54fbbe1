"""The GPU benchmark's batch mode, run as on the device but on the CPU with MPPI (no JAX
compile): jobs go through real warm evaluator processes, results and throughput are
written, and --resume runs only what is missing."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _bench(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "benchmarks/gpu_design.py", "--panel", "--controller", "mppi",
           "--presets", "smoke", "--slots", "2", *args]  # fmt: skip
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_batch_through_evaluator_slots_then_resume(tmp_path):
    out = tmp_path / "bench.json"
    first = _bench("--designs", "sampled-1", "--out", str(out))
    assert first.returncode == 0, first.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["device"] == "cpu" and report["designs"] == ["sampled-1"]
    [row] = report["results"]
    assert row["status"] == "ok" and row["fitness"] is not None and row["slot"] in (0, 1)
    assert report["batch"]["jobs"] == 1 and report["batch"]["gpu_s_per_design"] > 0

    out2 = tmp_path / "bench2.json"
    again = _bench("--designs", "sampled-1,sampled-5", "--out", str(out2), "--resume", str(out))
    assert again.returncode == 0, again.stderr[-2000:]
    report = json.loads(out2.read_text())
    assert [r["design"] for r in report["results"]] == ["sampled-1", "sampled-5"]
    assert report["results"][0] == row  # kept, not run again
    assert [c["jobs"] for c in report["calls"]] == [1, 1]
    assert report["batch_total"]["jobs"] == 2


def test_resume_refuses_a_file_made_with_other_settings(tmp_path):
    out = tmp_path / "bench.json"
    out.write_text(json.dumps({"presets": ["paper"], "variants": [{}], "results": []}))
    r = _bench("--designs", "sampled-1", "--resume", str(out))
    assert r.returncode != 0 and "other presets or variants" in r.stderr


def test_unknown_design_names_the_valid_ones():
    r = _bench("--designs", "robogrammar-moon")
    assert r.returncode != 0 and "robogrammar-flat" in r.stderr
