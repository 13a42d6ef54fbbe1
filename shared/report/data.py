"""Report data: pure functions from run, design and evaluation records to tables.

Every figure of a report is drawn from one of these tables and the same table is written
beside it as CSV, so a figure can always be checked against its numbers. The numbers are
the API's: a run's best fitness at generation g is `generation.stats["best_fitness"]`
(the elite queue's best so far, the paper's monotone curve), its max fitness there is
`stats["max_fitness"]`; the mean over seeds and its confidence interval come from
`robomorph.shared.evolution.metrics` (Student's t, as everywhere else in the project).

Tables (paper §Experiments):

- `main_table`: per terrain, and within a terrain per group of runs that differ only by
  seed, the mean over runs of the best fitness per generation with its confidence
  interval (Figure "terrain_plot"); a group of one run has no interval.
- `best_seed_table`: per terrain, the best seed's max fitness per generation and its
  best so far (Figure "best_seed").
- `top_designs` / `top_designs_table`: per terrain, the best distinct designs.
- `ablation_table`: per group of runs, the mean final best fitness with its interval
  (Figure "ablation").
- `controller_table`: designs evaluated under more than one controller (RL: sac, ppo;
  MPC: mppi); empty (with a note) when no design id was evaluated under two controllers
  on one terrain.
- `versus_table`: per terrain, controller and settings, the designs `robomorph recheck`
  measured again over fresh seeds: each run's best by the recheck mean against each
  design from a file (RoboGrammar's), the RoboMorph-vs-RoboGrammar comparison; empty
  (with a note) when the runs have no rechecks.

Runs are grouped by a label (`group_labels`): "auto" names the configuration fields in
which the runs differ (seeds, names and experiment labels aside), or a run's name, its
experiment, or chosen configuration fields.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from robomorph.shared.compiler.terrains import terrain_names
from robomorph.shared.errors import RoboMorphError
from robomorph.shared.evolution.config import EVOLUTION_STRATEGIES
from robomorph.shared.evolution.metrics import mean_confidence_interval, summarize_seeds

CONTROLLER_FAMILY = {"sac": "RL", "ppo": "RL", "mppi": "MPC"}
CONTROLLER_ORDER = ("sac", "ppo", "mppi")

# never part of an automatic group label: they differ between seeds of one experiment,
# or may hold something that is not for a report (an endpoint URL can carry credentials)
AUTO_IGNORED = frozenset(
    {"name", "experiment", "evolution.seed", "evolution.llm_base_url", "evolution.llm_endpoint"}
)
SPECIAL_GROUPS = ("auto", "name", "experiment", "run")

Cell = str | int | float | bool | tuple | None


# --- records ------------------------------------------------------------------------


@dataclass(frozen=True)
class GenerationPoint:
    """One generation of a run, from its `stats` (None where it has none yet)."""

    number: int
    status: str
    best_fitness: float | None = None
    max_fitness: float | None = None
    mean_fitness: float | None = None
    median_fitness: float | None = None
    valid: int | None = None
    invalid: int | None = None

    @classmethod
    def from_stats(cls, number: int, status: str, stats: Mapping[str, Any] | None):
        stats = stats or {}
        return cls(
            number=number, status=status,
            best_fitness=_num(stats.get("best_fitness")), max_fitness=_num(stats.get("max_fitness")),
            mean_fitness=_num(stats.get("mean_fitness")),
            median_fitness=_num(stats.get("median_fitness")),
            valid=stats.get("valid"), invalid=stats.get("invalid"),
        )  # fmt: skip


@dataclass(frozen=True)
class RunRecord:
    id: str
    name: str | None
    experiment: str | None
    status: str
    seed: int
    config: Mapping[str, Any]
    generations_total: int
    best_fitness: float | None
    generations: tuple[GenerationPoint, ...] = ()

    @property
    def terrain(self) -> str:
        return str(self.config.get("terrain", "flat"))

    @property
    def controller(self) -> str:
        return str(self.config.get("controller", "sac"))

    @property
    def generator(self) -> str:
        return str((self.config.get("evolution") or {}).get("generator", "llm"))

    @property
    def short(self) -> str:
        return self.id[:8]

    @property
    def label(self) -> str:
        return self.name or self.short

    @property
    def finished_generations(self) -> int:
        return sum(1 for g in self.generations if g.status == "done")

    def best_curve(self) -> list[float | None]:
        """Best fitness so far per generation; index g is generation g + 1."""
        length = max((g.number for g in self.generations), default=0)
        curve: list[float | None] = [None] * length
        for g in self.generations:
            if g.number >= 1:
                curve[g.number - 1] = g.best_fitness
        return curve

    def final_best(self) -> float | None:
        """The best fitness after the last generation that has one (the API's last
        `stats["best_fitness"]`)."""
        values = [v for v in self.best_curve() if v is not None]
        return values[-1] if values else None


@dataclass(frozen=True)
class DesignRecord:
    row_id: int
    run_id: str
    generation: int
    slot: int
    status: str
    design_id: str | None
    fitness: float | None
    text: str | None = None
    summary: str | None = None
    has_picture: bool = False
    # how long its fitness rollouts lasted (`robomorph.shared.sim.result.rollout_lengths`): a fitness
    # whose rollouts mostly ended early may be the speed of a fall (eq. 2)
    rollouts: int | None = None
    full_rollouts: int | None = None
    median_length: float | None = None
    fitness_per: str | None = None  # SimConfig.fitness_per: rollout (eq. 2), episode, survival

    @property
    def title(self) -> str | None:
        return design_title(self.text)


def design_title(text: str | None) -> str | None:
    """A design's `title:` line, if it has one."""
    for line in (text or "").splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip().lower() == "title" and value.strip():
            return value.strip()
    return None


@dataclass(frozen=True)
class EvaluationRecord:
    id: int
    run_id: str
    design_row: int
    design_id: str | None
    status: str
    fitness: float | None
    controller: str  # the result's config.controller, else the run's


@dataclass(frozen=True)
class RecheckRecord:
    """One seed of a recheck (`robomorph.shared.db.models.Recheck`)."""

    id: int
    run_id: str
    design_id: str
    label: str
    source: str  # "run" or "file"
    terrain: str
    controller: str
    preset: str
    fitness_per: str
    settings_hash: str
    seed: int
    status: str
    fitness: float | None = None
    search_rank: int | None = None
    search_fitness: float | None = None
    generation: int | None = None
    rollouts: int | None = None
    full_rollouts: int | None = None
    error_code: str | None = None
    sim_changed: Mapping[str, Any] = field(default_factory=dict)
    text: str | None = None


def evaluation_controller(result: Mapping[str, Any] | None, run_config: Mapping[str, Any]) -> str:
    """The controller an evaluation used: its result's config (a simulation result
    records the SimConfig), else the run's configuration."""
    config = (result or {}).get("config")
    if isinstance(config, Mapping) and config.get("controller"):
        return str(config["controller"])
    return str(run_config.get("controller", "sac"))


# --- tables -------------------------------------------------------------------------


@dataclass
class Table:
    """Named columns and rows of plain values; tuples are lists (space-separated in CSV)."""

    name: str
    columns: tuple[str, ...]
    rows: list[tuple[Cell, ...]] = field(default_factory=list)
    note: str | None = None  # why the table is empty, or what to know about it

    def add(self, **values: Cell) -> None:
        unknown = set(values) - set(self.columns)
        if unknown:
            raise ValueError(f"unknown columns {sorted(unknown)} for table {self.name}")
        self.rows.append(tuple(values.get(c) for c in self.columns))

    def column(self, name: str) -> list[Cell]:
        i = self.columns.index(name)
        return [r[i] for r in self.rows]

    def records(self) -> list[dict[str, Cell]]:
        return [dict(zip(self.columns, r, strict=True)) for r in self.rows]

    def __len__(self) -> int:
        return len(self.rows)


def _num(x: Any) -> float | None:
    if x is None or isinstance(x, bool):
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def terrain_order(runs: Iterable[RunRecord]) -> list[str]:
    """The terrains of `runs`: the registry's order first (terrain_names), then any other."""
    present = list(dict.fromkeys(r.terrain for r in runs))
    known = [t for t in terrain_names() if t in present]
    return known + [t for t in present if t not in known]


def by_terrain(runs: Sequence[RunRecord]) -> dict[str, list[RunRecord]]:
    return {t: [r for r in runs if r.terrain == t] for t in terrain_order(runs)}


# --- grouping -----------------------------------------------------------------------


def flatten_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"evolution": {"k": 3}} -> {"evolution.k": 3}; lists and other values are leaves."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        path = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            flat.update(flatten_config(value, path + "."))
        else:
            flat[path] = value
    return flat


def _leaf(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def _fmt_value(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping) and not value:
        return "{}"
    return str(value)


def _strategy(flat: Mapping[str, Any]) -> str | None:
    pair = {
        "few_shot_mode": flat.get("evolution.few_shot_mode", "evolve"),
        "fitness_in_prompt": flat.get("evolution.fitness_in_prompt", False),
    }
    for name, values in EVOLUTION_STRATEGIES.items():
        if values == pair:
            return name
    return None


def differing_keys(runs: Sequence[RunRecord], ignore: Iterable[str] = ()) -> list[str]:
    """Flattened configuration keys whose values are not the same in every run."""
    ignored = AUTO_IGNORED | set(ignore)
    flats = [flatten_config(r.config) for r in runs]
    keys = sorted({k for f in flats for k in f} - ignored)
    missing = object()
    return [k for k in keys if len({repr(f.get(k, missing)) for f in flats}) > 1]


def resolve_keys(spec: str, runs: Sequence[RunRecord]) -> list[str]:
    """Comma-separated configuration fields (full `evolution.k` or the unique last part
    `k`) to flattened keys; an unknown or ambiguous one is an error naming the choices."""
    available = sorted({k for r in runs for k in flatten_config(r.config)})
    keys = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if part in available:
            keys.append(part)
            continue
        matches = [k for k in available if _leaf(k) == part]
        if len(matches) != 1:
            what = "ambiguous" if matches else "unknown"
            choices = ", ".join(list(SPECIAL_GROUPS) + sorted({_leaf(k) for k in available}))
            raise RoboMorphError(
                f"{what} --group-by field {part!r}; choose from {choices}", code="bad_arguments"
            )
        keys.append(matches[0])
    if not keys:
        raise RoboMorphError("--group-by needs a field name", code="bad_arguments")
    return keys


def _label_from_keys(flat: Mapping[str, Any], keys: Sequence[str]) -> str:
    parts: list[str] = []
    strategy_keys = {"evolution.few_shot_mode", "evolution.fitness_in_prompt"}
    shown_strategy = False
    for key in keys:
        if key in strategy_keys:
            name = _strategy(flat)
            if name is not None:
                if not shown_strategy:
                    parts.append(name)
                    shown_strategy = True
                continue
        parts.append(f"{_leaf(key)}={_fmt_value(flat.get(key))}")
    return ", ".join(parts)


def _common_label(runs: Sequence[RunRecord]) -> str:
    experiments = {r.experiment for r in runs}
    if len(experiments) == 1 and None not in experiments:
        return str(next(iter(experiments)))
    first = runs[0]
    return f"{first.generator}, {first.controller}"


def group_labels(
    runs: Sequence[RunRecord], group_by: str = "auto", *, ignore: Iterable[str] = ()
) -> dict[str, str]:
    """Run id -> group label. `group_by`: "auto" (the configuration fields in which the
    runs differ, else their experiment), "name", "experiment", "run" (each run alone),
    or comma-separated configuration fields. `ignore`: fields auto leaves out (the main
    figure already splits by terrain)."""
    if not runs:
        return {}
    if group_by == "name":
        return {r.id: r.label for r in runs}
    if group_by == "run":
        return {r.id: f"{r.label} ({r.short})" if r.name else r.short for r in runs}
    if group_by == "experiment":
        return {r.id: r.experiment or "(no experiment)" for r in runs}
    if group_by == "auto":
        keys = differing_keys(runs, ignore)
        if not keys:
            if len({r.experiment for r in runs}) > 1:
                return {r.id: r.experiment or "(no experiment)" for r in runs}
            label = _common_label(runs)
            return {r.id: label for r in runs}
    else:
        keys = resolve_keys(group_by, runs)
    return {r.id: _label_from_keys(flatten_config(r.config), keys) for r in runs}


def _groups(runs: Sequence[RunRecord], labels: Mapping[str, str]) -> dict[str, list[RunRecord]]:
    out: dict[str, list[RunRecord]] = {}
    for r in runs:
        out.setdefault(labels[r.id], []).append(r)
    return out


# --- 1. the main figure -------------------------------------------------------------

MAIN_COLUMNS = (
    "terrain", "group", "generation", "n", "mean_best_fitness", "ci_low", "ci_high",
    "runs", "seeds",
)  # fmt: skip


def main_table(
    runs: Sequence[RunRecord], labels: Mapping[str, str], confidence: float = 0.95
) -> Table:
    """Per terrain and group: the mean over runs of the best fitness per generation with
    its `confidence` interval (`summarize_seeds`); `n` counts the runs with a value."""
    table = Table("main", MAIN_COLUMNS)
    for terrain, terrain_runs in by_terrain(runs).items():
        for group, members in _groups(terrain_runs, labels).items():
            summary = summarize_seeds([r.best_curve() for r in members], confidence)
            for g, mean in enumerate(summary.mean):
                table.add(
                    terrain=terrain, group=group, generation=g + 1, n=summary.n[g],
                    mean_best_fitness=mean, ci_low=summary.ci_low[g], ci_high=summary.ci_high[g],
                    runs=tuple(r.id for r in members), seeds=tuple(r.seed for r in members),
                )  # fmt: skip
    if not table.rows:
        table.note = "no run has a finished generation yet"
    return table


# --- 2. the best seed ---------------------------------------------------------------

BEST_SEED_COLUMNS = (
    "terrain", "run", "name", "seed", "generation", "max_fitness", "best_fitness",
)  # fmt: skip


def best_seeds(runs: Sequence[RunRecord]) -> dict[str, RunRecord]:
    """Per terrain, the run with the highest final best fitness (`summarize_seeds`)."""
    out = {}
    for terrain, members in by_terrain(runs).items():
        best = summarize_seeds([r.best_curve() for r in members]).best_seed
        if best is not None:
            out[terrain] = members[best]
    return out


def best_seed_table(runs: Sequence[RunRecord]) -> Table:
    """Per terrain, the best seed's max fitness per generation (this generation's best
    valid design) and its best so far."""
    table = Table("best_seed", BEST_SEED_COLUMNS)
    best = best_seeds(runs)
    for terrain, run in best.items():
        for g in sorted(run.generations, key=lambda g: g.number):
            table.add(
                terrain=terrain, run=run.id, name=run.name, seed=run.seed, generation=g.number,
                max_fitness=g.max_fitness, best_fitness=g.best_fitness,
            )  # fmt: skip
    missing = [t for t in terrain_order(runs) if t not in best]
    if missing:
        table.note = f"no fitness yet on {', '.join(missing)}"
    return table


# --- 3. the top designs -------------------------------------------------------------


@dataclass(frozen=True)
class TopDesign:
    terrain: str
    rank: int
    design: DesignRecord
    run: RunRecord
    occurrences: int  # rows (runs, generations) with this design id and a fitness
    picture_row: int | None  # a row holding a picture of this design id, if any


TOP_COLUMNS = (
    "terrain", "rank", "fitness", "rollouts", "full_rollouts", "median_length",
    "design_id", "run", "seed", "generation", "slot",
    "design_row", "controller", "occurrences", "title", "summary", "has_picture",
    "picture_row", "text",
)  # fmt: skip


def _rank(d: DesignRecord) -> tuple[float, int, int]:
    """Best first: higher fitness, then the earlier generation and row."""
    return (-(d.fitness or 0.0), d.generation, d.row_id)


def top_designs(
    runs: Sequence[RunRecord], designs: Sequence[DesignRecord], top: int = 5
) -> list[TopDesign]:
    """Per terrain, the `top` distinct designs (by design id) by fitness; a design met
    several times (reused, or in several runs) counts once, at its highest fitness. In a
    run that evaluated a design more than once (`elite_draws`, `reevaluate_duplicates`)
    its fitness there is the mean of those evaluations, shown on its first evaluated row."""
    by_id = {r.id: r for r in runs}
    out: list[TopDesign] = []
    for terrain, members in by_terrain(runs).items():
        ids = {r.id for r in members}
        rows = [d for d in designs if d.run_id in ids and d.fitness is not None and d.design_id]
        groups: dict[tuple[str, str], list[DesignRecord]] = {}
        count: dict[str, int] = {}
        for d in rows:
            groups.setdefault((d.run_id, d.design_id or ""), []).append(d)
            count[d.design_id or ""] = count.get(d.design_id or "", 0) + 1
        per_run = []
        for group in groups.values():
            draws = sorted(
                (d for d in group if d.status == "evaluated"),
                key=lambda d: (d.generation, d.row_id),
            )
            if len(draws) > 1:
                mean = math.fsum(d.fitness for d in draws) / len(draws)  # type: ignore[misc]
                per_run.append(replace(draws[0], fitness=mean))
            else:
                per_run.append(min(group, key=_rank))
        best: dict[str, DesignRecord] = {}
        for d in sorted(per_run, key=_rank):
            best.setdefault(d.design_id or "", d)
        picture: dict[str, int] = {}
        for d in designs:
            if d.run_id in ids and d.has_picture and d.design_id in best:
                picture.setdefault(d.design_id, d.row_id)
        ranked = sorted(best.values(), key=_rank)
        for rank, d in enumerate(ranked[:top], start=1):
            key = d.design_id or ""
            pic = d.row_id if d.has_picture else picture.get(key)
            out.append(TopDesign(terrain, rank, d, by_id[d.run_id], count[key], pic))
    return out


def top_designs_table(tops: Sequence[TopDesign]) -> Table:
    table = Table("top_designs", TOP_COLUMNS)
    for t in tops:
        d = t.design
        table.add(
            terrain=t.terrain, rank=t.rank, fitness=d.fitness, rollouts=d.rollouts,
            full_rollouts=d.full_rollouts, median_length=d.median_length, design_id=d.design_id,
            run=d.run_id, seed=t.run.seed, generation=d.generation, slot=d.slot,
            design_row=d.row_id, controller=t.run.controller, occurrences=t.occurrences,
            title=d.title, summary=d.summary, has_picture=t.picture_row is not None,
            picture_row=t.picture_row, text=d.text,
        )  # fmt: skip
    if not table.rows:
        table.note = "no design has a fitness yet"
    return table


# --- 4. the ablation ----------------------------------------------------------------

ABLATION_COLUMNS = (
    "group", "n", "mean_final_best_fitness", "ci_low", "ci_high", "min", "max",
    "final_best_fitness", "runs", "seeds", "terrains",
)  # fmt: skip


def ablation_table(
    runs: Sequence[RunRecord], labels: Mapping[str, str], confidence: float = 0.95
) -> Table:
    """Per group: the mean over its runs of the final best fitness (the last generation's
    `best_fitness`) with its `confidence` interval; runs without one are left out."""
    table = Table("ablation", ABLATION_COLUMNS)
    left_out = []
    for group, members in _groups(runs, labels).items():
        with_value = [(r, r.final_best()) for r in members]
        left_out += [r.short for r, v in with_value if v is None]
        scored = [(r, v) for r, v in with_value if v is not None]
        if not scored:
            continue
        values = [v for _, v in scored]
        mean, low, high = mean_confidence_interval(values, confidence)
        table.add(
            group=group, n=len(values), mean_final_best_fitness=mean, ci_low=low, ci_high=high,
            min=min(values), max=max(values), final_best_fitness=tuple(values),
            runs=tuple(r.id for r, _ in scored), seeds=tuple(r.seed for r, _ in scored),
            terrains=tuple(dict.fromkeys(r.terrain for r, _ in scored)),
        )  # fmt: skip
    notes = []
    if len(table.rows) < 2:
        notes.append("fewer than two groups: the runs do not differ in configuration")
    if left_out:
        notes.append(f"left out (no fitness yet): {', '.join(left_out)}")
    table.note = "; ".join(notes) or None
    return table


# --- 5. RL against MPC --------------------------------------------------------------

CONTROLLER_COLUMNS = (
    "terrain", "design_id", "title", "controller", "family", "n", "mean_fitness",
    "ci_low", "ci_high", "fitness", "runs", "note",
)  # fmt: skip
NO_CONTROLLER_DATA = (
    "no design id was evaluated under more than one controller on one terrain in these runs"
)


def controller_table(
    runs: Sequence[RunRecord],
    designs: Sequence[DesignRecord],
    evaluations: Sequence[EvaluationRecord],
    confidence: float = 0.95,
) -> Table:
    """Designs evaluated under several controllers (same design id, same terrain): per
    design and controller, the mean fitness over its evaluations with its interval.
    Only finished evaluations count (a reused row's copied fitness does not). With no
    such design the table holds one row with a note."""
    run_of = {r.id: r for r in runs}
    title_of = {d.design_id: d.title for d in designs if d.design_id}
    samples: dict[tuple[str, str], dict[str, list[tuple[float, str]]]] = {}
    for ev in evaluations:
        run = run_of.get(ev.run_id)
        if run is None or ev.design_id is None or ev.fitness is None or ev.status != "done":
            continue
        per = samples.setdefault((run.terrain, ev.design_id), {})
        per.setdefault(ev.controller, []).append((ev.fitness, ev.run_id))
    table = Table("controllers", CONTROLLER_COLUMNS)
    order = {t: i for i, t in enumerate(terrain_order(runs))}
    compared = [(k, v) for k, v in samples.items() if len(v) > 1]

    def best_mean(item) -> float:
        return max(math.fsum(f for f, _ in xs) / len(xs) for xs in item[1].values())

    compared.sort(key=lambda item: (order.get(item[0][0], 99), -best_mean(item), item[0][1]))
    rank = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    for (terrain, design_id), per in compared:
        for controller in sorted(per, key=lambda c: (rank.get(c, 99), c)):
            values = [f for f, _ in per[controller]]
            mean, low, high = mean_confidence_interval(values, confidence)
            table.add(
                terrain=terrain, design_id=design_id, title=title_of.get(design_id),
                controller=controller, family=CONTROLLER_FAMILY.get(controller, "other"),
                n=len(values), mean_fitness=mean, ci_low=low, ci_high=high, fitness=tuple(values),
                runs=tuple(dict.fromkeys(run_of[r].label for _, r in per[controller])),
            )  # fmt: skip
    if not table.rows:
        table.note = NO_CONTROLLER_DATA
        table.add(note=NO_CONTROLLER_DATA)
    return table


def controller_table_has_data(table: Table) -> bool:
    return any(r.get("design_id") for r in table.records())


# --- 6. rechecked designs against reference designs ---------------------------------

VERSUS_COLUMNS = (
    "terrain", "controller", "family", "preset", "fitness_per", "settings", "sim_changed",
    "role", "source", "design_id", "label", "title", "runs", "search_rank", "search_fitness",
    "n", "failed", "interrupted", "mean_fitness", "ci_low", "ci_high", "std", "fitness",
    "seeds", "rollouts", "full_rollouts", "full_share", "note",
)  # fmt: skip
VERSUS_ROLES = ("best", "file", "other")  # a run's best by the recheck mean, a file's, the rest
NO_RECHECKS = (
    "no recheck is stored for these runs (`robomorph recheck RUN --with DESIGN_FILE` "
    "measures a run's best designs beside a reference design)"
)


def _versus_row(rows: Sequence[RecheckRecord], confidence: float) -> dict[str, Any]:
    """The numbers of one design's seeds (the latest row of each seed)."""
    ok = [r for r in rows if r.status == "ok" and r.fitness is not None]
    values = [r.fitness for r in ok]
    out: dict[str, Any] = {
        "n": len(values),
        "failed": sum(1 for r in rows if r.status != "ok" and r.error_code != "interrupted"),
        "interrupted": sum(1 for r in rows if r.status != "ok" and r.error_code == "interrupted"),
        "fitness": tuple(values), "seeds": tuple(r.seed for r in ok),
        "mean_fitness": None, "ci_low": None, "ci_high": None, "std": None,
        "rollouts": None, "full_rollouts": None, "full_share": None,
    }  # fmt: skip
    if values:
        import statistics

        mean, low, high = mean_confidence_interval(values, confidence)
        out.update(mean_fitness=mean, ci_low=low, ci_high=high,
                   std=statistics.stdev(values) if len(values) > 1 else None)  # fmt: skip
    counted = [r for r in ok if r.rollouts and r.full_rollouts is not None]
    if counted:
        total = sum(r.rollouts or 0 for r in counted)
        full = sum(r.full_rollouts or 0 for r in counted)
        out.update(rollouts=total, full_rollouts=full, full_share=full / total)
    return out


def versus_table(
    runs: Sequence[RunRecord], rechecks: Sequence[RecheckRecord], confidence: float = 0.95
) -> Table:
    """Per terrain, controller and settings (their hash: rechecks under other settings
    answer another question), the rechecked designs with the mean fitness over their seeds
    and its `confidence` interval. A design measured again on a seed counts that seed once,
    at its latest row. Each run's designs are its own rows; the one with the highest mean
    is the run's `best`, the others `other`; a design from a file (`file`) is one row
    however many runs' rechecks measured it. Order: terrain, controller, then the runs'
    best, the files' and the others, each by mean. Without rechecks the table holds one row
    with a note."""
    run_of = {r.id: r for r in runs}
    latest: dict[tuple, RecheckRecord] = {}
    for r in sorted(rechecks, key=lambda r: r.id):
        if r.run_id not in run_of:
            continue
        owner = r.run_id if r.source == "run" else "file"
        latest[(r.terrain, r.controller, r.settings_hash, owner, r.design_id, r.seed)] = r
    designs: dict[tuple, list[RecheckRecord]] = {}
    for key, r in latest.items():
        designs.setdefault(key[:5], []).append(r)
    measured = {k: _versus_row(sorted(v, key=lambda r: r.seed), confidence)
                for k, v in designs.items()}  # fmt: skip
    best: dict[tuple, tuple] = {}  # (group, run) -> its design key with the highest mean
    for key, m in measured.items():
        if key[3] != "file" and m["n"]:
            held = best.get(key[:4])
            if held is None or m["mean_fitness"] > measured[held]["mean_fitness"]:
                best[key[:4]] = key

    def role(key) -> str:
        return "file" if key[3] == "file" else "best" if best.get(key[:4]) == key else "other"

    known = terrain_names()
    ctl = {c: i for i, c in enumerate(CONTROLLER_ORDER)}
    hashes = list(dict.fromkeys(r.settings_hash for r in latest.values()))

    def order(key):
        m = measured[key]
        return (
            known.index(key[0]) if key[0] in known else len(known), key[0],
            ctl.get(key[1], 99), key[1], hashes.index(key[2]), VERSUS_ROLES.index(role(key)),
            m["mean_fitness"] is None, -(m["mean_fitness"] or 0.0), key[3], key[4],
        )  # fmt: skip

    table = Table("versus", VERSUS_COLUMNS)
    for key in sorted(measured, key=order):
        rows = designs[key]
        last = max(rows, key=lambda r: r.id)
        runs_of = tuple(dict.fromkeys(r.run_id for r in sorted(rows, key=lambda r: r.id)))
        changed = ", ".join(f"{k}={v}" for k, v in sorted(last.sim_changed.items()))
        table.add(
            terrain=key[0], controller=key[1], family=CONTROLLER_FAMILY.get(key[1], "other"),
            preset=last.preset, fitness_per=last.fitness_per, settings=key[2],
            sim_changed=changed or None, role=role(key), source=last.source,
            design_id=key[4], label=last.label, title=design_title(last.text), runs=runs_of,
            search_rank=last.search_rank, search_fitness=last.search_fitness,
            **measured[key],
        )  # fmt: skip
    if not table.rows:
        table.note = NO_RECHECKS
        table.add(note=NO_RECHECKS)
    return table


def versus_table_has_data(table: Table) -> bool:
    return any(r.get("design_id") for r in table.records())


# --- CSV ----------------------------------------------------------------------------


def _csv_cell(value: Cell) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips exactly
    if isinstance(value, tuple):
        return " ".join(_csv_cell(v) for v in value)
    return str(value)


def csv_text(table: Table) -> str:
    """The table as CSV (header first; floats in full precision; lists space-separated)."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(table.columns)
    for row in table.rows:
        writer.writerow([_csv_cell(v) for v in row])
    return buf.getvalue()
