"""The embedded default: a whole evolution in one process, on SQLite, no broker.

Same schema, same scheduler transactions and same domain functions as the service; only
the transport differs: tasks go to in-process executors instead of Celery queues. Design
generation runs in a thread for each proposal a run's window may have in flight (`window`;
an LLM call is I/O). Evaluations run one at a time in this process with `slots=1`; with
`slots=S` up to S at once, each in its own warm evaluator process (the GPU worker's: on a
GPU, slots keep the card busy while other slots compile). JAX is never forked here. The
database can be served afterwards with `robomorph serve --db FILE`.

A runner on a SQLite file holds an exclusive lock on `FILE.lock` while it lives, so a
second runner on the same file is refused, and `resume` knows that whatever the file
says is in flight belongs to a process that is gone.
"""

from __future__ import annotations

import fcntl
import os
import socket
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from datetime import UTC, datetime
from queue import SimpleQueue

from sqlalchemy.orm import Session, sessionmaker

from robomorph.shared.coordination import (
    attempts,
    lifecycle,
    outbox,
    proposals,
    runs,
    sweeper,
    videos,
    window,
    worker_registry,
)
from robomorph.shared.coordination.evaluation import evaluate_payload, render_design_video
from robomorph.shared.coordination.evaluator_process import EvaluatorProcess
from robomorph.shared.coordination.generation import generate_proposal
from robomorph.shared.coordination.rendering import RenderThread
from robomorph.shared.db.engine import make_engine, make_session_factory, migrate, sqlite_path
from robomorph.shared.db.models import Run, RunStatus
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.llm.endpoints import LLMEndpoint
from robomorph.shared.queues import gpu_queue
from robomorph.shared.runconfig import RunConfig


def _now() -> datetime:
    return datetime.now(UTC)


@dataclass
class EmbeddedEvent:
    kind: str  # "generation" | "proposal" | "evaluation" | "progress" | "run"
    run_id: str
    data: dict = field(default_factory=dict)


class EmbeddedRunner:
    """Drives runs to completion. `endpoints`: the LLM endpoints its runs may call (default:
    `LLMGenerator`'s); `proposals_in_flight_max` caps each run's proposals in flight."""

    def __init__(
        self,
        database_url: str,
        *,
        proposals_in_flight_max: int = outbox.Timers.proposals_in_flight_max,
        on_event: Callable[[EmbeddedEvent], None] | None = None,
        worker_name: str | None = None,
        slots: int = 1,
        endpoints: Mapping[str, LLMEndpoint] | None = None,
    ) -> None:
        if slots < 1:
            raise ValueError(f"slots must be at least 1, got {slots}")
        self._lock = _lock_database(database_url)
        try:
            migrate(database_url)
        except BaseException:
            if self._lock is not None:
                os.close(self._lock)
            raise
        self._engine = make_engine(database_url)
        self._sessions: sessionmaker[Session] = make_session_factory(self._engine)
        self._pool = ThreadPoolExecutor(max_workers=1)  # generate and video tasks: see `run`
        self._on_event = on_event or (lambda e: None)
        self._render = RenderThread()  # pictures and videos: GL contexts belong to a thread
        self._endpoints = endpoints
        self.worker = worker_name or f"embedded@{socket.gethostname()}"
        self.slots = slots
        # S > 1: S threads; each evaluation takes a free evaluator process (started on
        # first use, warm after) and gives it back
        self._eval_pool = None
        self._evaluators: list[EvaluatorProcess] = []
        self._free: SimpleQueue[EvaluatorProcess] = SimpleQueue()
        if slots > 1:
            self._eval_pool = ThreadPoolExecutor(max_workers=slots, thread_name_prefix="evaluate")
            self._evaluators = [EvaluatorProcess() for _ in range(slots)]
            for evaluator in self._evaluators:
                self._free.put(evaluator)
        # the evaluator is a worker with `slots` slots: the same dispatch rules apply
        days = 10 * 24 * 3600
        self._timers = outbox.Timers(lease_s=days, dispatch_timeout_s=days, worker_offline_s=days,
                                     proposals_in_flight_max=proposals_in_flight_max)  # fmt: skip

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        if self._eval_pool is not None:
            self._eval_pool.shutdown(wait=True)
        for evaluator in self._evaluators:
            evaluator.close()
        self._render.close()
        self._engine.dispose()
        if self._lock is not None:
            os.close(self._lock)  # closing the descriptor releases the lock
            self._lock = None

    def _tx(self, fn):
        with self._sessions() as s:
            out = fn(s)
            s.commit()
            return out

    def create(self, configs: list[RunConfig]) -> list[str]:
        return [self._tx(lambda s, c=c: runs.create_run(s, c, now=_now()).id) for c in configs]

    def run(self, run_ids: list[str]) -> None:
        self._tx(
            lambda s: worker_registry.register_worker(
                s,
                name=self.worker,
                kind="gpu",
                queue=gpu_queue(self.worker),
                slots=self.slots,
                host=socket.gethostname(),
                device="local",
                now=_now(),
            )  # fmt: skip
        )
        self._pool.shutdown(wait=True)  # a thread for each proposal in flight, one for videos
        limits = self._tx(lambda s: [window.in_flight_limit(runs.run_config(runs.get_run(s, r)), self._timers) for r in run_ids])  # fmt: skip
        self._pool = ThreadPoolExecutor(sum(limits) + 1, thread_name_prefix="generate")
        tasks: deque[outbox.Task] = deque()
        for run_id in run_ids:
            tasks.extend(self._tx(lambda s, r=run_id: self._start_or_resume(s, r)))
        pending: list[Future] = []
        while True:
            # generation tasks go to the pool; their results come back as new tasks
            while tasks:
                task = tasks.popleft()
                if isinstance(task, outbox.GenerateTask):
                    pending.append(self._pool.submit(self._generate, task))
                elif isinstance(task, outbox.VideoTask):
                    pending.append(self._pool.submit(self._video, task))
                elif self._eval_pool is not None:
                    pending.append(self._eval_pool.submit(self._evaluate, task))
                else:
                    tasks.extend(self._evaluate(task))
            done = [f for f in pending if f.done()]
            pending = [f for f in pending if not f.done()]
            for f in done:
                tasks.extend(f.result())
            if tasks:
                continue
            if pending:
                wait(pending, return_when=FIRST_COMPLETED)  # whichever ends first frees a slot
                continue
            tasks.extend(self._tx(lambda s: sweeper.sweep(s, now=_now(), timers=self._timers)))
            if not tasks and self._all_finished(run_ids):
                break
            if not tasks:  # nothing to do and not finished: resend what may be stuck
                tasks.extend(self._tx(lambda s: sweeper.resend_undelivered(s, now=_now())))
                if not tasks:
                    break
        self._tx(
            lambda s: worker_registry.deregister_worker(
                s, self.worker, now=_now(), timers=self._timers
            )
        )

    def resume(self, run_ids: list[str]) -> None:
        """Continue runs that a process before this one left unfinished: killed or
        interrupted (still `running`), cancelled or failed. What it had in flight goes back
        to the backlog (this runner holds the file's lock, so that process is gone), then
        the runs are driven to the end as `run` does."""

        def check(s: Session) -> None:
            for run_id in run_ids:
                run = runs.get_run(s, run_id)
                if run.status == RunStatus.COMPLETED:
                    raise runs.StateError(f"run {run_id} is completed; nothing to resume")
            runs.release_interrupted(s, run_ids)

        self._tx(check)
        self.run(run_ids)

    def _start_or_resume(self, s: Session, run_id: str) -> list[outbox.Task]:
        run = runs.get_run(s, run_id)
        if run.status == RunStatus.PENDING:
            return lifecycle.start_run(s, run, now=_now(), timers=self._timers)
        if run.status in (RunStatus.CANCELLED, RunStatus.FAILED):
            return lifecycle.resume_run(s, run_id, now=_now(), timers=self._timers)
        return sweeper.resend_undelivered(s, now=_now())

    def _all_finished(self, run_ids: list[str]) -> bool:
        def check(s: Session) -> bool:
            return all(s.get(Run, r).status in RunStatus.TERMINAL for r in run_ids)

        return self._tx(check)

    def _generate(self, task: outbox.GenerateTask | None) -> list[outbox.Task]:
        """Propose, and the next row this frees a place for too, in this thread: the window
        stays full while the main loop evaluates (`slots=1`)."""
        out: list[outbox.Task] = []
        while task is not None:
            tasks = self._propose(task)
            task = next((t for t in tasks if isinstance(t, outbox.GenerateTask)), None)
            out += [t for t in tasks if t is not task]
        return out

    def _propose(self, task: outbox.GenerateTask) -> list[outbox.Task]:
        payload = self._tx(
            lambda s: proposals.generate_payload(s, task.design_row, task.attempt, now=_now())
        )
        if payload is None:
            return []
        proposal = generate_proposal(payload, endpoints=self._endpoints, renderer=self._render)
        self._on_event(EmbeddedEvent("proposal", payload.run_id, {"generation": payload.generation,
                                     "slot": payload.slot, "valid": proposal.error_code is None}))  # fmt: skip
        return self._tx(
            lambda s: proposals.record_proposal(
                s, task.design_row, task.attempt, proposal, now=_now(), timers=self._timers
            )
        )

    def _video(self, task: outbox.VideoTask) -> list[outbox.Task]:
        payload = self._tx(lambda s: videos.video_payload(s, task.design_row))
        if payload is not None:
            out = self._render.run(render_design_video, payload)
            if "video_b64" in out:
                self._tx(
                    lambda s: videos.record_video(s, task.design_row, out["video_b64"], now=_now())
                )
        return []

    def _evaluate(self, task: outbox.EvaluateTask) -> list[outbox.Task]:
        payload = self._tx(
            lambda s: attempts.claim_evaluation(
                s,
                task.evaluation,
                task.attempt,
                self.worker,
                claim_id="embedded",
                now=_now(),
                timers=self._timers,
            )
        )
        if payload is None:
            return []
        run_id = payload.run_id

        def progress(p: dict) -> None:
            self._on_event(EmbeddedEvent("progress", run_id, p))

        if self._eval_pool is None:
            result = evaluate_payload(payload, progress_fn=progress)
        else:
            evaluator = self._free.get()  # one of S, for one of S threads: never waits
            try:
                result = evaluator.run(payload, on_progress=progress)
            finally:
                self._free.put(evaluator)
        self._on_event(
            EmbeddedEvent(
                "evaluation",
                run_id,
                {"fitness": result.fitness, "status": result.status},
            )
        )
        before = self._tx(lambda s: runs.get_run(s, run_id).current_generation)
        tasks = self._tx(
            lambda s: attempts.complete_evaluation(
                s, task.evaluation, task.attempt, result, now=_now(), timers=self._timers
            )
        )
        after = self._tx(
            lambda s: (
                runs.get_run(s, run_id).current_generation,
                runs.get_run(s, run_id).status,
                runs.get_run(s, run_id).best_fitness,
            )
        )
        if after[0] != before or after[1] in RunStatus.TERMINAL:
            done = {"generation": before, "status": after[1], "best_fitness": after[2]}
            self._on_event(EmbeddedEvent("generation", run_id, done))
        return tasks


def _lock_database(url: str) -> int | None:
    """An exclusive lock on a SQLite database file's `.lock` companion, held by the
    returned descriptor; None for another database (a server arbitrates those)."""
    db = sqlite_path(url)
    if db is None:
        return None
    path = f"{db}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RoboMorphError(
            f"{db} is in use by another robomorph process on this machine "
            "(its runs go on there); wait for it to end, or use another --db",
            code="database_in_use",
        ) from None
    return fd
