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
