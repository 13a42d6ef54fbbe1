"""The run configuration: everything a run needs, frozen, validated, stored with the run.

A run is reproducible from its row: grammar version, terrain, controller and budget
preset (plus explicit overrides), the evolution parameters and seeds. `POST /runs`
validates a `RunConfig`; every bad field comes back as a 422 that names it.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from robomorph.shared.compiler.terrains import terrain_names
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.grammar.model import DEFAULT_GRAMMAR
from robomorph.shared.simconfig import controller_names, preset_names

# The choices are the registries' (`robomorph.shared.compiler.terrains`, the files of
# `shared/sim/controllers`, `robomorph.shared.simconfig.PRESETS`): a terrain, controller or preset
# added there is a choice of the API, the CLI and the dashboard's form. The `zero`
# controller (every actuator at 0) is one too: a run of it is the passive baseline, what
# designs score by falling, sliding or rolling on their own.
Terrain = Literal[terrain_names()]
Controller = Literal[controller_names()]
Preset = Literal[preset_names()]
Evaluator = Literal["simulation", "synthetic"]
# a sim_overrides value that is a list (terrain_scan, clock_hz, hidden_layers): numbers only
SimList = Annotated[list[float], Field(max_length=64)]

# Options of the machine that runs a run, not stored with it: `robomorph run --slots`,
# `robomorph worker gpu --slots` and the slots a worker registers with (`POST
# /v1/internal/workers/register`); `robomorph worker gpu --batch` (how many queued designs
# of one topology a slot claims and trains together, `POST
# /v1/internal/evaluations/{id}/claim-batch`), `--batch-fit` and `--compile-ahead` (`POST
# /v1/internal/evaluations/{id}/peek-batches`); `--seeds` of `robomorph run` and the
# dashboard's form.
Slots = Annotated[
    int, Field(ge=1, le=64, description="Designs evaluated at once, each in its own process.")
]
BATCH_MAX = 64
Batch = Annotated[
    int,
    Field(
        default=1, ge=1, le=BATCH_MAX,
        description="Designs of one topology a slot trains at once, in one batched SAC "
        "program (1: one at a time). Runs of other controllers train one at a time.",
    ),
]  # fmt: skip
BatchFit = Annotated[
    bool,
    Field(
        default=False,
        description="Choose each batch's size from its compiled program's memory "
        "(XLA's analysis) against the device's free memory (on a GPU the card's share "
        "of each slot, on the CPU the host's available memory), with a margin; never "
        "above --batch.",
    ),
]
CompileAhead = Annotated[
    bool,
    Field(
        default=False,
        description="While a batch trains, compile the programs of the next queued "
        "batches (read from the coordinator, nothing claimed) on the host's cores, so "
        "they compile nothing when they come.",
    ),
]
Seeds = Annotated[
    int,
    Field(
        default=1, ge=1, le=64, description="Runs of one experiment, with seeds seed, seed+1, ..."
    ),
]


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
        default="sac",
        description="Controller trained or run for each design, a module of "
        "shared/sim/controllers (sac: the paper's; zero: no control, the passive baseline).",
    )
    preset: Preset = Field(
        default="paper",
        description="Simulation budget: paper, fast (~1/10) or smoke (seconds, CPU).",
    )
    sim_overrides: dict[str, float | int | bool | str | SimList] = Field(
        default_factory=dict, max_length=32,
        description="Explicit simulation settings on top of the preset (e.g. "
        "{'num_timesteps': 200000}, {'terrain_scan': [0, 0.1, 0.2]}).",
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
        from robomorph.shared.grammar.model import available_grammars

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
        from robomorph.shared.simconfig import checked_preset

        sim = {k: v for k, v in value.items() if not k.startswith("synthetic_")}
        try:
            checked_preset(info.data["preset"], controller=info.data["controller"], **sim)
        except RoboMorphError as e:  # pydantic reports a ValueError as this field's error
            raise ValueError(e.message) from None
        return value

    @property
    def seed(self) -> int:
        return self.evolution.seed


# Slots (evaluator processes) for one GPU when not told: on one H100 with 16 CPU cores, at
# the paper's budget, 169 GPU-s per design with 1 slot, 60 with 2, 41 with 4 and 41 with 8
# over the 32-design panel (docs/benchmarks.md, "The slot sweep, pass by pass"); about
# 2.3 GB of GPU memory a slot. On the CPU every evaluator uses all the cores: one.
GPU_SLOTS = 4

# Without a GPU: MPPI on native MuJoCo at the smoke budget, and at that preset a small
# evolution, so that a first `robomorph run` ends in minutes.
CPU_RUN: dict[str, Any] = {"controller": "mppi", "preset": "smoke"}
CPU_EVOLUTION: dict[str, Any] = {"generations": 6, "population": 8}


def default_machine_options(*, gpu: bool, preset: str | None = None) -> dict[str, Any]:
    """What a run on this machine takes where not told: `controller`, `preset`,
    `generations`, `population` and `slots`. On a GPU, the configs' defaults (the paper's)
    and `GPU_SLOTS` evaluators; on a CPU, `CPU_RUN`, one evaluator, and `CPU_EVOLUTION` at
    the CPU preset. `preset`: the one chosen, if any (the evolution's size follows it)."""
    run, evolution = RunConfig.model_fields, EvolutionConfig.model_fields
    chosen = {name: run[name].default for name in CPU_RUN} if gpu else dict(CPU_RUN)
    chosen["preset"] = preset or chosen["preset"]
    small = not gpu and chosen["preset"] == CPU_RUN["preset"]
    for name in CPU_EVOLUTION:
        chosen[name] = CPU_EVOLUTION[name] if small else evolution[name].default
    chosen["slots"] = GPU_SLOTS if gpu else 1
    return chosen
