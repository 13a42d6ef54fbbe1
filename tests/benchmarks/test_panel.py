"""The GPU benchmark's saved panel: loads, still means the same robots, and every design
compiles on its terrain (a panel design that cannot be simulated would waste a GPU call)."""

import json

import pytest

from benchmarks.panel import PANEL_FILE, PanelError, build_panel, load_panel
from robomorph.shared.compiler import CompileOptions, compile_design
from robomorph.shared.design import parse_design


def test_saved_panel_is_its_definition():
    saved = load_panel()
    assert [d.design_id for d in saved] == [d.design_id for d in build_panel()]
    names = [d.name for d in saved]
    assert names[:4] == [f"robogrammar-{t}" for t in ("ridged", "flat", "gap", "frozen")]
    assert len(set(names)) == len(names) == 32


def test_a_changed_design_is_refused(tmp_path):
    doc = json.loads(PANEL_FILE.read_text())
    doc["designs"][1]["text"] = doc["designs"][4]["text"]  # same id kept, other robot
    path = tmp_path / "panel.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(PanelError, match="robogrammar-flat"):
        load_panel(path)


@pytest.mark.parametrize("design", load_panel(), ids=lambda d: d.name)
def test_every_panel_design_compiles(design):
    xml = compile_design(
        parse_design(design.text), design.terrain, CompileOptions(self_collisions=True)
    )
    assert "<mujoco" in xml and 'name="head"' in xml


def test_a_fresh_sample_file_loads_and_shares_no_design_with_the_panel(tmp_path):
    from benchmarks.panel import sampled, write_designs

    fresh = sampled(2027, 6)
    path = tmp_path / "sampled.json"
    write_designs(path, fresh, "test")
    loaded = load_panel(path)
    assert [d.name for d in loaded] == [f"sampled-2027-{i}" for i in range(6)]
    assert {d.design_id for d in loaded}.isdisjoint(d.design_id for d in load_panel())


def test_the_committed_fresh_sample_is_its_definition():
    from pathlib import Path

    from benchmarks.panel import sampled

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "sampled-2027.json"
    assert [d.design_id for d in load_panel(path)] == [d.design_id for d in sampled(2027, 32)]
