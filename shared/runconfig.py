"""The run configuration: everything a run needs, frozen, validated, stored with the run.

A run is reproducible from its row: grammar version, terrain, controller and budget
preset (plus explicit overrides), the evolution parameters and seeds. `POST /runs`
validates a `RunConfig`; every bad field comes back as a 422 that names it.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from shared.errors import RoboMorphError
from shared.evolution.config import EvolutionConfig
from shared.grammar.model import DEFAULT_GRAMMAR

TERRAINS = ("flat", "frozen", "ridged", "beams", "gap", "stepped", "wall")
CONTROLLERS = ("sac", "ppo", "mppi")
PRESETS = ("paper", "fast", "smoke")

Terrain = Literal["flat", "frozen", "ridged", "beams", "gap", "stepped", "wall"]
Controller = Literal["sac", "ppo", "mppi"]
Preset = Literal["paper", "fast", "smoke"]
Evaluator = Literal["simulation", "synthetic"]


class RunConfig(BaseModel):
    """One evolution run (one seed). Field descriptions are the API and CLI help."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str | None = Field(default=None, max_length=200, description="A label for people.")
    experiment: str | None = Field(
        default=None, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$",
        description="Groups the runs of one experiment (e.g. several seeds).",
    )  # fmt: skip
    terrain: Terrain = Field(default="flat", description="Terrain the designs are evaluated on.")
    controller: Controller = Field(
        default="sac", description="sac (the paper), ppo, or mppi (RoboGrammar's MPC)."
    )
    preset: Preset = Field(
        default="paper",
        description="Simulation budget: paper, fast (~1/10) or smoke (seconds, CPU).",
    )
    sim_overrides: dict[str, float | int | bool | str] = Field(
        default_factory=dict, max_length=32,
        description="Explicit simulation settings on top of the preset (e.g. {'num_timesteps': 200000}).",
    )  # fmt: skip
    evaluator: Evaluator = Field(
        default="simulation",
        description="simulation (train and evaluate in MuJoCo/MJX); synthetic: a cheap deterministic "
        "function of the body plan, for tests and load tests only.",
    )
    evolution: EvolutionConfig = Field(default_factory=EvolutionConfig)
    grammar: str = Field(
        default=DEFAULT_GRAMMAR, max_length=100, description="Grammar data file id."
    )
    max_attempts: int = Field(
        default=3, ge=1, le=10, description="Evaluation attempts before a design is failed."
    )
    pictures: bool = Field(
        default=True, description="Render a picture of every valid design on its terrain."
    )
    videos: bool = Field(
        default=True,
        description="Render a video of the trained policy for each generation's best design and the final top-K.",
    )

    @field_validator("grammar")
    @classmethod
    def _grammar(cls, value: str) -> str:
        from shared.grammar.model import available_grammars

        if value not in available_grammars():
            raise ValueError(
                f"unknown grammar {value!r}; packaged: {', '.join(available_grammars())}"
            )
        return value

    @field_validator("sim_overrides")
    @classmethod
    def _overrides(cls, value: dict, info: ValidationInfo) -> dict:
        for key in value:  # a SimConfig field, or section.field (e.g. sac.reward_scaling)
            if len(key) > 64 or not all(part.isidentifier() for part in key.split(".")):
                raise ValueError(f"{key!r} is not a simulation setting name")
        if "preset" not in info.data or "controller" not in info.data:
            return value  # those fields failed already; their errors say so
        # Refuse at submission what every evaluation would fail on: build the SimConfig.
        from shared.simconfig import checked_preset

        sim = {k: v for k, v in value.items() if not k.startswith("synthetic_")}
        try:
            checked_preset(info.data["preset"], controller=info.data["controller"], **sim)
        except RoboMorphError as e:  # pydantic reports a ValueError as this field's error
            raise ValueError(e.message) from None
        return value

    @property
    def seed(self) -> int:
        return self.evolution.seed
