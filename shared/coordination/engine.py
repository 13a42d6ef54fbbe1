"""The bridge between the scheduler's rows and the evolution engine (Algorithm 1).

The engine (`shared.evolution.Evolution`) is ask/tell over an immutable, serialisable
state; the scheduler keeps that state as JSON on the run row. Proposals are generated
one slot at a time (a Celery task or an in-process executor), each with the slot's own
seed, so a run's designs do not depend on which worker made them or in what order; at
the barrier the generation's proposals and fitnesses are told to the engine in slot
order, which updates Q and the next few-shots exactly as the in-process loop would.
"""

from __future__ import annotations

import base64
import threading
from dataclasses import dataclass
from typing import Any

from shared.coordination.evaluation import compile_options, sim_config
from shared.design import parse_design, validate_design
from shared.errors import RoboMorphError
from shared.evolution import (
    Elite,
    Evolution,
    EvolutionState,
    FewShot,
    GenerationRequest,
    Proposal,
    build_prompt,
)
from shared.evolution.loop import derive_seed
from shared.grammar import load_grammar
from shared.runconfig import RunConfig

_engines: dict[str, Evolution] = {}
_engines_lock = threading.Lock()


def _engine(config: RunConfig) -> Evolution:
    """One engine per configuration in this process, so its cache of checked designs
    (filled as proposals arrive) makes the barrier's tell cheap."""
    # the fields the engine's prompt depends on (the actuation comes from the last three)
    key = config.model_dump_json(
        include={"evolution", "grammar", "preset", "controller", "sim_overrides"}
    )
    with _engines_lock:
        evo = _engines.get(key)
        if evo is None:
            if len(_engines) > 64:
                _engines.clear()
            evo = _engines[key] = Evolution(
                config.evolution, load_grammar(config.grammar),
                actuation=sim_config(config).actuation,
            )  # fmt: skip
    return evo


def initial_state(config: RunConfig) -> dict:
    """The state before generation 1: K random few-shots from the run's seed."""
    return _engine(config).init().model_dump(mode="json")


def fewshots(state: dict, config: RunConfig) -> list[dict]:
    return [f for f in EvolutionState.model_validate(state).model_dump(mode="json")["fewshots"]]


def remeasure(state: dict, config: RunConfig, slot: int) -> dict | None:
    """The member of Q that slot `slot` of the coming generation evaluates again
    (`elite_draws`), as JSON; None for a slot that the generator fills."""
    if config.evolution.elite_draws <= 1:
        return None  # the paper's one draw: no plan, and no state to read per proposal
    elite = _engine(config).remeasure_plan(EvolutionState.model_validate(state)).get(slot)
    return None if elite is None else elite.model_dump(mode="json")


def remembered_fitness(state: dict, design_id: str) -> float | None:
    """The fitness the engine keeps for a design evaluated at an earlier barrier: the mean
    of its evaluations (one, unless it was drawn again); None if it has none."""
    value = (state.get("evaluated") or {}).get(design_id)
    return None if value is None else float(value)


def evaluation_seed(run_seed: int, generation: int, slot: int) -> int:
    return derive_seed(run_seed, "evaluate", generation, slot) % (2**31)


# ----------------------------------------------------------------- generation side


def generate_proposal(payload: dict, *, generator=None, endpoints=None) -> dict:
    """Run the run's generator for one slot; returns a JSON proposal. Never raises for a
    bad design: that is a proposal with an error. A slot that re-evaluates a member of Q
    (the payload's `remeasure`) proposes that design, without the generator. `endpoints`
    are the LLM endpoints this process may call (the settings' `llm_endpoints`): a run
    asking for another fails its proposal with `llm_endpoint_not_allowed`, unsent."""
    config = RunConfig.model_validate(payload["config"])
    grammar = load_grammar(config.grammar)
    shots = tuple(FewShot.model_validate(f) for f in payload["fewshots"])
    with_fitness = config.evolution.fitness_in_prompt
    request = GenerationRequest(
        generation=payload["generation"],
        slot=payload["slot"],
        seed=derive_seed(config.seed, payload["generation"], payload["slot"]),
        fewshots=shots,
        with_fitness=with_fitness,
        prompt=build_prompt(
            grammar, shots, with_fitness=with_fitness, actuation=sim_config(config).actuation
        ),
    )
    elite = payload.get("remeasure")
    if elite is not None:
        proposal = Elite.model_validate(elite).as_remeasure(request.slot)
    else:
        if generator is None:
            from shared.evolution import make_generator

            options = {"endpoints": endpoints} if config.evolution.generator == "llm" else {}
            generator = make_generator(config.evolution, grammar=grammar, **options)
        try:
            (proposal,) = generator.generate(
                [request], seed=derive_seed(config.seed, payload["generation"])
            )
        except RoboMorphError as exc:
            proposal = Proposal.failed(request.slot, exc.code, exc.one_line())
    out = {
        "text": proposal.design_text,
        "reasoning": proposal.reasoning,
        "raw_reply": proposal.raw,
        "prompt": proposal.prompt.model_dump(mode="json") if proposal.prompt is not None else None,
        "error_code": proposal.error_code,
        "error_message": proposal.error_message,
        "repaired": proposal.repaired,
        "first_error": proposal.first_error,
    }
    if proposal.prompt_tokens or proposal.completion_tokens or proposal.cost_usd:
        out["usage"] = {
            "model": config.evolution.llm_model,
            "prompt_tokens": proposal.prompt_tokens,
            "completion_tokens": proposal.completion_tokens,
            "cost_usd": proposal.cost_usd,
        }
    if proposal.design_text is not None and proposal.error_code is None:
        problem, topology = compile_check(proposal.design_text, config)
        if problem is not None:
            out["error_code"], out["error_message"] = problem
        else:
            out["topology"] = topology  # None without MuJoCo: no grouping for dispatch
            if config.pictures:
                picture = design_picture(proposal.design_text, config)
                if picture is not None:
                    out["picture_b64"] = picture
    return out


_renderer = None  # one thread renders for the whole process: GL contexts belong to a thread


def in_render_thread(fn, *args, timeout: float = 600, **kwargs):
    """Run `fn` on this process's one rendering thread."""
    global _renderer
    from concurrent.futures import ThreadPoolExecutor

    with _render_lock:
        if _renderer is None:
            _renderer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render")
    return _renderer.submit(fn, *args, **kwargs).result(timeout=timeout)


def _render(xml: str) -> bytes:
    from shared.compiler.render import render_png

    return in_render_thread(render_png, xml, width=320, height=240, timeout=120)


_render_lock = threading.Lock()


def design_picture(text: str, config: RunConfig) -> str | None:
    """A PNG (base64) of the design on its terrain, by whichever worker compiled it; None
    where no GL backend is available. One render at a time per process (GL contexts)."""
    try:
        from shared.compiler import CompileOptions
        from shared.compiler.design import compile_design

        xml = compile_design(
            parse_design(text), config.terrain, CompileOptions(self_collisions=True)
        )
        png = _render(xml)
    except Exception:  # no GL, or MuJoCo missing: the design has no picture
        return None
    return base64.b64encode(png).decode()


def compile_check(text: str, config: RunConfig) -> tuple[tuple[str, str] | None, str | None]:
    """The paper's "corrupted XML" check: the design must compile and load in MuJoCo.
    Returns ((code, message) or None, the loaded model's topology key or None). Without
    MuJoCo installed only the XML is built (and there is no topology)."""
    try:
        design = parse_design(text)
        validate_design(design, load_grammar(config.grammar))
        from shared.compiler.design import compile_design

        xml = compile_design(design, config.terrain, compile_options(config, self_collisions=True))
    except RoboMorphError as exc:
        return (exc.code, exc.one_line()), None
    try:
        import mujoco
    except ImportError:
        return None, None
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:  # MuJoCo's compiler error text
        return ("model_rejected", f"MuJoCo rejects the compiled design: {exc}"), None
    from shared.compiler.topology import model_topology

    return None, model_topology(model)


@dataclass(frozen=True)
class Checked:
    ok: bool
    text: str | None
    design_id: str | None = None
    plan: dict | None = None
    error_code: str | None = None
    error_message: str | None = None


def check_proposal(proposal: dict, config: RunConfig) -> Checked:
    """The coordinator's cheap check of a proposal (parse, grammar checker, id)."""
    text = proposal.get("text")
    if proposal.get("error_code") or not text:
        return Checked(
            False, text, error_code=proposal.get("error_code") or "no_design",
            error_message=proposal.get("error_message") or "the generator returned no design",
        )  # fmt: skip
    try:
        canonical, identity, plan = _engine(config).check_text(text)
    except RoboMorphError as exc:
        return Checked(False, text, error_code=exc.code, error_message=exc.one_line())
    return Checked(True, canonical, design_id=identity, plan=_plan_json(plan))


def _plan_json(plan) -> dict:
    from dataclasses import asdict

    out = asdict(plan)
    out.update(
        summary=plan.describe(), leg_pairs=plan.leg_pairs, wheels=plan.wheels, hinges=plan.hinges
    )
    return out


# ---------------------------------------------------------------- the barrier


def select(
    state: dict, config: RunConfig, number: int, rows: list[Any],
    *, usage: dict[int, tuple[int, int, float | None]] | None = None,
) -> tuple[dict, dict]:  # fmt: skip
    """Tell the engine generation `number` (all rows terminal); returns the new state and
    the generation's stats. `usage`: design row id -> (prompt tokens, completion tokens,
    cost in USD) of its LLM calls, so the generation's stats carry its cost."""
    evo = _engine(config)
    st = EvolutionState.model_validate(state)
    if st.generation != number or st.phase != "ask":
        raise RoboMorphError(
            f"engine state is at generation {st.generation} ({st.phase}), expected {number}",
            code="engine_out_of_step",
        )
    st, _ = evo.ask(st)
    proposals = []
    usage = usage or {}
    for row in sorted(rows, key=lambda r: r.slot):
        failed = row.status == "invalid"
        prompt_tokens, completion_tokens, cost = usage.get(row.id, (0, 0, 0.0))
        proposals.append(
            Proposal(
                slot=row.slot,
                design_text=row.text,
                reasoning=row.reasoning or "",
                raw=row.raw_reply,
                error_code=row.error_code if failed else None,
                error_message=row.error_message if failed else None,
                prompt_tokens=prompt_tokens,
                completion_tokens=completion_tokens,
                cost_usd=cost,
            )
        )
    st, candidates = evo.tell_proposals(st, proposals)
    by_slot = {r.slot: r for r in rows}
    results = {c.slot: by_slot[c.slot].fitness for c in candidates if c.evaluate}
    if results or st.phase == "fitness":
        st = evo.tell_fitness(st, results)
    stats = st.history[-1].model_dump(mode="json") if st.history else {}
    values = sorted(r.fitness for r in rows if r.fitness is not None)
    stats["median_fitness"] = (
        None if not values else (values[len(values) // 2] + values[(len(values) - 1) // 2]) / 2
    )
    best = st.best
    stats["best_fitness"] = best.fitness if best else None
    stats["best_generation"] = best.generation if best else None
    stats["best_slot"] = best.slot if best else None
    return st.model_dump(mode="json"), stats
