"""`robomorph recheck`: a finished run's top designs measured again over fresh seeds.

A search keeps each design's fitness from one training (or one set of MPPI episodes),
so its best design is often its luckiest draw (the winner's curse, measured in
docs/results.md). This command takes a run's top designs by that search fitness, trains
and scores each over several other seeds under the run's own settings (terrain,
controller, preset, simulation settings, fitness), optionally beside designs from files
(RoboGrammar's, say), and ranks them again by the mean over those seeds.

Each seed's result is stored as it ends in the `rechecks` table of the database the run
was read from (`robomorph.shared.db.models.Recheck`: the run, the design and where it came from,
the settings, the seed and its fitness or failure), so an interrupted recheck keeps what
it measured (the seed it was measuring is stored as failed, code `interrupted`;
`--resume` reads the stored seeds back and measures the rest), and `robomorph report`
draws the run's best beside the file designs (`versus`). The run's own rows are never
changed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from robomorph.shared.cli import DETERMINISTIC_HELP, app, sim_settings
from robomorph.shared.cli.evaluate import BATCH_HELP, check_batch
from robomorph.shared.cli.report import DbOption, DbUrlOption, database_url
from robomorph.shared.errors import NotFoundError, RoboMorphError


@dataclass(frozen=True)
class Entry:
    """One design to measure: from the run (with its search fitness and rank) or a file."""

    label: str
    design_id: str
    text: str
    search_fitness: float | None = None
    search_rank: int | None = None
    generation: int | None = None
    slot: int | None = None


@app.command("recheck")
def recheck(
    run_id: Annotated[
        str | None,
        typer.Argument(
            help="Run id or a unique prefix (optional when the database holds one run).",
            show_default=False,
        ),
    ] = None,
    db: DbOption = None,
    db_url: DbUrlOption = None,
    top: Annotated[
        int, typer.Option(min=1, max=50, help="How many of the run's best designs.")
    ] = 3,
    seed: Annotated[int, typer.Option(min=0, help="First seed.")] = 0,
    seeds: Annotated[
        int, typer.Option(min=1, max=64, help="Seeds per design (seed, seed+1, ...).")
    ] = 8,
    also: Annotated[
        list[Path] | None,
        typer.Option(
            "--with",
            help="A design file to measure beside them under the same settings "
            "(e.g. RoboGrammar's design: `robomorph design convert --rules ...`); repeatable.",
        ),
    ] = None,
    sim: Annotated[
        list[str] | None,
        typer.Option(
            "--sim",
            metavar="KEY=VALUE",
            help="Change a simulation setting of the run's (e.g. mppi.threads=1); repeatable. "
            "Figures then answer a different question than the search's.",
        ),
    ] = None,
    json_out: Annotated[
        Path | None,
        typer.Option("--json", help="Write every design's seeds, results and summary as JSON."),
    ] = None,
    deterministic: Annotated[bool, typer.Option(help=DETERMINISTIC_HELP)] = False,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Go on with an earlier recheck of this run: a design's seeds already stored "
            "under the same settings are read back, not measured again (an interrupted "
            "seed is measured again; a failed one stays failed).",
        ),
    ] = False,
    batch: Annotated[int, typer.Option(min=1, max=64, help=BATCH_HELP)] = 1,
) -> None:
    """Measure a run's top designs again over fresh seeds and rank them by the mean;
    each seed's result is stored in the run's database as it ends."""
    if deterministic:  # before anything starts JAX
        from robomorph.shared.sim import deterministic_gpu_ops

        deterministic_gpu_ops()
    from robomorph.shared.compiler import compile_for_evaluation
    from robomorph.shared.design import parse_design, validate_design
    from robomorph.shared.grammar import load_grammar
    from robomorph.shared.runconfig import RunConfig
    from robomorph.shared.sim.config import checked_preset

    extra = sim_settings(sim)
    url = database_url(db, db_url)
    run, entries = _run_and_top(url, run_id, top)
    config = RunConfig.model_validate(run.config)
    if config.evaluator != "simulation":
        raise RoboMorphError(
            f"run {run.id} used the {config.evaluator} evaluator; only simulated runs can be "
            "measured again",
            code="bad_arguments",
        )
    overrides = {k: v for k, v in config.sim_overrides.items() if not k.startswith("synthetic_")}
    sim_config = checked_preset(
        config.preset, controller=config.controller, **{**overrides, **extra}
    )
    check_batch(batch, sim_config)
    grammar = load_grammar(config.grammar)
    entries += [_file_entry(path) for path in also or []]
    seed_range = range(seed, seed + seeds)
    typer.echo(
        f"run {run.id}: {config.terrain}, {config.controller}/{config.preset}, fitness per "
        f"{sim_config.fitness_per}; {len(entries)} design(s) over seeds "
        f"{seed_range[0]}..{seed_range[-1]}"
        + (
            f"; settings changed: {', '.join(f'{k}={v}' for k, v in extra.items())}"
            if extra
            else ""
        )
    )
    from robomorph.shared.cli.evaluate import seed_summary, summary_line

    designs = []
    for entry in entries:  # every design checked before the first training
        design = parse_design(entry.text)
        validate_design(design, grammar)
        designs.append(design)
    store = RecheckStore(url, run.id, config, sim_config, extra, resume=resume)
    measured = []
    try:
        for i, (entry, design) in enumerate(zip(entries, designs, strict=True), start=1):
            typer.echo(f"[{i}/{len(entries)}] {_describe(entry)}")
            train_xml, eval_xml = compile_for_evaluation(
                design, config.terrain, sim_config.compile_options()
            )
            results = store.measure(entry, train_xml, eval_xml, seed_range, batch=batch)
            summary = seed_summary(results, seed_range)
            typer.echo("  " + summary_line(summary))
            measured.append((entry, summary, results))
    finally:
        store.close()
    ranked = rank_by_mean([(e, s) for e, s, _ in measured])
    typer.echo("")
    typer.echo(ranking_text(ranked, len(seed_range)))
    typer.echo(
        f"stored {store.stored} seed result(s) in the run's database (rechecks, batch "
        f"{store.batch}): `robomorph report {run.id[:8]} -o DIR` draws them (versus.png)"
    )
    if json_out is not None:
        data = {
            "run_id": run.id,
            "terrain": config.terrain,
            "controller": config.controller,
            "preset": config.preset,
            "sim": sim_config.model_dump(mode="json"),
            "sim_changed": extra,
            "seeds": list(seed_range),
            "designs": [
                {
                    "label": e.label,
                    "design_id": e.design_id,
                    "search_fitness": e.search_fitness,
                    "search_rank": e.search_rank,
                    "generation": e.generation,
                    "slot": e.slot,
                    "rank_by_mean": rank,
                    "summary": s,
                    "results": [r.model_dump(mode="json") for r in rs],
                }
                for (e, s, rs), rank in zip(measured, _ranks(measured, ranked), strict=True)
            ],
        }
        json_out.write_text(json.dumps(data, indent=2))
    failed = [e.label for e, s, _ in measured if s["failed"]]
    if failed:
        raise RoboMorphError(
            f"some seeds failed for {', '.join(failed)}; the others are above",
            code="evaluation_failed",
        )


def settings_hash(settings: dict) -> str:
    """16 hex digits naming a SimConfig dump: rechecks with the same hash were measured
    under the same settings."""
    import hashlib

    blob = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


class RecheckStore:
    """Writes each seed's result to the `rechecks` table as it ends, one short transaction
    a seed, in the database the run was read from (`_run_and_top` migrated it)."""

    def __init__(
        self, url: str, run_id: str, config, sim_config, extra: dict, *, resume: bool = False
    ) -> None:
        import uuid

        from robomorph.shared.db.engine import make_engine, make_session_factory

        self._engine = make_engine(url)
        self._sessions = make_session_factory(self._engine)
        self.run_id = run_id
        self.batch = uuid.uuid4().hex
        self.settings = sim_config.model_dump(mode="json")
        self.common = dict(
            terrain=config.terrain, controller=config.controller, preset=config.preset,
            fitness_per=sim_config.fitness_per, settings=self.settings,
            settings_hash=settings_hash(self.settings), sim_changed=dict(extra),
        )  # fmt: skip
        self.sim_config = sim_config
        self.resume = resume
        self.stored = 0

    def measure(
        self, entry: Entry, train_xml: str, eval_xml: str, seeds: range, batch: int = 1
    ) -> list:
        """`evaluate_seeds` over `seeds` (`batch` at a time), storing each seed as it
        ends; on an interrupt (Ctrl-C) the first seed not yet stored is stored as failed
        (`interrupted`) first."""
        from robomorph.shared.cli.evaluate import evaluate_seeds

        known = self.known(entry, seeds) if self.resume else {}
        done: list[int] = list(known)

        def on_result(seed: int, result) -> None:
            self.add(entry, seed, result)
            done.append(seed)

        try:
            return evaluate_seeds(
                train_xml, eval_xml, self.sim_config, seeds, prefix="  ", on_result=on_result,
                known=known, batch=batch,
            )  # fmt: skip
        except KeyboardInterrupt:
            measured = self.stored
            pending = next((s for s in seeds if s not in done), None)
            if pending is not None:
                self.add(entry, pending, None)
            typer.echo(
                f"the {measured} seed result(s) measured so far are stored"
                + ("" if pending is None else f", and seed {pending} as interrupted"),
                err=True,
            )
            raise

    def known(self, entry: Entry, seeds: range) -> dict:
        """Seed -> the stored result of this design's latest row on that seed under these
        settings (`--resume`); an interrupted seed's row holds none."""
        from sqlalchemy import select

        from robomorph.shared.db.models import Recheck
        from robomorph.shared.protocol.result import EvaluationResult
        from robomorph.shared.report.load import guarded

        R = Recheck
        query = (
            select(R.seed, R.error_code, R.result)
            .where(R.run_id == self.run_id, R.design_id == entry.design_id,
                   R.source == _source(entry), R.settings_hash == self.common["settings_hash"],
                   R.seed.in_(list(seeds)))
            .order_by(R.id)
        )  # fmt: skip

        def read():
            with self._sessions() as s:
                return s.execute(query).all()

        latest = {seed: (code, result) for seed, code, result in guarded(read)}
        return {
            seed: EvaluationResult.model_validate(result)
            for seed, (code, result) in latest.items()
            if code != "interrupted" and result
        }

    def add(self, entry: Entry, seed: int, result) -> None:
        """One seed's row; `result` None: the recheck was interrupted during it."""
        from datetime import UTC, datetime

        from robomorph.shared.db.models import Recheck, RecheckStatus
        from robomorph.shared.protocol.messages import jsonable
        from robomorph.shared.report.load import guarded
        from robomorph.shared.sim.result import rollout_lengths

        if result is None:
            outcome = dict(
                status=RecheckStatus.FAILED, error_code="interrupted",
                error_message="the recheck was interrupted during this seed",
            )  # fmt: skip
        else:
            # JSON's values, non-finite floats as strings (Postgres refuses NaN in JSON)
            data = jsonable(result, exclude={"trajectory", "picture_b64"})
            lengths = rollout_lengths(data) or {}
            failure = result.failure
            outcome = dict(
                status=RecheckStatus.OK if result.status == "ok" else RecheckStatus.FAILED,
                fitness=result.fitness, rollouts=lengths.get("rollouts"),
                full_rollouts=lengths.get("full_length"),
                median_length=lengths.get("median_length"),
                error_code=failure.code if failure else None,
                error_message=failure.message if failure else None,
                device=(result.device or "")[:128] or None, result=data,
            )  # fmt: skip
        row = Recheck(
            run_id=self.run_id, batch=self.batch, design_id=entry.design_id,
            label=entry.label[:200], source=_source(entry),
            source_name=entry.label[:200] if entry.search_rank is None else None,
            search_rank=entry.search_rank, search_fitness=entry.search_fitness,
            generation=entry.generation, slot=entry.slot, text=entry.text, seed=seed,
            created_at=datetime.now(UTC), **self.common, **outcome,
        )  # fmt: skip

        def write() -> None:
            with self._sessions() as s, s.begin():
                s.add(row)

        guarded(write)
        self.stored += 1

    def close(self) -> None:
        self._engine.dispose()


def _source(entry: Entry) -> str:
    return "file" if entry.search_rank is None else "run"


def _run_and_top(url: str, run_id: str | None, top: int):
    """The run (its record) and its `top` distinct designs by search fitness. A RoboMorph
    database is migrated first: it gets the rechecks table, and a run stored before a
    revision that pins its settings is read with them pinned, as a resumed run is."""
    from sqlalchemy import func, inspect, select

    from robomorph.shared.db.engine import make_engine, make_session_factory, migrate
    from robomorph.shared.db.models import Run
    from robomorph.shared.report.data import top_designs
    from robomorph.shared.report.load import check_database, guarded, load_records, resolve_runs

    check_database(url)
    engine = make_engine(url)
    try:
        if guarded(lambda: inspect(engine).has_table(Run.__tablename__)):
            guarded(lambda: migrate(url))  # (else the read below says what is wrong)
        with make_session_factory(engine)() as s:

            def read():
                if run_id is None:
                    ids = s.scalars(select(Run.id).limit(2)).all()
                    if len(ids) != 1:
                        count = s.scalar(select(func.count()).select_from(Run))
                        raise RoboMorphError(
                            f"the database holds {count} runs; name one (`robomorph runs`)",
                            code="bad_arguments",
                        )
                else:
                    ids = resolve_runs(s, [run_id])
                return load_records(s, ids)

            records = guarded(read)
    finally:
        engine.dispose()
    [run] = records.runs
    tops = top_designs(records.runs, records.designs, top)
    if not tops:
        raise NotFoundError(f"run {run.id} has no evaluated design yet")
    entries = [
        Entry(
            label=t.design.design_id or "",
            design_id=t.design.design_id or "",
            text=t.design.text or "",
            search_fitness=t.design.fitness,
            search_rank=t.rank,
            generation=t.design.generation,
            slot=t.design.slot,
        )
        for t in tops
    ]
    return run, entries


def _file_entry(path: Path) -> Entry:
    from robomorph.shared.cli.design import load_design_file
    from robomorph.shared.design import canonical_text, design_id

    design, derivation = load_design_file(str(path))
    return Entry(
        label=path.name, design_id=design_id(derivation.graph), text=canonical_text(design)
    )


def _describe(entry: Entry) -> str:
    if entry.search_rank is None:
        return f"{entry.label} ({entry.design_id}, from a file)"
    return (
        f"{entry.design_id}: the run's #{entry.search_rank} (generation {entry.generation}, "
        f"slot {entry.slot}), search fitness {entry.search_fitness:.4f}"
    )


def rank_by_mean(measured: list[tuple[Entry, dict]]) -> list[tuple[Entry, dict]]:
    """Designs by their mean over seeds, best first; those with no successful seed last,
    in the order given."""
    scored = [m for m in measured if m[1]["n"]]
    unscored = [m for m in measured if not m[1]["n"]]
    return sorted(scored, key=lambda m: -m[1]["mean"]) + unscored


def _ranks(measured, ranked) -> list[int | None]:
    place = {id(e): i for i, (e, s) in enumerate(ranked, start=1) if s["n"]}
    return [place.get(id(e)) for e, _, _ in measured]


def ranking_text(ranked: list[tuple[Entry, dict]], n_seeds: int) -> str:
    """The table of designs by their mean over seeds, and what it says of the search's best."""
    lines = [
        f"by the mean over {n_seeds} seed{'s' if n_seeds != 1 else ''}:",
        f"{'rank':>4}  {'design':<22} {'search':>8} {'mean':>8} {'sd':>8} {'95 % interval':>19}  seeds",
    ]
    for i, (e, s) in enumerate(ranked, start=1):
        search = "-" if e.search_fitness is None else f"{e.search_fitness:.4f}"
        name = e.label if e.search_rank is None else f"#{e.search_rank} {e.design_id}"
        if not s["n"]:
            lines.append(f"{'-':>4}  {name:<22} {search:>8} {'failed':>8}")
            continue
        sd = "-" if s["std"] is None else f"{s['std']:.4f}"
        interval = "-" if s["ci_low"] is None else f"{s['ci_low']:.4f} to {s['ci_high']:.4f}"
        seeds_ok = f"{s['n']}" + (f" ({len(s['failed'])} failed)" if s["failed"] else "")
        lines.append(
            f"{i:>4}  {name:<22} {search:>8} {s['mean']:>8.4f} {sd:>8} {interval:>19}  {seeds_ok}"
        )
    best = next((i for i, (e, s) in enumerate(ranked, 1) if e.search_rank == 1 and s["n"]), None)
    if best is not None and len(ranked) > 1:
        e, s = ranked[best - 1]
        lines.append(
            f"the search's best is {'still first' if best == 1 else f'rank {best}'} by the mean: "
            f"{e.search_fitness:.4f} in the search, {s['mean']:.4f} over these seeds"
        )
    return "\n".join(lines)
