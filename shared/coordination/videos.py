"""Videos of trained policies, best effort: each generation's best design and the final
top-K get one, rendered from the rollout their evaluation recorded; a lost video task is
sent again a bounded number of times."""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy import select
from sqlalchemy.orm import Session

from robomorph.shared.coordination.columns import aware, decode_picture
from robomorph.shared.coordination.outbox import Task, Timers, VideoTask
from robomorph.shared.db.models import DesignRow, DesignStatus, Evaluation, Run
from robomorph.shared.protocol.messages import VideoPayload
from robomorph.shared.runconfig import RunConfig

VIDEO_ATTEMPTS = 3  # video tasks sent per design at most (best effort, bounded)


def request_video(row: DesignRow, *, now: datetime) -> VideoTask:
    """A video task, remembered so the sweeper can send it again if it is lost."""
    row.video_requested_at = now
    row.video_attempts = (row.video_attempts or 0) + 1
    return VideoTask(row.id)


def video_tasks(
    s: Session, run: Run, config: RunConfig, rows, stats: dict, *, now: datetime
) -> list[Task]:
    """The generation's best evaluated design gets a video of its trained policy."""
    if not config.videos:
        return []
    scored = [r for r in rows if r.status == DesignStatus.EVALUATED and r.fitness is not None]
    if not scored:
        return []
    best = max(scored, key=lambda r: (r.fitness, -r.slot))
    return [] if best.has_video or best.video_requested_at else [request_video(best, now=now)]


def final_videos(
    s: Session, run: Run, config: RunConfig, state: dict, *, now: datetime
) -> list[Task]:
    """At the end, the final top-K (Q) get videos too."""
    if not config.videos:
        return []
    tasks: list[Task] = []
    for elite in state.get("q", []):
        row = s.scalars(
            select(DesignRow).where(
                DesignRow.run_id == run.id,
                DesignRow.generation == elite["generation"],
                DesignRow.slot == elite["slot"],
            )
        ).first()
        if (
            row is not None and not row.has_video and not row.video_requested_at
            and row.status == DesignStatus.EVALUATED
        ):  # fmt: skip
            tasks.append(request_video(row, now=now))
    return tasks


def video_payload(
    s: Session, design_row: int, *, even_if_stored: bool = False
) -> VideoPayload | None:
    """What a video task needs: the design, its terrain and the recorded rollout."""
    row = s.get(DesignRow, design_row)
    if row is None or (row.has_video and not even_if_stored) or not row.text:
        return None
    ev = s.scalars(select(Evaluation).where(Evaluation.design_row == row.id)).first()
    trajectory = (ev.result or {}).get("trajectory") if ev is not None else None
    if not trajectory:
        row.video_attempts = VIDEO_ATTEMPTS  # nothing to draw from: asking again won't help
        return None
    run = s.get(Run, row.run_id)
    return VideoPayload(
        design_row=row.id, design_text=row.text, config=run.config, trajectory=trajectory
    )


def record_video(s: Session, design_row: int, video_b64: str, *, now: datetime) -> bool:
    row = s.get(DesignRow, design_row, with_for_update=True)
    if row is None or row.has_video:
        return False  # a duplicate: the first video stays
    row.video = decode_picture(video_b64)
    row.updated_at = now
    return row.video is not None


def resend_lost_videos(s: Session, *, now: datetime, timers: Timers) -> list[Task]:
    """A video asked for but not stored within the generate time limit: its message or
    its worker was lost. Ask again, up to VIDEO_ATTEMPTS times in all."""
    stale = now - timedelta(seconds=timers.generate_timeout_s)
    rows = s.scalars(
        select(DesignRow).where(
            DesignRow.video_requested_at < stale,
            DesignRow.video_attempts < VIDEO_ATTEMPTS,
            DesignRow.video.is_(None),
            DesignRow.status == DesignStatus.EVALUATED,
        )
    ).all()
    return [request_video(row, now=now) for row in rows if aware(row.video_requested_at) < stale]
