"""Building a report: read the runs, compute the tables, draw, write the folder.

`build_report(database_url, run_ids, out_dir)` writes, for the paper's §Experiments:

    main.png / main.csv                 mean best fitness per generation, CI band, per terrain
    best_seed.png / best_seed.csv       the best seed's curve per terrain
    top_designs.png / top_designs.csv   the top designs per terrain
    ablation.png / ablation.csv         final best fitness per group of runs, with CI
    controllers.png / controllers.csv   designs under RL and MPC (skipped without data)
    versus.png / versus.csv             rechecked designs: each run's best against the
                                        designs from files (skipped without rechecks)
    report.html                         all of the above in one self-contained page

and returns what it wrote. `on_step(description)` is called before each step (STEPS).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from robomorph.shared.errors import RoboMorphError
from robomorph.shared.report import data as D
from robomorph.shared.report.load import (
    check_database,
    guarded,
    load_pictures,
    load_records,
    resolve_runs,
)

STEPS = (
    "reading runs",
    "main figure",
    "best seed",
    "top designs",
    "ablation",
    "controllers",
    "versus",
    "writing the page",
)
HTML_NAME = "report.html"


@dataclass
class ReportResult:
    out_dir: Path
    run_ids: list[str]
    files: list[Path] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)  # figure -> why
    notes: list[str] = field(default_factory=list)

    @property
    def html(self) -> Path:
        return self.out_dir / HTML_NAME


def _write(path: Path, content: bytes | str, result: ReportResult) -> None:
    try:
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
    except OSError as exc:
        raise RoboMorphError(
            f"cannot write {path}: {exc.strerror or type(exc).__name__}", code="write_error"
        ) from None
    result.files.append(path)


def build_report(
    database_url: str,
    run_ids: Sequence[str],
    out_dir: str | Path,
    *,
    experiments: Sequence[str] = (),
    group_by: str = "auto",
    top: int = 5,
    confidence: float = 0.95,
    title: str | None = None,
    on_step: Callable[[str], None] | None = None,
) -> ReportResult:
    step = on_step or (lambda _s: None)
    if not 0.0 < confidence < 1.0:
        raise RoboMorphError(
            f"--confidence must be in (0, 1), got {confidence}", code="bad_arguments"
        )
    if top < 1:
        raise RoboMorphError(f"--top must be at least 1, got {top}", code="bad_arguments")
    from sqlalchemy.exc import SQLAlchemyError

    from robomorph.shared.db.engine import make_engine, make_session_factory

    step(STEPS[0])
    check_database(database_url)
    try:
        engine = make_engine(database_url)
    except (SQLAlchemyError, ValueError, ImportError) as exc:
        raise RoboMorphError(
            f"cannot open the database: {type(exc).__name__}", code="database_error"
        ) from None
    try:
        with make_session_factory(engine)() as s:
            ids = guarded(lambda: resolve_runs(s, list(run_ids), list(experiments)))
            records = guarded(lambda: load_records(s, ids))
            runs = list(records.runs)
            tops = D.top_designs(runs, records.designs, top)
            pictures = guarded(lambda: load_pictures(s, [t.picture_row for t in tops]))
    finally:
        engine.dispose()

    # the main figure splits by terrain itself: its groups leave terrain out
    main_labels = D.group_labels(runs, group_by, ignore={"terrain"})
    labels = D.group_labels(runs, group_by)

    from robomorph.shared.report import figures as F
    from robomorph.shared.report.html import ReportPage, Section, render

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RoboMorphError(
            f"cannot create {out}: {exc.strerror or type(exc).__name__}", code="write_error"
        ) from None
    result = ReportResult(out_dir=out, run_ids=ids)
    pct = f"{confidence:.0%}"
    sections: list[Section] = []

    def section(key, title_, caption, table, draw, skipped=None):
        png = None if skipped else draw()
        _write(out / f"{key}.csv", D.csv_text(table), result)
        if png is not None:
            _write(out / f"{key}.png", png, result)
        else:
            result.skipped[key] = skipped
            (out / f"{key}.png").unlink(missing_ok=True)  # an earlier report's figure
        sections.append(Section(key, title_, caption, table, png, skipped))

    step(STEPS[1])
    t = D.main_table(runs, main_labels, confidence)
    section("main", "Best fitness per generation", (
        f"Per terrain: the mean over runs (seeds) of the best fitness found so far at each "
        f"generation, with its {pct} confidence interval (Student's t); runs that differ in "
        "configuration other than the seed are separate lines; one run has no band."
    ), t, lambda: F.main_figure(t, confidence))  # fmt: skip

    step(STEPS[2])
    t2 = D.best_seed_table(runs)
    section("best_seed", "Best seed", (
        "Per terrain: the run with the highest final best fitness; its generation's max "
        "fitness (dashed) and its best so far (solid)."
    ), t2, lambda: F.best_seed_figure(t2))  # fmt: skip

    step(STEPS[3])
    t3 = D.top_designs_table(tops)
    section("top_designs", "Top designs", (
        f"Per terrain: the {top} best distinct designs (by design id) over all runs."
    ), t3, lambda: F.top_designs_figure(t3, pictures))  # fmt: skip

    step(STEPS[4])
    t4 = D.ablation_table(runs, labels, confidence)
    section("ablation", "Ablation", (
        f"Per group of runs ({group_by}): the mean final best fitness with its {pct} "
        "confidence interval; each dot is one run."
    ), t4, lambda: F.ablation_figure(t4, confidence))  # fmt: skip

    step(STEPS[5])
    t5 = D.controller_table(runs, records.designs, records.evaluations, confidence)
    has = D.controller_table_has_data(t5)
    section("controllers", "RL against MPC", (
        "Designs (same design id, same terrain) evaluated under more than one controller: "
        f"mean fitness per controller with its {pct} confidence interval (sac, ppo: RL; mppi: MPC)."
    ), t5, lambda: F.controllers_figure(t5), skipped=None if has else D.NO_CONTROLLER_DATA)  # fmt: skip

    step(STEPS[6])
    t6 = D.versus_table(runs, records.rechecks, confidence)
    has = D.versus_table_has_data(t6)
    section("versus", "Rechecked designs against reference designs", (
        "Per terrain and controller: each run's best design by the mean over the fresh "
        "seeds of `robomorph recheck`, beside each design measured from a file (RoboGrammar's) "
        f"under the same settings: the mean with its {pct} confidence interval, each seed a "
        "dot, n seeds and the share of rollouts that ran the whole episode."
    ), t6, lambda: F.versus_figure(t6, confidence), skipped=None if has else D.NO_RECHECKS)  # fmt: skip

    step(STEPS[7])
    unfinished = [r.short for r in runs if r.status != "completed"]
    if unfinished:
        result.notes.append(
            f"not completed (figures show what is finished): {', '.join(unfinished)}"
        )
    page = ReportPage(
        title=title or _default_title(runs), generated_at=datetime.now(UTC), runs=runs,
        sections=sections, tops=tops, pictures=pictures, notes=result.notes,
        group_by=group_by, confidence=confidence,
    )  # fmt: skip
    _write(out / HTML_NAME, render(page), result)
    return result


def _default_title(runs: Sequence[D.RunRecord]) -> str:
    experiments = list(dict.fromkeys(r.experiment for r in runs if r.experiment))
    what = ", ".join(experiments[:3]) if experiments else f"{len(runs)} run(s)"
    if len(experiments) > 3:
        what += f" and {len(experiments) - 3} more"
    return f"RoboMorph report: {what}"
