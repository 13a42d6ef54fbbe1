"""Video tasks: lost ones are sent again a bounded number of times; one that cannot be
made is not asked for again; the first video stored stays."""

import base64

from sqlalchemy import select

from robomorph.shared.coordination import outbox, sweeper, videos
from robomorph.shared.db.models import DesignRow
from tests.coordination.bench import TIMERS, add_worker, config, drive, start, tx


def _videos_sent(tasks):
    return sorted(t.design_row for t in tasks if isinstance(t, outbox.VideoTask))


def test_lost_video_tasks_are_sent_again_a_bounded_number_of_times(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=2))
    drive(sessions, clock, tasks)  # every video task is "lost": drive() never runs one
    with sessions() as s:
        asked = sorted(
            r.id
            for r in s.scalars(select(DesignRow).where(DesignRow.run_id == run_id))
            if r.video_requested_at
        )
        assert asked and all(s.get(DesignRow, i).video_attempts == 1 for i in asked)
    assert (
        _videos_sent(tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))) == []
    )  # not yet
    for attempt in (2, 3):
        clock.advance(TIMERS.generate_timeout_s + 1)
        assert (
            _videos_sent(tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS)))
            == asked
        )
        with sessions() as s:
            assert all(s.get(DesignRow, i).video_attempts == attempt for i in asked)
    clock.advance(TIMERS.generate_timeout_s + 1)
    assert (
        _videos_sent(tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))) == []
    )  # bounded


def test_a_video_that_cannot_be_made_is_not_asked_for_again(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=1))
    drive(sessions, clock, tasks)
    with sessions() as s:
        asked = [
            r.id
            for r in s.scalars(select(DesignRow).where(DesignRow.run_id == run_id))
            if r.video_requested_at
        ]
    assert asked
    for row in asked:  # the video worker asks for its payload: no rollout was recorded
        assert tx(sessions, lambda s, row=row: videos.video_payload(s, row)) is None
    clock.advance(TIMERS.generate_timeout_s + 1)
    assert _videos_sent(tx(sessions, lambda s: sweeper.sweep(s, now=clock(), timers=TIMERS))) == []


def test_the_first_video_stored_stays(sessions, clock):
    add_worker(sessions, clock)
    run_id, tasks = start(sessions, clock, config(population=2, generations=1))
    drive(sessions, clock, tasks)
    with sessions() as s:
        row_id = s.scalars(select(DesignRow.id).where(DesignRow.run_id == run_id)).first()
    first, second = (base64.b64encode(b).decode() for b in (b"first", b"second"))
    assert tx(sessions, lambda s: videos.record_video(s, row_id, first, now=clock()))
    assert not tx(sessions, lambda s: videos.record_video(s, row_id, second, now=clock()))
    assert not tx(sessions, lambda s: videos.record_video(s, 10**9, first, now=clock()))
    with sessions() as s:
        assert s.get(DesignRow, row_id).video == b"first"
