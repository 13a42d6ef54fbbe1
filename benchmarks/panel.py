"""The GPU benchmark's design panel: RoboGrammar's four published designs plus a fixed set
of designs sampled from the grammar, saved in `benchmarks/panel.json` so the panel never
changes silently.

    python benchmarks/panel.py --check          # the saved file still means the same robots
    python benchmarks/panel.py --write          # (re)write it: only on purpose, say why
    python benchmarks/panel.py --sample 2027 --count 32 --out benchmarks/sampled-2027.json

`--sample` writes freshly sampled designs (a seed other than the panel's) in the panel's
format, for `benchmarks/gpu_design.py --designs-file`: designs no search or setting was
chosen on.

Each entry keeps the design text, its design id and the terrain it is scored on. Loading
re-derives every design and refuses a file whose designs no longer have their saved ids
(a grammar or language change would otherwise change the benchmark under our feet).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PANEL_FILE = Path(__file__).with_name("panel.json")
SAMPLE_SEED = 2026  # the seed the sampled part of the panel was drawn with
SAMPLE_COUNT = 28  # 4 + 28 = one 32-design generation for the throughput runs

# RoboGrammar's published rule sequences (ROBOGRAMMAR.md §6), scored on their own terrain.
ROBOGRAMMAR = {
    "ridged": "0, 7, 1, 13, 1, 2, 16, 12, 13, 6, 4, 19, 4, 17, 5, 3, 2, 16, 4, 5, 18, 9, 8, 9, 9, 8",
    "flat": "0, 12, 7, 1, 12, 3, 10, 1, 3, 1, 12, 12, 1, 3, 10, 2, 16, 8, 1, 3, 12, 4, 1, 3, 2, 12, 18, 9, 18, 8, 5, 5, 1, 12, 6, 3",
    "gap": "0, 1, 1, 7, 1, 6, 10, 3, 2, 4, 10, 10, 3, 16, 4, 16, 18, 2, 5, 16, 8, 4, 8, 8, 18, 4, 5, 15, 9, 8, 8",
    "frozen": "0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8",
}


@dataclass(frozen=True)
class PanelDesign:
    name: str
    source: str
    terrain: str
    design_id: str
    text: str


class PanelError(ValueError):
    pass


def _design_id(text: str) -> str:
    from robomorph.shared.design import derive, design_id, parse_design

    return design_id(derive(parse_design(text)).graph)


def sampled(
    seed: int, count: int, terrain: str = "flat", prefix: str | None = None
) -> list[PanelDesign]:
    """`sample_designs(seed, count)` as entries named <prefix><i> (default sampled-<seed>-)."""
    from robomorph.shared.design import canonical_text, sample_designs

    prefix = f"sampled-{seed}-" if prefix is None else prefix
    out = []
    for i, design in enumerate(sample_designs(seed, count)):
        text = canonical_text(design)
        out.append(PanelDesign(f"{prefix}{i}", f"sample_designs(seed={seed})[{i}]",
                               terrain, _design_id(text), text))  # fmt: skip
    return out


def write_designs(path: Path, designs: list[PanelDesign], about: str) -> None:
    doc = {"about": about, "designs": [d.__dict__ for d in designs]}
    path.write_text(json.dumps(doc, indent=2) + "\n")


def build_panel() -> list[PanelDesign]:
    """The panel from its definition (used by --write and --check)."""
    from robomorph.shared.design import canonical_text, from_rule_indices, parse_rule_indices

    out = []
    for name, seq in ROBOGRAMMAR.items():
        text = canonical_text(from_rule_indices(parse_rule_indices(seq)))
        out.append(PanelDesign(f"robogrammar-{name}", f"RoboGrammar's published {name} design",
                               name, _design_id(text), text))  # fmt: skip
    return out + sampled(SAMPLE_SEED, SAMPLE_COUNT, prefix="sampled-")


def load_panel(path: Path = PANEL_FILE) -> list[PanelDesign]:
    """The saved panel; `PanelError` if any design no longer derives to its saved id."""
    entries = json.loads(path.read_text())["designs"]
    panel = [PanelDesign(**e) for e in entries]
    for d in panel:
        got = _design_id(d.text)
        if got != d.design_id:
            raise PanelError(f"{path}: {d.name} now derives to {got}, saved as {d.design_id}")
    return panel


def write_panel(path: Path = PANEL_FILE) -> list[PanelDesign]:
    panel = build_panel()
    about = (
        "GPU benchmark panel (benchmarks/panel.py): RoboGrammar's 4 published designs "
        f"and {SAMPLE_COUNT} designs from sample_designs(seed={SAMPLE_SEED})."
    )
    write_designs(path, panel, about)
    return panel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help="rewrite the saved panel")
    ap.add_argument("--check", action="store_true", help="saved panel == its definition")
    ap.add_argument("--sample", type=int, default=None, metavar="SEED",
                    help="write sample_designs(SEED, --count) to --out instead")  # fmt: skip
    ap.add_argument("--count", type=int, default=32)
    ap.add_argument("--terrain", default="flat", help="the sampled designs' terrain")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.sample is not None:
        if args.sample == SAMPLE_SEED or args.out is None or args.count < 1:
            sys.exit(
                f"--sample needs a seed other than the panel's {SAMPLE_SEED}, --out, --count >= 1"
            )
        designs = sampled(args.sample, args.count, args.terrain)
        about = (f"sample_designs(seed={args.sample}, count={args.count}) on {args.terrain} "
                 f"(python benchmarks/panel.py --sample {args.sample} --count {args.count}).")  # fmt: skip
        write_designs(args.out, designs, about)
        for d in designs:
            print(f"{d.name:20} {d.terrain:7} {d.design_id}")
        return
    if args.write:
        for d in write_panel():
            print(f"{d.name:20} {d.terrain:7} {d.design_id}")
        return
    saved = load_panel()
    if args.check and [d.design_id for d in saved] != [d.design_id for d in build_panel()]:
        sys.exit("benchmarks/panel.json differs from build_panel(); rewrite it on purpose")
    for d in saved:
        print(f"{d.name:20} {d.terrain:7} {d.design_id}")


if __name__ == "__main__":
    main()
