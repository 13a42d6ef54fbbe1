"""The dashboard: four HTML pages, their static files and three small JSON helpers.

The pages are thin shells (open to all: they hold no data); `static/dashboard.js` fetches
the public JSON API (`/v1/...`, with the token it asked for when reads need one) and draws
everything in the browser (tables, progress bars, SVG charts), escaping every
string with `textContent`. Nothing is loaded from outside the coordinator: no CDN, no
web fonts. docs/dashboard.md describes each page.

Routes
  GET /                    runs (and a form that POSTs /v1/runs with a pasted token)
  GET /runs/{run_id}       one run, polled every 2 s until it is completed/cancelled/failed
  GET /designs/{row_id}    one design: picture, text, prompt, training curve, lineage
  GET /workers             GPU and generate workers, polled every 2 s
  GET /static/{name}       dashboard.js, dashboard.css
  GET /dashboard/api/options                    choices and defaults for the run form
  GET /dashboard/api/experiments/{experiment}   mean best-so-far over the runs of an
                                                experiment, with a 95% t-interval
  GET /dashboard/api/designs/{row_id}/lineage   the few-shot parents of a design
  GET /dashboard/api/runs/{run_id}/llm          LLM calls, tokens and cost per generation
"""

from __future__ import annotations

import html
import math
import statistics
from pathlib import Path
from typing import Annotated, get_args

from fastapi import APIRouter, Request
from fastapi import Path as PathParam
from fastapi.responses import FileResponse, HTMLResponse
from sqlalchemy import func, select

from robomorph.services.deps import ReadAuth, SessionDep
from robomorph.shared.coordination.runs import get_run
from robomorph.shared.db.models import (
    DesignRow,
    DesignStatus,
    Generation,
    GenerationStatus,
    LLMCall,
    Run,
)
from robomorph.shared.errors import NotFoundError
from robomorph.shared.evolution.metrics import mean_confidence_interval

STATIC_DIR = Path(__file__).resolve().parent / "static"
POLL_S = 2.0  # run, design and workers pages
RUNS_POLL_S = 5.0  # the runs list

# Only these files are served (no paths from the request reach the file system).
STATIC_TYPES = {".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
                ".svg": "image/svg+xml", ".png": "image/png"}  # fmt: skip
STATIC_FILES = {p.name: p for p in STATIC_DIR.glob("*") if p.is_file() and p.suffix in STATIC_TYPES}

# Everything comes from this origin; no inline scripts; no framing. blob: is the page's own
# copies of pictures and videos it fetched with the read token.
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
    "media-src 'self' blob:; connect-src 'self'; object-src 'none'; base-uri 'none'; "
    "form-action 'self'; frame-ancestors 'none'"
)

router = APIRouter(include_in_schema=False)

# --------------------------------------------------------------------------- pages

NAV = (("runs", "/", "Runs"), ("workers", "/workers", "Workers"))


def _page(title: str, page: str, **data: str | float) -> HTMLResponse:
    attrs = "".join(
        f' data-{html.escape(k.replace("_", "-"))}="{html.escape(str(v), quote=True)}"'
        for k, v in data.items()
    )
    nav = "".join(
        f'<a href="{href}"{" aria-current=page" if key == page else ""}>{label}</a>'
        for key, href, label in NAV
    )
    body = f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)} · RoboMorph</title>
<link rel="icon" href="data:,">
<link rel="stylesheet" href="/static/dashboard.css">
<script src="/static/dashboard.js" defer></script>
</head>
<body>
<header class="top">
<a class="brand" href="/">RoboMorph</a>
<nav>{nav}<a href="/docs">API</a></nav>
</header>
<main id="app" data-page="{page}"{attrs}>
<p class="muted" id="loading">Loading…</p>
<noscript><p>This dashboard needs JavaScript. The same data is in the JSON API under
<a href="/v1/runs">/v1/runs</a> and <a href="/v1/workers">/v1/workers</a>.</p></noscript>
</main>
</body>
</html>
"""
    return HTMLResponse(
        body, headers={"Content-Security-Policy": CSP, "Cache-Control": "no-cache",
                       "X-Content-Type-Options": "nosniff", "Referrer-Policy": "same-origin"},
    )  # fmt: skip


@router.get("/", response_class=HTMLResponse)
def runs_page() -> HTMLResponse:
    return _page("Runs", "runs", poll_s=RUNS_POLL_S)


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(run_id: Annotated[str, PathParam(max_length=64)]) -> HTMLResponse:
    return _page(f"Run {run_id[:12]}", "run", run_id=run_id, poll_s=POLL_S)


@router.get("/designs/{row_id}", response_class=HTMLResponse)
def design_page(row_id: Annotated[int, PathParam(ge=0)]) -> HTMLResponse:
    return _page(f"Design {row_id}", "design", design_id=row_id, poll_s=POLL_S)


@router.get("/workers", response_class=HTMLResponse)
def workers_page() -> HTMLResponse:
    return _page("Workers", "workers", poll_s=POLL_S)


@router.get("/static/{name}")
def static_file(name: str) -> FileResponse:
    path = STATIC_FILES.get(name)
    if path is None:
        raise NotFoundError(f"no static file {name!r}")
    return FileResponse(
        path, media_type=STATIC_TYPES[path.suffix],
        headers={"Cache-Control": "no-cache", "X-Content-Type-Options": "nosniff"},
    )  # fmt: skip


# --------------------------------------------------------------------------- JSON helpers


@router.get("/dashboard/api/options", dependencies=[ReadAuth])
def options(request: Request) -> dict:
    """Choices, defaults and bounds for the dashboard's run form, from the RunConfig models
    (the schemas `POST /v1/runs` validates with) and the allowed LLM endpoints."""
    from robomorph.shared.evolution.config import EvolutionConfig, FewShotMode, GeneratorName
    from robomorph.shared.runconfig import Controller, Evaluator, Preset, RunConfig, Terrain
    from robomorph.shared.simconfig import Actuation, SimConfig

    return {
        "terrains": list(get_args(Terrain)),
        "controllers": list(get_args(Controller)),
        "presets": list(get_args(Preset)),
        "evaluators": list(get_args(Evaluator)),
        "generators": list(get_args(GeneratorName)),
        "few_shot_modes": list(get_args(FewShotMode)),
        "actuations": list(get_args(Actuation)),
        "llm_endpoints": list(request.app.state.settings.llm_endpoints),
        "defaults": RunConfig().model_dump(mode="json"),
        "sim_defaults": {"actuation": SimConfig.model_fields["actuation"].default},
        "evolution_defaults": EvolutionConfig().model_dump(mode="json"),
        "fields": form_fields(),
    }


def form_fields() -> dict[str, dict]:
    """The JSON schema of every run option, as the form's inputs read it: `run` (RunConfig),
    `evolution` (EvolutionConfig) and `seeds` (how many runs the form starts), each with
    its `minimum`/`maximum` (or `exclusiveMinimum`...), `default`, `description`, `enum`."""
    from pydantic import TypeAdapter

    from robomorph.shared.evolution.config import EvolutionConfig
    from robomorph.shared.runconfig import RunConfig, Seeds

    def flat(prop: dict) -> dict:  # an optional field: its non-null branch, and what it says
        branches = [b for b in prop.get("anyOf", [prop]) if b.get("type") != "null"]
        spec = dict(branches[0]) if len(branches) == 1 else {}
        spec.update({k: prop[k] for k in ("default", "description") if k in prop})
        return spec

    def fields(model: type) -> dict:
        props = model.model_json_schema()["properties"]
        return {name: flat(p) for name, p in props.items() if "$ref" not in p}

    return {
        "run": fields(RunConfig),
        "evolution": fields(EvolutionConfig),
        "seeds": flat(TypeAdapter(Seeds).json_schema()),
    }


def mean_interval(values: list[float]) -> dict:
    """Mean and 95% t-interval of the mean (`mean_confidence_interval`); no interval for
    a single value."""
    mean, lo, hi = mean_confidence_interval(values, 0.95)
    sd = statistics.stdev(values) if len(values) > 1 else None
    return {"n": len(values), "mean": mean, "lo": lo, "hi": hi, "sd": sd}


def _finite(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


@router.get("/dashboard/api/experiments/{experiment}", dependencies=[ReadAuth])
def experiment_curve(experiment: Annotated[str, PathParam(max_length=64)], s: SessionDep) -> dict:
    """Best-so-far fitness per generation of every run of an experiment (one per seed),
    and across them the mean with a 95% t-interval, per generation reached by >= 1 run."""
    runs = s.scalars(
        select(Run).where(Run.experiment == experiment).order_by(Run.seed, Run.created_at, Run.id)
    ).all()
    if not runs:
        raise NotFoundError(f"no runs in experiment {experiment!r}")
    ids = [r.id for r in runs]
    rows = s.execute(
        select(Generation.run_id, Generation.number, Generation.stats)
        .where(Generation.run_id.in_(ids), Generation.status == GenerationStatus.DONE)
        .order_by(Generation.run_id, Generation.number)
    ).all()
    series: dict[str, list[list[float]]] = {i: [] for i in ids}
    best: dict[str, float | None] = dict.fromkeys(ids)
    for run_id, number, stats in rows:
        stats = stats or {}
        for key in ("best_fitness", "max_fitness"):
            v = stats.get(key)
            if _finite(v) and (best[run_id] is None or v > best[run_id]):
                best[run_id] = float(v)
        if best[run_id] is not None:
            series[run_id].append([number, best[run_id]])
    by_gen: dict[int, list[float]] = {}
    for points in series.values():
        for number, value in points:
            by_gen.setdefault(int(number), []).append(value)
    curve = [{"generation": g, **mean_interval(v)} for g, v in sorted(by_gen.items())]
    return {
        "experiment": experiment,
        "interval": "95% t-interval of the mean best-so-far fitness across runs",
        "runs": [
            {"id": r.id, "name": r.name, "seed": r.seed, "status": r.status,
             "current_generation": r.current_generation,
             "generations_total": r.generations_total,
             "best_fitness": r.best_fitness, "best_so_far": series[r.id]}
            for r in runs
        ],
        "curve": curve,
    }  # fmt: skip


def _parent(row: DesignRow | None, shot: dict | None) -> dict:
    shot = shot or {}

    def pick(key: str, attr: str):
        value = shot.get(key)
        return value if value is not None or row is None else getattr(row, attr)

    return {
        "row": row.id if row else None,
        "generation": row.generation if row else None,
        "slot": row.slot if row else None,
        "status": row.status if row else None,
        "design_id": pick("design_id", "design_id"),
        "fitness": pick("fitness", "fitness"),
        "reasoning": pick("reasoning", "reasoning"),
        "design_text": pick("design_text", "text"),
        "has_picture": bool(row is not None and row.has_picture),
    }


@router.get("/dashboard/api/designs/{row_id}/lineage", dependencies=[ReadAuth])
def lineage(row_id: Annotated[int, PathParam(ge=0)], s: SessionDep) -> dict:
    """The few-shot designs shown when this design was proposed, each matched to its
    design row: through `parents` (row ids), else by design id among earlier rows of the
    run. Initial random few-shots were never evaluated and have no row."""
    row = s.get(DesignRow, row_id)
    if row is None:
        raise NotFoundError(f"no design {row_id}")
    gen = s.scalars(
        select(Generation).where(
            Generation.run_id == row.run_id, Generation.number == row.generation
        )
    ).first()
    shots = list(gen.fewshots or []) if gen else []
    listed = [int(p) for p in (row.parents or []) if isinstance(p, int)]
    parent_rows = {r.id: r for r in s.scalars(select(DesignRow).where(DesignRow.id.in_(listed)))}
    by_design = {r.design_id: r for r in parent_rows.values() if r.design_id}
    out, used = [], set()
    for shot in shots:
        match = by_design.get(shot.get("design_id"))
        if match is None and shot.get("design_id"):
            match = s.scalars(
                select(DesignRow)
                .where(
                    DesignRow.run_id == row.run_id,
                    DesignRow.design_id == shot["design_id"],
                    DesignRow.generation < row.generation,
                    DesignRow.status.in_((DesignStatus.EVALUATED, DesignStatus.REUSED)),
                )
                .order_by(DesignRow.generation, DesignRow.slot)
            ).first()
        if match is not None:
            used.add(match.id)
        out.append(_parent(match, shot))
    for pid in listed:
        if pid not in used and pid in parent_rows:
            out.append(_parent(parent_rows[pid], None))
    return {"design": row.id, "run_id": row.run_id, "generation": row.generation, "parents": out}


@router.get("/dashboard/api/runs/{run_id}/llm", dependencies=[ReadAuth])
def llm_usage(run_id: Annotated[str, PathParam(max_length=64)], s: SessionDep) -> dict:
    """LLM calls of a run per generation (from the call log): tokens, cost, unpriced calls
    (no price known for the model), failed calls and mean latency."""
    run = get_run(s, run_id)
    rows = s.execute(
        select(
            DesignRow.generation, LLMCall.model, func.count(LLMCall.id),
            func.sum(LLMCall.prompt_tokens), func.sum(LLMCall.completion_tokens),
            func.sum(LLMCall.cost_usd), func.count(LLMCall.cost_usd),
            func.count(LLMCall.error_code), func.avg(LLMCall.latency_s),
        )
        .join(DesignRow, DesignRow.id == LLMCall.design_row, isouter=True)
        .where(LLMCall.run_id == run.id)
        .group_by(DesignRow.generation, LLMCall.model)
        .order_by(DesignRow.generation, LLMCall.model)
    ).all()  # fmt: skip
    return {
        "run_id": run.id,
        "cost_usd": run.cost_usd,
        "prompt_tokens": run.prompt_tokens,
        "completion_tokens": run.completion_tokens,
        "generations": [
            {"generation": g, "model": model, "calls": calls, "prompt_tokens": int(pt or 0),
             "completion_tokens": int(ct or 0), "cost_usd": float(cost or 0.0),
             "unpriced_calls": calls - priced, "failed_calls": failed, "mean_latency_s": latency}
            for g, model, calls, pt, ct, cost, priced, failed, latency in rows
        ],
    }  # fmt: skip
