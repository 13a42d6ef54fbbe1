"""`render_prompt`: the exact prompt generation 1 of a run would send (for
`robomorph prompt --terrain flat --seed 0`).

The paper's prompt does not name the terrain (the model learns what works only from the
few-shots), so the terrain appears only in a leading `#` comment line that says so; the
messages below it are byte for byte what the LLM generator sends.
"""

from __future__ import annotations

from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.evolution.loop import Evolution
from robomorph.shared.grammar import Grammar


def render_prompt(
    terrain: str,
    seed: int,
    *,
    config: EvolutionConfig | None = None,
    grammar: Grammar | None = None,
    actuation: str = "position",
) -> str:
    """The generation-1 prompt of a run with this seed (other settings from `config`)."""
    config = (config or EvolutionConfig()).model_copy(update={"seed": seed})
    config = EvolutionConfig.model_validate(config.model_dump())  # re-check the seed's bounds
    evolution = Evolution(config, grammar, actuation=actuation)
    state = evolution.init()
    _, requests = evolution.ask(state)
    prompt = requests[0].prompt
    header = (
        f"# generation 1 prompt: terrain {terrain} (not part of the prompt: the paper's prompt "
        f"does not name the terrain), seed {seed}, few-shot mode {config.few_shot_mode}, "
        f"grammar {evolution.grammar.id}, joints {actuation}, templates {prompt.version}, "
        f"hash {prompt.hash}"
    )
    return f"{header}\n\n{prompt.render()}"
