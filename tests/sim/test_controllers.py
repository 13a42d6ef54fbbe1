"""Every controller returns a finite fitness on the reference design with the smoke
preset, through the public entry point, with the full provenance stored; and SAC's
`keep_policy` ("best", the default, or "last") through the real brax SAC (the recorder's
rule on its own: test_keep_policy.py)."""

from __future__ import annotations

import math

import pytest

from robomorph.shared.cli.evaluate import fitness_line
from robomorph.shared.sim import evaluate_xml, preset

CONTROLLERS = ["sac", "ppo", "mppi", "zero"]
# SAC's training: 5 curve points after the untrained one (smoke has 1), so that
# `keep_policy` has a choice; the keep_policy test below scores this training again
CURVE = dict(num_evals=6, num_timesteps=4096)


@pytest.fixture(scope="module")
def results(reference_xmls):
    """One smoke evaluation per controller, shared by the tests below."""
    train_xml, eval_xml = reference_xmls
    out = {}
    for name in CONTROLLERS:
        events: list[dict] = []
        config = preset("smoke", controller=name, **(CURVE if name == "sac" else {}))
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


@pytest.mark.slow
def test_sac_scores_the_policy_of_the_best_curve_point(results, reference_xmls):
    """Two smoke trainings of one seed (bitwise equal on the CPU; the "best" one is the
    SAC evaluation above): "best" scores the policy of the highest curve point, "last"
    the final one, and where they are different points the fitness differs."""
    config, best, _ = results["sac"]
    assert config.keep_policy == "best"
    last_config = preset("smoke", controller="sac", keep_policy="last", **CURVE)
    last = evaluate_xml(*reference_xmls, last_config, seed=0)
    assert best.ok and last.ok
    assert best.training_curve == last.training_curve
    curve = best.training_curve
    assert len(curve) == CURVE["num_evals"]
    top = max(reward for _, reward in curve[1:])
    assert best.policy_step == max(step for step, reward in curve[1:] if reward == top)
    assert last.policy_step == curve[-1][0]
    assert best.policy_step != last.policy_step  # this seed's curve peaks before its end
    assert best.fitness != last.fitness
    assert best.config["keep_policy"] == "best"
    # `robomorph evaluate` says which policy it scored
    assert f"the policy of step {best.policy_step:,}" in fitness_line(best)
