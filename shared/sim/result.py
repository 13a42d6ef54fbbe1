"""`EvaluationResult`: what one design evaluation returns, ok or failed, with provenance.

A frozen pydantic model so it crosses process boundaries (Celery, the API, the database)
as JSON. No JAX here.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, model_validator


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
    """Eq. 2 rollouts: each one's length T_i and average reward (return / T_i, or
    return / episode length where `SimConfig.fitness_per` is "episode", that times
    T_i / episode length where it is "survival")."""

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


class Trajectory(_Frozen):
    """The joint positions of one recorded evaluation rollout, for a video of it.

    `qpos[k]` is the full `qpos` (nq floats, rounded to 5 decimals) after `k × stride`
    control steps: frame 0 is the reset pose, the last frame is at or before the
    rollout's end. `fps = 1 / (control dt × stride)` plays it back in real time.

    The qpos order is that of the model MuJoCo compiles from the *evaluation* XML with
    `fusestatic` (welded bodies merged into their parents): load the XML with
    `shared.sim.model.load_mj_model(eval_xml)` (as `shared.compiler.video.render_video`
    does) before writing these rows into an `MjData`, never with
    `MjModel.from_xml_string`, whose body and joint order may differ.
    """

    fps: float
    nq: int
    stride: int = 1  # control steps between two frames
    qpos: tuple[tuple[float, ...], ...]

    @model_validator(mode="after")
    def _rows_have_nq_columns(self) -> Trajectory:
        bad = [i for i, row in enumerate(self.qpos) if len(row) != self.nq]
        if bad:
            raise ValueError(f"trajectory rows {bad[:5]} do not have nq={self.nq} values")
        return self


class Versions(_Frozen):
    mujoco: str
    mujoco_mjx: str
    brax: str
    jax: str
    jaxlib: str
    # None in results stored before these were recorded
    flax: str | None = None  # brax's networks
    optax: str | None = None  # its optimiser
    xla_flags: str | None = None  # $XLA_FLAGS as the evaluation ran ("" when unset)


class EvaluationResult(_Frozen):
    status: Literal["ok", "failed"]
    failure: Failure | None = None
    fitness: float | None = None  # eq. 2; None when failed
    rollouts: Rollouts | None = None
    training_curve: tuple[tuple[int, float], ...] = ()  # (env steps, eval episode return)
    # the env step of the training-curve point whose policy the fitness scored
    # (`SimConfig.keep_policy`); None for a controller that learns nothing (mppi, zero)
    # and in results stored before it was recorded
    policy_step: int | None = None
    timings: Timings
    device: str
    # the CPU that compiled it: "model (widest vector extension, CPUs)"; None in older results
    host: str | None = None
    seeds: dict[str, int]
    versions: Versions
    config: dict[str, Any]  # SimConfig.model_dump(): every value used
    # rollout 0 of the fitness rollouts (MPPI: its first episode), for a video; see
    # `Trajectory`. None when the controller recorded none or the evaluation failed early.
    trajectory: Trajectory | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"


# ---------------------------------------------------------------- rollout lengths
#
# Eq. 2 averages each rollout's reward over its own length T_i, and a rollout ends early
# once the robot is unhealthy (the head below `min_head_height_ratio` of its start
# height). A policy that pitches its head forward and falls in a few steps can therefore
# score a high mean forward speed over those steps: the fitness alone does not tell a
# design that moves for the whole episode from one that dives. Reports carry how long
# the rollouts lasted beside the fitness so the two can be told apart.


def rollout_lengths(result: dict) -> dict | None:
    """`{"rollouts", "full_length", "median_length", "episode_length"}` from an
    EvaluationResult dict; None where it has no rollouts (a failed evaluation).
    `full_length` (how many ran the whole episode) is None where the result does not say
    how long an episode is."""
    from statistics import median

    lengths = (result.get("rollouts") or {}).get("lengths") or []
    episode = (result.get("config") or {}).get("episode_length")
    if not lengths:
        return None
    return {
        "rollouts": len(lengths),
        "full_length": None if episode is None else sum(1 for n in lengths if n >= episode),
        "median_length": median(lengths),
        "episode_length": episode,
    }


def mostly_fell(full_length: int | None, rollouts: int, fitness_per: str | None) -> bool:
    """Whether most rollouts ended early under the per-rollout score (eq. 2), so that the
    fitness may be the speed of a fall; never where the score counts the whole episode
    or how long an episode is was not recorded."""
    return (
        full_length is not None and fitness_per in (None, "rollout") and 2 * full_length < rollouts
    )


def describe_lengths(result: dict) -> tuple[str | None, str | None]:
    """For a person reading one evaluation: how many rollouts ran the whole episode, and a
    warning where most ended early under the per-rollout score (eq. 2), since then the
    fitness may be the speed of a fall. (None, None) without rollouts."""
    n = rollout_lengths(result)
    if n is None:
        return None, None
    episode = n["episode_length"]
    if n["full_length"] is None:
        return f"{n['rollouts']} rollouts (median length {n['median_length']:g} steps)", None
    line = (
        f"{n['full_length']} of {n['rollouts']} rollouts ran the whole episode "
        f"(median length {n['median_length']:g} of {episode} steps)"
    )
    if mostly_fell(
        n["full_length"], n["rollouts"], (result.get("config") or {}).get("fitness_per")
    ):
        return line, (
            "most of its rollouts ended early (a fall ends one) and eq. 2 scores each over "
            "its own length, so this fitness may be the speed of a fall; `--fitness episode` "
            "scores the distance over the whole episode"
        )
    return line, None
