"""The evolution state of a run (Algorithm 1), as the scheduler keeps it on the run row.

The engine (`robomorph.shared.evolution.Evolution`) is ask/tell over an immutable, serialisable
state; the scheduler keeps that state as JSON on the run row and asks this module what
it means: the initial few-shots, which member of Q a slot re-measures, whether a
proposal is a valid design and which, the fitness remembered for a design. At the
barrier the generation's proposals and fitnesses are told to the engine in slot order,
which updates Q and the next few-shots exactly as the in-process loop would.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

from robomorph.shared.coordination.evaluation import sim_config
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution import Evolution, EvolutionState, Proposal
from robomorph.shared.evolution.loop import derive_seed
from robomorph.shared.grammar import load_grammar
from robomorph.shared.protocol.messages import DesignProposal
from robomorph.shared.runconfig import RunConfig


class EngineCache:
    """The `Evolution` of each run configuration, built once and kept, so its cache of
    checked designs (filled as proposals arrive) makes the barrier's tell cheap.

    An `Evolution` only memoises pure checks, so one cache may serve every run and
    thread of a process, and no result depends on whether an engine was built afresh.
    Bounded: past `limit` configurations it starts empty again."""

    def __init__(self, limit: int = 64) -> None:
        self._limit = limit
        self._engines: dict[str, Evolution] = {}
        self._lock = threading.Lock()

    def __call__(self, config: RunConfig) -> Evolution:
        # the fields the engine's prompt depends on (the actuation comes from the last three)
        key = config.model_dump_json(
            include={"evolution", "grammar", "preset", "controller", "sim_overrides"}
        )
        with self._lock:
            evo = self._engines.get(key)
            if evo is None:
                if len(self._engines) > self._limit:
                    self._engines.clear()
                evo = self._engines[key] = Evolution(
                    config.evolution, load_grammar(config.grammar),
                    actuation=sim_config(config).actuation,
                )  # fmt: skip
        return evo

    def __len__(self) -> int:
        return len(self._engines)


# The scheduler's transactions are plain functions over a `Session`, run by the API's
# request threads, its sweeper and the embedded runner's threads; the process running
# them owns this one cache, for its lifetime (a cache, not state: see `EngineCache`).
ENGINES = EngineCache()


def initial_state(config: RunConfig) -> dict:
    """The state before generation 1: K random few-shots from the run's seed."""
    return ENGINES(config).init().model_dump(mode="json")


def fewshots(state: dict, config: RunConfig) -> list[dict]:
    return [f for f in EvolutionState.model_validate(state).model_dump(mode="json")["fewshots"]]


def remeasure(state: dict, config: RunConfig, slot: int) -> dict | None:
    """The member of Q that slot `slot` of the coming generation evaluates again
    (`elite_draws`), as JSON; None for a slot that the generator fills."""
    if config.evolution.elite_draws <= 1:
        return None  # the paper's one draw: no plan, and no state to read per proposal
    elite = ENGINES(config).remeasure_plan(EvolutionState.model_validate(state)).get(slot)
    return None if elite is None else elite.model_dump(mode="json")


def remembered_fitness(state: dict, design_id: str) -> float | None:
    """The fitness the engine keeps for a design evaluated at an earlier barrier: the mean
    of its evaluations (one, unless it was drawn again); None if it has none."""
    value = (state.get("evaluated") or {}).get(design_id)
    return None if value is None else float(value)


def evaluation_seed(run_seed: int, generation: int, slot: int) -> int:
    return derive_seed(run_seed, "evaluate", generation, slot) % (2**31)


@dataclass(frozen=True)
class Checked:
    ok: bool
    text: str | None
    design_id: str | None = None
    plan: dict | None = None
    error_code: str | None = None
    error_message: str | None = None


def check_proposal(proposal: DesignProposal, config: RunConfig) -> Checked:
    """The coordinator's cheap check of a proposal (parse, grammar checker, id)."""
    text = proposal.text
    if proposal.error_code or not text:
        return Checked(
            False, text, error_code=proposal.error_code or "no_design",
            error_message=proposal.error_message or "the generator returned no design",
        )  # fmt: skip
    try:
        canonical, identity, plan = ENGINES(config).check_text(text)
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


def select(
    state: dict, config: RunConfig, number: int, rows: list[Any],
    *, usage: dict[int, tuple[int, int, float | None]] | None = None,
) -> tuple[dict, dict]:  # fmt: skip
    """Tell the engine generation `number` (all rows terminal); returns the new state and
    the generation's stats. `usage`: design row id -> (prompt tokens, completion tokens,
    cost in USD) of its LLM calls, so the generation's stats carry its cost."""
    evo = ENGINES(config)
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
