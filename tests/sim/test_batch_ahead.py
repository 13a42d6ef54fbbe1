"""Compiling batched SAC programs ahead (`_batched_sac.compile_batch`) and choosing B from
their memory (`peak_bytes`, `choose_batch`): a batch of a topology compiled ahead trains
without compiling anything, bitwise as it would have trained; what was compiled ahead is
counted apart from the training's compile time; B follows the compiled programs' memory.
On the CPU, at the tiny budget of `test_batched_sac`."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from robomorph.shared.sim import runtime
from robomorph.shared.sim.controllers._batched_sac import (
    ProgramCache,
    choose_batch,
    compile_batch,
    train_batch,
)
from robomorph.shared.sim.task import ControllerRun
from tests.sim.test_batched_sac import LONG, SHORT, _task

# the batched programs (the small eager ops between them aside)
PROGRAMS = ("jit(init)", "jit(prefill)", "jit(epoch)", "jit(evaluate)", "jit(rollouts)")


def _compiles() -> int:
    return sum(n for name, (_, n) in runtime.compile_by_program().items() if name in PROGRAMS)


def _loads() -> int:
    table = runtime.cache_loads_by_program()
    return sum(n for name, (_, n) in table.items() if name in PROGRAMS)


@pytest.fixture(scope="module")
def ahead() -> tuple[ProgramCache, dict]:
    """A cache with B = 2 of the tests' topology compiled ahead, and what that counted."""
    programs = ProgramCache()
    before, compiles0 = runtime.ahead_by_program(), _compiles()
    with runtime.compiling_ahead():
        p = compile_batch([_task(LONG, 0), _task(SHORT, 1)], programs=programs)
    after = runtime.ahead_by_program()
    counted = {name: n - before.get(name, (0, 0))[1] for name, (_, n) in after.items()}
    return programs, {"p": p, "ahead": counted, "compiles": _compiles() - compiles0}


@pytest.mark.slow
def test_a_batch_compiled_ahead_trains_without_compiling(ahead):
    programs, info = ahead
    assert info["compiles"] == 0  # what was compiled ahead is not a training's compile
    assert all(info["ahead"].get(name, 0) >= 1 for name in PROGRAMS)
    compiles0, loads0 = _compiles(), _loads()
    # other designs and seeds of the topology: only the numbers differ
    runs = train_batch([_task(SHORT, 5), _task(LONG, 6)], programs=programs)
    assert all(isinstance(r, ControllerRun) for r in runs)
    assert [r.batch_size for r in runs] == [2, 2]  # each records the batch it trained in
    assert (_compiles() - compiles0, _loads() - loads0) == (0, 0)


@pytest.mark.slow
def test_compiling_ahead_beside_a_training_leaves_it_bitwise_as_it_was(ahead):
    """A compile on another thread (another B of the topology, the JAX caches shared)
    while a batch trains: the same results to the bit as the batch trained alone."""
    programs, _ = ahead
    tasks = lambda: [_task(LONG, 2), _task(SHORT, 3)]  # noqa: E731
    quiet = train_batch(tasks(), programs=programs)
    errors: list[BaseException] = []

    def compile_ahead() -> None:
        try:
            with runtime.compiling_ahead():
                compile_batch([_task(LONG, 0), _task(SHORT, 1), _task(LONG, 4)], programs=programs)
        except BaseException as exc:  # noqa: BLE001  reported below
            errors.append(exc)

    thread = threading.Thread(target=compile_ahead)
    thread.start()
    busy = train_batch(tasks(), programs=programs)
    thread.join()
    assert not errors
    for a, b in zip(quiet, busy, strict=True):
        assert a.training_curve == b.training_curve
        np.testing.assert_array_equal(a.returns, b.returns)
    # ... and the batch of three compiled ahead is kept for its training
    p = ahead[1]["p"]
    assert 3 in p.init.compiled and 3 in p.peaks


@pytest.mark.slow
def test_b_is_chosen_from_the_compiled_programs_memory(ahead):
    """The peak of B = 2 bounds B = 3's as `choose_batch` assumes (at most in
    proportion), and the chosen B's real programs fit the budget it was chosen for."""
    programs, info = ahead
    p = info["p"]
    if 3 not in p.peaks:  # compiled by the test before, or here
        compile_batch([_task(LONG, 0), _task(SHORT, 1), _task(LONG, 4)], programs=programs)
    two, three = p.peaks[2], p.peaks[3]
    assert two < three <= 1.5 * two  # grows with B, at most in proportion
    free = int(1.5 * two / 0.75) + 1  # room for B = 3 by B = 2's bound, after the margin
    assert choose_batch({2: two}, free, most=16, margin=0.25) == 3
    assert three <= free * 0.75  # ... where its real programs fit
    assert choose_batch({2: two}, free, most=2, margin=0.25) == 2  # never above the cap
    assert choose_batch({2: two, 3: three}, free, most=16, margin=0.25) >= 3
    assert choose_batch({2: two}, two // 2, most=16) == 1  # nothing fits: one design alone
    with pytest.raises(ValueError):
        choose_batch({}, free, most=4)


def test_free_device_memory_on_the_cpu_is_the_hosts_available_share():
    whole, half = runtime.free_device_bytes(), runtime.free_device_bytes(share=2)
    assert whole > 0 and abs(half - whole // 2) < 0.1 * whole  # the host's memory moves


def test_a_compile_ahead_drops_a_set_but_leaves_the_release_to_the_next_training(monkeypatch):
    """A set dropped from a full cache by a compile ahead (another thread: a training may
    run) clears no JAX cache; the next `get` that may release does, before it builds."""
    from robomorph.shared.sim.controllers import _batched_sac
    from tests.sim.test_batched_sac import CONFIG

    built, released = [], []
    monkeypatch.setattr(_batched_sac, "BatchedSAC", lambda env, *_: built.append(env) or object())
    monkeypatch.setattr(_batched_sac.runtime, "release_programs", lambda: released.append(built[:]))

    class Env:
        def __init__(self, signature: str) -> None:
            self.signature = signature

        def program_signature(self) -> str:
            return self.signature

    a, b, c = Env("a"), Env("b"), Env("c")
    cache = ProgramCache(capacity=1)
    cache.get(a, a, CONFIG)
    cache.get(b, b, CONFIG, release=False)  # ahead: a dropped, nothing released
    assert released == [] and (a, a, CONFIG) not in cache
    cache.get(b, b, CONFIG)  # the training of b: the release that was due, nothing built
    assert released == [[a, b]] and built == [a, b]
    cache.get(c, c, CONFIG)
    assert released == [[a, b], [a, b]]  # cleared before c was built


@pytest.mark.slow
def test_a_fit_measures_an_unseen_topology_at_b_2_and_an_ahead_compile_keeps_within_it():
    """`fit_xml_batch` on a cache that holds nothing of the topology compiles it at B = 2
    to measure it; `compile_xml_batch` given a budget compiles the largest group only up
    to the B that fits it, and nothing of a design alone."""
    from robomorph.shared.compiler import compile_for_evaluation
    from robomorph.shared.design import parse_design
    from robomorph.shared.sim.evaluate import BatchJob, compile_xml_batch, fit_xml_batch
    from tests.sim.test_batched_sac import CONFIG

    def job(text: str, seed: int) -> BatchJob:
        xmls = compile_for_evaluation(parse_design(text), "flat", CONFIG.compile_options())
        return BatchJob(*xmls, seed)

    programs = ProgramCache()
    roomy = fit_xml_batch(job(LONG, 0), CONFIG, programs=programs, free_bytes=10**12, most=6)
    (p,) = programs._sets.values()
    assert roomy == 6 and list(p.peaks) == [2]
    two = p.peaks[2]
    assert fit_xml_batch(job(SHORT, 1), CONFIG, programs=programs, free_bytes=two, most=6) == 1
    jobs = [job(LONG, 0), job(SHORT, 1), job(LONG, 2)]
    budget = int(two / 0.75) + 1  # B = 2 fits, B = 3 (bounded at 1.5 × B = 2's) does not
    assert compile_xml_batch(jobs, CONFIG, programs=programs, free_bytes=budget) == 2
    assert list(p.peaks) == [2]  # nothing more was compiled
    assert compile_xml_batch(jobs[:1], CONFIG, programs=programs) == 0
