"""The embedded runner: a whole run in one process on a SQLite file, which it holds
against a second runner while it lives."""

import pytest

from shared.coordination.embedded import EmbeddedRunner
from shared.coordination.runs import StateError, get_run
from shared.db.engine import make_engine, make_session_factory
from shared.errors import RoboMorphError
from tests.coordination.bench import config


@pytest.fixture
def db_url(tmp_path):
    return f"sqlite:///{tmp_path / 'run.db'}"


def test_a_run_goes_to_the_end_and_says_so_as_it_goes(db_url):
    events = []
    runner = EmbeddedRunner(db_url, on_event=events.append, worker_name="here")
    try:
        (run_id,) = runner.create([config(generations=2, population=2)])
        runner.run([run_id])
    finally:
        runner.close()
    kinds = [e.kind for e in events]
    assert kinds.count("proposal") == 4 and kinds.count("generation") == 2
    assert {e.run_id for e in events} == {run_id}
    assert events[-1].kind == "generation" and events[-1].data["status"] == "completed"
    engine = make_engine(db_url)
    with make_session_factory(engine)() as s:
        run = get_run(s, run_id)
        assert run.status == "completed" and run.best_fitness is not None
    engine.dispose()


def test_a_second_runner_on_the_same_file_is_refused_until_the_first_closes(db_url):
    first = EmbeddedRunner(db_url)
    with pytest.raises(RoboMorphError) as refused:
        EmbeddedRunner(db_url)
    assert refused.value.code == "database_in_use"
    first.close()
    EmbeddedRunner(db_url).close()


def test_a_completed_run_cannot_be_resumed(db_url):
    runner = EmbeddedRunner(db_url)
    try:
        (run_id,) = runner.create([config(generations=1, population=1)])
        runner.run([run_id])
        with pytest.raises(StateError, match="completed"):
            runner.resume([run_id])
    finally:
        runner.close()


def test_slots_must_be_at_least_one(db_url):
    with pytest.raises(ValueError, match="at least 1"):
        EmbeddedRunner(db_url, slots=0)
