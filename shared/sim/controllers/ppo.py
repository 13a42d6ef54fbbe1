"""Brax PPO: an alternative learner with the same env, networks' width and fitness.

Not the paper's learner. Policy and value networks use `hidden_layers` (ReLU) like SAC;
the PPO-specific settings (`PPOConfig`) are mujoco_playground's locomotion defaults.
"""

from __future__ import annotations

import functools
import time

from robomorph.shared.sim import _mjx  # noqa: F401  before brax: keeps mjx's warp notice quiet

# isort: split
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo_train
from flax import linen

from robomorph.shared.sim.controllers._brax import (
    CurveRecorder,
    evaluate_policy,
    make_envs,
    wrap_for_training,
)
from robomorph.shared.sim.task import ControllerRun, Task


def run(task: Task) -> ControllerRun:
    c, p = task.config, task.config.ppo
    env, eval_env = make_envs(task)
    recorder = CurveRecorder(task)
    network_factory = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=tuple(c.hidden_layers),
        value_hidden_layer_sizes=tuple(c.hidden_layers),
        activation=linen.relu,
    )
    t0 = time.monotonic()
    with recorder.recording():
        make_policy, params, _ = ppo_train.train(
            environment=env,
            num_timesteps=c.num_timesteps,
            episode_length=c.episode_length,
            num_envs=c.num_envs,
            learning_rate=c.learning_rate,
            entropy_cost=p.entropy_cost,
            discounting=c.discounting,
            unroll_length=p.unroll_length,
            batch_size=c.batch_size,
            num_minibatches=p.num_minibatches,
            num_updates_per_batch=p.num_updates_per_batch,
            normalize_observations=c.normalize_observations,
            clipping_epsilon=p.clipping_epsilon,
            gae_lambda=p.gae_lambda,
            max_grad_norm=p.max_grad_norm,
            network_factory=network_factory,
            seed=task.seed,
            num_evals=c.num_evals,
            eval_env=eval_env,
            num_eval_envs=c.train_eval_envs,
            deterministic_eval=True,
            progress_fn=recorder,
            wrap_env_fn=wrap_for_training,
        )
    train_s = time.monotonic() - t0
    return evaluate_policy(task, eval_env, make_policy, params, recorder=recorder, train_s=train_s)
