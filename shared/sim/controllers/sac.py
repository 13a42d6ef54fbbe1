"""Brax SAC, the paper's learner (§Experimental Setup).

Paper settings: actor and critic are MLPs of 2 × 256 ReLU units (`hidden_layers`), Adam,
batch 256, 10^6 environment steps, one set of hyper-parameters for every design. The rest
(256 parallel envs, 16 gradient updates per env step, reward scaling 30, lr 6e-4, discount 0.997, replay 10^6,
8192 prefill, observation normalisation) is ours and lives in `SimConfig`/`SACConfig`.
The training curve comes from brax's evaluator (`num_evals` points, deterministic
policy); the fitness from `robomorph.shared.sim.fitness` on the evaluation model.
"""

from __future__ import annotations

import functools
import time

from robomorph.shared.sim import _mjx  # noqa: F401  before brax: keeps mjx's warp notice quiet

# isort: split
from brax.training.agents.sac import networks as sac_networks
from brax.training.agents.sac import train as sac_train

from robomorph.shared.sim.controllers._brax import (
    CurveRecorder,
    evaluate_policy,
    make_envs,
    wrap_for_training,
)
from robomorph.shared.sim.task import ControllerRun, Task


def run(task: Task) -> ControllerRun:
    c, s = task.config, task.config.sac
    env, eval_env = make_envs(task)
    recorder = CurveRecorder(task)
    network_factory = functools.partial(
        sac_networks.make_sac_networks, hidden_layer_sizes=tuple(c.hidden_layers)
    )
    t0 = time.monotonic()
    with recorder.recording():
        make_policy, params, _ = sac_train.train(
            environment=env,
            num_timesteps=c.num_timesteps,
            episode_length=c.episode_length,
            num_envs=c.num_envs,
            num_eval_envs=c.train_eval_envs,
            learning_rate=c.learning_rate,
            discounting=c.discounting,
            seed=task.seed,
            batch_size=c.batch_size,
            num_evals=c.num_evals,
            normalize_observations=c.normalize_observations,
            reward_scaling=s.reward_scaling,
            tau=s.tau,
            min_replay_size=min(s.min_replay_size, c.num_timesteps - c.num_envs),
            max_replay_size=s.max_replay_size,
            grad_updates_per_step=c.grad_updates_per_step,
            deterministic_eval=True,
            network_factory=network_factory,
            progress_fn=recorder,
            wrap_env_fn=wrap_for_training,
            eval_env=eval_env,
        )
    train_s = time.monotonic() - t0
    return evaluate_policy(task, eval_env, make_policy, params, recorder=recorder, train_s=train_s)
