"""benchmarks/proposals.py, embedded, at a small size: every proposal recorded, the
server's calls in flight as the run's window allows, and the report's figures."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_benchmark_reports_when_a_generations_proposals_are_queued(tmp_path):
    out = tmp_path / "proposals.json"
    done = subprocess.run(
        [sys.executable, "benchmarks/proposals.py", "--modes", "embedded", "--delay", "0.5",
         "--population", "6", "--in-flight", "3", "--old", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    assert report["command"].startswith("python benchmarks/proposals.py") and report["date"]
    new, old = report["rows"]
    assert (new["proposals_in_flight"], new["max_requests_in_flight"]) == (3, 3)
    assert (old["behaviour"], old["max_requests_in_flight"]) == ("old", 4)
    for row in (new, old):
        assert row["requests"] == 6 and len(row["recorded_s"]) == 6
        assert row["all_recorded_s"] == max(row["recorded_s"]) >= 0.5
