"""Would stopping hopeless designs early have changed what a generation selects?

Reads `benchmarks/gpu_design.py` batch outputs (every job keeps its training curve: brax's
evaluation return at `num_evals` points) and asks, for each curve point before the end:

- how well the return there ranks the designs as their final fitness does (Spearman's ρ);
- a rule that keeps training only the best `--keep` fraction by that point's return, and
  stops the rest: which of the final top `--top` designs it would have stopped (any is a
  change in what the evolution selects), and the share of training steps it saves.

    python benchmarks/early_stop.py benchmarks/results/2026-12-12-batch32-h100.json --keep 0.5 --top 3

Designs appearing twice (same text, e.g. a repeat in the panel) count once, with their
first job. Multi-fidelity is adopted only where no curve point's rule changes the top.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x)).astype(float)


def spearman(a, b) -> float:
    a, b = _ranks(np.asarray(a, float)), _ranks(np.asarray(b, float))
    return float(np.corrcoef(a, b)[0, 1])


def jobs_from(paths: list[Path]) -> list[dict]:
    """ok jobs with a full training curve, one per design (by text when known)."""
    return unique_jobs([r for path in paths for r in json.loads(path.read_text())["results"]])


def unique_jobs(results: list[dict]) -> list[dict]:
    """`jobs_from` over job results already read (in their order)."""
    from benchmarks.panel import load_panel

    texts = {d.name: d.text for d in load_panel()}
    seen, out = set(), []
    for r in results:
        key = texts.get(r["design"], r["design"])
        if r.get("status") != "ok" or not r.get("training_curve") or key in seen:
            continue
        seen.add(key)
        out.append(r)
    lengths = {len(r["training_curve"]) for r in out}
    if len(lengths) > 1:
        raise SystemExit(f"jobs have training curves of different lengths {sorted(lengths)}")
    return out


def analyse(jobs: list[dict], keep: float, top: int) -> dict:
    final = np.array([r["fitness"] for r in jobs])
    best = set(np.argsort(-final)[:top])
    points = []
    total = jobs[0]["training_curve"][-1][0]
    for i in range(len(jobs[0]["training_curve"]) - 1):
        step = jobs[0]["training_curve"][i][0]
        ret = np.array([r["training_curve"][i][1] for r in jobs])
        kept = set(np.argsort(-ret)[: max(1, int(round(keep * len(jobs))))])
        lost = sorted(jobs[j]["design"] for j in best - kept)
        points.append({
            "env_steps": step, "spearman": round(spearman(ret, final), 3),
            "top_stopped": lost,
            "steps_saved": round((1 - keep) * (1 - step / total), 3),
        })  # fmt: skip
    return {"designs": len(jobs), "keep": keep, "top": top,
            "top_designs": [jobs[j]["design"] for j in sorted(best, key=lambda j: -final[j])],
            "points": points}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--keep", type=float, default=0.5, help="fraction trained to the end")
    ap.add_argument("--top", type=int, default=3, help="final top designs that must survive")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if not 0 < args.keep <= 1:
        raise SystemExit("--keep must be in (0, 1]")
    jobs = jobs_from(args.files)
    if len(jobs) < 3:
        raise SystemExit(f"need at least 3 designs with training curves, got {len(jobs)}")
    report = analyse(jobs, args.keep, args.top)
    print(f"{report['designs']} designs; final top {args.top}: {', '.join(report['top_designs'])}")
    print(f"| stop at env step | Spearman ρ (return there vs final fitness) | top-{args.top} stopped "
          f"by keeping the best {args.keep:.0%} | training steps saved |")  # fmt: skip
    print("|---|---|---|---|")
    for p in report["points"]:
        print(f"| {p['env_steps']:,} | {p['spearman']:.2f} | {', '.join(p['top_stopped']) or 'none'} "
              f"| {p['steps_saved']:.0%} |")  # fmt: skip
    if args.out:
        args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
