"""The slot sweep's report: one GPU worker with 1, 2, 4 and 8 slots over the panel.

Each pass of the sweep is one `gpu_design.py --panel --slots S` file in
`benchmarks/results/`, named `<date>-slot-sweep-<preset>-s<S>-<card>.json` (one card, one
preset, one slot count; the date is its last call's), grown call by call with `--resume`.
This script reads every pass and writes what the GPU-cost issue asks for:

    python benchmarks/sweep.py                       # the table, on stdout
    python benchmarks/sweep.py --write docs/benchmarks.md --json benchmarks/results/2026-12-23-slot-sweep-summary-h100-h200.json

`--write` puts the table in FILE between the lines `<!-- slot-sweep:begin -->` and
`<!-- slot-sweep:end -->` (appended at the end the first time, replaced after), so
running it again after each day's calls keeps one current table; `--json` writes the
same figures beside it. Per pass: designs finished of those planned, calls, card time
(the calls' wall time × GPUs, each call's idle start included), designs per hour,
GPU-seconds per design, the range of per-job XLA compile times and how many jobs loaded
their programs from the persistent cache (compile under `CACHED_S`). Per RoboGrammar
design: its fitness in the pass, how many rollouts ran to the end, and whether it lies
inside the range of its trainings done one per process (`--reference`,
`benchmarks/results/2026-12-13-reference-sac-paper-h100.json`), which is the target's second
condition.

Where FILE also holds the lines `<!-- cost-headline:begin -->` and `<!-- cost-headline:end -->`
(never appended), `--write` puts between them the headline table of docs/benchmarks.md: each
pass's GPU-seconds per design against the paper's and plain Brax's (`PAPER_GPU_S`,
`BRAX_GPU_S`), with a link to its file.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.gpu_design import calls_total  # noqa: E402

RESULTS_DIR = ROOT / "benchmarks" / "results"
PASS_NAME = re.compile(r"\d{4}-\d\d-\d\d-slot-sweep-[a-z]+-s\d+-[a-z0-9]+\.json")
REFERENCE_FILE = RESULTS_DIR / "2026-12-13-reference-sac-paper-h100.json"
BEGIN, END = "<!-- slot-sweep:begin -->", "<!-- slot-sweep:end -->"
HEADLINE_BEGIN, HEADLINE_END = "<!-- cost-headline:begin -->", "<!-- cost-headline:end -->"
PAPER_GPU_S = 450.0  # the paper's ≈ 450 A100-seconds per design at its budget
BRAX_GPU_S = 183.0  # plain Brax SAC, one design at a time on one H100 (GPU_BASELINE.md)
CACHED_S = 20.0  # a compile this short loaded its programs from the persistent cache


class SweepError(ValueError):
    """A pass file or the reference file is not what this report reads."""


def _load(path: Path, what: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise SweepError(f"{what} {path}: cannot be read ({e.strerror or e})") from e
    except json.JSONDecodeError as e:
        raise SweepError(f"{what} {path}: not JSON ({e})") from e
    if not isinstance(data, dict):
        raise SweepError(f"{what} {path}: not a JSON object")
    return data


def load_reference(path: Path) -> dict:
    """`{"card": ..., "trainings": {design: [fitness, ...]}}` from the reference file."""
    data = _load(path, "reference file")
    trainings = data.get("trainings")
    if not isinstance(trainings, dict) or not all(
        isinstance(v, list) and v and all(isinstance(x, (int, float)) for x in v)
        for v in trainings.values()
    ):
        raise SweepError(
            f"reference file {path}: 'trainings' must map design names to lists of fitness values"
        )
    return {"card": data.get("card"), "trainings": trainings}


def summarize(path: Path, reference: dict | None = None) -> dict:
    """One pass file's figures (see the module docstring)."""
    data = _load(path, "pass file")
    if data.get("mode") != "batch":
        raise SweepError(
            f"pass file {path}: not a gpu_design.py --panel batch (mode {data.get('mode')!r})"
        )
    try:
        calls = list(data.get("calls") or [])
        slots = sorted({int(c["slots"]) for c in calls})
        results = list(data["results"])
        planned = (
            len(data["designs"]) * len(data["presets"]) * len(data["variants"]) * len(data["seeds"])
        )
        total = calls_total(calls)
    except (KeyError, TypeError, ValueError) as e:
        raise SweepError(
            f"pass file {path}: missing or malformed field ({type(e).__name__}: {e})"
        ) from e
    if len(slots) > 1:
        raise SweepError(
            f"pass file {path}: calls with different slot counts {slots}; one pass per file"
        )
    ok = [r for r in results if r.get("status") == "ok"]
    compiles = [r["compile_s"] for r in ok if r.get("compile_s") is not None]
    card = str(data.get("device", "")).removeprefix("gpu:")
    refs = []
    for r in ok:
        if not str(r.get("design", "")).startswith("robogrammar-"):
            continue
        entry = {"design": r["design"], "seed": r.get("seed"), "fitness": r["fitness"],
                 "lengths": r.get("lengths")}  # fmt: skip
        others = (reference or {}).get("trainings", {}).get(r["design"])
        if others:
            entry["reference_range"] = [min(others), max(others)]
            entry["inside"] = min(others) <= r["fitness"] <= max(others)
            entry["same_card"] = reference.get("card") in (None, card)
        refs.append(entry)
    return {
        "file": _shown(path),
        "card": card,
        "presets": data["presets"],
        "slots": slots[0] if slots else None,
        "planned": planned,
        "finished": len(ok),
        "complete": len(ok) >= planned,
        **{
            k: total[k]
            for k in (
                "calls",
                "cut_calls",
                "wall_s",
                "card_s",
                "designs_per_hour",
                "gpu_s_per_design",
            )
        },
        "compile_s": [round(min(compiles), 1), round(max(compiles), 1)] if compiles else None,
        "cached_jobs": sum(1 for c in compiles if c < CACHED_S),
        "reference_designs": refs,
    }


def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def _num(x, nd=1) -> str:
    return "—" if x is None else f"{x:,.{nd}f}"


def markdown(passes: list[dict], reference_file: str | None) -> str:
    passes = _ordered(passes)
    out = [
        "One GPU worker, S slots, over the 32-design panel (`benchmarks/sweep.py` wrote this "
        "table from the `*-slot-sweep-*` pass files in `benchmarks/results/`; each pass is spread over device calls of one wave or "
        "more, each call's idle start counted).",
        "",
        "| card | preset | slots | designs finished | calls | card time | designs/h | GPU-s/design "
        "| compile per job | jobs from the cache |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in passes:
        done = f"{p['finished']} of {p['planned']}" + (
            "" if p["complete"] else " (pass not finished)"
        )
        calls = f"{p['calls']}" + (f" ({p['cut_calls']} cut)" if p["cut_calls"] else "")
        compile_s = (
            "—" if not p["compile_s"] else f"{p['compile_s'][0]:.0f}–{p['compile_s'][1]:.0f} s"
        )
        out.append(
            f"| {p['card']} | {','.join(p['presets'])} | {p['slots']} | {done} | {calls} "
            f"| {_num(p['wall_s'])} s | {_num(p['designs_per_hour'])} | **{_num(p['gpu_s_per_design'])}** "
            f"| {compile_s} | {p['cached_jobs']} |"
        )
    out += ["", "RoboGrammar's designs in each pass (fitness in m/s; to the end: how many of the 128 "
            "rollouts ran the whole episode)"
            + (f", against the range of their trainings one per process (`{reference_file}`; "
               "a range from another card is marked):" if reference_file else ":"), "",
            "| card | slots | design | seed | fitness | to the end | reference range | inside |",
            "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for p in passes:
        for r in p["reference_designs"]:
            n = r.get("lengths") or {}
            rng = r.get("reference_range")
            out.append(
                f"| {p['card']} | {p['slots']} | {r['design'].removeprefix('robogrammar-')} | {r['seed']} "
                f"| {r['fitness']:.4f} | {n.get('full_length', '—')} "
                f"| {'—' if not rng else f'{rng[0]:.4f} to {rng[1]:.4f}'} "
                f"| {_inside(r)} |"
            )
    return "\n".join(out) + "\n"


def headline(passes: list[dict]) -> str:
    """The cost table at the top of docs/benchmarks.md: GPU-s per design by card and slot
    count, against the paper's and plain Brax's, each row linking its pass file."""
    passes = _ordered(passes)
    out = [
        f"| card | preset | slots | designs | GPU-s/design | vs the paper's ≈ {PAPER_GPU_S:.0f} "
        f"| vs plain Brax's {BRAX_GPU_S:.0f} | last call | data |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for p in passes:
        g, name = p["gpu_s_per_design"], Path(p["file"]).name
        out.append(
            f"| {p['card']} | {','.join(p['presets'])} | {p['slots']} "
            f"| {p['finished']} of {p['planned']} | **{_num(g)}** | {_less(PAPER_GPU_S, g)} "
            f"| {_less(BRAX_GPU_S, g)} | {name[:10]} | [{name}](../{p['file']}) |"
        )
    return "\n".join(out) + "\n"


def _ordered(passes: list[dict]) -> list[dict]:
    """Both tables' row order: by card, preset, slot count."""
    return sorted(passes, key=lambda p: (p["card"], ",".join(p["presets"]), p["slots"] or 0))


def _less(base: float, gpu_s: float | None) -> str:
    return "—" if not gpu_s else f"{base / gpu_s:.1f}× less"


def _inside(r: dict) -> str:
    if "inside" not in r:
        return "—"
    word = "yes" if r["inside"] else "**no**"
    return word if r.get("same_card", True) else f"{word} (range from another card)"


def write_block(path: Path, table: str) -> None:
    """Put `table` between the slot-sweep markers in `path` (`write_marked`)."""
    write_marked(path, table, BEGIN, END, SweepError)


def write_marked(
    path: Path, table: str, begin: str, end: str, error: type[ValueError] = ValueError
) -> None:
    """Put `table` between the lines `begin` and `end` in `path`: replaced where they
    are, else appended; a file with only one of them raises `error` and is left as it is.
    Every generated table in docs/ is written by this."""
    text = path.read_text() if path.exists() else ""
    block = f"{begin}\n{table}{end}\n"
    if begin in text and end in text:
        head, _, rest = text.partition(begin)
        _, _, tail = rest.partition(end)
        text = head + block + tail.removeprefix("\n")
    elif begin in text or end in text:
        raise error(f"{path}: holds only one of the markers {begin} / {end}")
    else:
        text = (
            text
            + ("" if not text or text.endswith("\n\n") else "\n" if text.endswith("\n") else "\n\n")
            + block
        )
    part = path.with_name(path.name + ".part")
    part.write_text(text)
    part.replace(path)


def default_passes(folder: Path = RESULTS_DIR) -> list[Path]:
    """The pass files in `folder`, by name (`PASS_NAME`); per-call logs beside them are not passes."""
    return sorted(p for p in folder.glob("*.json") if PASS_NAME.fullmatch(p.name))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "passes",
        nargs="*",
        type=Path,
        help=f"pass files (default the <date>-slot-sweep-<preset>-s<S>-<card>.json files in {_shown(RESULTS_DIR)})",
    )
    ap.add_argument("--reference", type=Path, default=REFERENCE_FILE, metavar="JSON",
                    help="the reference designs' trainings, one per process; 'none' to skip")  # fmt: skip
    ap.add_argument("--write", type=Path, metavar="MD", help="put the table in this markdown file")
    ap.add_argument("--json", type=Path, metavar="JSON", help="write the figures to this file")
    args = ap.parse_args(argv)
    files = args.passes or default_passes()
    try:
        if not files:
            raise SweepError(f"no pass files (looked in {_shown(RESULTS_DIR)})")
        use_ref = str(args.reference) != "none"
        reference = load_reference(args.reference) if use_ref else None
        passes = [summarize(f, reference) for f in files]
        table = markdown(passes, _shown(args.reference) if use_ref else None)
        if args.write:
            write_block(args.write, table)
            text = args.write.read_text()
            if HEADLINE_BEGIN in text or HEADLINE_END in text:
                write_marked(args.write, headline(passes), HEADLINE_BEGIN, HEADLINE_END, SweepError)
    except SweepError as e:
        print(f"sweep: {e}", file=sys.stderr)
        return 2
    if args.json:
        args.json.write_text(json.dumps({"reference": _shown(args.reference) if use_ref else None,
                                         "cached_below_s": CACHED_S, "passes": passes}, indent=2) + "\n")  # fmt: skip
    print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
