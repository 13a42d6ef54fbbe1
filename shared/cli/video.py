"""`robomorph video DESIGN_ID`: a video of a design's trained policy, from its stored run."""

from __future__ import annotations

import base64
import os
from pathlib import Path
from typing import Annotated

import typer

from robomorph.shared.cli import app
from robomorph.shared.errors import NotFoundError, RoboMorphError


@app.command("video")
def video(
    design: Annotated[int, typer.Argument(help="Design row id (as in the API and dashboard).")],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Output file (.mp4 or .gif).")
    ] = None,
    db: Annotated[
        Path | None,
        typer.Option(help="SQLite file of the run (default $DATABASE_URL or robomorph.db)."),
    ] = None,
    database_url: Annotated[str | None, typer.Option(help="Database URL instead of --db.")] = None,
) -> None:
    """Render the rollout recorded when the design's controller was evaluated."""
    from robomorph.shared.coordination import videos
    from robomorph.shared.coordination.evaluation import render_design_video
    from robomorph.shared.db.engine import make_engine, make_session_factory, sqlite_url
    from robomorph.shared.db.models import DesignRow

    url = database_url or (
        sqlite_url(db) if db else os.environ.get("DATABASE_URL") or sqlite_url("robomorph.db")
    )
    if url.startswith("sqlite") and not Path(url.removeprefix("sqlite:///")).exists():
        raise NotFoundError(f"no database file {url.removeprefix('sqlite:///')}")
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as s:
            row = s.get(DesignRow, design)
            if row is None:
                raise NotFoundError(f"no design {design}")
            if (
                row.video is not None
                and output is not None
                and output.suffix == ".mp4"
                and row.video[:4] != b"GIF8"
            ):
                output.write_bytes(row.video)
                typer.echo(f"wrote {output} (stored video)", err=True)
                return
            payload = videos.video_payload(s, design, even_if_stored=True)
    finally:
        engine.dispose()
    if payload is None:
        raise RoboMorphError(
            f"design {design} has no recorded rollout (it was not evaluated, or its evaluation failed)",
            code="no_trajectory",
        )
    out = render_design_video(payload)
    if "error" in out:
        raise RoboMorphError(out["error"], code="video_failed")
    path = output or Path(f"design-{design}.{out['format']}")
    path.write_bytes(base64.b64decode(out["video_b64"]))
    typer.echo(f"wrote {path}", err=True)
