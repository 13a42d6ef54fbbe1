"""Evolution: Algorithm 1 of the paper as ask/tell, its prompts, generators and metrics.

Pure domain code: no Celery, HTTP server or database. The service and the CLI drive
`Evolution.init/ask/tell_proposals/tell_fitness`; `run_evolution` drives them in-process.

Public API: `EvolutionConfig`, `Evolution`, `EvolutionState`, `run_evolution`,
`RunResult`, the records (`GenerationRequest`, `Proposal`, `Candidate`, `DesignRecord`,
`GenerationRecord`, `Elite`), the prompts (`FewShot`, `Prompt`, `build_system_prompt`,
`build_user_prompt`, `build_messages`, `build_prompt`), the generators (`Generator`,
`LLMGenerator`, `MutationGenerator`, `RandomGenerator`, `make_generator`, `propose`), the metrics
(`GenerationStats`, `Diversity`, `plan_distance`, `summarize_seeds`, `t_quantile`) and
`render_prompt`.
"""

from robomorph.shared.evolution.config import (
    EVOLUTION_STRATEGIES,
    EvolutionConfig,
    default_evolution_config,
)
from robomorph.shared.evolution.generators import (
    GENERATORS,
    Generator,
    MutationGenerator,
    RandomGenerator,
    generator_names,
    make_generator,
    propose,
)
from robomorph.shared.evolution.llm_generator import LLMGenerator
from robomorph.shared.evolution.loop import Evolution, EvolutionState, derive_seed
from robomorph.shared.evolution.metrics import (
    Diversity,
    GenerationStats,
    SeedSummary,
    best_fitness_curve,
    diversity,
    mean_confidence_interval,
    plan_distance,
    summarize_seeds,
    t_quantile,
)
from robomorph.shared.evolution.preview import render_prompt
from robomorph.shared.evolution.prompts import (
    PROMPT_VERSION,
    FewShot,
    Prompt,
    build_messages,
    build_prompt,
    build_system_prompt,
    build_user_prompt,
)
from robomorph.shared.evolution.records import (
    Candidate,
    DesignRecord,
    Elite,
    EvolutionError,
    GenerationRecord,
    GenerationRequest,
    Proposal,
)
from robomorph.shared.evolution.run import RunResult, run_evolution

__all__ = [
    "EVOLUTION_STRATEGIES", "GENERATORS", "PROMPT_VERSION", "Candidate", "DesignRecord",
    "Diversity", "Elite", "Evolution", "EvolutionConfig", "EvolutionError", "EvolutionState",
    "FewShot", "GenerationRecord", "GenerationRequest", "GenerationStats", "Generator",
    "LLMGenerator", "MutationGenerator", "Prompt", "Proposal", "RandomGenerator", "RunResult",
    "SeedSummary", "best_fitness_curve", "build_messages", "build_prompt",
    "build_system_prompt", "build_user_prompt", "default_evolution_config", "derive_seed",
    "diversity", "generator_names", "make_generator", "mean_confidence_interval",
    "plan_distance", "propose", "render_prompt", "run_evolution", "summarize_seeds", "t_quantile",
]  # fmt: skip
