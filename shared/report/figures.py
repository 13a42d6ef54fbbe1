"""Report figures: each drawn from its `robomorph.shared.report.data` table, returned as PNG bytes.

Matplotlib's object API with the Agg canvas (no pyplot, no global state, no display),
so figures can be drawn from any thread or a server. A figure with nothing to show
says so in its middle instead of failing.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

from robomorph.shared.errors import RoboMorphError
from robomorph.shared.report.data import (
    CONTROLLER_FAMILY,
    Table,
    controller_table_has_data,
    versus_table_has_data,
)

try:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator
except ModuleNotFoundError as exc:  # pragma: no cover - depends on the environment
    if not (exc.name or "").startswith("matplotlib"):
        raise
    raise RoboMorphError(
        "reports need matplotlib: pip install 'matplotlib>=3.8,<4'", code="missing_dependency"
    ) from None

DPI = 110
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
CONTROLLER_COLORS = {"sac": "#1f77b4", "ppo": "#17becf", "mppi": "#d62728"}
MAX_CONTROLLER_DESIGNS = 12


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _nan(x) -> float:
    return math.nan if x is None else float(x)


def _empty(title: str, message: str) -> bytes:
    fig = Figure(figsize=(6.4, 2.4), layout="constrained")
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.set_title(title)
    ax.text(0.5, 0.5, message, ha="center", va="center", wrap=True, fontsize=11, color="#555")
    return _png(fig)


def _panels(n: int, width: float = 6.0, height: float = 4.0, max_cols: int = 2):
    cols = min(max_cols, max(1, n))
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n)]
    return fig, axes


def _style(ax, xlabel: str, ylabel: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.spines[["top", "right"]].set_visible(False)


def _ordered(values: Sequence) -> list:
    return list(dict.fromkeys(values))


def main_figure(table: Table, confidence: float = 0.95) -> bytes:
    """One panel per terrain: per group, the mean best fitness over runs per generation
    with its confidence band (no band for a group of one run)."""
    rows = table.records()
    if not rows:
        return _empty("Best fitness per generation", table.note or "no data")
    terrains = _ordered(r["terrain"] for r in rows)
    fig, axes = _panels(len(terrains))
    pct = f"{confidence:.0%}"
    for ax, terrain in zip(axes, terrains, strict=True):
        mine = [r for r in rows if r["terrain"] == terrain]
        groups = _ordered(r["group"] for r in mine)
        for i, group in enumerate(groups):
            g = [r for r in mine if r["group"] == group]
            x = [r["generation"] for r in g]
            mean = [_nan(r["mean_best_fitness"]) for r in g]
            low = [_nan(r["ci_low"]) for r in g]
            high = [_nan(r["ci_high"]) for r in g]
            runs = max(len(r["runs"] or ()) for r in g)
            color = COLORS[i % len(COLORS)]
            label = f"{group} (mean of {runs} run{'s' if runs != 1 else ''})"
            ax.plot(x, mean, color=color, marker="o", markersize=3, linewidth=1.8, label=label)
            if any(not math.isnan(v) for v in low):
                ax.fill_between(x, low, high, color=color, alpha=0.2, linewidth=0,
                                label=f"{pct} CI" if len(groups) == 1 else None)  # fmt: skip
        ax.set_title(f"{terrain}")
        _style(ax, "generation", "best fitness so far")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"Mean over seeds of the best fitness per generation ({pct} confidence band)")
    return _png(fig)


def best_seed_figure(table: Table) -> bytes:
    """One panel per terrain: the best seed's max fitness per generation and its best so
    far, with the highest fitness it reached marked."""
    rows = table.records()
    if not rows:
        return _empty("Best seed", table.note or "no data")
    terrains = _ordered(r["terrain"] for r in rows)
    fig, axes = _panels(len(terrains))
    for ax, terrain in zip(axes, terrains, strict=True):
        g = [r for r in rows if r["terrain"] == terrain]
        x = [r["generation"] for r in g]
        best = [_nan(r["best_fitness"]) for r in g]
        ax.plot(x, [_nan(r["max_fitness"]) for r in g], color="#888", marker="o", markersize=4,
                linewidth=1, linestyle="--", label="max fitness of the generation")  # fmt: skip
        ax.plot(x, best, color=COLORS[0], linewidth=2.2, drawstyle="steps-post",
                label="best so far")  # fmt: skip
        finite = [(v, gen) for v, gen in zip(best, x, strict=True) if not math.isnan(v)]
        if finite:
            top, at = max(finite, key=lambda t: (t[0], -t[1]))
            ax.scatter([at], [top], color=COLORS[1], zorder=5, s=40)
            ax.annotate(f"best {top:.4g} (gen {at})", (at, top), textcoords="offset points",
                        xytext=(0, 8), ha="center", fontsize=8)  # fmt: skip
        run = g[0]
        who = run["name"] or str(run["run"])[:8]
        ax.set_title(f"{terrain}: seed {run['seed']} ({who})", fontsize=10)
        _style(ax, "generation", "fitness")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("Best seed per terrain")
    return _png(fig)


def _image(data: bytes):
    """A picture's pixels, or None where it is not a PNG matplotlib can read."""
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return None
    try:
        from matplotlib.image import imread

        return imread(io.BytesIO(data), format="png")
    except Exception:  # a broken picture is no reason to lose the report
        return None


def top_designs_figure(table: Table, pictures: Mapping[int, bytes] | None = None) -> bytes:
    """The top designs per terrain: a grid of their pictures (one row per terrain) when
    any has one, else their fitness as horizontal bars, one panel per terrain."""
    rows = table.records()
    if not rows:
        return _empty("Top designs", table.note or "no data")
    images = {}
    for r in rows:
        pic = (pictures or {}).get(r["picture_row"]) if r["picture_row"] is not None else None
        img = _image(pic) if pic else None
        if img is not None:
            images[r["design_row"]] = img
    if images:
        return _top_designs_pictures(rows, images)
    terrains = _ordered(r["terrain"] for r in rows)
    most = max(sum(1 for r in rows if r["terrain"] == t) for t in terrains)
    fig, axes = _panels(len(terrains), width=6.4, height=0.9 + 0.45 * most)
    for ax, terrain in zip(axes, terrains, strict=True):
        g = [r for r in rows if r["terrain"] == terrain]
        labels = [
            f"#{r['rank']} {str(r['design_id'])[:10]}  (seed {r['seed']}, gen {r['generation']})"
            for r in g
        ]
        values = [float(r["fitness"]) for r in g]
        y = list(range(len(g)))
        bars = ax.barh(y, values, color=COLORS[0], alpha=0.85)
        ax.set_yticks(y, labels, fontsize=8)
        ax.invert_yaxis()
        ax.bar_label(bars, labels=[f"{v:.4g}" for v in values], padding=3, fontsize=8)
        ax.set_xlim(min(0.0, min(values)) * 1.1, max(0.0, max(values)) * 1.18 or 1.0)
        ax.set_title(terrain)
        _style(ax, "fitness", "")
        ax.grid(True, axis="x", alpha=0.3)
        ax.grid(False, axis="y")
    fig.suptitle("Top designs per terrain")
    return _png(fig)


def _top_designs_pictures(rows: list[dict], images: Mapping[int, object]) -> bytes:
    terrains = _ordered(r["terrain"] for r in rows)
    cols = max(sum(1 for r in rows if r["terrain"] == t) for t in terrains)
    fig = Figure(figsize=(2.6 * cols, 2.5 * len(terrains) + 0.4), layout="constrained")
    grid = fig.subplots(len(terrains), cols, squeeze=False)
    for i, terrain in enumerate(terrains):
        g = [r for r in rows if r["terrain"] == terrain]
        for j in range(cols):
            ax = grid[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if j >= len(g):
                ax.set_axis_off()
                continue
            r = g[j]
            img = images.get(r["design_row"])
            if img is not None:
                ax.imshow(img)
            else:
                ax.text(0.5, 0.5, "no picture", ha="center", va="center", color="#888",
                        transform=ax.transAxes)  # fmt: skip
            ax.set_title(f"#{r['rank']}  fitness {float(r['fitness']):.4g}", fontsize=9)
            ax.set_xlabel(f"{str(r['design_id'])[:10]} (seed {r['seed']}, gen {r['generation']})",
                          fontsize=7)  # fmt: skip
            if j == 0:
                ax.set_ylabel(terrain, fontsize=11)
    fig.suptitle("Top designs per terrain")
    return _png(fig)


def _wrap(label: str, width: int = 22) -> str:
    """Break a group label at its commas into lines of about `width` characters."""
    lines: list[str] = []
    for part in label.split(", "):
        if lines and len(lines[-1]) + len(part) + 2 <= width:
            lines[-1] += ", " + part
        else:
            lines.append(part)
    return "\n".join(lines)


def _errorbars(ax, xs, means, lows, highs, **kw) -> None:
    """Error bars only where an interval exists (a single value has none)."""
    pts = [(x, m, lo, hi) for x, m, lo, hi in zip(xs, means, lows, highs, strict=True)
           if lo is not None and hi is not None]  # fmt: skip
    if pts:
        ax.errorbar([p[0] for p in pts], [p[1] for p in pts],
                    yerr=[[p[1] - p[2] for p in pts], [p[3] - p[1] for p in pts]],
                    fmt="none", ecolor="black", elinewidth=1.4, capsize=6, zorder=4, **kw)  # fmt: skip


def ablation_figure(table: Table, confidence: float = 0.95) -> bytes:
    """One bar per group: mean final best fitness with its confidence interval, and each
    run's value as a dot."""
    rows = table.records()
    if not rows:
        return _empty("Ablation", table.note or "no data")
    labels = [_wrap(str(r["group"])) for r in rows]
    widest = max(len(line) for label in labels for line in label.splitlines())
    fig = Figure(
        figsize=(max(6.0, (0.075 * widest + 0.6) * len(rows) + 1.5), 4.8), layout="constrained"
    )
    ax = fig.add_subplot()
    x = list(range(len(rows)))
    means = [float(r["mean_final_best_fitness"]) for r in rows]
    ax.bar(x, means, color=[COLORS[i % len(COLORS)] for i in x], alpha=0.75)
    _errorbars(ax, x, means, [r["ci_low"] for r in rows], [r["ci_high"] for r in rows])
    for i, r in enumerate(rows):
        values = list(r["final_best_fitness"] or ())
        spread = [i + 0.25 * (j / max(1, len(values) - 1) - 0.5) if len(values) > 1 else i
                  for j in range(len(values))]  # fmt: skip
        ax.scatter(spread, values, color="black", s=14, zorder=5)
        top = max([means[i], *values, *(v for v in (r["ci_high"],) if v is not None)])
        ax.annotate(f"n={r['n']}", (i, top), textcoords="offset points", xytext=(0, 5),
                    ha="center", fontsize=8)  # fmt: skip
    ax.set_xticks(x, labels, fontsize=8)
    ax.margins(y=0.12)
    _style(ax, "", "final best fitness")
    ax.grid(False, axis="x")
    ax.set_title(f"Final best fitness: mean with {confidence:.0%} CI (dots: runs)")
    return _png(fig)


def controllers_figure(table: Table) -> bytes:
    """Per design (terrain, design id): its mean fitness under each controller with the
    confidence interval where it was evaluated more than once."""
    if not controller_table_has_data(table):
        return _empty("RL against MPC", table.note or "no data")
    rows = [r for r in table.records() if r["design_id"]]
    designs = _ordered((r["terrain"], r["design_id"]) for r in rows)[:MAX_CONTROLLER_DESIGNS]
    controllers = _ordered(r["controller"] for r in rows)
    width = 0.8 / len(controllers)
    fig = Figure(figsize=(max(6.0, 1.0 * len(designs) + 2.5), 4.6), layout="constrained")
    ax = fig.add_subplot()
    for j, controller in enumerate(controllers):
        xs, means, lower, upper = [], [], [], []
        for i, key in enumerate(designs):
            match = [
                r
                for r in rows
                if (r["terrain"], r["design_id"]) == key and r["controller"] == controller
            ]
            if not match:
                continue
            r = match[0]
            xs.append(i - 0.4 + width * (j + 0.5))
            means.append(float(r["mean_fitness"]))
            lower.append(r["ci_low"])
            upper.append(r["ci_high"])
        family = CONTROLLER_FAMILY.get(controller, "other")
        _errorbars(ax, xs, means, lower, upper)
        ax.bar(xs, means, width=width * 0.95,
               color=CONTROLLER_COLORS.get(controller, COLORS[j % len(COLORS)]),
               hatch="//" if family == "MPC" else None, alpha=0.85, label=f"{controller} ({family})")  # fmt: skip
    ax.set_xticks(range(len(designs)), [f"{t}\n{d[:10]}" for t, d in designs], fontsize=8,
                  rotation=30 if len(designs) > 6 else 0)  # fmt: skip
    _style(ax, "design (terrain, design id)", "fitness")
    ax.grid(False, axis="x")
    ax.legend(fontsize=8)
    shown = (
        ""
        if len(designs) == len(_ordered((r["terrain"], r["design_id"]) for r in rows))
        else (f" (first {len(designs)})")
    )
    ax.set_title(f"Designs under RL and MPC controllers{shown}: mean with CI")
    return _png(fig)


def _versus_label(r: dict) -> str:
    if r["role"] == "file":
        label = str(r["label"])
        return label if len(label) <= 30 else label[:29] + "…"
    runs = str(r["runs"][0] if r["runs"] else "")[:8]
    return f"run {runs}\nbest {str(r['design_id'])[:10]}"


def versus_figure(table: Table, confidence: float = 0.95) -> bytes:
    """One panel per terrain and controller (and settings, where they differ): each run's
    best design by the recheck mean beside each design from a file, as bars of the mean
    over seeds with the confidence interval, each seed a dot, n and the share of rollouts
    that ran the whole episode above."""
    if not versus_table_has_data(table):
        return _empty("Rechecked designs", table.note or "no data")
    rows = [r for r in table.records() if r["design_id"] and r["role"] in ("best", "file")]
    if not rows:
        return _empty("Rechecked designs", "no design has a successful seed")
    panels = _ordered((r["terrain"], r["controller"], r["settings"]) for r in rows)
    several = {(t, c) for t, c, _ in panels if sum(1 for p in panels if p[:2] == (t, c)) > 1}
    most = max(sum(1 for r in rows if (r["terrain"], r["controller"], r["settings"]) == p)
               for p in panels)  # fmt: skip
    fig, axes = _panels(len(panels), width=max(6.4, 1.4 * most + 2.0), height=4.4)
    pct = f"{confidence:.0%}"
    for ax, (terrain, controller, settings) in zip(axes, panels, strict=True):
        g = [r for r in rows if (r["terrain"], r["controller"], r["settings"]) ==
             (terrain, controller, settings)]  # fmt: skip
        x = list(range(len(g)))
        means = [_nan(r["mean_fitness"]) for r in g]
        for i, r in enumerate(g):
            file = r["role"] == "file"
            ax.bar(i, 0.0 if math.isnan(means[i]) else means[i], width=0.7, alpha=0.8,
                   color=COLORS[1] if file else COLORS[0], hatch="//" if file else None,
                   label=("design from a file" if file else "a run's best by the recheck mean"))  # fmt: skip
            values = list(r["fitness"] or ())
            spread = [i + 0.3 * (j / max(1, len(values) - 1) - 0.5) if len(values) > 1 else i
                      for j in range(len(values))]  # fmt: skip
            ax.scatter(spread, values, color="black", s=10, zorder=5)
            note = f"n={r['n']}" + (f", {r['failed']} failed" if r["failed"] else "")
            if r["full_share"] is not None:
                note += f"\n{r['full_share']:.0%} full-length"
            top = max([0.0, *(v for v in (means[i], r["ci_high"], *values)
                              if v is not None and not math.isnan(v))])  # fmt: skip
            ax.annotate(note, (i, top), textcoords="offset points", xytext=(0, 4),
                        ha="center", fontsize=7)  # fmt: skip
        _errorbars(ax, x, means, [r["ci_low"] for r in g], [r["ci_high"] for r in g])
        ax.set_xticks(x, [_versus_label(r) for r in g], fontsize=7)
        ax.axhline(0.0, color="#999", linewidth=0.8)
        ax.margins(y=0.18)
        family = CONTROLLER_FAMILY.get(controller, "other")
        which = f" [settings {str(settings)[:6]}]" if (terrain, controller) in several else ""
        ax.set_title(f"{terrain}, {controller} ({family}){which}", fontsize=10)
        _style(ax, "", "fitness over fresh seeds")
        ax.grid(False, axis="x")
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        ax.legend(unique.values(), unique.keys(), fontsize=7, loc="best")
    fig.suptitle(f"Rechecked designs: mean over fresh seeds, {pct} CI (dots: seeds)")
    return _png(fig)
