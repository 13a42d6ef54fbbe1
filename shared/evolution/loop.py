"""Algorithm 1 of the paper (§Method, "Evolution"), as ask/tell.

    fewshots <- K random designs sampled from the grammar
    for each generation:
        for j in 1..population:
            design, reason <- generator(prompt_system, prompt_user, fewshots)
            if the design does not compile: continue          # recorded, skipped
            fitness <- Evaluate(design)
            if fitness > Q's worst fitness: replace Q's worst by (fitness, design, reason)
        fewshots <- Q's designs with their reasons

The strategy never calls the generator or the fitness function: `ask` says what to
generate, `tell_proposals` checks what came back and says what to evaluate,
`tell_fitness` takes the fitnesses. `run_evolution` (run.py) drives the loop in-process;
the service drives the same calls across processes. State is an immutable value.

Readings of what Algorithm 1 leaves open, and the choices made here:
- Q starts as the K random few-shots at fitness -inf: Q holds evaluated designs only,
  and until K designs have a fitness the remaining few-shots are the first random ones.
- Q keeps the top K by fitness, ties going to the older design (Algorithm 1 replaces
  only on a strict improvement); "older" is (generation, slot), so the result does not
  depend on the order in which fitnesses arrive. Q holds distinct design ids: the same
  robot proposed twice is one few-shot, not two.
- A failed evaluation (None, NaN or infinite fitness) never enters Q.
- A design id evaluated before is not evaluated again (its fitness is reused) unless
  `reevaluate_duplicates`; within a generation, a repeated new id is evaluated once.
  Only finite fitnesses are remembered, so a failed design is tried again.
- A design's fitness is the mean of its finite draws (evaluations). Algorithm 1 draws
  once; beyond the paper, `elite_draws` = N > 1 spends slots 0, 1, ... of each generation
  on Q's members with fewer than N draws (best first, at most population - 1 slots; the
  rest go to the generator), and `reevaluate_duplicates` draws again whenever a design is
  proposed again. A member of Q whose mean falls is re-ranked within Q, and leaves it only
  when a better design is offered, as Algorithm 1 replaces Q's worst.
- Q and the remembered fitnesses are updated when a generation ends, from its draws in
  slot order, so the result does not depend on the order in which fitnesses arrive.
- Randomness is counter-based: every slot's seed is derived from (run seed,
  generation, slot), so a run replays exactly whatever the batching or arrival order.
- Few-shots per `few_shot_mode`: `evolve` Q's designs (best first), `fixed` the initial
  random designs (prompting without evolution), `zero_shot` none.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from typing import Literal

from pydantic import BaseModel, ConfigDict

from robomorph.shared.design import (
    DEFAULT_LIMITS,
    BodyPlan,
    Design,
    Limits,
    body_plan,
    design_id,
    parse_design,
    print_design,
    sample_designs,
    validate_design,
)
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.evolution.metrics import GenerationStats, generation_stats
from robomorph.shared.evolution.prompts import FewShot, build_prompt
from robomorph.shared.evolution.records import (
    EVALUATED_SOURCES,
    Candidate,
    DesignRecord,
    Elite,
    EvolutionError,
    GenerationRecord,
    GenerationRequest,
    Proposal,
    clean_fitness,
)
from robomorph.shared.grammar import Grammar, load_grammar

Phase = Literal["ask", "proposals", "fitness", "done"]
BUDGET_EXCEEDED = "llm_budget_exceeded"
_CHECK_CACHE = 4096


def derive_seed(seed: int, *parts: object) -> int:
    """A 63-bit seed for one use of the run seed (stable across processes and runs)."""
    blob = "/".join(str(p) for p in ("robomorph", seed, *parts))
    return int.from_bytes(hashlib.sha256(blob.encode()).digest()[:8], "big") >> 1


class EvolutionState(BaseModel):
    """Everything that changes during a run.

    `generation` is the generation being run (1-based; `generations + 1` once done).
    `phase` says which call comes next. `q` is Q, best first. `evaluated` maps each
    design id evaluated so far to its fitness, the mean of its `draws[id]` finite
    evaluations (an id missing from `draws` has one). `current` is the generation in progress,
    `last` the one finished most recently. Totals count every LLM call of the run."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int
    generation: int = 1
    phase: Phase = "ask"
    q: tuple[Elite, ...] = ()
    initial_fewshots: tuple[FewShot, ...] = ()
    fewshots: tuple[FewShot, ...] = ()
    evaluated: dict[str, float] = {}
    draws: dict[str, int] = {}
    history: tuple[GenerationStats, ...] = ()
    current: GenerationRecord | None = None
    last: GenerationRecord | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    stop_reason: str | None = None

    @property
    def done(self) -> bool:
        return self.phase == "done"

    @property
    def best(self) -> Elite | None:
        return self.q[0] if self.q else None

    @property
    def best_fitness(self) -> float | None:
        return self.q[0].fitness if self.q else None


def _admit(q: tuple[Elite, ...], elite: Elite, k: int) -> tuple[Elite, ...]:
    """Q after offering it `elite`: the top K distinct designs by (fitness, age)."""
    for i, e in enumerate(q):
        if e.design_id == elite.design_id:
            if elite.rank_key() <= e.rank_key():
                return q
            q = q[:i] + q[i + 1 :]
            break
    return tuple(sorted(q + (elite,), key=Elite.rank_key, reverse=True)[:k])


class Evolution:
    """The strategy. `config` and `grammar` are fixed for the run; state is passed in
    and returned by every call."""

    def __init__(
        self,
        config: EvolutionConfig,
        grammar: Grammar | None = None,
        limits: Limits = DEFAULT_LIMITS,
        actuation: str = "position",
    ) -> None:
        self.config = config
        self.grammar = grammar or load_grammar()
        self.limits = limits
        self.actuation = actuation  # how the joints are driven: the prompt says so
        # design text -> (canonical text, design id, plan): checking a design derives it,
        # which is the costly part of a tell; texts recur (duplicates, offline operators).
        self._checked: dict[str, tuple[str, str, BodyPlan]] = {}

    # -- the three calls ----------------------------------------------------------------

    def init(self, seed: int | None = None) -> EvolutionState:
        """The state before generation 1: K random few-shots (none for zero-shot)."""
        seed = self.config.seed if seed is None else seed
        shots: tuple[FewShot, ...] = ()
        if self.config.few_shot_mode != "zero_shot":
            designs = sample_designs(
                derive_seed(seed, "init"), self.config.k, self.grammar, self.limits
            )
            shots = tuple(self._random_fewshot(d) for d in designs)
        return EvolutionState(seed=seed, initial_fewshots=shots, fewshots=shots)

    def ask(self, state: EvolutionState) -> tuple[EvolutionState, list[GenerationRequest]]:
        """The `population` requests of the current generation, all with the same prompt."""
        self._expect(state, "ask")
        with_fitness = self.config.fitness_in_prompt
        prompt = build_prompt(
            self.grammar, state.fewshots, with_fitness=with_fitness, actuation=self.actuation
        )
        remeasure = self.remeasure_plan(state)
        requests = [
            GenerationRequest(
                generation=state.generation,
                slot=slot,
                seed=derive_seed(state.seed, state.generation, slot),
                fewshots=state.fewshots,
                with_fitness=with_fitness,
                prompt=prompt,
                remeasure=remeasure.get(slot),
            )
            for slot in range(self.config.population)
        ]
        current = GenerationRecord(generation=state.generation, prompt=prompt)
        return state.model_copy(update={"phase": "proposals", "current": current}), requests

    def remeasure_plan(self, state: EvolutionState) -> dict[int, Elite]:
        """The slots of the coming generation that re-evaluate a member of Q (`elite_draws`),
        and which: Q's members with fewer draws than asked, best first, in slots 0, 1, ..."""
        wanted = self.config.elite_draws
        due = [e for e in state.q if e.draws < wanted][: self.config.population - 1]
        return dict(enumerate(due))

    def tell_proposals(
        self, state: EvolutionState, proposals: Sequence[Proposal]
    ) -> tuple[EvolutionState, list[Candidate]]:
        """Check every proposal (parse, validate, design id). Invalid ones are recorded
        with their error and skipped; the valid ones come back as candidates, those to
        evaluate marked `evaluate`, reused ones carrying their stored fitness. A slot that
        `ask` gave to a member of Q and that came back with that design is a `remeasure`.
        When nothing needs evaluating the generation ends here."""
        self._expect(state, "proposals")
        assert state.current is not None
        slots = sorted(p.slot for p in proposals)
        if slots != list(range(self.config.population)):
            raise EvolutionError(
                f"expected one proposal for each slot 0..{self.config.population - 1}, "
                f"got slots {slots}",
                code="bad_slots",
            )
        records: list[DesignRecord] = []
        candidates: list[Candidate] = []
        new_ids: dict[str, int] = {}
        q = state.q
        remeasure = self.remeasure_plan(state)
        for proposal in sorted(proposals, key=lambda p: p.slot):
            record, design = self._judge(state.current, proposal)
            if record.valid:
                assert (
                    design is not None and record.design_id is not None and record.plan is not None
                )
                planned = remeasure.get(record.slot)
                if planned is not None and planned.design_id == record.design_id:
                    record = record.model_copy(update={"source": "remeasure"})
                elif not self.config.reevaluate_duplicates and record.design_id in state.evaluated:
                    fitness = state.evaluated[record.design_id]
                    record = record.model_copy(
                        update={"source": "reused", "fitness": fitness, "told": True}
                    )
                    draws = state.draws.get(record.design_id, 1)
                    elite = self._elite(record).model_copy(update={"draws": draws})
                    q = _admit(q, elite, self.config.k)
                elif not self.config.reevaluate_duplicates and record.design_id in new_ids:
                    record = record.model_copy(update={"source": "duplicate"})
                else:
                    new_ids[record.design_id] = record.slot
                    record = record.model_copy(update={"source": "new"})
                candidates.append(
                    Candidate(
                        slot=record.slot,
                        design_id=record.design_id,
                        design_text=record.design_text or "",
                        reasoning=record.reasoning,
                        design=design,
                        plan=record.plan,
                        source=record.source or "new",
                        fitness=record.fitness,
                    )
                )
            records.append(record)
        stop = state.stop_reason
        if any(p.error_code == BUDGET_EXCEEDED for p in proposals):
            stop = "budget_exceeded"
        current = state.current.model_copy(update={"records": tuple(records)})
        state = state.model_copy(
            update={
                "phase": "fitness",
                "current": current,
                "q": q,
                "stop_reason": stop,
                "prompt_tokens": state.prompt_tokens + sum(p.prompt_tokens for p in proposals),
                "completion_tokens": state.completion_tokens
                + sum(p.completion_tokens for p in proposals),
                "cost_usd": state.cost_usd + sum(p.cost_usd or 0.0 for p in proposals),
            }
        )
        if not current.pending:
            state = self._finish(state)
        return state, candidates

    def tell_fitness(
        self, state: EvolutionState, results: Mapping[int, float | None]
    ) -> EvolutionState:
        """Take fitnesses by slot (None or NaN: the evaluation failed). May be called
        several times per generation; the generation ends when every candidate marked
        `evaluate` has been told, and only then do Q and the remembered fitnesses take
        its draws."""
        self._expect(state, "fitness")
        assert state.current is not None
        records = list(state.current.records)
        for slot, value in sorted(results.items()):
            if not 0 <= slot < len(records):
                raise EvolutionError(
                    f"no slot {slot} in generation {state.generation}", code="unknown_slot"
                )
            record = records[slot]
            if not (record.valid and record.source in EVALUATED_SOURCES):
                raise EvolutionError(
                    f"slot {slot} of generation {state.generation} is not to be evaluated "
                    f"({'invalid' if not record.valid else record.source})",
                    code="not_evaluated",
                )
            if record.told:
                raise EvolutionError(f"slot {slot} was already told", code="already_told")
            fitness = clean_fitness(value)
            for i, other in enumerate(records):
                same = other.slot == slot or (
                    other.source == "duplicate" and other.design_id == record.design_id
                )
                if same and not other.told:
                    records[i] = other.model_copy(update={"fitness": fitness, "told": True})
        current = state.current.model_copy(update={"records": tuple(records)})
        state = state.model_copy(update={"current": current})
        if not current.pending:
            state = self._finish(state)
        return state

    # -- inside -------------------------------------------------------------------------

    def _expect(self, state: EvolutionState, phase: Phase) -> None:
        if state.phase != phase:
            raise EvolutionError(
                f"the run is in phase {state.phase!r} (generation {state.generation}); "
                f"this call needs phase {phase!r}",
                code="wrong_phase",
            )

    def _random_fewshot(self, design: Design) -> FewShot:
        derivation = validate_design(design, self.grammar, self.limits)
        plan = body_plan(derivation.graph, self.grammar)
        return FewShot(
            design_text=print_design(design, derivation.created),
            reasoning=(
                "This design was generated by applying grammar rules at random. "
                f"Its body plan: {plan.describe()}."
            ),
            design_id=design_id(derivation.graph),
        )

    def _judge(self, current: GenerationRecord, p: Proposal) -> tuple[DesignRecord, Design | None]:
        common = {
            "generation": current.generation,
            "slot": p.slot,
            "reasoning": p.reasoning,
            "raw": p.raw,
            "prompt_hash": p.prompt.hash if p.prompt is not None else None,
            "repair_prompt": p.prompt if p.repaired else None,
            "prompt_tokens": p.prompt_tokens,
            "completion_tokens": p.completion_tokens,
            "cost_usd": p.cost_usd,
            "repaired": p.repaired,
            "first_error": p.first_error,
        }
        if p.design_text is None:
            return DesignRecord(
                valid=False,
                error_code=p.error_code or "no_design",
                error_message=p.error_message or "the generator returned no design",
                **common,
            ), None
        try:
            design = parse_design(p.design_text)
            canonical, identity, plan = self._check(p.design_text, design)
        except RoboMorphError as exc:
            return DesignRecord(
                valid=False,
                design_text=p.design_text,
                error_code=exc.code,
                error_message=exc.one_line(),
                **common,
            ), None
        record = DesignRecord(
            valid=True, design_id=identity, design_text=canonical, plan=plan, **common
        )
        return record, design

    def check_text(self, text: str) -> tuple[str, str, BodyPlan]:
        """Parse and validate a design text (raising DesignError): its canonical text, id
        and plan. Cached, so a caller that checks proposals as they arrive makes the
        generation's tell cheap."""
        return self._check(text, parse_design(text))

    def _check(self, text: str, design: Design) -> tuple[str, str, BodyPlan]:
        """Validate (raising DesignError), with the canonical text, id and plan."""
        hit = self._checked.get(text)
        if hit is None:
            derivation = validate_design(design, self.grammar, self.limits)
            hit = (
                print_design(design, derivation.created),
                design_id(derivation.graph),
                body_plan(derivation.graph, self.grammar),
            )
            if len(self._checked) >= _CHECK_CACHE:
                self._checked.clear()
            self._checked[text] = hit
            # what callers store and tell back later is the canonical text: same answer
            self._checked[hit[0]] = hit
        return hit

    def _elite(self, record: DesignRecord) -> Elite:
        assert record.fitness is not None and record.design_id and record.design_text
        return Elite(
            fitness=record.fitness,
            design_text=record.design_text,
            reasoning=record.reasoning,
            design_id=record.design_id,
            generation=record.generation,
            slot=record.slot,
        )

    def _take_draws(self, state: EvolutionState) -> EvolutionState:
        """Q and the remembered fitnesses after the current generation's draws (its
        evaluated records with a fitness), in slot order: each draw moves its design's
        mean; a member of Q is re-ranked with its new mean, any other design is offered."""
        assert state.current is not None
        evaluated, draws, q = dict(state.evaluated), dict(state.draws), state.q
        for record in state.current.records:
            if record.source not in EVALUATED_SOURCES or record.fitness is None:
                continue
            assert record.design_id is not None
            key = record.design_id
            n = draws.get(key, 1) if key in evaluated else 0
            mean = record.fitness if n == 0 else (evaluated[key] * n + record.fitness) / (n + 1)
            evaluated[key], draws[key] = mean, n + 1
            held = next((e for e in q if e.design_id == key), None)
            if held is None:
                elite = self._elite(record).model_copy(update={"fitness": mean, "draws": n + 1})
                q = _admit(q, elite, self.config.k)
            else:
                moved = held.model_copy(update={"fitness": mean, "draws": n + 1})
                rest = [e for e in q if e.design_id != key]
                q = tuple(sorted([*rest, moved], key=Elite.rank_key, reverse=True))
        return state.model_copy(update={"evaluated": evaluated, "draws": draws, "q": q})

    def _fewshots(self, state: EvolutionState) -> tuple[FewShot, ...]:
        mode = self.config.few_shot_mode
        if mode == "zero_shot":
            return ()
        if mode == "fixed":
            return state.initial_fewshots
        elites = tuple(e.as_fewshot() for e in state.q)
        return elites + state.initial_fewshots[: self.config.k - len(elites)]

    def _finish(self, state: EvolutionState) -> EvolutionState:
        state = self._take_draws(state)
        assert state.current is not None
        stats = generation_stats(state.current, state.best_fitness)
        following = state.generation + 1
        done = following > self.config.generations or state.stop_reason is not None
        return state.model_copy(
            update={
                "history": state.history + (stats,),
                "fewshots": self._fewshots(state),
                "last": state.current,
                "current": None,
                "generation": following,
                "phase": "done" if done else "ask",
            }
        )
