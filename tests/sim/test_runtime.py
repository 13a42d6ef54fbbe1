"""Process-level set-up: the XLA CPU flag and the persistent compilation cache."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_importing_shared_sim_sets_the_xla_cpu_flag_where_jaxlib_knows_it():
    from importlib import metadata

    import shared.sim  # noqa: F401

    version = tuple(int(p) for p in metadata.version("jaxlib").split(".")[:2])
    flag_set = "--xla_cpu_use_fusion_emitters=false" in os.environ.get("XLA_FLAGS", "")
    assert flag_set == ((0, 7) <= version < (0, 11))


@pytest.mark.slow
def test_compilation_cache_is_written_to_the_configured_directory(tmp_path):
    """In a fresh process (the first call decides the directory)."""
    code = (
        "import shared.sim.runtime as rt, jax, jax.numpy as jnp\n"
        f"assert rt.enable_compilation_cache() == r'{tmp_path}'\n"
        "jax.jit(lambda x: jnp.sin(x) * 2)(jnp.ones(3)).block_until_ready()\n"
        "assert rt.compile_seconds() >= 0\n"
    )
    env = {**os.environ, "ROBOMORPH_JAX_CACHE": str(tmp_path), "PYTHONPATH": str(REPO)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=REPO, timeout=120)
    assert any(tmp_path.iterdir())


def test_compile_time_is_metered_per_program():
    import jax
    import jax.numpy as jnp

    from shared.sim import runtime

    before = runtime.compile_by_program()

    @jax.jit
    def metered_square(x):
        return x * x

    metered_square(jnp.ones(5)).block_until_ready()
    metered_square(jnp.ones(5)).block_until_ready()  # cached: no second compile
    seconds, compiles = runtime.compile_by_program()["jit(metered_square)"]
    assert compiles - before.get("jit(metered_square)", (0.0, 0))[1] == 1 and seconds > 0
    assert runtime.compile_seconds() >= seconds


def test_cache_can_be_switched_off(tmp_path):
    code = "import shared.sim.runtime as rt\nassert rt.enable_compilation_cache('off') is None\n"
    subprocess.run(
        [sys.executable, "-c", code],
        check=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        timeout=60,
    )


@pytest.mark.parametrize(
    "module",
    ["shared.sim.env", "shared.sim.controllers.sac", "shared.sim.controllers.ppo",
     "shared.sim.controllers._mppi_mjx"],
)  # fmt: skip
def test_importing_the_simulation_prints_nothing(module):
    """mujoco.mjx's "Failed to import warp" notice (its optional backend) stays off
    stdout, where it read like an error at the top of every command's output; whatever
    else the import prints still gets through (shared/sim/_mjx.py)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-c", f"import {module}"],
        check=True, env=env, cwd=REPO, timeout=120, capture_output=True, text=True,
    )  # fmt: skip
    assert out.stdout == ""


def _mujoco_import_that_prints(monkeypatch, *lines, fails=False):
    """Make `import mujoco` print `lines` first (and then fail, with `fails`)."""
    import builtins

    real_import = builtins.__import__

    def noisy_import(name, *args, **kwargs):
        if name == "mujoco":
            for line in lines:
                print(line)
            if fails:
                raise ImportError("mujoco is broken")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", noisy_import)


def test_the_quiet_mjx_import_passes_other_output_through(monkeypatch, capsys):
    import shared.sim._mjx as quiet

    _mujoco_import_that_prints(
        monkeypatch, "Failed to import warp: No module named 'warp'", "something else mujoco said"
    )
    assert quiet._import_quietly() is quiet.mjx
    assert capsys.readouterr().out == "something else mujoco said\n"


def test_a_failed_mjx_import_still_passes_its_output_through(monkeypatch, capsys):
    import shared.sim._mjx as quiet

    _mujoco_import_that_prints(
        monkeypatch, "Failed to import mujoco_warp: No module named 'warp'", "why it broke",
        fails=True,
    )  # fmt: skip
    with pytest.raises(ImportError, match="mujoco is broken"):
        quiet._import_quietly()
    assert capsys.readouterr().out == "why it broke\n"
