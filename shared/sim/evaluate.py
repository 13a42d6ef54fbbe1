"""`evaluate_xml`: one design's fitness (paper eq. 2) from its two MuJoCo XMLs.

Train (or plan) on `train_xml` (self-collisions off), score on `eval_xml` (self-collisions
on), return an `EvaluationResult`, with rollout 0's qpos as its `trajectory` (for a
video). Failures never escape as exceptions: a model MuJoCo or MJX rejects, a diverging
simulation, a non-finite reward, a training over its time limit and device out-of-memory
each come back as `status="failed"` with a stable code.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable

from shared.errors import RoboMorphError, SimulationError
from shared.sim import runtime
from shared.sim.config import SimConfig
from shared.sim.controllers import get_controller
from shared.sim.fitness import summarize_rollouts
from shared.sim.host import host_summary
from shared.sim.model import check_stability, load_model
from shared.sim.result import EvaluationResult, Failure, Rollouts, Timings, Versions
from shared.sim.task import Task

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
        return _evaluate(train_xml, eval_xml, config, seed=seed, progress_fn=progress_fn,
                         cache_dir=cache_dir)  # fmt: skip
    finally:
        runtime.release_programs()


def _evaluate(
    train_xml: str,
    eval_xml: str,
    config: SimConfig,
    *,
    seed: int,
    progress_fn: Callable[[dict], None] | None,
    cache_dir: str | os.PathLike | None,
) -> EvaluationResult:
    started = time.monotonic()
    runtime.enable_compilation_cache(cache_dir)
    compile0 = runtime.compile_seconds()
    phase = ["load"]

    def set_phase(name: str) -> None:
        phase[0] = name

    def progress(event: dict) -> None:
        if progress_fn is not None:
            progress_fn(event)

    def result(**fields) -> EvaluationResult:
        run = fields.pop("run", None)
        return EvaluationResult(
            timings=Timings(
                xla_compile_s=runtime.compile_seconds() - compile0,
                train_s=run.train_s if run else 0.0,
                eval_s=run.eval_s if run else 0.0,
                total_s=time.monotonic() - started,
            ),
            device=(run.device if run and run.device else runtime.device_name()),
            host=host_summary(),
            seeds={
                "train": seed,
                **({"eval": run.eval_seed} if run and run.eval_seed is not None else {}),
            },
            versions=Versions(**runtime.versions()),
            config=config.model_dump(mode="json"),
            **fields,
        )

    def failed(code: str, message: str, run=None) -> EvaluationResult:
        return result(
            status="failed", failure=Failure(code=code, message=message, phase=phase[0]), run=run
        )

    try:
        train_model, eval_model = load_model(train_xml), load_model(eval_xml)
        if (train_model.mj_model.nq, train_model.nu) != (eval_model.mj_model.nq, eval_model.nu):
            raise SimulationError(
                "the training and evaluation XMLs describe different robots "
                f"(nq/nu {train_model.mj_model.nq}/{train_model.nu} vs "
                f"{eval_model.mj_model.nq}/{eval_model.nu})",
                code="contract_violation",
            )
        phase[0] = "preflight"
        check_stability(train_model, seed=seed)
        check_stability(eval_model, seed=seed)
        controller = get_controller(config.controller)
        phase[0] = "train"
        task = Task(train_model, eval_model, config, seed, started, progress, set_phase)
        run = controller(task)
    except SimulationError as e:
        return failed(e.code, e.message)
    except RoboMorphError as e:
        return failed(e.code, e.message)
    except Exception as e:  # the contract: nothing escapes to the caller
        text = f"{type(e).__name__}: {e}"
        if any(m in text.lower() for m in _OOM_MARKERS):
            return failed("out_of_memory", text[:2000])
        if isinstance(e, FloatingPointError):
            return failed("nan_state", text[:2000])
        log.exception("simulation failed unexpectedly")
        return failed("internal_error", text[:2000])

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
    if summary.nonfinite > config.max_nonfinite_fraction * n or not math.isfinite(summary.fitness):
        phase[0] = "evaluate"
        res = failed(
            "nan_state",
            f"{summary.nonfinite} of {n} evaluation rollouts diverged (non-finite state or "
            f"reward); at most {config.max_nonfinite_fraction:.0%} are tolerated",
            run=run,
        )
        return res.model_copy(
            update={
                "rollouts": rollouts,
                "training_curve": run.training_curve,
                "policy_step": run.policy_step,
                "trajectory": run.trajectory,
            }
        )
    return result(
        status="ok",
        fitness=float(summary.fitness),
        rollouts=rollouts,
        training_curve=run.training_curve,
        policy_step=run.policy_step,
        trajectory=run.trajectory,
        run=run,
    )
