"""The interface between `evaluate_xml` and the controllers.

A controller is a module in `robomorph.shared.sim.controllers` with one public verb,
`run(task: Task) -> ControllerRun`: it gets a controller for the design (train a policy,
or plan online) and returns the raw results of the fitness rollouts on the evaluation
model. Aggregation (eq. 2), failure mapping, timings and provenance are `evaluate_xml`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from robomorph.shared.errors import SimulationError
from robomorph.shared.sim.config import SimConfig

if TYPE_CHECKING:  # MuJoCo stays unimported for code that only builds configs
    from robomorph.shared.sim.model import LoadedModel
    from robomorph.shared.sim.result import Trajectory

ProgressFn = Callable[[dict], None]


@dataclass(frozen=True)
class Task:
    """One evaluation: the training model (self-collisions off), the evaluation model
    (self-collisions on), the settings, the seed, a deadline and the progress sink."""

    train_model: LoadedModel
    eval_model: LoadedModel
    config: SimConfig
    seed: int
    started: float  # time.monotonic() at the start of the evaluation
    progress_fn: ProgressFn = field(default=lambda _: None)
    on_phase: Callable[[str], None] = field(default=lambda _: None)  # "train" | "evaluate"

    @property
    def deadline(self) -> float:
        return self.started + self.config.time_limit_s

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def check_deadline(self, phase: str) -> None:
        """Raise SimulationError `timeout` once the evaluation is over its time limit.
        `phase` is "train" or "evaluate" (recorded with a failure)."""
        self.on_phase(phase)
        if time.monotonic() > self.deadline:
            what = {"train": "training", "evaluate": "evaluation"}.get(phase, phase)
            raise SimulationError(
                f"{what} exceeded the time limit of {self.config.time_limit_s:g} s "
                f"(elapsed {self.elapsed():.1f} s)",
                code="timeout",
            )

    def report(self, phase: str, done: int, total: int, reward: float | None = None) -> None:
        """Send one progress event: steps done/total, latest reward, elapsed, ETA."""
        self.on_phase(phase)
        elapsed = self.elapsed()
        eta = elapsed * (total - done) / done if done > 0 and total >= done else None
        self.progress_fn(
            {
                "phase": phase,
                "controller": self.config.controller,
                "env_steps": int(done),
                "total_env_steps": int(total),
                "reward": None if reward is None or not math.isfinite(reward) else float(reward),
                "elapsed_s": elapsed,
                "eta_s": eta,
            }
        )


@dataclass(frozen=True)
class ControllerRun:
    """Raw fitness rollouts (on the evaluation model) and the training record."""

    returns: np.ndarray  # (N,) sum of per-step rewards of each rollout
    lengths: np.ndarray  # (N,) steps of each rollout (T_i)
    nonfinite: np.ndarray  # (N,) bool: the rollout's simulation diverged
    training_curve: tuple[tuple[int, float], ...] = ()  # (env steps, eval episode return)
    policy_step: int | None = None  # the curve point whose policy the rollouts ran
    train_s: float = 0.0
    eval_s: float = 0.0
    eval_seed: int | None = None
    device: str | None = None  # where the rollouts ran, when not JAX's default device
    trajectory: Trajectory | None = None  # rollout 0's qpos (robomorph.shared.sim.trajectory)
    batch_size: int | None = None  # designs trained in its program (train_batch); None: alone


Controller = Callable[[Task], ControllerRun]
