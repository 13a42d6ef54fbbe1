"""benchmarks/early_stop.py on a batch file: rank agreement of each training-curve point
with the final fitness, and which final top designs a keep-the-best rule would stop."""

import json
import subprocess
import sys
from pathlib import Path

from benchmarks.early_stop import analyse, jobs_from, spearman

ROOT = Path(__file__).resolve().parents[2]


def _job(name, fitness, curve, status="ok"):
    steps = [0, 250, 500, 750, 1000]
    return {"design": name, "status": status, "fitness": fitness,
            "training_curve": [[s, v] for s, v in zip(steps, curve, strict=True)]}  # fmt: skip


def _batch(tmp_path) -> Path:
    jobs = [
        _job("a", 0.9, [0, 1, 9, 9, 9]),   # best at the end, slow start
        _job("b", 0.8, [0, 8, 8, 8, 8]),
        _job("c", 0.1, [0, 7, 1, 1, 1]),   # early promise, fades
        _job("d", 0.0, [0, 6, 0, 0, 0]),
        _job("e", -0.1, [0, 0, -1, -1, -1]),
        _job("f", -0.2, [0, -1, -2, -2, -2]),
        _job("g", 5.0, [0, 0, 0, 0, 0], status="failed"),  # not counted
        _job("a", 0.1, [0, 0, 0, 0, 0]),  # the same design again: first job counts
    ]  # fmt: skip
    path = tmp_path / "batch.json"
    path.write_text(json.dumps({"results": jobs}))
    return path


def test_rules_that_would_stop_a_final_top_design_are_named(tmp_path):
    jobs = jobs_from([_batch(tmp_path)])
    assert [j["design"] for j in jobs] == ["a", "b", "c", "d", "e", "f"]
    report = analyse(jobs, keep=0.5, top=2)
    assert report["top_designs"] == ["a", "b"]
    by_step = {p["env_steps"]: p for p in report["points"]}
    assert by_step[250]["top_stopped"] == ["a"]  # 'a' was 4th of 6 at 250 steps
    assert by_step[500]["top_stopped"] == [] and by_step[500]["spearman"] == 1.0
    assert by_step[500]["steps_saved"] == 0.25  # half the designs skip half their steps
    assert 1000 not in by_step  # the last point is the end of training


def test_spearman_is_rank_correlation():
    assert spearman([1, 2, 3], [10, 200, 3000]) == 1.0
    assert spearman([1, 2, 3], [3, 2, 1]) == -1.0


def test_cli_prints_a_table(tmp_path):
    out = tmp_path / "report.json"
    r = subprocess.run([sys.executable, "benchmarks/early_stop.py", str(_batch(tmp_path)),
                        "--top", "2", "--out", str(out)], cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "| 250 |" in r.stdout and json.loads(out.read_text())["designs"] == 6
    bad = subprocess.run([sys.executable, "benchmarks/early_stop.py", str(_batch(tmp_path)), "--keep", "0"],
                         cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    assert bad.returncode != 0 and "--keep" in bad.stderr
