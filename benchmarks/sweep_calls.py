"""The slot sweep call by call: the per-call table of docs/benchmarks.md, "The slot sweep,
pass by pass", built from the pass files `benchmarks/sweep.py` reads and each call's files.

A pass `<date>-slot-sweep-<preset>-s<S>-<card>.json` records its device calls in order
(`calls`, the jobs each added in `results`). Call N's console output and `nvidia-smi`
samples (5 s apart, `time, GPU %, memory MiB` a line) are
`<date>-slot-sweep-<preset>-s<S>-call<N>-<card>.log` and `…-call<N>-util-<card>.csv`,
dated by the call. Per call the table gives its date (its log's), designs, wall time,
GPU-seconds per design, the range of its jobs' XLA compile times (those under
`sweep.CACHED_S` loaded their programs from the cache) and how many of its samples the
card was ≥ 90 % and < 10 % busy.

The samples cover the whole device command (start-up, and in a few calls other work before
or after), so only those within the call count: the `wall_s` seconds up to the last
sample at which the card still held memory, since the call's process frees the card when
it exits right after its last job. Either end of that window is known to a sample.

    python benchmarks/sweep_calls.py                            # the table, on stdout
    python benchmarks/sweep_calls.py --write docs/benchmarks.md  # between its markers

tests/benchmarks/test_sweep_calls.py checks that the table in docs/benchmarks.md is this
script's output.
"""

from __future__ import annotations

import re
import sys
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.gpu_design import calls_results  # noqa: E402
from benchmarks.sweep import CACHED_S, PASS_NAME, default_passes  # noqa: E402
from benchmarks.tables import (  # noqa: E402
    BUSY,
    IDLE,
    Block,
    TableError,
    busy_counts,
    cli,
    read_json,
    table,
)

RESULTS = ROOT / "benchmarks" / "results"
COMMAND = "python benchmarks/sweep_calls.py --write docs/benchmarks.md"
BEGIN, END = "<!-- slot-sweep-calls:begin -->", "<!-- slot-sweep-calls:end -->"
SAMPLE = re.compile(r"(\d{4}/\d\d/\d\d \d\d:\d\d:\d\d\.\d+), (\d+) %, (\d+) MiB")
FILE = re.compile(r"(\d{4}-\d\d-\d\d)-(.+)-([a-z0-9]+)\.json")  # date, what, card
BATCH = re.compile(r"^batch: (\d+) jobs \(.*\) through \d+ slot\(s\) in ([\d.]+)s", re.M)


def samples(path: Path) -> list[tuple[datetime, int, int]]:
    """A call's `nvidia-smi` samples: (time, GPU %, memory MiB). Lines that are no sample
    (the header; a line torn where two samplers wrote one file) are left out."""
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise TableError(f"{path}: not nvidia-smi samples ({e.strerror or e})") from e
    out = []
    for line in lines:
        if m := SAMPLE.fullmatch(line.strip()):
            when = datetime.strptime(m[1], "%Y/%m/%d %H:%M:%S.%f")
            out.append((when, int(m[2]), int(m[3])))
    if not out:
        raise TableError(f"{path}: not nvidia-smi samples (no line of time, GPU %, memory)")
    return out


def busy_in_call(rows: list[tuple[datetime, int, int]], wall_s: float) -> dict:
    """The samples within a call of `wall_s` seconds that ended at the last sample with
    card memory in use: how many, how many ≥ `BUSY` % and < `IDLE` % busy."""
    held = [t for t, _, memory in rows if memory > 0]
    if not held:
        raise TableError("no sample with card memory in use: the call's end is unknown")
    end = max(held)
    return busy_counts([gpu for t, gpu, _ in rows if 0 <= (end - t).total_seconds() < wall_s])


def _names(designs: list[str]) -> str:
    """The designs of a call, in panel order: RoboGrammar's four as one phrase, runs of
    three or more sampled designs as `sampled-a…b`."""
    robo = [d.removeprefix("robogrammar-") for d in designs if d.startswith("robogrammar-")]
    parts = (["the 4 RoboGrammar designs"] if len(robo) == 4 else
             [f"robogrammar-{robo[0]}", *(f"-{r}" for r in robo[1:])] if robo else [])  # fmt: skip
    numbers = [int(d.removeprefix("sampled-")) for d in designs if d.startswith("sampled-")]
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    sampled = []
    for run in runs:
        sampled += [f"{run[0]}…{run[-1]}"] if len(run) >= 3 else [str(n) for n in run]
    if sampled:
        parts.append("sampled-" + ", ".join(sampled))
    others = [d for d in designs if not d.startswith(("robogrammar-", "sampled-"))]
    return ", ".join(parts + others)


def _span(values: list[float]) -> str:
    lo, hi = round(min(values)), round(max(values))
    return f"{lo} s" if lo == hi else f"{lo}–{hi} s"


def _compile(jobs: list[dict]) -> str:
    """The range of a call's compile times; those from the cache apart, with their count."""
    times = [float(r["compile_s"]) for r in jobs if r.get("compile_s") is not None]
    cold = [t for t in times if t >= CACHED_S]
    cached = [t for t in times if t < CACHED_S]
    text = _span(cold) if cold else ""
    if cached:
        text += ("; " if text else "") + f"{len(cached)} from the cache, {_span(cached)}"
    return text or "—"


def _one(folder: Path, pattern: str) -> Path | None:
    found = sorted(folder.glob(pattern))
    if len(found) > 1:
        raise TableError(f"{folder}: more than one {pattern}: {[p.name for p in found]}")
    return found[0] if found else None


class Pass(NamedTuple):
    path: Path
    slots: int
    card: str  # the file name's: h100, h200
    rows: list[list[str]]  # one a call
    unsampled: list[str]  # the calls without samples


def read_pass(path: Path) -> Pass:
    """One pass file's calls, each with its log's date and its samples' busy counts."""
    data = read_json(path, "a slot-sweep pass file")
    name = FILE.fullmatch(path.name)
    if not name or not PASS_NAME.fullmatch(path.name):
        raise TableError(f"{path}: not named <date>-slot-sweep-<preset>-s<S>-<card>.json")
    what, card = name[2], name[3]
    try:
        order = {d: i for i, d in enumerate(data["designs"])}
        calls = calls_results(data)
        slots = int(calls[0][0]["slots"])
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise TableError(f"{path}: not a slot-sweep pass file ({type(e).__name__}: {e})") from e
    label = f"{slots} slot{'s' if slots > 1 else ''}, {card.upper()}"
    rows, unsampled = [], []
    for n, (call, jobs) in enumerate(calls, 1):
        wall = float(call["wall_s"])
        log = _one(path.parent, f"*-{what}-call{n}-{card}.log")
        util = _one(path.parent, f"*-{what}-call{n}-util-{card}.csv")
        if log is not None:
            date = log.name[:10]
            m = BATCH.search(log.read_text())
            if not m or (int(m[1]), float(m[2])) != (int(call["jobs"]), wall):
                raise TableError(f"{log}: its batch line is not call {n} of {path.name} "
                                 f"({call['jobs']} jobs in {wall}s)")  # fmt: skip
        else:  # a pass file is dated by its last call
            date = name[1] if n == len(calls) else "—"
        if util is None:
            counts = "—"
            unsampled.append(f"{label}, call {n}")
        else:
            try:
                c = busy_in_call(samples(util), wall)
            except TableError as e:
                raise TableError(f"{util}: {e}") from e
            counts = f"{c['busy']} / {c['idle']} of {c['samples']}"
        designs = sorted({r["design"] for r in jobs}, key=lambda d: order.get(d, len(order)))
        rows.append([label, str(n), date, _names(designs), f"{wall:,.1f} s",
                     f"{float(call['gpu_s_per_design']):.1f}", _compile(jobs), counts])  # fmt: skip
    return Pass(path, slots, card, rows, unsampled)


def calls_table(files: list[Path] | None = None) -> str:
    """Every pass's calls, by slot count (most first), the H100's before other cards'."""
    files = default_passes(RESULTS) if files is None else files
    if not files:
        raise TableError(f"{RESULTS}: no slot-sweep pass files")
    passes = sorted(map(read_pass, files), key=lambda p: (-p.slots, p.card != "h100", p.card))
    links = ", ".join(f"[`{p.path.name}`](../benchmarks/results/{p.path.name})" for p in passes)
    head = (
        f"Generated by `{COMMAND}` from {links} and each call's "
        "`…-call<N>-<card>.log` and `…-call<N>-util-<card>.csv` beside them. GPU busy: "
        "the call's `nvidia-smi` samples within its wall time, counted back from the last "
        "sample with card memory in use (the samples cover the whole device command).\n\n"
    )
    header = ["pass", "call", "date", "designs", "wall", "GPU-s/design", "compile per job",
              f"GPU ≥ {BUSY} % / < {IDLE} % busy (5 s samples)"]  # fmt: skip
    unsampled = [u for p in passes for u in p.unsampled]
    note = (f"\n—: no `nvidia-smi` samples were kept for {'; '.join(unsampled)}.\n"
            if unsampled else "")  # fmt: skip
    return head + table(header, [r for p in passes for r in p.rows]) + note


if __name__ == "__main__":
    cli(__doc__, lambda: [Block(calls_table(), BEGIN, END)])
