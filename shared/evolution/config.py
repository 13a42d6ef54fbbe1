"""The evolution part of a run configuration (paper §Experiments/Experimental Setup).

Defaults are the paper's: K=3 few-shot examples, 32 designs per generation, 50
generations, GPT-4o at temperature 1.0, no fitness in the prompt. `few_shot_mode` and
`fitness_in_prompt` select the four evolution strategies of §Ablation (see
`EVOLUTION_STRATEGIES`). Every field is bounded so that an API can answer 422 naming the
offending field.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

FewShotMode = Literal["evolve", "fixed", "zero_shot"]
GeneratorName = Literal["llm", "mutation", "random"]

MAX_SEED = 2**63 - 1


class EvolutionConfig(BaseModel):
    """How designs are proposed and selected. The field descriptions are the CLI help."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    k: int = Field(
        default=3, ge=1, le=64, description="Few-shot examples, and size of the elite queue Q."
    )
    population: int = Field(
        default=32, ge=1, le=1024, description="Designs proposed per generation."
    )
    generations: int = Field(
        default=50, ge=1, le=1000, description="Number of generations (evolutions)."
    )
    temperature: float = Field(default=1.0, ge=0.0, le=2.0, description="LLM sampling temperature.")
    fitness_in_prompt: bool = Field(
        default=False,
        description="Show each few-shot's fitness in the prompt (the paper omits it: it reduced exploration).",
    )
    few_shot_mode: FewShotMode = Field(
        default="evolve",
        description=(
            "evolve: few-shots are Q's designs (the method); fixed: few-shots stay the initial "
            "random designs (prompting without evolution); zero_shot: no few-shots."
        ),
    )
    generator: GeneratorName = Field(
        default="llm",
        description="Design generator: llm (the paper), mutation (grammar mutation/crossover EA), random.",
    )
    llm_model: str = Field(
        default="gpt-4o", min_length=1, max_length=200, description="Chat model name."
    )
    llm_max_tokens: int = Field(
        default=4096,
        ge=1,
        le=100_000,
        description="Reply token limit (the paper's replies average ~1500 tokens; a cut reply is lost).",
    )
    llm_endpoint: str | None = Field(
        default=None,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        description=(
            "Name of an LLM endpoint the operator allows (ROBOMORPH_LLM_ENDPOINTS; "
            "GET /dashboard/api/options lists them); None: the first allowed one."
        ),
    )
    llm_base_url: str | None = Field(
        default=None,
        max_length=2000,
        description=(
            "OpenAI-compatible endpoint root (e.g. http://127.0.0.1:8000/v1); it must be the URL "
            "of an allowed endpoint (with `robomorph run`, --llm-base-url allows it). None: "
            "llm_endpoint's."
        ),
    )
    repair_round: bool = Field(
        default=False,
        description="Send an invalid design's checker error back to the LLM once, and use its corrected design.",
    )
    reevaluate_duplicates: bool = Field(
        default=False,
        description=(
            "Evaluate a design again when it was already evaluated (default: reuse its "
            "fitness); its fitness is then the mean of its draws."
        ),
    )
    elite_draws: int = Field(
        default=1,
        ge=1,
        le=64,
        description=(
            "Evaluations a member of Q is scored by (beyond the paper, which uses one): each "
            "generation, every member of Q with fewer draws is evaluated once more in one of "
            "the population's slots (at most population - 1 of them), and Q ranks it by the "
            "mean of its draws, so one lucky draw does not hold a place."
        ),
    )
    seed: int = Field(
        default=0, ge=0, le=MAX_SEED, description="Seed of the run (initial few-shots, operators)."
    )
    budget_usd: float | None = Field(
        default=None,
        gt=0.0,
        le=1_000_000.0,
        description="Stop sending LLM requests once this much is spent.",
    )
    proposals_in_flight: int = Field(
        default=32,
        ge=1,
        le=256,
        description=(
            "A generation's proposals (LLM calls) in flight at once; the operator's "
            "ROBOMORPH_PROPOSALS_IN_FLIGHT_MAX caps it. Designs do not depend on it."
        ),
    )
    crossover_rate: float = Field(
        default=0.2,
        ge=0.0,
        le=1.0,
        description="Mutation generator: chance a child is a crossover of two parents.",
    )

    @field_validator("llm_base_url")
    @classmethod
    def _url(cls, value: str | None) -> str | None:
        if value is None:
            return None
        from robomorph.shared.llm.endpoints import normalize_url

        value = value.strip()
        normalize_url(value)  # http(s), a host, no credentials, query or fragment
        return value.rstrip("/")

    @field_validator("llm_model")
    @classmethod
    def _model(cls, value: str) -> str:
        value = value.strip()
        if not value or any(c.isspace() for c in value):
            raise ValueError("must be a model name without spaces, e.g. 'gpt-4o'")
        return value

    @model_validator(mode="after")
    def _fitness_needs_evolution(self) -> EvolutionConfig:
        if self.fitness_in_prompt and self.few_shot_mode != "evolve":
            # fixed few-shots are the unevaluated random designs, zero-shot has none.
            raise ValueError(
                f"fitness_in_prompt needs few_shot_mode 'evolve' (got {self.few_shot_mode!r}): "
                "only evolved few-shots have a fitness"
            )
        return self


# The four evolution strategies of §Ablation ("Evolution strategy"), as config overrides.
EVOLUTION_STRATEGIES: dict[str, dict[str, object]] = {
    "zero_shot": {"few_shot_mode": "zero_shot", "fitness_in_prompt": False},
    "prompting_without_evolution": {"few_shot_mode": "fixed", "fitness_in_prompt": False},
    "evolution_with_fitness": {"few_shot_mode": "evolve", "fitness_in_prompt": True},
    "evolution_without_fitness": {"few_shot_mode": "evolve", "fitness_in_prompt": False},
}


def default_evolution_config() -> EvolutionConfig:
    """The paper's settings."""
    return EvolutionConfig()
