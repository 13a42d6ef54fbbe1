"""The generate task's body: a slot's payload to a JSON proposal, checked to compile and
load in MuJoCo, the same for the same payload wherever it runs."""

from robomorph.shared.coordination import evolution_state
from robomorph.shared.coordination.generation import (
    compile_check,
    design_picture,
    generate_proposal,
)
from robomorph.shared.coordination.rendering import RenderThread
from tests.coordination.bench import config


def _payload(cfg, slot=0):
    state = evolution_state.initial_state(cfg)
    return {
        "design_row": 1, "attempt": 1, "run_id": "r", "generation": 1, "slot": slot,
        "config": cfg.model_dump(mode="json"), "fewshots": evolution_state.fewshots(state, cfg),
        "remeasure": None,
    }  # fmt: skip


def test_the_same_payload_gives_the_same_proposal():
    payload = _payload(config(seed=3))
    first = generate_proposal(payload)
    assert first.text and first.error_code is None
    assert generate_proposal(payload) == first
    assert generate_proposal(_payload(config(seed=3), slot=1)).text != first.text


def test_a_slot_that_remeasures_proposes_its_elite_without_the_generator():
    cfg = config()
    payload = _payload(cfg)
    shot = payload["fewshots"][0]
    payload["remeasure"] = {
        "design_text": shot["design_text"], "reasoning": "", "design_id": "d0", "fitness": 0.5,
        "generation": 1, "slot": 3,
    }  # fmt: skip

    class NoGenerator:
        def generate(self, *_a, **_k):  # pragma: no cover - must not be called
            raise AssertionError("the generator was asked")

    out = generate_proposal(payload, generator=NoGenerator())
    assert out.text == shot["design_text"] and out.error_code is None


def test_a_design_that_does_not_parse_fails_the_compile_check():
    (code, message), topology = compile_check("not a design", config())
    assert code and message and topology is None


def test_a_sampled_design_passes_the_compile_check_with_a_topology_key():
    cfg = config()
    text = _payload(cfg)["fewshots"][0]["design_text"]
    problem, topology = compile_check(text, cfg)
    assert problem is None
    assert topology is None or (isinstance(topology, str) and topology)  # None without MuJoCo


def test_a_picture_is_a_png_or_none_where_there_is_no_gl():
    cfg = config()
    text = _payload(cfg)["fewshots"][0]["design_text"]
    with RenderThread() as render:
        picture = design_picture(text, cfg, render)
        assert design_picture("not a design", cfg, render) is None
    assert picture is None or isinstance(picture, str)
