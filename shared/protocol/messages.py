"""The worker <-> coordinator protocol: every message either side sends, as a model.

Three channels carry them (docs/architecture.md, "The worker protocol"):

- the Celery queues, coordinator -> worker: `GenerateMessage`, `EvaluateMessage`,
  `VideoMessage` (ids and an attempt number; the task's content is fetched over HTTP);
- HTTP requests, worker -> coordinator (`/v1/internal`): a POST's JSON body is one of the
  `...In` models, a GET names the protocol as its `protocol` query parameter;
- HTTP replies, coordinator -> worker: `Registered`, `WorkerState`, `TaskReply[...]`
  (whose task is a `GeneratePayload`, `EvaluatePayload` or `VideoPayload`),
  `BatchClaimed` (more `EvaluatePayload`s, for a batch), `BatchPeek` (queued ones, to
  compile ahead), `HeartbeatReply`, `Ack`, `VideoStored`.

Every message names `PROTOCOL`, the version both sides must speak: a message of another
version (or of none: a worker from before versioning) is refused by its reader, the
coordinator with a 422 `protocol_mismatch`, the worker with a `ProtocolError`. Change
`PROTOCOL` with any change a reader of the other version would misread. Messages are
read strictly (unknown fields are refused) and build their `protocol` with `build`.
Sim-free: the coordinator imports this without JAX or MuJoCo.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Generic, Literal, Self, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from robomorph.shared.errors import ProtocolError
from robomorph.shared.protocol.result import EvaluationResult, Trajectory
from robomorph.shared.runconfig import BATCH_MAX, Slots

PROTOCOL = 1

_WORKER_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.@-]*$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="strings")


class Message(_Strict):
    """A whole message: it names the protocol version it was written in."""

    protocol: Literal[PROTOCOL] = Field(
        description="The worker protocol version this message is written in."
    )

    @classmethod
    def build(cls, **fields: Any) -> Self:
        """This side's message, in this side's protocol version."""
        return cls(protocol=PROTOCOL, **fields)

    def wire(self) -> dict[str, Any]:
        """As JSON values (non-finite floats as strings, as the JSON encoding writes them)."""
        return jsonable(self)


def jsonable(model: BaseModel, **options: Any) -> Any:
    """`model` as plain JSON values: what its JSON text reads back as (non-finite floats
    become "NaN"/"Infinity" strings, which a JSON column and `json.dumps` accept)."""
    import json

    return json.loads(model.model_dump_json(**options))


T = TypeVar("T", bound=BaseModel)


def read(model: type[T], data: Any, *, what: str) -> T:
    """`data` read as `model`, or a `ProtocolError` naming each field that does not match."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or 'message'}: {e['msg']}" for e in exc.errors()
        )
        raise ProtocolError(
            f"{what} does not match worker protocol {PROTOCOL}: {problems}"
        ) from None


# ---------------------------------------------------------------- Celery queue messages


class GenerateMessage(Message):
    """Generate one design: the row's slot, at this attempt."""

    design_row: int
    attempt: int


class EvaluateMessage(Message):
    """Evaluate one design: the evaluation, at this attempt."""

    evaluation: int
    attempt: int


class VideoMessage(Message):
    """Render the video of a design's recorded rollout."""

    design_row: int


def read_task(model: type[T], args: Sequence[Any], kwargs: Mapping[str, Any]) -> T:
    """A Celery task's one argument, read as `model`. A message of the protocol before
    versioning (positional ids) or of another version is a `ProtocolError`."""
    if len(args) != 1 or kwargs or not isinstance(args[0], Mapping):
        raise ProtocolError(
            f"a {model.__name__} is one JSON object of worker protocol {PROTOCOL}; this "
            f"task message has arguments {list(args)!r} {dict(kwargs)!r} (a coordinator of "
            "another version sent it)"
        )
    return read(model, args[0], what=f"the task message {args[0]!r}")


# ---------------------------------------------------------------- worker -> coordinator


class WorkerRegister(Message):
    name: str = Field(min_length=1, max_length=121, pattern=_WORKER_NAME)
    kind: str = Field(pattern=r"^(gpu|generate)$")
    slots: Slots = 1
    host: str | None = Field(default=None, max_length=200)
    device: str | None = Field(default=None, max_length=200)


class WorkerBeat(Message):
    draining: bool = False


class AttemptIn(Message):
    attempt: int = Field(ge=1, le=1_000_000)
    worker: str = Field(min_length=1, max_length=121)


class ClaimIn(AttemptIn):
    claim_id: str = Field(default="", max_length=64)


class BatchClaimIn(ClaimIn):
    """Claim, beside the attempt this execution holds (`claim_id`), up to `more` queued
    evaluations that train in one batch with it: of its design's topology, in runs with
    its batch settings (`robomorph.shared.coordination.evaluation.batch_key`). Each is then an
    attempt of its own (its number, lease, heartbeats and result), held by `claim_id`."""

    more: int = Field(ge=1, le=BATCH_MAX - 1)


class BatchPeekIn(ClaimIn):
    """Ask, read-only, which queued evaluations may train in the next batches of this
    worker's kind (those whose programs a worker compiles ahead): beside the attempt
    this execution holds (`claim_id`), up to `groups` topologies of queued or
    dispatched, unclaimed evaluations in runs with its batch settings, up to `most`
    designs each. Nothing is claimed, dispatched or leased."""

    most: int = Field(ge=1, le=BATCH_MAX)
    groups: int = Field(default=1, ge=1, le=16)


class Progress(_Strict):
    """How far an evaluation is (what the evaluator reports; every field optional)."""

    phase: str | None = None
    controller: str | None = None
    env_steps: int | None = None
    total_env_steps: int | None = None
    reward: float | None = None
    elapsed_s: float | None = None
    eta_s: float | None = None


class HeartbeatIn(AttemptIn):
    progress: Progress | None = None


class CompleteIn(AttemptIn):
    result: EvaluationResult


class Usage(_Strict):
    """One proposal's LLM usage and cost."""

    model: str = ""
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    cost_usd: float | None = None
    latency_s: float | None = None
    attempts: int | None = None
    error_code: str | None = None


class DesignProposal(_Strict):
    """A generate task's outcome: a design (checked to compile) or why there is none."""

    text: str | None = None
    reasoning: str | None = None
    raw_reply: str | None = None
    prompt: dict[str, Any] | None = None
    error_code: str | None = None
    error_message: str | None = None
    repaired: bool = False
    first_error: str | None = None
    usage: Usage | None = None
    topology: str | None = None  # the compiled model's topology key (only orders dispatch)
    picture_b64: str | None = None  # a PNG of the design on its terrain


class ProposalIn(Message):
    attempt: int = Field(ge=1, le=1_000_000)
    proposal: DesignProposal


class VideoIn(Message):
    video_b64: str = Field(max_length=64 * 1024 * 1024)
    format: str = Field(default="mp4", pattern="^(mp4|gif)$")


# ---------------------------------------------------------------- coordinator -> worker


class GeneratePayload(_Strict):
    """What a generate task needs."""

    design_row: int
    attempt: int
    run_id: str
    generation: int
    slot: int
    config: dict[str, Any]  # the run's RunConfig, as stored (the worker validates it)
    fewshots: list[dict[str, Any]]
    remeasure: dict[str, Any] | None = None  # the member of Q this slot re-evaluates
    # what this slot's LLM calls may spend (USD), reserved on its row against the run's
    # budget (robomorph.shared.coordination.proposals); None: the run has no budget or the model no price
    llm_budget_usd: float | None = Field(None, ge=0)


class EvaluatePayload(_Strict):
    """What an evaluation needs: the design, the run's config and the slot's seed, and
    which attempt of which design it is (the coordinator always says; None for a job run
    outside one, as a benchmark's)."""

    design_text: str
    config: dict[str, Any]  # the run's RunConfig, as stored (the evaluator validates it)
    seed: int
    evaluation: int | None = None
    attempt: int | None = None
    run_id: str | None = None
    design_row: int | None = None
    design_id: str | None = None


class VideoPayload(_Strict):
    """What a video needs: the design, its run's config and the recorded rollout."""

    design_row: int
    design_text: str
    config: dict[str, Any]
    trajectory: Trajectory


class Registered(Message):
    name: str
    queue: str
    slots: int


class WorkerState(Message):
    name: str
    status: str


P = TypeVar("P", GeneratePayload, EvaluatePayload, VideoPayload)


class TaskReply(Message, Generic[P]):
    """A task's content, or `stale`: the attempt was superseded and must not run."""

    stale: bool
    task: P | None = None


class BatchClaimed(Message):
    """The evaluations a `BatchClaimIn` claimed (none: nothing queued can join)."""

    tasks: list[EvaluatePayload] = Field(default_factory=list, max_length=BATCH_MAX - 1)


class BatchPeek(Message):
    """What a `BatchPeekIn` found: per topology (dispatch's order), its designs'
    payloads, for compiling their programs ahead; their attempt numbers are those of
    the moment, no claim (none: nothing queued can batch with it)."""

    groups: list[list[EvaluatePayload]] = Field(default_factory=list, max_length=16)


class HeartbeatReply(Message):
    ok: bool
    cancel: bool  # stop: the run is no longer running, or the attempt is not this worker's


class Ack(Message):
    ok: bool = True


class VideoStored(Message):
    stored: bool
