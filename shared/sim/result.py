"""`EvaluationResult`: what one design evaluation returns, ok or failed, with provenance.

A frozen pydantic model so it crosses process boundaries (Celery, the API, the database)
as JSON. No JAX here.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Failure(_Frozen):
    """Why an evaluation failed. Codes are stable: model_rejected, contract_violation,
    mjx_unsupported, nan_state, nan_reward, timeout, out_of_memory, unknown_controller,
    internal_error."""

    code: str
    message: str
    phase: str  # load | preflight | train | evaluate


class Rollouts(_Frozen):
    """Eq. 2 rollouts: each one's length T_i and average reward (return / T_i)."""

    lengths: tuple[int, ...]
    averages: tuple[float, ...]
    std: float
    min: float
    max: float
    nonfinite: int  # rollouts whose simulation diverged (left out of the mean)


class Timings(_Frozen):
    xla_compile_s: float  # backend compilation, summed over every program compiled
    train_s: float  # the controller's training phase (includes its compiles)
    eval_s: float  # the fitness rollouts (includes their compile)
    total_s: float


class Versions(_Frozen):
    mujoco: str
    mujoco_mjx: str
    brax: str
    jax: str
    jaxlib: str


class EvaluationResult(_Frozen):
    status: Literal["ok", "failed"]
    failure: Failure | None = None
    fitness: float | None = None  # eq. 2; None when failed
    rollouts: Rollouts | None = None
    training_curve: tuple[tuple[int, float], ...] = ()  # (env steps, eval episode return)
    timings: Timings
    device: str
    seeds: dict[str, int]
    versions: Versions
    config: dict[str, Any]  # SimConfig.model_dump(): every value used

    @property
    def ok(self) -> bool:
        return self.status == "ok"
