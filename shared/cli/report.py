"""`robomorph report`: figures, CSVs and one self-contained HTML page for finished runs."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from robomorph.shared.cli import app
from robomorph.shared.errors import RoboMorphError


def database_url(db: Path | None, url: str | None) -> str:
    """--db FILE, else --database-url, else $DATABASE_URL, else robomorph.db."""
    from robomorph.shared.db.engine import sqlite_url

    if db is not None and url is not None:
        raise RoboMorphError("give --db or --database-url, not both", code="bad_arguments")
    if db is not None:
        return sqlite_url(db)
    if url:
        return url
    return os.environ.get("DATABASE_URL") or sqlite_url("robomorph.db")


DbOption = Annotated[
    Path | None, typer.Option(help="SQLite file (default: $DATABASE_URL, else robomorph.db).")
]
DbUrlOption = Annotated[
    str | None, typer.Option("--database-url", help="SQLAlchemy URL (SQLite or Postgres).")
]


@app.command("report")
def report(
    run_ids: Annotated[
        list[str] | None,
        typer.Argument(
            help="Run ids (or unique prefixes of at least 4 characters).", show_default=False
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Folder for the PNGs, CSVs and report.html (required).",
            show_default=False,
        ),
    ] = None,
    db: DbOption = None,
    db_url: DbUrlOption = None,
    experiment: Annotated[
        list[str] | None,
        typer.Option("--experiment", "-e", help="Add every run of this experiment (repeatable)."),
    ] = None,
    group_by: Annotated[
        str,
        typer.Option(
            help="Groups for the ablation and the main figure's lines: auto (the config "
            "fields the runs differ in), name, experiment, run, or config fields such as "
            "generator, few_shot_mode, fitness_in_prompt, llm_model (comma-separated)."
        ),
    ] = "auto",
    top: Annotated[int, typer.Option(help="Top designs per terrain (1 or more).")] = 5,
    confidence: Annotated[
        float, typer.Option(help="Confidence level of the intervals, in (0, 1).")
    ] = 0.95,
    title: Annotated[str | None, typer.Option(help="Title of the page.")] = None,
) -> None:
    """Write the paper's figures (main, best seed, top designs, ablation, RL vs MPC, the
    rechecked best against reference designs) for RUN_IDs, each with its data as CSV,
    and one self-contained report.html."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from robomorph.shared.report.build import STEPS, build_report

    if out is None:
        raise RoboMorphError("give the output folder: -o DIR", code="bad_arguments")
    if not run_ids and not experiment:
        raise RoboMorphError("name at least one run id (or --experiment)", code="bad_arguments")
    url = database_url(db, db_url)
    console = Console(stderr=True)
    with Progress(
        TextColumn("report"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
        TimeElapsedColumn(), console=console, disable=not sys.stderr.isatty(), transient=True,
    ) as bar:  # fmt: skip
        task = bar.add_task("", total=len(STEPS))
        seen: list[str] = []

        def step(description: str) -> None:
            if seen:
                bar.advance(task)
            seen.append(description)
            bar.update(task, description=description)

        result = build_report(
            url, run_ids or [], out, experiments=experiment or [], group_by=group_by,
            top=top, confidence=confidence, title=title, on_step=step,
        )  # fmt: skip
        bar.update(task, completed=len(STEPS))
    for key, why in result.skipped.items():
        typer.echo(f"note: {key} figure skipped: {why}", err=True)
    for note in result.notes:
        typer.echo(f"note: {note}", err=True)
    typer.echo(
        f"report of {len(result.run_ids)} run(s): {len(result.files)} files in {result.out_dir}; "
        f"open {result.html}"
    )
