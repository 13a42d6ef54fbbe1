"""benchmarks/topology.py: designs that differ only in numbers share a topology."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_length_change_keeps_the_topology_a_new_leg_does_not():
    from benchmarks.topology import topology
    from robomorph.shared.design import parse_design
    from tests.sim.designs import ONE_LEG_PAIR

    base = ONE_LEG_PAIR
    shorter = base.replace("make_long_limb_link", "make_normal_limb_link")
    wheeled = base.replace("5. end_limb limb1", "5. end_limb_with_wheel limb1 => wheel1")
    t = [topology(parse_design(x)) for x in (base, shorter, wheeled)]
    assert t[0] == t[1] and t[0] != t[2]


def test_children_of_panel_designs_are_counted(tmp_path):
    out = tmp_path / "topo.json"
    cmd = [sys.executable, "benchmarks/topology.py", "--parents", "sampled-5,sampled-12",
           "--children", "12", "--generation", "6", "--out", str(out)]  # fmt: skip
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(out.read_text())
    assert [g["designs"] for g in report["generations"]] == [6, 6]
    assert all(1 <= g["topologies"] <= 6 for g in report["generations"])
    assert 0 <= report["same_as_a_parent"] <= 12


def test_an_unknown_parent_names_the_valid_ones():
    r = subprocess.run([sys.executable, "benchmarks/topology.py", "--parents", "sampled-99"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode != 0 and "sampled-5" in r.stderr
