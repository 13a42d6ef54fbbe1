"""The load benchmark (benchmarks/load.py) runs end to end at a small size: a run
completes under concurrent pollers and every measurement is produced. The figures at
full size are recorded in docs/benchmarks.md, not asserted here."""

from benchmarks.load import run_load
from tests.conftest import redis_url


def test_load_benchmark_small(postgres_db_url, tmp_path):
    result = run_load(
        database_url=postgres_db_url, redis_url=redis_url(2), population=6,
        generations=3, pollers=4, gpu_workers=2, slots=2, time_limit=180, log_dir=tmp_path,
    )  # fmt: skip
    assert result["status"] == "completed"
    assert result["status_requests"] > 20 and result["poll_errors"] == 0
    assert result["status_p99_ms"] is not None
    assert result["barrier_to_next_task_s"]["n"] == 2
