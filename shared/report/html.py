"""The report page: one self-contained HTML file.

Figures, design pictures and even the CSV downloads are `data:` URIs, and the style is
inline: the page loads nothing from anywhere and can be mailed or archived alone. Every
string from the database (run names, design text written by an LLM, ...) is escaped.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from html import escape

from robomorph.shared.report.data import RunRecord, Table, TopDesign, csv_text
from robomorph.shared.sim.result import mostly_fell

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#1d2330;background:#f6f7f9}
main{max-width:1180px;margin:0 auto;padding:24px}
h1{font-size:1.6em;margin:0 0 4px}h2{margin-top:36px;border-bottom:1px solid #d8dce3;padding-bottom:4px}
.muted{color:#667085;font-size:.9em}
.warn{color:#b35c00;font-size:.9em}
figure{margin:12px 0;background:#fff;border:1px solid #e1e4ea;border-radius:6px;padding:8px}
figure img{max-width:100%;height:auto;display:block;margin:0 auto}
figcaption{font-size:.9em;color:#475467;margin-top:6px}
table{border-collapse:collapse;font-size:.85em;background:#fff;margin:8px 0}
th,td{border:1px solid #e1e4ea;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#eef1f5}td.num{text-align:right;font-variant-numeric:tabular-nums}
.note{background:#fff8e6;border:1px solid #f0d98c;border-radius:6px;padding:8px 12px;margin:8px 0}
.cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(330px,1fr));gap:12px}
.card{background:#fff;border:1px solid #e1e4ea;border-radius:6px;padding:10px}
.card img{max-width:100%;border-radius:4px}
.card pre{white-space:pre-wrap;font-size:.75em;max-height:260px;overflow:auto;background:#f6f7f9;padding:6px}
.nopic{height:60px;display:flex;align-items:center;justify-content:center;color:#98a2b3;border:1px dashed #d0d5dd;border-radius:4px}
a.csv{font-size:.85em}
details summary{cursor:pointer;color:#475467;font-size:.9em}
"""

MAX_TABLE_ROWS = 60


@dataclass
class Section:
    key: str  # file stem: main, best_seed, ...
    title: str
    caption: str
    table: Table
    png: bytes | None  # None: the figure was skipped
    skipped: str | None = None  # why there is no figure


@dataclass
class ReportPage:
    title: str
    generated_at: datetime
    runs: Sequence[RunRecord]
    sections: Sequence[Section]
    tops: Sequence[TopDesign] = ()
    pictures: Mapping[int, bytes] = field(default_factory=dict)
    notes: Sequence[str] = ()
    group_by: str = "auto"
    confidence: float = 0.95


def _data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def image_mime(data: bytes) -> str | None:
    """The type of a picture by its first bytes (only formats a browser shows)."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "image/png"
    if data.startswith(b"\xff\xd8\xff"):
        return "image/jpeg"
    if data[:6] in (b"GIF87a", b"GIF89a"):
        return "image/gif"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "image/webp"
    return None


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, tuple):
        return " ".join(_fmt(v) for v in value)
    return str(value)


def _table_html(table: Table, columns: Sequence[str] | None = None) -> str:
    cols = [c for c in (columns or table.columns) if c in table.columns]
    idx = [table.columns.index(c) for c in cols]
    head = "".join(f"<th>{escape(c)}</th>" for c in cols)
    body = []
    for row in table.rows[:MAX_TABLE_ROWS]:
        cells = []
        for i in idx:
            v = row[i]
            cls = ' class="num"' if isinstance(v, int | float) and not isinstance(v, bool) else ""
            text = _fmt(v)
            if len(text) > 80:
                text = text[:77] + "..."
            cells.append(f"<td{cls}>{escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    more = ""
    if len(table.rows) > MAX_TABLE_ROWS:
        more = f'<p class="muted">{len(table.rows) - MAX_TABLE_ROWS} more rows in the CSV.</p>'
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>{more}"


SUMMARY_COLUMNS = {
    "main": ("terrain", "group", "generation", "n", "mean_best_fitness", "ci_low", "ci_high"),
    "best_seed": ("terrain", "run", "seed", "generation", "max_fitness", "best_fitness"),
    "top_designs": (
        "terrain",
        "rank",
        "fitness",
        "full_rollouts",
        "design_id",
        "run",
        "seed",
        "generation",
        "summary",
    ),
    "ablation": (
        "group",
        "n",
        "mean_final_best_fitness",
        "ci_low",
        "ci_high",
        "min",
        "max",
        "seeds",
    ),
    "controllers": (
        "terrain",
        "design_id",
        "controller",
        "family",
        "n",
        "mean_fitness",
        "ci_low",
        "ci_high",
        "runs",
    ),
    "versus": (
        "terrain",
        "controller",
        "role",
        "label",
        "runs",
        "n",
        "failed",
        "mean_fitness",
        "ci_low",
        "ci_high",
        "full_share",
    ),
}


def _csv_link(section: Section) -> str:
    uri = _data_uri(csv_text(section.table).encode("utf-8"), "text/csv")
    name = f"{section.key}.csv"
    return f'<a class="csv" download="{name}" href="{uri}">{escape(name)}</a>'


def _section_html(section: Section, extra: str = "") -> str:
    parts = [f'<section id="{escape(section.key)}"><h2>{escape(section.title)}</h2>']
    if section.png is not None:
        parts.append(
            f'<figure><img alt="{escape(section.title)}" src="{_data_uri(section.png, "image/png")}">'
            f"<figcaption>{escape(section.caption)}</figcaption></figure>"
        )
    parts.append(extra)
    if section.skipped:
        parts.append(f'<div class="note">Figure skipped: {escape(section.skipped)}</div>')
    elif section.table.note:
        parts.append(f'<div class="note">{escape(section.table.note)}</div>')
    parts.append(f"<p>Data: {_csv_link(section)} (also written beside this page).</p>")
    if not section.skipped:  # a skipped figure's table is its note
        parts.append(
            f"<details><summary>Table ({len(section.table)} rows)</summary>"
            f"{_table_html(section.table, SUMMARY_COLUMNS.get(section.key))}</details>"
        )
    parts.append("</section>")
    return "".join(parts)


def _lengths_line(d) -> str:
    """How many of the design's fitness rollouts ran the whole episode (eq. 2 scores a
    fall at its speed, so under that score a design whose rollouts mostly ended early is
    marked)."""
    if d.rollouts is None or d.full_rollouts is None:
        return ""
    fell = mostly_fell(d.full_rollouts, d.rollouts, d.fitness_per)
    return (
        f"<div class='{'warn' if fell else 'muted'} lengths'>{d.full_rollouts} of {d.rollouts} "
        f"rollouts ran the whole episode{' (most ended early: may be a fall)' if fell else ''}</div>"
    )


def _design_cards(page: ReportPage) -> str:
    if not page.tops:
        return ""
    out = ['<div id="top_designs_cards">']
    for terrain in dict.fromkeys(t.terrain for t in page.tops):
        out.append(f"<h3>Top designs on {escape(terrain)}</h3><div class='cards'>")
        for t in (t for t in page.tops if t.terrain == terrain):
            d = t.design
            pic = page.pictures.get(t.picture_row) if t.picture_row is not None else None
            mime = image_mime(pic) if pic else None
            if pic and mime:
                img = f'<img alt="design {escape(d.design_id or "")}" src="{_data_uri(pic, mime)}">'
            else:
                img = '<div class="nopic">no picture</div>'
            title = d.title or "(untitled)"
            out.append(
                "<div class='card'>"
                f"<div><b>#{t.rank}</b> fitness <b>{escape(_fmt(d.fitness))}</b></div>{img}"
                f"{_lengths_line(d)}"
                f"<div><b>{escape(title)}</b></div>"
                f"<div class='muted'>{escape(d.summary or '')}</div>"
                f"<div class='muted'>design {escape(d.design_id or '')} &middot; run "
                f"{escape(t.run.label)} (seed {t.run.seed}) &middot; generation {d.generation}, "
                f"slot {d.slot} &middot; seen {t.occurrences}&times;</div>"
                f"<details><summary>design text</summary><pre>{escape(d.text or '')}</pre></details>"
                "</div>"
            )
        out.append("</div>")
    out.append("</div>")
    return "".join(out)


def _runs_html(runs: Sequence[RunRecord]) -> str:
    head = ("run", "name", "experiment", "terrain", "generator", "controller", "seed",
            "status", "generations", "best fitness")  # fmt: skip
    rows = []
    for r in runs:
        cells = (
            r.short, r.name or "", r.experiment or "", r.terrain, r.generator, r.controller,
            str(r.seed), r.status, f"{r.finished_generations}/{r.generations_total}",
            _fmt(r.final_best()),
        )  # fmt: skip
        rows.append("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in cells) + "</tr>")
    th = "".join(f"<th>{escape(h)}</th>" for h in head)
    return f"<table><thead><tr>{th}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def render(page: ReportPage) -> str:
    """The whole page as one string."""
    notes = "".join(f'<div class="note">{escape(n)}</div>' for n in page.notes)
    toc = " &middot; ".join(
        f'<a href="#{escape(s.key)}">{escape(s.title)}</a>' for s in page.sections
    )
    sections = []
    for s in page.sections:
        sections.append(_section_html(s, _design_cards(page) if s.key == "top_designs" else ""))
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{escape(page.title)}</title><style>{STYLE}</style></head><body><main>"
        f"<h1>{escape(page.title)}</h1>"
        f"<p class='muted'>{len(page.runs)} run(s); generated {escape(page.generated_at.isoformat(timespec='seconds'))}; "
        f"groups: {escape(page.group_by)}; intervals: {page.confidence:.0%} (Student's t over runs)</p>"
        f"<p>{toc}</p>{notes}<h2>Runs</h2>{_runs_html(page.runs)}{''.join(sections)}"
        "</main></body></html>"
    )
