"""Simulation settings: one frozen `SimConfig` per evaluation, and named presets.

The paper (§Experimental Setup) fixes: Brax SAC, actor and critic 2×256 ReLU MLPs, Adam,
batch 256, 10^6 environment steps per design, the same hyper-parameters for every design,
fitness = mean over N = 128 rollouts (eq. 2). Everything else here is our choice; the field
comments say where a value comes from. A preset is only a named set of values; every value
is stored with each result (`EvaluationResult.config`).

This module lives outside `robomorph.shared.sim` so that the coordinator can check a run's settings
(`robomorph.shared.runconfig`) without importing that package, whose `__init__` sets XLA_FLAGS: it
imports no JAX, no MuJoCo and nothing from `robomorph.shared.sim`. `robomorph.shared.sim.config` re-exports it.
"""

from __future__ import annotations

import pkgutil
from pathlib import Path
from typing import Any, Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from robomorph.shared.compiler.mjcf import ACTUATIONS, CompileOptions
from robomorph.shared.errors import CompileError, NotFoundError, RoboMorphError

# The controller registry's directory (`robomorph.shared.sim.controllers`): every public module in it
# is a controller, and its file name is the controller's name. Read as files, so that
# listing the names imports neither that package (its `__init__` imports `robomorph.shared.sim`, and
# its modules import JAX) nor any controller.
CONTROLLERS_DIR = Path(__file__).parent / "sim" / "controllers"


def controller_names() -> tuple[str, ...]:
    """Every public module of `shared/sim/controllers/` (a leading underscore marks a helper)."""
    modules = pkgutil.iter_modules([str(CONTROLLERS_DIR)])
    return tuple(sorted(m.name for m in modules if not m.name.startswith("_")))


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class SACConfig(_Frozen):
    """Brax SAC settings the paper leaves open."""

    tau: float = Field(0.005, gt=0, le=1)  # target-network averaging (SAC paper)
    # 30, with learning_rate 6e-4 and discounting 0.997 (the settings of a later Brax-SAC
    # project by the paper's first author): on RoboGrammar's four designs under position
    # servos, 8 paper-budget trainings (2 seeds each) on one H200 averaged 0.286 m/s per
    # episode against 0.183 with 10 / 3e-4 / 0.99 (flat 1.01 and 0.73 against 0.41 and
    # 0.46); docs/results.md, "Joint actuation". 10 was chosen under torque motors, where
    # per-step rewards were head speeds of ~0.01-0.1 m/s.
    reward_scaling: float = 30.0
    min_replay_size: int = Field(8192, ge=0)  # random-policy prefill (Playground's value)
    max_replay_size: int = Field(1_000_000, gt=0)  # = the paper's step budget


class PPOConfig(_Frozen):
    """Brax PPO settings (mujoco_playground's locomotion defaults; not in the paper)."""

    entropy_cost: float = 1e-2
    unroll_length: int = Field(20, gt=0)
    num_minibatches: int = Field(32, gt=0)
    num_updates_per_batch: int = Field(4, gt=0)
    gae_lambda: float = Field(0.95, gt=0, le=1)
    clipping_epsilon: float = Field(0.3, gt=0)
    max_grad_norm: float | None = 1.0


class MPPIConfig(_Frozen):
    """RoboGrammar's MPPI (ROBOGRAMMAR.md §4), replanning faster than it.

    RoboGrammar holds each input for 16 physics steps of 1/240 s (15 Hz) over a horizon of
    16 inputs (1.07 s). Here one input is held for `hold_steps` control steps of
    n_frames × timestep = 0.02 s: 2 gives 25 Hz, and a horizon of 24 the same 0.96 s
    ahead as RoboGrammar's scale (3 and 16, which `fast` and `smoke` keep). With 256
    samples a replan, RoboGrammar's designs under servos (3 seeds each, per episode) went
    flat 1.074 -> 1.299, gap 0.426 -> 0.516 (one of three episodes fell into a gap; three
    of six over seeds 0-5, where 16.7 Hz kept gap's three whole),
    ridged 0.445 -> 0.578, frozen 0.196 -> 0.293 against 128 samples at 16.7 Hz, for
    about 1.3x the planning time (docs/results.md, "Joint actuation").
    """

    kappa: float = Field(1.0, gt=0)  # weights exp(kappa (R - max R))
    discount: float = Field(0.99, gt=0, le=1)  # per plan step
    horizon: int = Field(24, gt=1)  # plan steps
    hold_steps: int = Field(2, gt=0)  # control steps per plan step
    first_samples: int = Field(512, gt=0)  # samples for the first plan
    # samples for every replan. RoboGrammar uses 64; under servos with avoid_falls,
    # RoboGrammar's designs (3 seeds each, per episode) went flat 1.040 -> 1.074, gap
    # 0.370 -> 0.426, frozen 0.138 -> 0.196, ridged 0.459 -> 0.445 with 128, every episode
    # whole, for twice the planning time; 256 gave flat 1.231, gap 0.411, ridged 0.451,
    # frozen 0.243 at four times at 16.7 Hz (docs/results.md, "Joint actuation"); 256 is
    # the default with 25 Hz plans (above). Fast keeps 128, smoke 32.
    samples: int = Field(256, gt=0)
    history_noise: float = Field(0.05, ge=0)  # even samples: periodic history + noise
    warm_start_noise: float = Field(0.25, ge=0)  # odd samples: current plan + noise
    episodes: int = Field(1, gt=0)  # closed-loop episodes in the fitness (RoboGrammar: 1)
    # plans whose rollout ends the episode (a flip, the head under the health threshold)
    # get no weight unless every sample does (_mppi_planner.without_falls); RoboGrammar's
    # MPC has no such rule (its episodes do not end). On RoboGrammar's frozen design under
    # servos it doubled the fitness (0.138 against 0.064 m/s per episode, 3 seeds) and every
    # episode ran to the end (none did without); flat, gap, ridged within their spread
    # (docs/results.md, "Joint actuation").
    avoid_falls: bool = True
    backend: Literal["auto", "native", "mjx"] = "auto"  # auto: native MuJoCo on a CPU
    threads: int | None = Field(None, gt=0)  # native rollout threads (None: all cores)

    @model_validator(mode="after")
    def _first_covers_replans(self) -> MPPIConfig:
        if self.first_samples < self.samples:
            raise ValueError("mppi.first_samples must be >= mppi.samples")
        return self


class ServoConfig(_Frozen):
    """The PD servo of `actuation="position"` (`robomorph.shared.compiler.mjcf`, "Actuators"): the
    action u in (-1, 1) is a target angle u × `range` from the rest pose, tracked with
    torque kp (target - q) - kv qdot, capped at the joint's torque. Defaults: the
    compiler's (`CompileOptions.servo_*`), where the field comments say why."""

    kp: float = Field(CompileOptions.servo_kp, gt=0)  # N m / rad
    kv: float = Field(CompileOptions.servo_kv, ge=0)  # N m s / rad
    range: float = Field(CompileOptions.servo_range, gt=0)  # rad


Actuation = Literal[ACTUATIONS]  # SimConfig.actuation: the compiler's actuations
MAX_SCAN_POINTS, SCAN_REACH = 64, 5.0  # SimConfig.terrain_scan: rays, m from the head
MAX_CLOCKS, MAX_CLOCK_HZ = 8, 12.5  # SimConfig.clock_hz; 12.5 Hz: 4 samples a period at 50 Hz
HealthRule = Literal["lift", "height"]  # SimConfig.health_rule; robomorph.shared.sim.model
KeepPolicy = Literal["last", "best"]  # SimConfig.keep_policy
TrainTermination = Literal["health", "none"]  # SimConfig.train_termination
FitnessPer = Literal["rollout", "episode", "survival"]  # SimConfig.fitness_per; --fitness
FITNESS_PER: tuple[str, ...] = get_args(FitnessPer)


class SimConfig(_Frozen):
    """Everything that decides a fitness value. Defaults are the `paper` preset."""

    preset: str | None = None  # the preset these values started from (provenance only)
    controller: str = (
        "sac"  # a name in robomorph.shared.sim.controllers (sac, ppo, mppi, zero, ...)
    )

    # how the joints are driven (the compiled XML's actuators): "position", RoboGrammar's
    # servos (`servo`), or "torque", the paper's text (a motor, the action a share of the
    # joint's torque). Under torque no learner or planner here made RoboGrammar's legged
    # designs walk (1-3 cm/s); with servos they do (docs/results.md, "Joint actuation").
    actuation: Actuation = CompileOptions.actuation
    servo: ServoConfig = ServoConfig()

    # environment (robomorph.shared.sim.env)
    episode_length: int = Field(1000, gt=0)  # control steps; see docs below
    n_frames: int = Field(4, gt=0)  # physics steps per control step (4 × 0.005 s = 0.02 s)
    reset_noise_scale: float = Field(0.05, ge=0)  # uniform noise on hinge angles, velocities
    # unhealthy (the rollout ends) below this share of the head's rest height: "height",
    # of its height above the floor; "lift", of its rest height above lying on its body,
    # so that the body lying on the floor ends it (robomorph.shared.sim.model.min_head_height). A
    # flip ends a rollout either way. "height" stays the default: for RoboGrammar's legged
    # designs it is 0.012-0.039 m, under the body's 0.045 m radius, so on a plane only
    # flips and falls into gaps end a rollout; "lift" (with 0.1: 0.053 m on the flat
    # design, which sags to 0.064 m standing under servos) also ends MPPI's 0.98 m/s
    # gait there, whose head dips to 0.051 m (docs/results.md, "Joint actuation").
    # Both are heights above the ground under the head (robomorph.shared.sim.model.Ground:
    # gap's last platform lies 0.085 m under the start, and from z = 0 a robot standing
    # there read as fallen).
    min_head_height_ratio: float = Field(0.25, ge=0)
    health_rule: HealthRule = "height"
    # training only: added to each step's reward while the robot stays healthy (brax's
    # Ant has 1.0 against speeds of ~1 m/s). 0: the reward is eq. 1's head speed alone.
    alive_bonus: float = Field(0.0, ge=0)
    # training only: "health", an unhealthy step (a flip, the head under the threshold)
    # ends the training rollout, as it ends an evaluation rollout; "none", training
    # rollouts run to episode_length whatever happens, so a flip leaves the robot on its
    # back for the rest of the episode instead of ending the returns the learner weighs.
    # Against frozen's flips under SAC at `paper` neither this nor fall_penalty helped:
    # "none", a penalty of 10, or both, 2 seeds each on one H100, all within 0.01 m/s of
    # zero (the learner lies still; the default 0.016), so both stay off by default
    # (docs/results.md, "Joint actuation", 2026-12-23).
    train_termination: TrainTermination = "health"
    # training only: taken off the reward (m/s, before sac.reward_scaling) of each
    # unhealthy step; 0 leaves eq. 1's reward.
    fall_penalty: float = Field(0.0, ge=0)
    # learners (sac, ppo) only: observation extras (robomorph.shared.sim.env, "Observation"),
    # in the training env and the fitness's alike. terrain_scan: x offsets (m) from the head
    # at which the terrain's height under the robot is sensed (one ray each), e.g.
    # [-0.5, -0.4, ..., 0.6]; clock_hz: frequencies (Hz) whose sin and cos of the time
    # since reset are observed. Both empty by default, the programs then unchanged: at
    # `paper` the scan gave gap 0.179 and ridged 0.179 m/s, a 1 and 2 Hz clock frozen
    # 0.013, against 0.188, 0.136, 0.015 without (8 seeds each, one H100, 2026-12-24;
    # docs/results.md, "Joint actuation").
    terrain_scan: tuple[float, ...] = ()
    clock_hz: tuple[float, ...] = ()
    # the MJX model as an argument of the compiled training and fitness programs rather
    # than constants in them: designs of one topology share programs through JAX's
    # persistent cache (robomorph.shared.sim.env, "Where the model lives"). On an H100 the first
    # design of a topology compiles and trains as with the model baked in, later ones
    # compile 2.4x shorter (docs/benchmarks.md, "`model_in_state` on the GPU", H100,
    # 2026-12-13); False restores the old programs.
    model_in_state: bool = True

    # learning (sac, ppo): the paper's budget and networks
    num_timesteps: int = Field(1_000_000, gt=0)
    num_envs: int = Field(256, gt=0)  # SAC: 256 envs x 3907 steps (docs/benchmarks.md)
    batch_size: int = Field(256, gt=0)
    learning_rate: float = Field(6e-4, gt=0)  # Adam, actor and critic (sac.reward_scaling)
    discounting: float = Field(0.997, gt=0, le=1)  # 0.99 before servos (sac.reward_scaling)
    # SAC: 3907 steps x 16 -> 62.5k updates. 32 gave gap 0.195 against 0.173 and ridged
    # 0.197 against 0.200 m/s (4 paper trainings each, best policy scored) for twice the
    # updates; batch_size 512 scored lower (docs/results.md, "Joint actuation")
    grad_updates_per_step: int = Field(16, gt=0)
    hidden_layers: tuple[int, ...] = (256, 256)  # actor and critic, ReLU (paper)
    normalize_observations: bool = True
    num_evals: int = Field(5, gt=0)  # points on the training curve (brax's evaluator)
    # the trained policy the fitness scores (sac, ppo): "last", the one training ends
    # with; "best", that of the training-curve point after the first with the highest
    # eval return (train_eval_envs deterministic episodes), scored by the fitness's own
    # fresh rollouts (another seed). SAC's curves swing between gaits and none: of 8
    # paper-budget trainings of RoboGrammar's flat design, 3 fell from 0.54-0.75 m/s at
    # a curve point to 0.0 or below at the end (mean 0.335 m/s); with "best", 8 fresh
    # seeds gave 0.504-0.857 (mean 0.650; ridged 0.200 against 0.076, 4 seeds). At the
    # fast budget on a CPU (flat, seeds 0-2, the same trainings scored both ways) best
    # 0.310 against last 0.151 (docs/results.md, "Joint actuation"). "last" is brax's
    # rule and that of every result before.
    keep_policy: KeepPolicy = "best"
    train_eval_envs: int = Field(16, gt=0)  # episodes per training-curve point

    # fitness (eq. 2)
    eval_rollouts: int = Field(128, gt=0)  # N
    # T_i in eq. 2. "rollout" (the paper): each rollout's return over its own length, so a
    # rollout that ends early (a fall) scores the speed it had until then, and a design that
    # dives forward can outscore one that walks the whole episode. "episode": over
    # `episode_length` for every rollout, so a fall stops the robot's progress but not the
    # clock: the fitness is the distance covered per second of the whole episode.
    # "survival": the per-episode score times the share of the episode the rollout lasted
    # (return × T_i / episode_length²), so a lunge that falls after 30 of 1,000 steps
    # keeps 3 % of its distance and a slow walk that stays up all of it keeps all of its.
    fitness_per: FitnessPer = "rollout"
    max_nonfinite_fraction: float = Field(0.0, ge=0, le=1)  # diverged rollouts tolerated
    time_limit_s: float = Field(3600.0, gt=0)  # whole evaluation; over it -> failed "timeout"

    sac: SACConfig = SACConfig()
    ppo: PPOConfig = PPOConfig()
    mppi: MPPIConfig = MPPIConfig()

    @model_validator(mode="after")
    def _ppo_batches_divide(self) -> SimConfig:
        # brax asserts it inside ppo.train; say it here, with the numbers
        if (
            self.controller == "ppo"
            and (self.batch_size * self.ppo.num_minibatches) % self.num_envs
        ):
            raise ValueError(
                f"ppo needs batch_size × ppo.num_minibatches ({self.batch_size} × "
                f"{self.ppo.num_minibatches}) divisible by num_envs ({self.num_envs})"
            )
        return self

    @field_validator("terrain_scan")
    @classmethod
    def _scan_in_reach(cls, offsets: tuple[float, ...]) -> tuple[float, ...]:
        if len(offsets) > MAX_SCAN_POINTS:
            raise ValueError(f"at most {MAX_SCAN_POINTS} points, not {len(offsets)}")
        far = [x for x in offsets if not -SCAN_REACH <= x <= SCAN_REACH]
        if far:
            raise ValueError(f"offsets must lie within ±{SCAN_REACH} m of the head, not {far}")
        return offsets

    @field_validator("clock_hz")
    @classmethod
    def _clock_below_nyquist(cls, freqs: tuple[float, ...]) -> tuple[float, ...]:
        if len(freqs) > MAX_CLOCKS:
            raise ValueError(f"at most {MAX_CLOCKS} frequencies, not {len(freqs)}")
        bad = [f for f in freqs if not 0 < f <= MAX_CLOCK_HZ]
        if bad:
            raise ValueError(f"frequencies must lie in (0, {MAX_CLOCK_HZ}] Hz, not {bad}")
        return freqs

    def observation_kwargs(self) -> dict[str, Any]:
        """The learners' observation extras (`LocomotionEnv`'s terrain_scan, clock_hz)."""
        return dict(terrain_scan=self.terrain_scan, clock_hz=self.clock_hz)

    def trains_in_batches(self) -> bool:
        """Whether designs under these settings can train several in one program
        (`robomorph.shared.sim.controllers._batched_sac`): SAC with `model_in_state`."""
        return self.controller == "sac" and self.model_in_state

    def compile_options(self, **options: Any) -> CompileOptions:
        """The compiler's options for this config's models (`actuation`, `servo`); the
        caller's `options` (e.g. self_collisions) on top. Raises CompileError
        `invalid_option` for servo gains the integrator cannot hold."""
        return CompileOptions(
            actuation=self.actuation,
            servo_kp=self.servo.kp,
            servo_kv=self.servo.kv,
            servo_range=self.servo.range,
            **options,
        )

    def env_kwargs(self) -> dict[str, Any]:
        """The task's settings every environment (MJX or native) takes."""
        return dict(
            n_frames=self.n_frames,
            reset_noise_scale=self.reset_noise_scale,
            min_head_height_ratio=self.min_head_height_ratio,
            health_rule=self.health_rule,
        )

    @model_validator(mode="after")
    def _servo_compiles(self) -> SimConfig:
        # the compiler refuses servo gains its integrator cannot hold: say so at submission
        try:
            self.compile_options()
        except CompileError as e:  # named as the settings are: servo_kv -> servo.kv
            message = e.message.removeprefix("invalid compile option: ")
            raise ValueError(message.replace("servo_", "servo.")) from None
        return self

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, name: str) -> str:
        names = controller_names()
        if name not in names:
            raise ValueError(f"unknown controller {name!r}; valid: {', '.join(names)}")
        return name


# Episode length. The paper does not state it. It trains with Brax SAC on a custom MJX env,
# and brax's locomotion environments and training notebooks use episode_length=1000, which
# is also what a 10^6-step budget divides into (1000 episodes): most likely the paper's
# setting. RoboGrammar used 128 control steps (8.5 s); 1000 × 0.02 s = 20 s here.
PRESETS: dict[str, dict[str, Any]] = {
    # The paper's budget (SAC, 10^6 env steps, batch 256, N = 128).
    "paper": {},
    # About a tenth of the paper's budget, same task and fitness definition.
    # Its learning settings are the ones chosen under torque motors: at this budget the
    # paper preset's long-horizon ones (discount 0.997) had not learnt to walk yet
    # (RoboGrammar's flat design on a CPU, seed 0, per episode: -0.071 m/s against 0.464;
    # benchmarks/results/2026-12-23-actuation-fast-learning-settings-flat-cpu.json).
    "fast": dict(
        num_timesteps=100_000,
        num_evals=3,
        eval_rollouts=32,
        time_limit_s=1200.0,
        learning_rate=3e-4,
        discounting=0.99,
        sac=dict(min_replay_size=4096, max_replay_size=100_000, reward_scaling=10.0),
        mppi=dict(samples=128, hold_steps=3, horizon=16),  # the paper's before 2026-12-24
    ),
    # Seconds of stepping on a CPU (XLA compilation dominates): tests and demos only.
    "smoke": dict(
        episode_length=100,
        num_timesteps=2048,
        num_envs=16,
        batch_size=64,
        grad_updates_per_step=2,
        hidden_layers=(32, 32),
        num_evals=1,
        train_eval_envs=4,
        eval_rollouts=8,
        time_limit_s=600.0,
        learning_rate=3e-4,  # as fast
        discounting=0.99,
        sac=dict(min_replay_size=256, max_replay_size=4096, reward_scaling=10.0),
        ppo=dict(unroll_length=8, num_minibatches=4, num_updates_per_batch=2),
        mppi=dict(first_samples=128, samples=32, hold_steps=3, horizon=12),
    ),
}


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def checked_preset(name: str, **overrides: Any) -> SimConfig:
    """`preset`, with settings that make no SimConfig raised as one typed error
    (`bad_sim_settings`) naming each bad setting, instead of pydantic's."""
    try:
        return preset(name, **overrides)
    except ValidationError as e:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in err['loc']) or 'settings'}: "
            f"{err['msg'].removeprefix('Value error, ')}"
            for err in e.errors()
        )
        raise RoboMorphError(
            f"not valid simulation settings: {problems}", code="bad_sim_settings"
        ) from None


def preset(name: str, **overrides: Any) -> SimConfig:
    """The named preset with `overrides` applied (sub-config dicts are merged key by key;
    a dotted key such as "sac.reward_scaling" sets one field of a sub-config).

    Raises NotFoundError (`unknown_preset`) listing the valid names.
    """
    if name not in PRESETS:
        raise NotFoundError(
            f"unknown simulation preset {name!r}; valid: {', '.join(PRESETS)}",
            code="unknown_preset",
        )
    values: dict[str, Any] = {
        k: (dict(v) if isinstance(v, dict) else v) for k, v in PRESETS[name].items()
    }
    for key, value in overrides.items():
        if "." in key:  # "sac.reward_scaling": one field of a sub-config
            key, field = key.split(".", 1)
            value = {field: value}
            values.setdefault(key, {})
        if isinstance(value, dict) and isinstance(values.get(key), dict):
            values[key] = {**values[key], **value}
        else:
            values[key] = value
    return SimConfig(preset=name, **values)
