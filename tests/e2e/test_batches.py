"""End to end, batch-aware dispatch (issue 41): a GPU worker started with `--batch 4`
(a real Celery worker on real Redis and Postgres) trains the queued designs of one
topology four at a time, each an attempt of its own with its own result; so it does with
`--batch-fit --compile-ahead` (synthetic designs fit any memory and compile nothing, so
the sizes are the same: what runs here is the fit and the peek through the service)."""

import re

import pytest
from sqlalchemy import select, update

from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.db.models import DesignRow, Evaluation

RUN = {
    "terrain": "flat", "controller": "sac", "preset": "smoke", "evaluator": "synthetic",
    "sim_overrides": {"synthetic_seconds": 0.2},
    "evolution": {"generator": "mutation", "generations": 1, "population": 8, "k": 2, "seed": 21},
}  # fmt: skip


@pytest.mark.parametrize("flags", [(), ("--batch-fit", "--compile-ahead")], ids=["fixed", "fit"])
def test_a_batch_worker_trains_queued_designs_of_one_topology_together(
    service, postgres_db_url, flags
):
    service.coordinator()
    service.generate_worker()
    run_id = service.api("POST", "/v1/runs", json=RUN).json()["id"]
    sessions = make_session_factory(engine := make_engine(postgres_db_url))
    try:

        def evaluations():
            with sessions() as s:
                return s.scalars(select(Evaluation).order_by(Evaluation.id)).all()

        # no GPU worker yet: every proposal waits queued; then one topology key for all
        # (the generator's children rarely share one; the key only groups work)
        service.wait(lambda: len(evaluations()) >= 6 and all(
            r["status"] != "pending" for r in service.api("GET", f"/v1/runs/{run_id}/designs").json()["items"]
        ), 90, "every proposal recorded")  # fmt: skip
        with sessions() as s:
            s.execute(update(DesignRow).where(DesignRow.run_id == run_id).values(topology="ab" * 8))
            s.commit()
        service.gpu_worker("cpu0", 1, "--batch", "4", *flags)
        run = service.wait_run(run_id, timeout=120)
        evs = evaluations()
    finally:
        engine.dispose()
    assert run["status"] == "completed"
    assert all(e.status == "done" and e.attempt == 1 and e.worker == "cpu0" for e in evs)
    assert all([h["outcome"] for h in e.history] == ["ok"] for e in evs)
    batches = [[int(i) for i in m.split(", ")] for m in re.findall(
        r"evaluations \[([\d, ]+)\] trained as one batch", service.logs())]  # fmt: skip
    assert sorted(i for b in batches for i in b) == [e.id for e in evs]  # all, once each
    assert max(len(b) for b in batches) == 4
    if flags:
        assert "batches of 4 of its topology fit in memory" in service.logs()
        logs = service.logs()
        assert "no batch peeks" not in logs and "no compile ahead" not in logs  # peeks answered
