"""`EvaluationResult`: what one design evaluation returns, ok or failed, with provenance.

A frozen pydantic model so it crosses process boundaries (the evaluator's pipe, the
worker protocol, the database) as JSON. It lives outside `robomorph.shared.sim` so that the
coordinator reads it without the simulation stack; the simulator fills every field, the
synthetic stand-in and a failure before the simulation started only some (the others
are None).

JSON has no NaN or infinity: a non-finite float (a diverged rollout's average, a NaN
qpos) is written as the string "NaN", "Infinity" or "-Infinity" and read back as the
float; the fitness itself must be finite (a result with a NaN fitness is refused).
No JAX here.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    FiniteFloat,
    SerializationInfo,
    SerializerFunctionWrapHandler,
    ValidationInfo,
    field_validator,
    model_serializer,
    model_validator,
)


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="strings")


class Failure(_Frozen):
    """Why an evaluation failed. Codes are stable: model_rejected, contract_violation,
    mjx_unsupported, nan_state, nan_reward, timeout, out_of_memory, unknown_controller,
    internal_error."""

    code: str
    message: str
    # load | preflight | train | evaluate; None where it failed before the simulation
    # (a bad payload, the evaluator process died, the time limit)
    phase: str | None = None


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
    """The simulator measures all four; the synthetic evaluator only `total_s`."""

    xla_compile_s: float | None = None  # backend compilation, summed over every program
    train_s: float | None = None  # the controller's training phase (includes its compiles)
    eval_s: float | None = None  # the fitness rollouts (includes their compile)
    total_s: float


class Trajectory(_Frozen):
    """The joint positions of one recorded evaluation rollout, for a video of it.

    `qpos[k]` is the full `qpos` (nq floats, rounded to 5 decimals) after `k × stride`
    control steps: frame 0 is the reset pose, the last frame is at or before the
    rollout's end. `fps = 1 / (control dt × stride)` plays it back in real time.

    The qpos order is that of the model MuJoCo compiles from the *evaluation* XML with
    `fusestatic` (welded bodies merged into their parents): load the XML with
    `robomorph.shared.sim.model.load_mj_model(eval_xml)` (as `robomorph.shared.compiler.video.render_video`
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
    # eq. 2: finite, and given exactly when ok (None when failed)
    fitness: FiniteFloat | None = Field(default=None, validate_default=True)
    rollouts: Rollouts | None = None
    training_curve: tuple[tuple[int, float], ...] = ()  # (env steps, eval episode return)
    # the env step of the training-curve point whose policy the fitness scored
    # (`SimConfig.keep_policy`); None for a controller that learns nothing (mppi, zero)
    # and in results stored before it was recorded
    policy_step: int | None = None
    # None below: a failure before the simulation started, or (seeds, versions, config)
    # the synthetic evaluator
    timings: Timings | None = None
    device: str | None = None
    # the CPU that compiled it: "model (widest vector extension, CPUs)"; None in older results
    host: str | None = None
    seeds: dict[str, int] | None = None
    versions: Versions | None = None
    config: dict[str, Any] | None = None  # SimConfig.model_dump(): every value used
    # rollout 0 of the fitness rollouts (MPPI: its first episode), for a video; see
    # `Trajectory`. None when the controller recorded none or the evaluation failed early.
    trajectory: Trajectory | None = None
    evaluator: Literal["synthetic"] | None = None  # None: the simulator
    # designs trained in one batched program with this one (issue 41), this one among
    # them; its `timings` (train_s, eval_s, xla_compile_s) are then the whole batch's,
    # not a share. None: trained by itself (`evaluate_xml`), failed before its fitness
    # rollouts, or stored before it was recorded
    batch_size: int | None = Field(default=None, ge=1)
    # the GPU worker that ran it and its process (set by the worker)
    worker: str | None = None
    pid: int | None = None
    # a PNG (base64) of the design, for a design that has none yet; not stored with the result
    picture_b64: str | None = None

    @field_validator("fitness")
    @classmethod
    def _ok_has_fitness(cls, value: float | None, info: ValidationInfo) -> float | None:
        if value is None and info.data.get("status") == "ok":
            raise ValueError("an ok result needs a finite fitness")
        return value

    @model_serializer(mode="wrap")
    def _no_batch_size_alone(
        self, handler: SerializerFunctionWrapHandler, info: SerializationInfo
    ) -> dict[str, Any]:
        """Written only where set: a coordinator from before `batch_size` (which reads
        results strictly) still reads the result of a design trained alone."""
        data = handler(self)
        if isinstance(data, dict) and data.get("batch_size", 0) is None:
            del data["batch_size"]
        return data

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @classmethod
    def failed(cls, code: str, message: str, **fields: Any) -> EvaluationResult:
        """A failed result: `code` and `message` (and a `phase` among `fields`, if known)."""
        phase = fields.pop("phase", None)
        return cls(
            status="failed", failure=Failure(code=code, message=message, phase=phase), **fields
        )
