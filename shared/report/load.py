"""Reading a report's records from the database (SQLite or Postgres), read-only.

`resolve_runs` turns run ids (or unique prefixes) and experiment labels into runs, in
the order given; `load_records` reads their generations, designs (pictures only as a
flag: `load_pictures` fetches the few that a report shows), finished evaluations and
rechecks (none in a database migrated before the rechecks table: a report does not
migrate).
Database failures become one-line `RoboMorphError`s that never repeat the URL.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from sqlalchemy import inspect, select
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from robomorph.shared.db.engine import sqlite_path
from robomorph.shared.db.models import DesignRow, Evaluation, Generation, Recheck, Run
from robomorph.shared.errors import NotFoundError, RoboMorphError
from robomorph.shared.report.data import (
    DesignRecord,
    EvaluationRecord,
    GenerationPoint,
    RecheckRecord,
    RunRecord,
    evaluation_controller,
)
from robomorph.shared.sim.result import rollout_lengths

_CREDENTIALS = re.compile(r"(\w+://)[^/@\s]*@")


def redact(text: str) -> str:
    """Drop `user:password@` from anything that looks like a URL."""
    return _CREDENTIALS.sub(r"\1***@", text)


def database_error(exc: BaseException) -> RoboMorphError:
    """A one-line error for a failed database read, without the URL or the SQL."""
    orig = getattr(exc, "orig", None) or exc
    first = (str(orig).strip().splitlines() or [""])[0][:300]
    if "no such table" in first or ("relation" in first and "does not exist" in first):
        return RoboMorphError(
            "the database has no RoboMorph tables (wrong file, or not migrated: "
            "run `robomorph serve` or `robomorph run` on it once)",
            code="database_error",
        )
    return RoboMorphError(
        f"cannot read the database: {type(orig).__name__}: {redact(first)}", code="database_error"
    )


def check_database(url: str) -> None:
    """Refuse a SQLite file that does not exist (SQLAlchemy would create an empty one)."""
    path = sqlite_path(url)
    if path is not None and not path.is_file():
        raise NotFoundError(f"no database file {str(path)!r}")


@dataclass(frozen=True)
class Records:
    runs: tuple[RunRecord, ...]
    designs: tuple[DesignRecord, ...]
    evaluations: tuple[EvaluationRecord, ...]
    rechecks: tuple[RecheckRecord, ...] = ()


def resolve_runs(s: Session, run_ids: Sequence[str], experiments: Sequence[str] = ()) -> list[str]:
    """Full run ids for ids or unique id prefixes and experiment labels, in the order
    given, without repeats. Unknown ones are one NotFoundError naming all of them."""
    found: list[str] = []
    unknown: list[str] = []
    ambiguous: list[str] = []
    for given in run_ids:
        given = given.strip()
        if not given:
            continue
        if s.get(Run, given) is not None:
            found.append(given)
            continue
        if not re.fullmatch(r"[0-9A-Za-z_-]{4,32}", given):
            unknown.append(given)
            continue
        matches = s.scalars(
            select(Run.id).where(Run.id.startswith(given, autoescape=True)).limit(2)
        ).all()
        if len(matches) == 1:
            found.append(matches[0])
        elif matches:
            ambiguous.append(given)
        else:
            unknown.append(given)
    for name in experiments:
        ids = s.scalars(
            select(Run.id).where(Run.experiment == name).order_by(Run.created_at, Run.id)
        ).all()
        if ids:
            found.extend(ids)
        else:
            unknown.append(f"experiment {name}")
    if unknown or ambiguous:
        parts = []
        if unknown:
            parts.append("no run " + ", ".join(repr(u) for u in unknown))
        if ambiguous:
            parts.append("ambiguous run id prefix " + ", ".join(repr(a) for a in ambiguous))
        raise NotFoundError("; ".join(parts))
    if not found:
        raise RoboMorphError("name at least one run id (or --experiment)", code="bad_arguments")
    return list(dict.fromkeys(found))


def load_records(s: Session, run_ids: Sequence[str]) -> Records:
    runs = []
    for run_id in run_ids:
        run = s.get(Run, run_id)
        if run is None:
            raise NotFoundError(f"no run {run_id!r}")
        gens = s.execute(
            select(Generation.number, Generation.status, Generation.stats)
            .where(Generation.run_id == run_id)
            .order_by(Generation.number)
        ).all()
        runs.append(
            RunRecord(
                id=run.id,
                name=run.name,
                experiment=run.experiment,
                status=run.status,
                seed=run.seed,
                config=run.config or {},
                generations_total=run.generations_total,
                best_fitness=run.best_fitness,
                generations=tuple(
                    GenerationPoint.from_stats(n, st, stats) for n, st, stats in gens
                ),
            )  # fmt: skip
        )
    ids = list(run_ids)
    evs = s.execute(
        select(
            Evaluation.id, Evaluation.run_id, Evaluation.design_row, Evaluation.status,
            Evaluation.fitness, Evaluation.result,
        )
        .where(Evaluation.run_id.in_(ids))
        .order_by(Evaluation.id)
    ).all()  # fmt: skip
    done = {e[2]: e[5] or {} for e in evs if e[3] == "done"}  # design row -> its result
    lengths = {row: n for row, result in done.items() if (n := rollout_lengths(result))}
    rows = s.execute(
        select(
            DesignRow.id, DesignRow.run_id, DesignRow.generation, DesignRow.slot, DesignRow.status,
            DesignRow.design_id, DesignRow.fitness, DesignRow.text, DesignRow.plan,
            DesignRow.picture.is_not(None),
        )
        .where(DesignRow.run_id.in_(ids))
        .order_by(DesignRow.run_id, DesignRow.generation, DesignRow.slot)
    ).all()  # fmt: skip
    designs = [
        DesignRecord(
            row_id=r[0],
            run_id=r[1],
            generation=r[2],
            slot=r[3],
            status=r[4],
            design_id=r[5],
            fitness=r[6],
            text=r[7],
            summary=(r[8] or {}).get("summary") if isinstance(r[8], dict) else None,
            has_picture=bool(r[9]),
            rollouts=lengths.get(r[0], {}).get("rollouts"),
            full_rollouts=lengths.get(r[0], {}).get("full_length"),
            median_length=lengths.get(r[0], {}).get("median_length"),
            fitness_per=(done.get(r[0], {}).get("config") or {}).get("fitness_per"),
        )  # fmt: skip
        for r in rows
    ]
    design_id_of = {d.row_id: d.design_id for d in designs}
    config_of = {r.id: r.config for r in runs}
    evaluations = [
        EvaluationRecord(
            id=e[0],
            run_id=e[1],
            design_row=e[2],
            design_id=design_id_of.get(e[2]),
            status=e[3],
            fitness=e[4],
            controller=evaluation_controller(e[5], config_of[e[1]]),
        )  # fmt: skip
        for e in evs
    ]
    return Records(tuple(runs), tuple(designs), tuple(evaluations), load_rechecks(s, ids))


def load_rechecks(s: Session, run_ids: Sequence[str]) -> tuple[RecheckRecord, ...]:
    """The runs' recheck rows in the order stored; none where the table does not exist."""
    if not inspect(s.connection()).has_table(Recheck.__tablename__):
        return ()
    R = Recheck
    rows = s.execute(
        select(
            R.id, R.run_id, R.design_id, R.label, R.source, R.terrain, R.controller, R.preset,
            R.fitness_per, R.settings_hash, R.seed, R.status, R.fitness, R.search_rank,
            R.search_fitness, R.generation, R.rollouts, R.full_rollouts, R.error_code,
            R.sim_changed, R.text,
        )
        .where(R.run_id.in_(list(run_ids)))
        .order_by(R.id)
    ).all()  # fmt: skip
    return tuple(RecheckRecord(**{**r._asdict(), "sim_changed": r.sim_changed or {}}) for r in rows)


def load_pictures(s: Session, rows: Iterable[int]) -> dict[int, bytes]:
    wanted = sorted({r for r in rows if r is not None})
    if not wanted:
        return {}
    got = s.execute(select(DesignRow.id, DesignRow.picture).where(DesignRow.id.in_(wanted))).all()
    return {row: bytes(pic) for row, pic in got if pic}


def guarded(fn):
    """Run `fn()` turning SQLAlchemy failures into one-line RoboMorphErrors."""
    try:
        return fn()
    except SQLAlchemyError as exc:
        raise database_error(exc) from None
