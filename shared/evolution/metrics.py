"""Run statistics: per generation (fitness, validity, diversity) and across seeds.

Paper §Experiments plots, per generation, the mean over 8 seeds of the best fitness in
the population so far with a 95% confidence interval (Figure "terrain_plot"), and the
best seed's curve (Figure "best_seed"); `summarize_seeds` computes both. The paper's
diversity claims are qualitative (§Discussion); `Diversity` measures them.

Distance between body plans (`plan_distance`, in [0, 1]): a plan is the sequence of its
body segments front to back, each segment the pair (joint to the previous segment, leg
pair or none). Two plans are aligned by edit distance with unit cost to insert or delete
a segment and a substitution cost in [0, 1] of half "joint differs" plus half the leg
distance; the total is divided by the longer plan's length. The leg distance is 0 for
two legless segments, 1 for legs against none, and otherwise the edit distance between
the two chains of limb links (a link costs 0.5 per differing joint type or length, 1 to
insert or delete), plus 1 if one leg has a wheel and the other not, divided by the longer
chain's length plus one. Identical plans are at 0; a distance of 1 means nothing aligns.
(Dividing by length makes it a normalised dissimilarity, not a strict metric.)

Confidence intervals use Student's t with n - 1 degrees of freedom (scipy.stats).
"""

from __future__ import annotations

import hashlib
import math
import random
from collections import Counter
from collections.abc import Sequence

from pydantic import BaseModel, ConfigDict

from robomorph.shared.design import BodyPlan, Leg
from robomorph.shared.evolution.records import EVALUATED_SOURCES, GenerationRecord

_FROZEN = ConfigDict(frozen=True, extra="forbid")

# Above this many distinct designs the mean pairwise distance is estimated from a seeded
# sample of pairs, so that a population of 1024 costs no more than a few seconds.
MAX_DISTANCE_PAIRS = 20_000


class Diversity(BaseModel):
    """How varied a generation's valid designs are. The histograms map a count (leg
    pairs, body segments, wheels) or a joint type to how many designs (for joint types:
    how many joints) have it."""

    model_config = _FROZEN

    designs: int = 0
    distinct_ids: int = 0
    leg_pairs: dict[int, int] = {}
    segments: dict[int, int] = {}
    wheels: dict[int, int] = {}
    body_joints: dict[str, int] = {}
    limb_joints: dict[str, int] = {}
    mean_pairwise_distance: float | None = None


class GenerationStats(BaseModel):
    """One generation's summary. `max_fitness`/`mean_fitness` are over this generation's
    valid designs with a fitness (reused ones included); `best_fitness` is Q's best so
    far, the paper's curve (monotone unless members of Q are drawn again). `evaluated`
    counts evaluations told (of new designs, and `remeasured` of them of Q's members
    drawn again), `failed` those that came back without a fitness."""

    model_config = _FROZEN

    generation: int
    proposals: int
    valid: int
    invalid: int
    evaluated: int
    reused: int
    duplicates: int
    failed: int
    repaired: int
    max_fitness: float | None
    mean_fitness: float | None
    best_fitness: float | None
    error_codes: dict[str, int]
    diversity: Diversity
    prompt_tokens: int
    completion_tokens: int
    cost_usd: float
    unpriced_calls: int = 0
    remeasured: int = 0


# --- distance between body plans ----------------------------------------------------


def _edit_distance(a: Sequence, b: Sequence, substitution) -> float:
    previous = [float(j) for j in range(len(b) + 1)]
    for i in range(1, len(a) + 1):
        current = [float(i)] + [0.0] * len(b)
        for j in range(1, len(b) + 1):
            current[j] = min(
                previous[j] + 1.0,
                current[j - 1] + 1.0,
                previous[j - 1] + substitution(a[i - 1], b[j - 1]),
            )
        previous = current
    return previous[-1]


def _link_cost(x, y) -> float:
    return 0.5 * (x.joint != y.joint) + 0.5 * (x.length != y.length)


def leg_distance(a: Leg | None, b: Leg | None) -> float:
    if a is None and b is None:
        return 0.0
    if a is None or b is None:
        return 1.0
    links = _edit_distance(a.links, b.links, _link_cost)
    return (links + (a.wheel != b.wheel)) / (max(len(a.links), len(b.links)) + 1)


def _tokens(plan: BodyPlan) -> list[tuple[str, Leg | None]]:
    joints = ("",) + tuple(plan.joints)
    return [(j, s.legs) for j, s in zip(joints, plan.segments, strict=True)]


def _segment_cost(x: tuple[str, Leg | None], y: tuple[str, Leg | None]) -> float:
    return 0.5 * (x[0] != y[0]) + 0.5 * leg_distance(x[1], y[1])


def plan_distance(a: BodyPlan, b: BodyPlan) -> float:
    """Normalised alignment distance between two body plans, in [0, 1] (module doc)."""
    if a == b:
        return 0.0
    longest = max(len(a.segments), len(b.segments), 1)
    return _edit_distance(_tokens(a), _tokens(b), _segment_cost) / longest


# --- per-generation statistics -------------------------------------------------------


def mean_pairwise_distance(plans: Sequence[BodyPlan], ids: Sequence[str]) -> float | None:
    """Mean `plan_distance` over all pairs of designs (identical ids are at 0); None for
    fewer than two designs. Distances are computed once per pair of distinct ids."""
    n = len(plans)
    if n < 2:
        return None
    count = Counter(ids)
    plan_of = dict(zip(ids, plans, strict=True))
    distinct = sorted(count)
    pairs = [(i, j) for i in range(len(distinct)) for j in range(i + 1, len(distinct))]
    total_pairs = n * (n - 1) / 2
    if len(pairs) > MAX_DISTANCE_PAIRS:
        seed = int(hashlib.sha256("".join(distinct).encode()).hexdigest()[:16], 16)
        sample = random.Random(seed).sample(pairs, MAX_DISTANCE_PAIRS)
        weight = sum(count[distinct[i]] * count[distinct[j]] for i, j in pairs)
        got = sum(count[distinct[i]] * count[distinct[j]] for i, j in sample)
        scale = weight / got
    else:
        sample, scale = pairs, 1.0
    total = 0.0
    for i, j in sample:
        a, b = distinct[i], distinct[j]
        total += count[a] * count[b] * plan_distance(plan_of[a], plan_of[b])
    return total * scale / total_pairs


def diversity(plans: Sequence[BodyPlan], ids: Sequence[str]) -> Diversity:
    """Diversity of a population of designs (one plan and id per design)."""
    body_joints: Counter[str] = Counter()
    limb_joints: Counter[str] = Counter()
    for plan in plans:
        body_joints.update(plan.joints)
        for s in plan.segments:
            if s.legs:
                limb_joints.update(link.joint for link in s.legs.links)
                if s.legs.wheel:
                    limb_joints["wheel"] += 1
    return Diversity(
        designs=len(plans),
        distinct_ids=len(set(ids)),
        leg_pairs=dict(sorted(Counter(p.leg_pairs for p in plans).items())),
        segments=dict(sorted(Counter(len(p.segments) for p in plans).items())),
        wheels=dict(sorted(Counter(p.wheels for p in plans).items())),
        body_joints=dict(sorted(body_joints.items())),
        limb_joints=dict(sorted(limb_joints.items())),
        mean_pairwise_distance=mean_pairwise_distance(plans, ids),
    )


def generation_stats(record: GenerationRecord, best_fitness: float | None) -> GenerationStats:
    """The summary of a finished generation; `best_fitness` is Q's best after it."""
    valid = [r for r in record.records if r.valid]
    fitness = [r.fitness for r in valid if r.fitness is not None]
    plans = [r.plan for r in valid if r.plan is not None]
    ids = [r.design_id for r in valid if r.plan is not None]
    errors = Counter(r.error_code or "unknown" for r in record.records if not r.valid)
    return GenerationStats(
        generation=record.generation,
        proposals=len(record.records),
        valid=len(valid),
        invalid=len(record.records) - len(valid),
        evaluated=sum(1 for r in valid if r.source in EVALUATED_SOURCES and r.told),
        reused=sum(1 for r in valid if r.source == "reused"),
        duplicates=sum(1 for r in valid if r.source == "duplicate"),
        failed=sum(1 for r in valid if r.source in EVALUATED_SOURCES and r.failed),
        remeasured=sum(1 for r in valid if r.source == "remeasure" and r.told),
        repaired=sum(1 for r in valid if r.repaired),
        max_fitness=max(fitness) if fitness else None,
        mean_fitness=math.fsum(fitness) / len(fitness) if fitness else None,
        best_fitness=best_fitness,
        error_codes=dict(sorted(errors.items())),
        diversity=diversity(plans, ids),  # type: ignore[arg-type]
        prompt_tokens=sum(r.prompt_tokens for r in record.records),
        completion_tokens=sum(r.completion_tokens for r in record.records),
        cost_usd=math.fsum(r.cost_usd or 0.0 for r in record.records),
        unpriced_calls=sum(1 for r in record.records if r.cost_usd is None),
    )


# --- across seeds --------------------------------------------------------------------


def t_quantile(p: float, df: float) -> float:
    """The `p` quantile of Student's t (e.g. `t_quantile(0.975, 7)` = 2.3646)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    if df <= 0:
        raise ValueError(f"df must be positive, got {df}")
    from scipy import stats  # at call time: importing scipy.stats costs ~0.3 s

    return float(stats.t.ppf(p, df))


def mean_confidence_interval(
    values: Sequence[float], confidence: float = 0.95
) -> tuple[float, float | None, float | None]:
    """(mean, low, high) with a t interval; low and high are None for fewer than 2 values."""
    n = len(values)
    if n == 0:
        raise ValueError("no values")
    mean = math.fsum(values) / n
    if n < 2:
        return mean, None, None
    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    half = t_quantile(0.5 + confidence / 2.0, n - 1) * sd / math.sqrt(n)
    return mean, mean - half, mean + half


class SeedSummary(BaseModel):
    """Across seeds, per generation (index g is generation g + 1): the mean of the seeds'
    best fitness so far with its confidence interval, how many seeds had a value, and
    the best seed (highest final best fitness) with its curve."""

    model_config = _FROZEN

    confidence: float
    mean: tuple[float | None, ...]
    ci_low: tuple[float | None, ...]
    ci_high: tuple[float | None, ...]
    n: tuple[int, ...]
    best_seed: int | None
    best_curve: tuple[float | None, ...]


def best_fitness_curve(history: Sequence[GenerationStats]) -> list[float | None]:
    """A run's best-so-far fitness per generation (the paper's monotone curve)."""
    return [s.best_fitness for s in history]


def summarize_seeds(
    curves: Sequence[Sequence[float | None]], confidence: float = 0.95
) -> SeedSummary:
    """Combine per-seed best-fitness curves (one per seed; None where a seed had no
    fitness yet; seeds may have run different numbers of generations)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    length = max((len(c) for c in curves), default=0)
    mean: list[float | None] = []
    low: list[float | None] = []
    high: list[float | None] = []
    counts: list[int] = []
    for g in range(length):
        values = [c[g] for c in curves if g < len(c) and c[g] is not None]
        counts.append(len(values))
        m: float | None = None
        lo: float | None = None
        hi: float | None = None
        if values:
            m, lo, hi = mean_confidence_interval(values, confidence)  # type: ignore[arg-type]
        mean.append(m)
        low.append(lo)
        high.append(hi)
    finals = [
        (max(v for v in c if v is not None), -i)
        for i, c in enumerate(curves)
        if any(v is not None for v in c)
    ]
    best = -max(finals)[1] if finals else None
    return SeedSummary(
        confidence=confidence,
        mean=tuple(mean),
        ci_low=tuple(low),
        ci_high=tuple(high),
        n=tuple(counts),
        best_seed=best,
        best_curve=tuple(curves[best]) if best is not None else (),
    )
