"""`run_evolution`: Algorithm 1 driven to the end in this process.

The impure edge of the package: it calls the generator (which may use the network) and
the injected `evaluate`. The service does not use it; it drives `Evolution`'s ask/tell
itself, across processes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from pydantic import BaseModel, ConfigDict

from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.evolution.generators import Generator, make_generator, propose
from robomorph.shared.evolution.loop import Evolution, EvolutionState, derive_seed
from robomorph.shared.evolution.metrics import GenerationStats
from robomorph.shared.evolution.records import Candidate, Elite, EvolutionError, GenerationRecord
from robomorph.shared.grammar import Grammar


class RunResult(BaseModel):
    """A finished in-process run: the final state and every generation's records."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    config: EvolutionConfig
    state: EvolutionState
    generations: tuple[GenerationRecord, ...]

    @property
    def history(self) -> tuple[GenerationStats, ...]:
        return self.state.history

    @property
    def best(self) -> Elite | None:
        return self.state.best

    @property
    def best_curve(self) -> list[float | None]:
        return [s.best_fitness for s in self.state.history]


Evaluate = Callable[[list[Candidate]], Sequence[float | None]]
Progress = Callable[[GenerationStats, EvolutionState], None]


def run_evolution(
    config: EvolutionConfig,
    generator: Generator | None,
    evaluate: Evaluate,
    *,
    grammar: Grammar | None = None,
    progress: Progress | None = None,
) -> RunResult:
    """Run Algorithm 1 to the end in this process. `generator` None builds the one the
    config names. `evaluate` gets the candidates that need a fitness and returns one
    fitness (None/NaN: failed) per candidate, in order. `progress(stats, state)` is called
    after every generation."""
    evolution = Evolution(config, grammar)
    owned = generator is None
    if generator is None:
        generator = make_generator(config, grammar=evolution.grammar)
    state = evolution.init()
    generations: list[GenerationRecord] = []
    try:
        while not state.done:
            state, requests = evolution.ask(state)
            seed = derive_seed(state.seed, state.generation)
            proposals = propose(generator, requests, seed=seed)
            state, candidates = evolution.tell_proposals(state, proposals)
            todo = [c for c in candidates if c.evaluate]
            if todo:
                values = list(evaluate(todo))
                if len(values) != len(todo):
                    raise EvolutionError(
                        f"evaluate returned {len(values)} fitnesses for {len(todo)} designs",
                        code="bad_fitness_count",
                    )
                results = {c.slot: v for c, v in zip(todo, values, strict=True)}
                state = evolution.tell_fitness(state, results)
            assert state.last is not None
            generations.append(state.last)
            if progress is not None:
                progress(state.history[-1], state)
    finally:
        close = getattr(generator, "close", None)
        if owned and callable(close):
            close()  # a generator built here may hold a client (threads, connections)
    return RunResult(config=config, state=state, generations=tuple(generations))
