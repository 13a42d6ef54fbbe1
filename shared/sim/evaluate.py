"""`evaluate_xml`: one design's fitness (paper eq. 2) from its two MuJoCo XMLs;
`evaluate_xml_batch`: several designs of one topology trained together (issue 41), and
`compile_xml_batch` / `fit_xml_batch`: such a batch's programs compiled ahead, and how
many designs fit in one.

Train (or plan) on `train_xml` (self-collisions off), score on `eval_xml` (self-collisions
on), return an `EvaluationResult`, with rollout 0's qpos as its `trajectory` (for a
video). Failures never escape as exceptions: a model MuJoCo or MJX rejects, a diverging
simulation, a non-finite reward, a training over its time limit and device out-of-memory
each come back as `status="failed"` with a stable code. In a batch each design fails
alone; only what fails the whole launch (out of memory) raises, as `BatchLaunchError`,
for the caller to split the batch.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from robomorph.shared.errors import RoboMorphError, SimulationError
from robomorph.shared.sim import runtime
from robomorph.shared.sim.config import SimConfig
from robomorph.shared.sim.controllers import get_controller
from robomorph.shared.sim.fitness import summarize_rollouts
from robomorph.shared.sim.host import host_summary
from robomorph.shared.sim.model import check_stability, load_model
from robomorph.shared.sim.result import EvaluationResult, Failure, Rollouts, Timings, Versions
from robomorph.shared.sim.task import ControllerRun, Task

log = logging.getLogger(__name__)

_OOM_MARKERS = (
    "resource_exhausted",
    "out of memory",
)  # XLA: "RESOURCE_EXHAUSTED: Out of memory ..."


def evaluate_xml(
    train_xml: str,
    eval_xml: str,
    config: SimConfig,
    *,
    seed: int,
    progress_fn: Callable[[dict], None] | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> EvaluationResult:
    """Fitness of one design. `progress_fn(event)` gets dicts with phase, env_steps,
    total_env_steps, reward, elapsed_s and eta_s. `cache_dir`: see
    `runtime.enable_compilation_cache`. The design's compiled programs are dropped from
    memory when it returns (`runtime.release_programs`), so a process can evaluate
    designs without end."""
    try:
        runtime.enable_compilation_cache(cache_dir)
        record = _Record(config, seed, progress_fn)
        try:
            task = record.load(train_xml, eval_xml)
            run = get_controller(config.controller)(task)
        except Exception as e:  # the contract: nothing escapes to the caller
            return record.failure(e)
        return record.finish(run)
    finally:
        runtime.release_programs()


@dataclass(frozen=True)
class BatchJob:
    """One design of a batch: its two XMLs, its seed and its progress sink."""

    train_xml: str
    eval_xml: str
    seed: int
    progress_fn: Callable[[dict], None] | None = None


class BatchLaunchError(SimulationError):
    """A batch's launch failed as a whole (device out of memory, an XLA error): no
    design of it failed on its own, so the caller splits the batch and tries again."""

    code = "batch_launch_failed"


def evaluate_xml_batch(
    jobs: Sequence[BatchJob],
    config: SimConfig,
    *,
    programs: object | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> list[EvaluationResult]:
    """Fitness of several designs with one `SimConfig` (SAC, `model_in_state`), trained
    together by `_batched_sac.train_batch`: per job, in order, what `evaluate_xml` would
    return for it (up to float rounding: a batch's matrix products sum in another order).

    Each design is loaded and pre-flighted alone, and one that fails there fails alone;
    the rest train in one batch per topology (`program_groups`: a design whose key
    grouped it wrongly trains in its own batch). A design failing in training (a
    non-finite reward, its deadline) fails alone. What fails a whole launch raises
    `BatchLaunchError` (its code `out_of_memory` or `internal_error`). `programs`: a
    `_batched_sac.ProgramCache` kept by the caller, so the next batch of a topology
    reuses the compiled programs (they are not released here, unlike `evaluate_xml`'s);
    None: built for this call."""
    from robomorph.shared.sim.controllers import _batched_sac

    runtime.enable_compilation_cache(cache_dir)
    programs = programs if programs is not None else _batched_sac.ProgramCache()
    records = [_Record(config, job.seed, job.progress_fn) for job in jobs]
    out: list[EvaluationResult | None] = [None] * len(jobs)
    tasks: dict[int, Task] = {}
    for i, (job, record) in enumerate(zip(jobs, records, strict=True)):
        try:
            tasks[i] = record.load(job.train_xml, job.eval_xml)
        except Exception as e:
            out[i] = record.failure(e)
    live = list(tasks)
    for group in _batched_sac.program_groups([tasks[i] for i in live]):
        members = [live[k] for k in group]
        try:
            runs = _batched_sac.train_batch([tasks[i] for i in members], programs=programs)
        except SimulationError as e:  # settings no batch can train with: every design's
            runs = [e] * len(members)
        except Exception as e:
            failed = records[members[0]].failure(e)
            raise BatchLaunchError(failed.failure.message, code=failed.failure.code) from e
        for i, run in zip(members, runs, strict=True):
            out[i] = (
                records[i].failure(run) if isinstance(run, Exception) else records[i].finish(run)
            )
    return out  # type: ignore[return-value]


def compile_xml_batch(
    jobs: Sequence[BatchJob],
    config: SimConfig,
    *,
    programs: object,
    free_bytes: int | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> int:
    """Compile ahead, into `programs` (a `_batched_sac.ProgramCache`), the programs that
    `evaluate_xml_batch` trains the largest group of one topology among `jobs` in, at
    that group's size; given `free_bytes`, at the largest size ≤ it whose training fits
    them (`choose_batch`, from a B = 2 compile where the topology has no measurement
    yet). The B compiled, 0 where no two designs share a topology (a design alone trains
    outside these programs). Safe beside a training on another thread. Raises what
    fails (a model MuJoCo or MJX rejects, no memory analysis): the caller logs it."""
    from robomorph.shared.sim.controllers import _batched_sac

    runtime.enable_compilation_cache(cache_dir)
    tasks = [_task(job, config) for job in jobs]
    group = max(_batched_sac.program_groups(tasks), key=len, default=[])
    members = [tasks[i] for i in group]
    if len(members) < 2:
        return 0
    if free_bytes is not None:
        fits = _fitting(members[:2], config, programs, free_bytes, len(members), release=False)
        members = members[:fits]
        if len(members) < 2:
            return 0
    _batched_sac.compile_batch(members, programs=programs)
    return len(members)


def fit_xml_batch(
    job: BatchJob, config: SimConfig, *, programs: object, free_bytes: int, most: int
) -> int:
    """How many designs of `job`'s topology (`most` at most) train in one batch within
    `free_bytes` (`_batched_sac.choose_batch`), from the memory of its compiled
    programs: those `programs` holds, else compiled now at B = 2 (and kept). Raises
    what fails (a model MuJoCo or MJX rejects, a backend without memory analysis)."""
    runtime.enable_compilation_cache()
    task = _task(job, config)
    return _fitting([task, task], config, programs, free_bytes, most, release=True)


def _fitting(
    pair: Sequence[Task], config: SimConfig, programs: object, free_bytes: int, most: int, *,
    release: bool,
) -> int:  # fmt: skip
    """The largest B ≤ `most` of `pair`'s topology whose training fits `free_bytes`
    (`_batched_sac.choose_batch`), from the memory of its compiled programs: those
    `programs` holds, else compiled now at B = 2 (`pair`) and kept. `release`: as
    `ProgramCache.get`'s (False beside a training on another thread). Raises where the
    backend gives no memory analysis."""
    from robomorph.shared.sim.controllers import _batched_sac
    from robomorph.shared.sim.controllers._brax import make_envs

    p = programs.get(*make_envs(pair[0]), config, release=release)
    if not p.peaks:
        _batched_sac.compile_batch(pair, programs=programs)
    if not p.peaks:
        raise SimulationError("this backend gives no memory analysis", code="internal_error")
    return _batched_sac.choose_batch(p.peaks, free_bytes, most=most)


def _task(job: BatchJob, config: SimConfig) -> Task:
    """A job's `Task` for compiling its programs (its models loaded, not pre-flighted)."""
    return Task(load_model(job.train_xml), load_model(job.eval_xml), config, job.seed,
                time.monotonic())  # fmt: skip


class _Record:
    """One design's evaluation as it goes: its clock, the compile meter's start, its
    phase, and how its `EvaluationResult` is built (timings, provenance, failures)."""

    def __init__(
        self, config: SimConfig, seed: int, progress_fn: Callable[[dict], None] | None
    ) -> None:
        self.config, self.seed, self.progress_fn = config, seed, progress_fn
        self.started = time.monotonic()
        self.compile0 = runtime.compile_seconds()
        self.phase = "load"

    def set_phase(self, name: str) -> None:
        self.phase = name

    def progress(self, event: dict) -> None:
        if self.progress_fn is not None:
            self.progress_fn(event)

    def load(self, train_xml: str, eval_xml: str) -> Task:
        """The design's `Task`: both models loaded, the same robot, stable at rest."""
        train_model, eval_model = load_model(train_xml), load_model(eval_xml)
        if (train_model.mj_model.nq, train_model.nu) != (eval_model.mj_model.nq, eval_model.nu):
            raise SimulationError(
                "the training and evaluation XMLs describe different robots "
                f"(nq/nu {train_model.mj_model.nq}/{train_model.nu} vs "
                f"{eval_model.mj_model.nq}/{eval_model.nu})",
                code="contract_violation",
            )
        self.phase = "preflight"
        check_stability(train_model, seed=self.seed)
        check_stability(eval_model, seed=self.seed)
        get_controller(self.config.controller)  # an unknown one fails here, before training
        self.phase = "train"
        return Task(train_model, eval_model, self.config, self.seed, self.started,
                    self.progress, self.set_phase)  # fmt: skip

    def result(self, run: ControllerRun | None = None, **fields) -> EvaluationResult:
        return EvaluationResult(
            timings=Timings(
                xla_compile_s=runtime.compile_seconds() - self.compile0,
                train_s=run.train_s if run else 0.0,
                eval_s=run.eval_s if run else 0.0,
                total_s=time.monotonic() - self.started,
            ),
            device=(run.device if run and run.device else runtime.device_name()),
            host=host_summary(),
            seeds={
                "train": self.seed,
                **({"eval": run.eval_seed} if run and run.eval_seed is not None else {}),
            },
            versions=Versions(**runtime.versions()),
            config=self.config.model_dump(mode="json"),
            batch_size=run.batch_size if run else None,
            **fields,
        )

    def failed(self, code: str, message: str, run: ControllerRun | None = None) -> EvaluationResult:
        return self.result(
            run, status="failed", failure=Failure(code=code, message=message, phase=self.phase)
        )

    def failure(self, e: Exception) -> EvaluationResult:
        """The failed result an exception of loading or training stands for."""
        if isinstance(e, RoboMorphError):  # SimulationError among them
            return self.failed(e.code, e.message)
        text = f"{type(e).__name__}: {e}"
        if any(m in text.lower() for m in _OOM_MARKERS):
            return self.failed("out_of_memory", text[:2000])
        if isinstance(e, FloatingPointError):
            return self.failed("nan_state", text[:2000])
        log.error("simulation failed unexpectedly", exc_info=e)
        return self.failed("internal_error", text[:2000])

    def finish(self, run: ControllerRun) -> EvaluationResult:
        """The result of a trained (or planned) design: eq. 2 over its rollouts."""
        config = self.config
        per_steps = None if config.fitness_per == "rollout" else config.episode_length
        summary = summarize_rollouts(
            run.returns,
            run.lengths,
            run.nonfinite,
            per_steps=per_steps,
            survival=config.fitness_per == "survival",
        )
        rollouts = Rollouts(
            lengths=summary.lengths,
            averages=summary.averages,
            std=summary.std,
            min=summary.min,
            max=summary.max,
            nonfinite=summary.nonfinite,
        )
        n = len(summary.lengths)
        record = dict(rollouts=rollouts, training_curve=run.training_curve,
                      policy_step=run.policy_step, trajectory=run.trajectory)  # fmt: skip
        if summary.nonfinite > config.max_nonfinite_fraction * n or not math.isfinite(
            summary.fitness
        ):
            self.phase = "evaluate"
            res = self.failed(
                "nan_state",
                f"{summary.nonfinite} of {n} evaluation rollouts diverged (non-finite state or "
                f"reward); at most {config.max_nonfinite_fraction:.0%} are tolerated",
                run=run,
            )
            return res.model_copy(update=record)
        return self.result(run, status="ok", fitness=float(summary.fitness), **record)
