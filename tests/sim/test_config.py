"""SimConfig and presets: named value sets, lookup errors that list the valid names."""

import pydantic
import pytest

from robomorph.shared.errors import NotFoundError
from robomorph.shared.sim import SimConfig, preset, preset_names
from robomorph.shared.sim.controllers import controller_names, get_controller


def test_presets_are_named_value_sets_with_the_paper_budget():
    assert set(preset_names()) >= {"paper", "fast", "smoke"}
    paper = preset("paper")
    assert paper == SimConfig(preset="paper")
    assert (paper.controller, paper.num_timesteps, paper.batch_size) == ("sac", 1_000_000, 256)
    assert paper.eval_rollouts == 128 and paper.hidden_layers == (256, 256)
    assert preset("fast").num_timesteps == paper.num_timesteps // 10
    assert preset("smoke").num_timesteps < 10_000


def test_unknown_preset_lists_valid_names():
    with pytest.raises(NotFoundError) as e:
        preset("papr")
    assert e.value.code == "unknown_preset"
    assert "paper" in e.value.message and "smoke" in e.value.message


def test_overrides_merge_into_sub_configs():
    c = preset("smoke", controller="mppi", mppi={"episodes": 3})
    assert c.controller == "mppi" and c.mppi.episodes == 3
    assert c.mppi.samples == preset("smoke").mppi.samples  # the rest of the preset is kept
    assert c.preset == "smoke"


def test_dotted_overrides_set_one_sub_config_field():
    # the form a run's flat `sim_overrides` can carry (RunConfig allows "section.field")
    c = preset("fast", **{"sac.reward_scaling": 3.0, "num_envs": 512})
    assert c.sac.reward_scaling == 3.0 and c.num_envs == 512
    assert c.sac.max_replay_size == preset("fast").sac.max_replay_size  # preset's value kept
    assert preset("paper", **{"sac.tau": 0.01}).sac.min_replay_size == 8192
    with pytest.raises(pydantic.ValidationError, match="sac.bogus"):
        preset("fast", **{"sac.bogus": 1})


def test_config_is_frozen_and_strict():
    c = preset("smoke")
    with pytest.raises(pydantic.ValidationError):
        c.num_envs = 3  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError):
        SimConfig(num_envs=0)
    with pytest.raises(pydantic.ValidationError):
        SimConfig(nonsense=1)  # type: ignore[call-arg]


def test_unknown_controller_is_rejected_with_valid_names():
    with pytest.raises(pydantic.ValidationError) as e:
        SimConfig(controller="dqn")
    assert "sac" in str(e.value) and "mppi" in str(e.value)


def test_registry_lists_every_controller_module_without_importing_jax():
    assert {"sac", "ppo", "mppi", "zero"} <= set(controller_names())
    assert not any(n.startswith("_") for n in controller_names())
    with pytest.raises(NotFoundError) as e:
        get_controller("dqn")
    assert e.value.code == "unknown_controller" and "ppo" in e.value.message
    assert callable(get_controller("zero"))


def test_config_round_trips_through_json():
    c = preset("fast", controller="ppo")
    assert SimConfig.model_validate_json(c.model_dump_json()) == c


def test_configs_and_results_need_neither_jax_nor_mujoco():
    """The coordinator builds configs and reads results without the simulation stack."""
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('jax', 'jaxlib', 'mujoco', 'brax'):\n"
        "            raise ImportError(name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "from robomorph.shared.sim import EvaluationResult, preset\n"
        "assert preset('smoke', controller='ppo').controller == 'ppo'\n"
        "EvaluationResult.model_json_schema()\n"
    )
    repo = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=repo, timeout=60)


def test_joint_actuation_is_a_setting_that_reaches_the_compiler():
    paper = preset("paper")
    assert paper.actuation == "position" and paper.alive_bonus == 0.0
    options = paper.compile_options(self_collisions=True)
    assert (options.actuation, options.servo_kp, options.servo_kv, options.servo_range) == (
        "position", paper.servo.kp, paper.servo.kv, paper.servo.range,
    )  # fmt: skip
    assert options.self_collisions
    torque = preset("paper", actuation="torque", **{"servo.kp": 2.0})
    assert torque.compile_options().actuation == "torque"
    assert preset("smoke").actuation == preset("fast").actuation == "position"


def test_bad_actuation_settings_name_the_setting():
    from robomorph.shared.errors import RoboMorphError
    from robomorph.shared.sim.config import checked_preset

    for settings, named in (
        ({"actuation": "hydraulic"}, "actuation"),
        ({"servo.kp": -1.0}, "servo.kp"),
        ({"servo.kv": 5.0}, "servo.kv 5 is unstable"),
        ({"health_rule": "vibes"}, "health_rule"),
        ({"alive_bonus": -0.1}, "alive_bonus"),
        ({"train_termination": "never"}, "train_termination"),
        ({"fall_penalty": -1.0}, "fall_penalty"),
    ):
        with pytest.raises(RoboMorphError) as e:
            checked_preset("paper", **settings)
        assert e.value.code == "bad_sim_settings" and named in e.value.message, e.value.message
