"""The terrain registry: names, errors, seeded layouts, contact conventions."""

from __future__ import annotations

import dataclasses
import math

import pytest

from robomorph.shared.compiler import PAPER_TERRAINS, TERRAINS, UnknownTerrainError, get_terrain
from robomorph.shared.compiler.terrains import BeamsTerrain, RidgedTerrain, terrain_names
from robomorph.shared.errors import CompileError, NotFoundError


def test_registry_names():
    assert terrain_names() == ("flat", "frozen", "ridged", "beams", "gap", "stepped", "wall")
    assert set(PAPER_TERRAINS) <= set(TERRAINS)
    for name, t in TERRAINS.items():
        assert t.name == name and get_terrain(name) is t
        assert dataclasses.is_dataclass(t)
        with pytest.raises(dataclasses.FrozenInstanceError):
            t.friction = 2.0  # type: ignore[misc]


def test_unknown_terrain_error():
    with pytest.raises(UnknownTerrainError) as info:
        get_terrain("lava")
    err = info.value
    assert isinstance(err, NotFoundError) and isinstance(err, CompileError)
    assert err.code == "unknown_terrain"
    assert "'lava'" in err.message
    for name in TERRAINS:
        assert name in err.message


def test_friction_values():
    assert TERRAINS["flat"].friction == pytest.approx(1.0)
    assert TERRAINS["frozen"].friction == pytest.approx(0.05)


def test_geoms_follow_conventions(terrain):
    geoms = TERRAINS[terrain].geoms(0)
    assert geoms and len(geoms) <= 30  # MJX evaluates every robot x terrain pair
    names = [g.name for g in geoms]
    assert len(set(names)) == len(names)
    for g in geoms:
        assert g.name.startswith("terrain_")
        assert g.type in ("plane", "box", "capsule")  # all collide with sphere/capsule in MJX
        el = g.element()
        assert el.get("contype") == "0" and el.get("conaffinity") == "1"
        assert el.get("priority") == "1"
        assert float(el.get("friction").split()[0]) == pytest.approx(TERRAINS[terrain].friction)
    many = any(g.type != "plane" for g in geoms)
    assert (TERRAINS[terrain].pairs_per_robot_geom is not None) == many


def test_layout_is_seeded(terrain):
    t = TERRAINS[terrain]
    assert t.geoms(0) == t.geoms(0)
    assert t.geoms(7) == t.geoms(7)
    if terrain not in ("flat", "frozen"):
        assert t.geoms(0) != t.geoms(1)


def test_start_region_is_flat_ground(terrain):
    """Nothing but flat ground at z=0 where the robot starts (x <= 0, up to 1 m high)."""
    for g in TERRAINS[terrain].geoms(0):
        if g.type == "plane":
            if g.quat is None:  # a floor
                assert g.pos[2] in (0.0, -1.0)
            continue
        if g.type == "capsule":
            x0, _, z0, x1, _, z1 = g.fromto
            assert min(x0, x1) - g.size[0] > 0.0
        else:
            lo_x = g.pos[0] - g.size[0]
            top = g.pos[2] + g.size[2]
            if lo_x < 0.0:  # a platform under the start: its top is the ground
                assert top == pytest.approx(0.0)
            else:
                assert lo_x > 0.0


def test_ridged_matches_robogrammar_layout():
    geoms = [g for g in TERRAINS["ridged"].geoms(0) if g.type == "capsule"]
    assert len(geoms) == 10
    # RoboGrammar's seed-0 ridge centres (ROBOGRAMMAR.md §3.2) and tops 0.02 (i + 1).
    centres = [0.676, 1.540, 2.598, 3.724, 4.687, 5.402, 6.595, 7.485, 8.490, 9.541]
    for i, (g, c) in enumerate(zip(geoms, centres, strict=True)):
        x0, y0, z0, x1, y1, z1 = g.fromto
        assert x0 == x1 == pytest.approx(c, abs=1e-3)
        assert z0 == z1 and y0 < 0 < y1  # horizontal, along y
        assert z0 + g.size[0] == pytest.approx(0.02 * (i + 1))


def test_beams_are_overhead_and_lowering():
    t = TERRAINS["beams"]
    beams = [g for g in t.geoms(0) if g.type == "capsule"]
    assert len(beams) == t.count
    clear = [g.fromto[2] - g.size[0] for g in beams]
    assert clear == sorted(clear, reverse=True)
    assert clear[0] == pytest.approx(0.40) and min(clear) >= t.min_clearance - 1e-9
    assert all(c > 0.2 for c in clear)  # a 0.1 m-wheel robot lying flat fits under


def test_gap_and_stepped_boxes_have_similar_bounding_radii():
    """MJX's max_geom_pairs ranks pairs by bounding-sphere distance; long boxes are
    tiled so that ranking follows the distance along the path."""
    for name in ("gap", "stepped"):
        boxes = [g for g in TERRAINS[name].geoms(0) if g.type == "box"]
        radii = [math.sqrt(sum(s * s for s in g.size)) for g in boxes]
        assert max(radii) - min(radii) < 0.15, name
        assert max(g.size[0] for g in boxes) <= 0.5 + 1e-9


def test_gap_has_gaps_and_catch_floor():
    geoms = TERRAINS["gap"].geoms(0)
    boxes = sorted((g for g in geoms if g.type == "box"), key=lambda g: g.pos[0])
    holes = [
        b.pos[0] - b.size[0] - (a.pos[0] + a.size[0])
        for a, b in zip(boxes, boxes[1:], strict=False)
    ]
    wide = [h for h in holes if h > 1e-6]
    assert len(wide) == TERRAINS["gap"].count
    assert wide[0] == pytest.approx(0.1) and wide[-1] == pytest.approx(0.5)
    assert any(g.name == "terrain_catch" and g.pos[2] == -1.0 for g in geoms)


def test_custom_variant():
    t = dataclasses.replace(RidgedTerrain(), count=3, friction=0.7)
    geoms = t.geoms(0)
    assert len([g for g in geoms if g.type == "capsule"]) == 3
    assert get_terrain(t) is t
    with pytest.raises(CompileError) as info:
        dataclasses.replace(BeamsTerrain(), radius=-1.0).geoms(0)
    assert info.value.code == "invalid_terrain"
    with pytest.raises(CompileError) as info:
        dataclasses.replace(RidgedTerrain(), friction=0.0).geoms(0)
    assert info.value.code == "invalid_terrain"
