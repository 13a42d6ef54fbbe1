"""`robomorph serve`, `submit`, `status` and `runs`."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Annotated

import typer

from robomorph.shared.cli import FITNESS_HELP, SIM_HELP, sim_settings
from robomorph.shared.cli.options import with_config_options
from robomorph.shared.errors import RoboMorphError


def _base(url: str | None) -> str:
    from robomorph.shared.settings import get_settings

    return (url or get_settings().coordinator_url).rstrip("/")


def _http():
    import httpx

    return httpx


def _api(method: str, url: str, *, token: bool = False, **kw):
    """`token`: send the API token (to write); otherwise the read token, else the API
    token, which a coordinator with `ROBOMORPH_READ_ACCESS=token` asks for."""
    from robomorph.shared.settings import get_settings

    httpx = _http()
    settings = get_settings()
    secret = settings.api_token.get_secret_value() if token else settings.read_credential
    headers = {"Authorization": f"Bearer {secret}"}
    try:
        resp = httpx.request(method, url, headers=headers, timeout=30, **kw)
    except httpx.HTTPError as exc:
        raise RoboMorphError(
            f"cannot reach the coordinator at {url}: {type(exc).__name__}", code="unreachable"
        ) from None
    if resp.status_code >= 400:
        try:
            detail = resp.json().get("detail")
            msg = detail.get("message") if isinstance(detail, dict) else str(detail)
        except ValueError:
            msg = resp.text[:300]
        raise RoboMorphError(f"HTTP {resp.status_code}: {msg}", code="api_error")
    return resp.json()


def _run_body(
    path: Path | None, options: dict, *, fitness: str | None, sim: list[str] | None
) -> dict:
    """The RunConfig JSON to post: the file's (or none), with the options given on top."""
    body: dict = {}
    if path is not None:
        try:
            body = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise RoboMorphError(f"cannot read {path}: {exc}", code="bad_config") from None
        if not isinstance(body, dict):
            raise RoboMorphError(f"{path} is not a JSON object (a RunConfig)", code="bad_config")
    body.update(options["run"])
    if options["evolution"]:
        body["evolution"] = {**(body.get("evolution") or {}), **options["evolution"]}
    overrides = sim_settings(sim)
    if fitness is not None:
        overrides["fitness_per"] = fitness
    if overrides:
        body["sim_overrides"] = {**(body.get("sim_overrides") or {}), **overrides}
    return body


def register(app: typer.Typer) -> None:
    @app.command("serve")
    def serve(
        host: Annotated[
            str,
            typer.Option(
                help="Interface to listen on. Off loopback, reads need a token unless "
                "ROBOMORPH_READ_ACCESS=open."
            ),
        ] = "127.0.0.1",
        port: Annotated[int, typer.Option(min=1, max=65535)] = 8000,
        db: Annotated[
            str | None, typer.Option(help="SQLite file (overrides DATABASE_URL).")
        ] = None,
        no_sweeper: Annotated[
            bool, typer.Option("--no-sweeper", help="Serve only; schedule nothing.")
        ] = False,
    ) -> None:
        """Start the coordinator: migrate the database, then serve the API and dashboard."""
        import uvicorn

        from robomorph.shared.db.engine import migrate, sqlite_url
        from robomorph.shared.settings import get_settings, is_loopback

        if db is not None:
            os.environ["DATABASE_URL"] = sqlite_url(db)
            get_settings.cache_clear()
        settings = get_settings()  # a SettingsError names the variable, never its value
        migrate(settings.database_url)
        from robomorph.services.main import create_app

        dispatcher = None
        if no_sweeper:
            from robomorph.services.dispatch import NullDispatcher

            dispatcher = NullDispatcher()
        application = create_app(settings, dispatcher=dispatcher, sweeper=not no_sweeper, host=host)
        typer.echo(
            f"coordinator on http://{host}:{port} (docs at /docs), database {settings.database_url.split('@')[-1]}; "
            f"reads: {application.state.read_access}, metrics: {application.state.metrics_access} "
            f"(ROBOMORPH_READ_ACCESS, ROBOMORPH_METRICS_ACCESS)",
            err=True,
        )
        if settings.environment == "development" and not is_loopback(host):
            typer.echo(
                f"warning: serving on {host} with ROBOMORPH_ENV=development: unless you set "
                "them, the tokens are the public development ones; use ROBOMORPH_ENV=production",
                err=True,
            )
        uvicorn.run(application, host=host, port=port, log_level="info", workers=1)

    @app.command("submit")
    @with_config_options
    def submit(
        config_file: Annotated[
            Path | None,
            typer.Argument(
                metavar="[CONFIG]",
                help="RunConfig as JSON (see `POST /v1/runs` in /docs); the options below "
                "change it. Without one: the options' values, else the fields' defaults.",
            ),
        ] = None,
        url: Annotated[str | None, typer.Option(help="Coordinator URL.")] = None,
        fitness: Annotated[
            str | None, typer.Option(help=f"{FITNESS_HELP} Default: the config's.")
        ] = None,
        sim: Annotated[
            list[str] | None, typer.Option("--sim", metavar="KEY=VALUE", help=SIM_HELP)
        ] = None,
        *,
        config: dict,
    ) -> None:
        """Post a run to a coordinator; prints its id. The coordinator checks it (a bad
        value is refused with the field it names)."""
        body = _run_body(config_file, config, fitness=fitness, sim=sim)
        run = _api("POST", f"{_base(url)}/v1/runs", token=True, json=body)
        typer.echo(run["id"])

    @app.command("status")
    def status(
        run_id: str,
        url: Annotated[str | None, typer.Option(help="Coordinator URL.")] = None,
        follow: Annotated[
            bool, typer.Option("--follow/--once", help="Keep printing until the run ends.")
        ] = True,
        interval: Annotated[float, typer.Option(min=0.2)] = 2.0,
    ) -> None:
        """Follow a run: generation, progress, best fitness, until it ends."""
        last = None
        while True:
            r = _api("GET", f"{_base(url)}/v1/runs/{run_id}")
            p = r.get("progress") or {}
            line = (
                f"{r['status']:10} generation {r['current_generation']}/{r['generations_total']}  "
                f"designs {p.get('designs', 0)} (evaluated {p.get('evaluated', 0)}, invalid {p.get('invalid', 0)}, "
                f"failed {p.get('failed', 0)}, running {p.get('evaluations_running', 0)})  best {r['best_fitness']}"
            )
            if line != last:
                typer.echo(line)
                last = line
            if not follow or r["status"] in ("completed", "cancelled", "failed"):
                return
            time.sleep(interval)

    @app.command("runs")
    def runs(
        url: Annotated[str | None, typer.Option(help="Coordinator URL.")] = None, limit: int = 50
    ) -> None:
        """List runs as a table."""
        from rich.console import Console
        from rich.table import Table

        data = _api("GET", f"{_base(url)}/v1/runs", params={"limit": limit})
        table = Table("id", "status", "terrain", "generator", "generation", "best", "cost $")
        for r in data["items"]:
            best = "-" if r["best_fitness"] is None else f"{r['best_fitness']:.3f}"
            table.add_row(r["id"][:12], r["status"], r["terrain"], r["generator"],
                          f"{r['current_generation']}/{r['generations_total']}", best, f"{r['cost_usd']:.2f}")  # fmt: skip
        Console().print(table)
