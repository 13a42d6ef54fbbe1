"""One generate task, as a domain function: a slot's payload -> a JSON proposal.

Called by a generate worker's Celery task and by the embedded runner. Each slot has its
own seed, so a run's designs do not depend on which worker made them or in what order.
The design must pass the paper's "corrupted XML" check (it compiles and loads in MuJoCo)
before it is proposed; a picture of it on its terrain goes along where GL is available.
Never raises for a bad design: that is a proposal with an error.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from typing import Any

from robomorph.shared.coordination.evaluation import compile_options, sim_config
from robomorph.shared.coordination.rendering import RenderThread
from robomorph.shared.design import parse_design, validate_design
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution import (
    Elite,
    FewShot,
    GenerationRequest,
    Proposal,
    build_prompt,
)
from robomorph.shared.evolution.loop import derive_seed
from robomorph.shared.grammar import load_grammar
from robomorph.shared.protocol.messages import DesignProposal, GeneratePayload, Usage
from robomorph.shared.runconfig import RunConfig


def generate_proposal(
    payload: GeneratePayload | Mapping[str, Any], *, generator=None, endpoints=None,
    renderer: RenderThread | None = None,
) -> DesignProposal:  # fmt: skip
    """Run the run's generator for one slot; returns its proposal. Never raises for a
    bad design: that is a proposal with an error. A slot that re-evaluates a member of Q
    (the payload's `remeasure`) proposes that design, without the generator. `endpoints`
    are the LLM endpoints this process may call (the settings' `llm_endpoints`): a run
    asking for another fails its proposal with `llm_endpoint_not_allowed`, unsent.
    `renderer` draws the design's picture (the caller's render thread; without one, a
    thread of its own for this call)."""
    payload = GeneratePayload.model_validate(payload)
    config = RunConfig.model_validate(payload.config)
    grammar = load_grammar(config.grammar)
    request = generation_request(config, payload)
    elite = payload.remeasure
    if elite is not None:
        proposal = Elite.model_validate(elite).as_remeasure(request.slot)
    else:
        if generator is None:
            from robomorph.shared.evolution import make_generator

            options = {}
            if config.evolution.generator == "llm":
                # what the coordinator reserved of the run's budget for this slot, if any
                options = {"endpoints": endpoints, "budget_usd": payload.llm_budget_usd}
            generator = make_generator(config.evolution, grammar=grammar, **options)
        try:
            (proposal,) = generator.generate(
                [request], seed=derive_seed(config.seed, payload.generation)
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
        out["usage"] = Usage(
            model=config.evolution.llm_model,
            prompt_tokens=proposal.prompt_tokens,
            completion_tokens=proposal.completion_tokens,
            cost_usd=proposal.cost_usd,
        )
    if proposal.design_text is not None and proposal.error_code is None:
        problem, topology = compile_check(proposal.design_text, config)
        if problem is not None:
            out["error_code"], out["error_message"] = problem
        else:
            out["topology"] = topology  # None without MuJoCo: no grouping for dispatch
            if config.pictures:
                if renderer is None:
                    with RenderThread() as own:
                        picture = design_picture(proposal.design_text, config, own)
                else:
                    picture = design_picture(proposal.design_text, config, renderer)
                if picture is not None:
                    out["picture_b64"] = picture
    return DesignProposal(**out)


def generation_request(
    config: RunConfig, payload: GeneratePayload | Mapping[str, Any]
) -> GenerationRequest:
    """A slot's request to its generator: its seed, the generation's few-shots, the prompt."""
    payload = GeneratePayload.model_validate(payload)
    shots = tuple(FewShot.model_validate(f) for f in payload.fewshots)
    with_fitness = config.evolution.fitness_in_prompt
    return GenerationRequest(
        generation=payload.generation,
        slot=payload.slot,
        seed=derive_seed(config.seed, payload.generation, payload.slot),
        fewshots=shots,
        with_fitness=with_fitness,
        prompt=build_prompt(
            load_grammar(config.grammar), shots, with_fitness=with_fitness,
            actuation=sim_config(config).actuation,
        ),
    )  # fmt: skip


def design_picture(text: str, config: RunConfig, renderer: RenderThread) -> str | None:
    """A PNG (base64) of the design on its terrain, by whichever worker compiled it; None
    where no GL backend is available. Drawn on `renderer` (GL contexts belong to a thread)."""
    try:
        from robomorph.shared.compiler import CompileOptions
        from robomorph.shared.compiler.design import compile_design
        from robomorph.shared.compiler.render import render_png

        xml = compile_design(
            parse_design(text), config.terrain, CompileOptions(self_collisions=True)
        )
        png = renderer.run(render_png, xml, width=320, height=240, timeout=120)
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
        from robomorph.shared.compiler.design import compile_design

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
    from robomorph.shared.compiler.topology import model_topology

    return None, model_topology(model)
