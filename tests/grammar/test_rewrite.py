"""RoboGrammar's rewriting semantics, checked against the FrozenLake trace and the
rest-pose geometry vectors of ROBOGRAMMAR.md §2.1 and §6."""

import numpy as np
import pytest

from robomorph.shared.errors import GrammarError
from robomorph.shared.grammar import (
    applicable_matches,
    apply_rule,
    build_links,
    initial_graph,
    is_complete,
    load_grammar,
)
from robomorph.shared.grammar.model import loads_grammar
from robomorph.shared.grammar.robot import link_frames
from tests.conftest import ROBOGRAMMAR_DESIGNS

# (rule index, matched target node indices) for every step of the FrozenLake sequence
FROZEN_TRACE = [
    (0, (0,)), (1, (2, 1)), (1, (1, 3)), (1, (2, 4)), (6, (3, 5)), (7, (0, 1)), (10, (0, 1)),
    (11, (1, 2)), (13, (1, 0)), (2, (0,)), (4, (6, 5)), (3, (0,)), (4, (4, 6)), (16, (3, 4)),
    (8, (5,)), (14, (7, 8)), (4, (4, 5)), (8, (5,)), (3, (0,)), (15, (4, 6)), (15, (9, 5)),
    (5, (4, 9)), (3, (0,)), (9, (6,)), (8, (6,)),
]  # fmt: skip


def replay(grammar, seq):
    graph = initial_graph(grammar)
    trace = []
    for i in seq:
        rule = grammar.rules[i]
        matches = applicable_matches(rule, graph)
        trace.append((i, matches[0].node_map))
        graph = apply_rule(grammar, rule, graph, matches[0])
    return graph, trace


def test_grammar_has_the_21_rules_in_robogrammar_order(grammar):
    assert len(grammar.rules) == 21
    assert grammar.rules[0].name == "make_robot"
    assert grammar.rules[19].name == "make_backwards_lift_limb_joint"
    assert grammar.rules[20].name == "end_limb_with_wheel"
    legs = grammar.rule("make_body_with_legs")
    mounts = [e for e in legs.rhs_edges if e.attrs.type == "fixed"]
    assert [e.attrs.mirror for e in mounts] == [False, True]
    assert mounts[0].attrs.axis_angle == (0.0, 1.0, 0.0, 90.0)


def test_frozen_lake_trace_matches_hand_trace(grammar):
    graph, trace = replay(grammar, ROBOGRAMMAR_DESIGNS["frozen"])
    assert trace == FROZEN_TRACE
    assert is_complete(graph)
    links = build_links(graph)
    assert len(links) == 14
    assert sum(link.actuated for link in links) == 10


def test_frozen_lake_rest_pose_geometry(grammar):
    graph, _ = replay(grammar, ROBOGRAMMAR_DESIGNS["frozen"])
    links = build_links(graph)
    frames = link_frames(links)
    base_com = np.array([0.075, 0.0, 0.0])  # the vectors put the base COM at the origin
    expected = {  # link: (start, end, world joint axis)
        2: ((0, 0, 0), (0, 0, 0.1), None),
        3: ((0, 0, 0), (0, 0, -0.1), None),
        5: ((0, 0, 0.1), (0, 0, 0.2), (0, 1, 0)),
        8: ((0, 0, 0.2), (0.1, 0, 0.2), (1, 0, 0)),
        10: ((0.1, 0, 0.2), (0.1, 0, 0.35), (0, 0, 1)),
        11: ((0.1, 0, -0.2), (0.1, 0, -0.35), (0, 0, -1)),
        12: ((0.1, 0, 0.35), (0, 0, 0.35), (-1, 0, 0)),
    }
    for i, (start, end, axis) in expected.items():
        pos, rot = frames[i]
        np.testing.assert_allclose(pos - base_com, start, atol=1e-9)
        np.testing.assert_allclose(pos + rot @ [links[i].length, 0, 0] - base_com, end, atol=1e-9)
        if axis is not None:
            np.testing.assert_allclose(rot @ np.array(links[i].joint_axis), axis, atol=1e-9)


@pytest.mark.parametrize("name", sorted(ROBOGRAMMAR_DESIGNS))
def test_published_designs_replay_to_complete_graphs(grammar, name):
    graph, _ = replay(grammar, ROBOGRAMMAR_DESIGNS[name])
    assert is_complete(graph)


def test_mirrored_limbs_are_mirror_images(grammar):
    graph, _ = replay(grammar, ROBOGRAMMAR_DESIGNS["ridged"])
    links = build_links(graph)
    frames = link_frames(links)
    by_node: dict[str, list[int]] = {}
    for link in links:
        by_node.setdefault(link.node, []).append(link.index)
    pairs = [v for v in by_node.values() if len(v) == 2]
    assert pairs, "a legged design has mirrored pairs"
    for a, b in pairs:
        (pa, ra), (pb, rb) = frames[a], frames[b]
        ea = pa + ra @ [links[a].length, 0, 0]
        eb = pb + rb @ [links[b].length, 0, 0]
        np.testing.assert_allclose(ea * [1, 1, -1], eb, atol=1e-9)  # z is lateral


def test_dangling_condition_blocks_deleting_a_connected_head(grammar):
    graph, _ = replay(grammar, [0])
    # end_tail's parent->tail edge exists; append_limb_link has no limb to act on
    assert applicable_matches(grammar.rule("append_limb_link"), graph) == []
    assert applicable_matches(grammar.rule("end_head"), graph)


def test_unknown_rule_lists_valid_names(grammar):
    with pytest.raises(GrammarError) as info:
        grammar.rule("make_tentacle")
    assert info.value.code == "unknown_rule"
    assert "append_body" in info.value.message


def test_bad_grammar_file_is_a_typed_error():
    with pytest.raises(GrammarError):
        loads_grammar("{not json")
    with pytest.raises(GrammarError):
        loads_grammar('{"format": "other"}')
    with pytest.raises(GrammarError) as info:
        load_grammar("no-such-grammar")
    assert info.value.code == "unknown_grammar"
