"""One evaluation task, as a domain function: design text + run config -> EvaluationResult.

Called by the GPU worker's warm evaluator process and by the embedded runner. The design
is compiled twice (self-collisions off for training, on for the final evaluation, as the
paper does), then `robomorph.shared.sim.evaluate_xml` trains a controller and scores it (eq. 2).
A `synthetic` run config swaps the simulator for a cheap deterministic function of the
body plan, so the service's machinery can be tested and load-tested without physics.
Never raises: every failure is a result with a code.

`evaluate_payloads` is the same for a batch (issue 41): designs of one topology whose
runs share a `batch_key` train in one batched SAC program, each failing alone; only a
whole launch's failure raises (`BatchLaunchError`), for the caller to split the batch.
`compile_payloads_ahead` compiles such a batch's programs before it trains, and
`fit_payload` says how many designs of a topology fit in one batch.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

from robomorph.shared.design import body_plan, parse_design, validate_design
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.grammar import load_grammar
from robomorph.shared.protocol.messages import EvaluatePayload, VideoPayload
from robomorph.shared.protocol.result import EvaluationResult, Timings
from robomorph.shared.runconfig import RunConfig

if TYPE_CHECKING:
    from robomorph.shared.simconfig import SimConfig


def sim_config(config: RunConfig):
    from robomorph.shared.simconfig import preset

    overrides = {k: v for k, v in config.sim_overrides.items() if not k.startswith("synthetic_")}
    return preset(config.preset, controller=config.controller, **overrides)


def compile_options(config: RunConfig, **options):
    """The compiler's options for a run's models (its actuation), `options` on top."""
    return sim_config(config).compile_options(**options)


def batch_key(config: RunConfig) -> str | None:
    """What evaluations must share to train in one batch: the terrain and every
    simulation setting (a batch trains with one `SimConfig`; the designs' topology is
    matched apart), or None where a run's evaluations train one at a time: a controller
    other than SAC, or `model_in_state` off. Synthetic runs batch as SAC runs would
    (their stand-in evaluates a batch one design after another), so the batch path of
    the service can be tested without physics; they never share a batch with real ones.
    A string, so that the coordinator compares keys without building a `SimConfig`."""
    if config.controller != "sac":  # spares building the settings of most runs
        return None
    sim = sim_config(config)
    if not sim.trains_in_batches():
        return None
    key = {"evaluator": config.evaluator, "terrain": config.terrain,
           "sim": sim.model_dump(mode="json")}  # fmt: skip
    return json.dumps(key, sort_keys=True)


def synthetic_fitness(plan, seed: int) -> float:
    """A smooth, deterministic stand-in for fitness: rewards legs and actuated joints,
    penalises very long bodies, plus a seeded jitter in [0, 0.01)."""
    score = 0.3 * plan.leg_pairs + 0.05 * plan.hinges - 0.04 * max(0, len(plan.segments) - 3) ** 2
    score += 0.1 * sum(len(s.legs.links) for s in plan.segments if s.legs) / max(1, plan.leg_pairs)
    jitter = int.from_bytes(hashlib.sha256(f"{seed}".encode()).digest()[:4], "big") / 2**32
    return round(score + 0.01 * jitter, 9)


_failed = EvaluationResult.failed


class _Read(NamedTuple):
    """A payload as `_read` read it."""

    payload: EvaluatePayload
    config: RunConfig
    grammar: Any
    design: Any
    derivation: Any


def evaluate_payload(
    payload: EvaluatePayload | Mapping[str, Any],
    *,
    progress_fn: Callable[[dict], None] | None = None,
) -> EvaluationResult:
    started = time.monotonic()
    read = _read(payload)
    if isinstance(read, EvaluationResult):
        return read
    return _evaluate_read(read, progress_fn, started)


def _read(data: EvaluatePayload | Mapping[str, Any]) -> _Read | EvaluationResult:
    """A payload read and its design checked against its grammar, or the failed result
    of a payload that is malformed or whose design is not valid."""
    try:
        payload = EvaluatePayload.model_validate(data)
        config = RunConfig.model_validate(payload.config)
        grammar = load_grammar(config.grammar)
        design = parse_design(payload.design_text)
        return _Read(payload, config, grammar, design, validate_design(design, grammar))
    except RoboMorphError as exc:
        return _failed(exc.code, exc.one_line())
    except Exception as exc:  # a malformed payload (ValidationError) is a failed evaluation
        return _failed("bad_payload", f"{type(exc).__name__}: {exc}")


def _evaluate_read(
    read: _Read, progress_fn: Callable[[dict], None] | None, started: float
) -> EvaluationResult:
    """`evaluate_payload` of a payload `_read` has read: one design alone."""
    payload, config, grammar, design, derivation = read
    seed = payload.seed
    if config.evaluator == "synthetic":
        return _synthetic(config, body_plan(derivation.graph, grammar), seed, progress_fn, started)
    try:
        sim = sim_config(config)
        train_xml, eval_xml = _compile(read, sim)
        from robomorph.shared.sim.evaluate import evaluate_xml

        result = evaluate_xml(train_xml, eval_xml, sim, seed=seed, progress_fn=progress_fn)
    except RoboMorphError as exc:
        return _failed(exc.code, exc.one_line())
    return result


def evaluate_payloads(
    payloads: Sequence[EvaluatePayload | Mapping[str, Any]],
    *,
    progress_fn: Callable[[int, dict], None] | None = None,
    programs: Callable[[], Any] | None = None,
) -> list[EvaluationResult]:
    """Evaluate several payloads as one batch: per payload, in order, its own result.

    Each design is read, checked and compiled alone (a bad one fails alone); those of
    runs with one `batch_key` train together (`robomorph.shared.sim.evaluate_xml_batch`), a
    payload of another key in a batch of its own, and a synthetic one by itself.
    `progress_fn(i, event)`: payload i's progress. `programs()`: the caller's
    `ProgramCache` (asked for only where a batch trains), which keeps the compiled
    programs for the next batch; None: built for each batch. Raises
    `robomorph.shared.sim.evaluate.BatchLaunchError` where a launch failed as a whole."""
    out: list[EvaluationResult | None] = [None] * len(payloads)
    sims: dict[str, SimConfig] = {}  # batch key -> the settings its designs train with
    batches: dict[str, list[tuple[int, Any]]] = {}  # batch key -> (i, its BatchJob)

    def progress(i: int) -> Callable[[dict], None] | None:
        return None if progress_fn is None else (lambda event: progress_fn(i, event))

    for i, data in enumerate(payloads):
        read = _read(data)
        if isinstance(read, EvaluationResult):
            out[i] = read
            continue
        try:
            key = batch_key(read.config)
            if read.config.evaluator == "synthetic" or key is None:
                out[i] = _evaluate_read(read, progress(i), time.monotonic())
                continue
            if key not in sims:
                sims[key] = sim_config(read.config)
            xmls = _compile(read, sims[key])
        except RoboMorphError as exc:
            out[i] = _failed(exc.code, exc.one_line())
            continue
        from robomorph.shared.sim.evaluate import BatchJob  # only where a design trains in a batch

        batches.setdefault(key, []).append((i, BatchJob(*xmls, read.payload.seed, progress(i))))
    for key, members in batches.items():
        from robomorph.shared.sim.evaluate import evaluate_xml_batch

        cache = None if programs is None else programs()
        results = evaluate_xml_batch([job for _, job in members], sims[key], programs=cache)
        for (i, _), result in zip(members, results, strict=True):
            out[i] = result
    return out  # type: ignore[return-value]


def compile_payloads_ahead(
    payloads: Sequence[EvaluatePayload | Mapping[str, Any]],
    *,
    programs: Callable[[], Any],
    free_bytes: int | None = None,
) -> int:
    """Compile ahead the batched programs that `evaluate_payloads(payloads,
    programs=programs)` would train the designs in (the largest group of one topology
    and `batch_key`; `robomorph.shared.sim.evaluate.compile_xml_batch`), kept in `programs()`.
    `free_bytes`: the batch size is the largest that fits them (as `fit_payload`).
    The B compiled; 0 where nothing would train in a batch (a payload that does not
    read or compile is left out). Raises what fails in the compile: the caller logs it,
    and a training never waits on it."""
    reads = [r for r in map(_read, payloads) if not isinstance(r, EvaluationResult)]
    keyed: dict[str, list[_Read]] = {}
    for r in reads:
        key = batch_key(r.config)
        if key is not None and r.config.evaluator != "synthetic":
            keyed.setdefault(key, []).append(r)
    if not keyed:
        return 0
    group = max(keyed.values(), key=len)
    sim = sim_config(group[0].config)
    from robomorph.shared.sim.evaluate import BatchJob, compile_xml_batch

    jobs = []
    for r in group:
        try:
            jobs.append(BatchJob(*_compile(r, sim), r.payload.seed))
        except RoboMorphError:
            continue  # it would fail alone; the rest may still batch
    return compile_xml_batch(jobs, sim, programs=programs(), free_bytes=free_bytes)


def fit_payload(
    payload: EvaluatePayload | Mapping[str, Any],
    *,
    programs: Callable[[], Any],
    free_bytes: int,
    most: int,
) -> int:
    """How many designs of the payload's topology and settings may train in one batch
    (`most` at most) within `free_bytes` of device memory, from its compiled programs'
    memory (`robomorph.shared.sim.evaluate.fit_xml_batch`). `most` for a run that trains no
    batched program (synthetic, another controller); 1 for a payload that does not read
    or compile (it fails alone). Raises what fails in the compile."""
    read = _read(payload)
    if isinstance(read, EvaluationResult):
        return 1
    if batch_key(read.config) is None or read.config.evaluator == "synthetic":
        return most
    sim = sim_config(read.config)
    try:
        xmls = _compile(read, sim)
    except RoboMorphError:
        return 1
    from robomorph.shared.sim.evaluate import BatchJob, fit_xml_batch

    job = BatchJob(*xmls, read.payload.seed)
    return fit_xml_batch(job, sim, programs=programs(), free_bytes=free_bytes, most=most)


def _compile(read: _Read, sim: SimConfig) -> tuple[str, str]:
    """The design's training and evaluation XMLs on its run's terrain."""
    from robomorph.shared.compiler.design import compile_for_evaluation

    return compile_for_evaluation(read.design, read.config.terrain, sim.compile_options())


def _synthetic(config: RunConfig, plan, seed: int, progress_fn, started: float) -> EvaluationResult:
    seconds = float(config.sim_overrides.get("synthetic_seconds", 0.0))
    if config.sim_overrides.get("synthetic_nan"):
        return _failed("nonfinite", "the synthetic evaluator was told to produce NaN")
    steps = 10
    for i in range(steps):
        if seconds > 0:
            time.sleep(seconds / steps)
        if progress_fn is not None:
            progress_fn({"phase": "train", "env_steps": (i + 1) * 100, "total_env_steps": steps * 100,
                         "elapsed_s": time.monotonic() - started})  # fmt: skip
    fitness = synthetic_fitness(plan, seed)
    if not math.isfinite(fitness):  # pragma: no cover - the function is finite
        return _failed("nonfinite", "non-finite synthetic fitness")
    return EvaluationResult(
        status="ok",
        fitness=fitness,
        evaluator="synthetic",
        timings=Timings(total_s=time.monotonic() - started),
        device="synthetic",
        seeds={"train": seed},
    )


def render_design_video(payload: VideoPayload | Mapping[str, Any]) -> dict:
    """The video of a design's recorded rollout: {"video_b64", "format"} or {"error"}.
    Runs wherever MuJoCo and a GL backend are (a generate or GPU worker, the embedded
    runner)."""
    import base64

    try:
        from robomorph.shared.compiler import CompileOptions, compile_design
        from robomorph.shared.compiler.video import render_video

        payload = VideoPayload.model_validate(payload)
        config = RunConfig.model_validate(payload.config)
        xml = compile_design(
            parse_design(payload.design_text),
            config.terrain,
            CompileOptions(self_collisions=True),
        )
        traj = payload.trajectory
        try:
            data = render_video(xml, traj.qpos, traj.fps, fmt="mp4")
            fmt = "mp4"
        except RoboMorphError as exc:
            if exc.code != "no_video_encoder":
                raise
            data, fmt = render_video(xml, traj.qpos, traj.fps, fmt="gif"), "gif"
    except RoboMorphError as exc:
        return {"error": exc.one_line()}
    except Exception as exc:  # a video is best-effort: never fail a run for one
        return {"error": f"{type(exc).__name__}: {exc}"}
    return {"video_b64": base64.b64encode(data).decode(), "format": fmt}
