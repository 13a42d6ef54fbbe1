"""Every controller returns a finite fitness on the reference design with the smoke
preset, through the public entry point, with the full provenance stored."""

from __future__ import annotations

import math

import pytest

from shared.sim import evaluate_xml, preset

CONTROLLERS = ["sac", "ppo", "mppi", "zero"]


@pytest.fixture(scope="module")
def results(reference_xmls):
    """One smoke evaluation per controller, shared by the tests below."""
    train_xml, eval_xml = reference_xmls
    out = {}
    for name in CONTROLLERS:
        events: list[dict] = []
        config = preset("smoke", controller=name)
        result = evaluate_xml(train_xml, eval_xml, config, seed=0, progress_fn=events.append)
        out[name] = (config, result, events)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_returns_a_finite_fitness(results, name):
    config, r, events = results[name]
    assert r.status == "ok", r.failure
    assert r.fitness is not None and math.isfinite(r.fitness)
    n = config.mppi.episodes if name == "mppi" else config.eval_rollouts
    assert len(r.rollouts.lengths) == len(r.rollouts.averages) == n
    assert all(1 <= t <= config.episode_length for t in r.rollouts.lengths)
    assert r.rollouts.min <= r.fitness <= r.rollouts.max
    # eq. 2: the fitness is the mean of the per-rollout averages
    assert r.fitness == pytest.approx(sum(r.rollouts.averages) / n)
    assert events and events[-1]["env_steps"] <= events[-1]["total_env_steps"]
    assert {"phase", "env_steps", "total_env_steps", "reward", "elapsed_s", "eta_s"} <= set(
        events[0]
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sac", "ppo"])
def test_learners_record_curve_timings_and_provenance(results, name):
    config, r, events = results[name]
    assert r.training_curve and r.training_curve[-1][0] >= config.num_timesteps
    assert all(math.isfinite(reward) for _, reward in r.training_curve)
    assert any(e["phase"] == "train" for e in events)
    t = r.timings
    assert t.xla_compile_s > 0 and t.train_s > 0 and t.eval_s > 0
    assert t.total_s >= t.train_s + t.eval_s
    assert r.device.startswith("cpu")
    assert r.seeds["train"] == 0 and "eval" in r.seeds
    assert r.versions.brax == "0.14.2" and r.versions.jax
    assert r.versions.flax and r.versions.optax  # brax's networks and optimiser
    assert "xla_cpu_use_fusion_emitters" in r.versions.xla_flags  # what XLA compiled with
    # the CPU that compiled it (XLA targets its instruction set)
    assert r.host and r.host.endswith("CPUs)") and "unknown" not in r.host
    assert r.config == config.model_dump(mode="json")


@pytest.mark.slow
def test_results_are_reproducible_on_cpu(results, reference_xmls):
    """CPU runs are bitwise reproducible (MJX_BRAX.md §5): the same seed, the same fitness."""
    _, first, _ = results["mppi"]
    again = evaluate_xml(*reference_xmls, preset("smoke", controller="mppi"), seed=0)
    assert again.fitness == first.fitness
