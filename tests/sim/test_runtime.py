"""Process-level set-up: the XLA CPU flag and the persistent compilation cache."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _flag_window() -> bool:
    from importlib import metadata

    version = tuple(int(p) for p in metadata.version("jaxlib").split(".")[:2])
    return (0, 7) <= version < (0, 11)


def test_importing_shared_sim_sets_the_xla_cpu_flag_where_jaxlib_knows_it():
    import robomorph.shared.sim  # noqa: F401

    flag_set = "--xla_cpu_use_fusion_emitters=false" in os.environ.get("XLA_FLAGS", "")
    assert flag_set == _flag_window()


def _fresh_python(code: str) -> subprocess.CompletedProcess:
    """`code` in a new interpreter whose XLA_FLAGS is not this test process's (which
    imported robomorph.shared.sim and so holds the flag already)."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu")
    return subprocess.run(
        [sys.executable, "-c", code],
        check=True, env=env, cwd=REPO, timeout=120, capture_output=True, text=True,
    )  # fmt: skip


def test_asking_for_a_gpu_sets_the_flag_before_it_starts_jax():
    """`robomorph run` asks JAX for a GPU before anything else imports robomorph.shared.sim; XLA
    reads XLA_FLAGS then, once. When it asked JAX directly, a whole embedded run compiled
    and trained with the fusion emitters on: slower, and different trainings
    (docs/results.md, "Reproducing a CPU run"). It asks `robomorph.shared.sim.has_gpu()` now."""
    spy = (
        "import os\n"
        "from jax._src import xla_bridge\n"
        "seen, real = [], xla_bridge.backends\n"
        "def spy():\n"
        "    seen.append(os.environ.get('XLA_FLAGS', ''))\n"
        "    return real()\n"
        "xla_bridge.backends = spy\n"
        "from robomorph.shared.sim import has_gpu\n"
        "assert has_gpu() is False\n"
        "assert seen, 'no JAX backend started'\n"
        "print(seen[0])\n"
    )
    flags_at_start = _fresh_python(spy).stdout.strip()
    assert ("--xla_cpu_use_fusion_emitters=false" in flags_at_start) == _flag_window()


def test_importing_shared_sim_after_jax_started_says_the_flag_is_lost():
    late = _fresh_python("import jax\njax.devices()\nimport robomorph.shared.sim\n")
    assert ("has no effect in this process" in late.stderr) == _flag_window()
    in_time = _fresh_python("import robomorph.shared.sim\nimport jax\njax.devices()\n")
    assert "has no effect" not in in_time.stderr


@pytest.mark.slow
def test_compilation_cache_is_written_to_the_configured_directory(tmp_path):
    """In a fresh process (the first call decides the directory)."""
    code = (
        "import robomorph.shared.sim.runtime as rt, jax, jax.numpy as jnp\n"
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

    from robomorph.shared.sim import runtime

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
    code = "import robomorph.shared.sim.runtime as rt\nassert rt.enable_compilation_cache('off') is None\n"
    subprocess.run(
        [sys.executable, "-c", code],
        check=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        timeout=60,
    )


@pytest.mark.parametrize(
    "module",
    ["robomorph.shared.sim.env", "robomorph.shared.sim.controllers.sac", "robomorph.shared.sim.controllers.ppo",
     "robomorph.shared.sim.controllers._mppi_mjx"],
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
    import robomorph.shared.sim._mjx as quiet

    _mujoco_import_that_prints(
        monkeypatch, "Failed to import warp: No module named 'warp'", "something else mujoco said"
    )
    assert quiet._import_quietly() is quiet.mjx
    assert capsys.readouterr().out == "something else mujoco said\n"


def test_a_failed_mjx_import_still_passes_its_output_through(monkeypatch, capsys):
    import robomorph.shared.sim._mjx as quiet

    _mujoco_import_that_prints(
        monkeypatch, "Failed to import mujoco_warp: No module named 'warp'", "why it broke",
        fails=True,
    )  # fmt: skip
    with pytest.raises(ImportError, match="mujoco is broken"):
        quiet._import_quietly()
    assert capsys.readouterr().out == "why it broke\n"


def test_the_gpu_probe_says_no_gpu_when_jax_does_not_answer_in_time(caplog, monkeypatch):
    import robomorph.shared.sim
    from robomorph.shared.sim import gpu_in_a_child

    monkeypatch.setattr(robomorph.shared.sim, "gpu_plugin_installed", lambda: True)  # ask the child
    assert gpu_in_a_child(timeout_s=0.01) is False
    assert "could not ask JAX for a GPU" in caplog.text


def test_without_a_gpu_plugin_the_probe_answers_without_starting_a_child(monkeypatch):
    """The test machines have jaxlib alone (CPU): no plugin, so no 4-7 s child."""
    import robomorph.shared.sim

    monkeypatch.delenv("PJRT_NAMES_AND_LIBRARY_PATHS", raising=False)
    assert robomorph.shared.sim.gpu_plugin_installed() is False

    def no_child(*args, **kwargs):
        raise AssertionError("started a child to ask JAX")

    monkeypatch.setattr(subprocess, "run", no_child)
    assert robomorph.shared.sim.gpu_in_a_child() is False


def test_a_gpu_plugin_is_found_where_jax_would_find_it(tmp_path, monkeypatch):
    import robomorph.shared.sim

    monkeypatch.delenv("PJRT_NAMES_AND_LIBRARY_PATHS", raising=False)
    # a module of the jax_plugins namespace package, as jax-cuda12-plugin installs one
    plugin = tmp_path / "jax_plugins" / "xla_example"
    plugin.mkdir(parents=True)
    (plugin / "__init__.py").write_text("raise RuntimeError('a plugin must not be imported')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert robomorph.shared.sim.gpu_plugin_installed() is True
    # or named by path in the environment
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(tmp_path)])
    assert robomorph.shared.sim.gpu_plugin_installed() is False
    monkeypatch.setenv("PJRT_NAMES_AND_LIBRARY_PATHS", "cuda:/opt/libpjrt_cuda.so")
    assert robomorph.shared.sim.gpu_plugin_installed() is True


def test_deterministic_gpu_ops_are_a_flag_xla_knows_set_before_jax_starts():
    """The flag reaches XLA_FLAGS once, and a JAX started after it runs (XLA aborts on a
    flag it does not know, as jaxlib 0.11 did on the fusion-emitters one)."""
    out = _fresh_python(
        "import os, jax.numpy as jnp\n"
        "from robomorph.shared.sim import DETERMINISTIC_GPU_FLAG, deterministic_gpu_ops\n"
        "deterministic_gpu_ops(); deterministic_gpu_ops()\n"
        "assert os.environ['XLA_FLAGS'].split().count(DETERMINISTIC_GPU_FLAG) == 1\n"
        "print(float(jnp.ones(4).sum()))\n"
    )
    assert out.stdout.strip() == "4.0" and "warning" not in out.stderr.lower()
    late = _fresh_python(
        "import jax\njax.devices()\nfrom robomorph.shared.sim import deterministic_gpu_ops\n"
        "deterministic_gpu_ops()\n"
    )
    assert "evaluator processes started from now on use them" in late.stderr


def test_deterministic_gpu_ops_refuse_an_xla_flags_that_turns_them_off(monkeypatch):
    from robomorph.shared.errors import RoboMorphError
    from robomorph.shared.sim import deterministic_gpu_ops

    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_deterministic_ops=false")
    with pytest.raises(RoboMorphError, match="xla_gpu_deterministic_ops=false") as err:
        deterministic_gpu_ops()
    assert err.value.code == "bad_arguments"
    assert os.environ["XLA_FLAGS"] == "--xla_gpu_deterministic_ops=false"  # left as it was


@pytest.mark.parametrize(
    ("flags", "agrees"),
    [
        ("--xla_gpu_deterministic_ops", True),  # XLA reads a bare boolean flag as true
        ("--xla_gpu_deterministic_ops=1 --xla_gpu_autotune_level=0", True),
        ("--xla_gpu_deterministic_ops=TRUE", True),
        ("--xla_gpu_deterministic_ops=false --xla_gpu_deterministic_ops=true", True),
        ("--xla_gpu_deterministic_ops=true --xla_gpu_deterministic_ops=0", False),
        ("--xla_gpu_deterministic_ops=yes", False),  # XLA aborts on it
    ],
)
def test_deterministic_gpu_ops_read_xla_flags_as_xla_does(monkeypatch, flags, agrees):
    """Every spelling XLA takes for true counts as already asked (checked against
    jaxlib 0.11: `=1`, `=TRUE` and a bare flag start a backend, `=yes` does not); the
    last occurrence wins, as in XLA's parser."""
    from robomorph.shared.errors import RoboMorphError
    from robomorph.shared.sim import deterministic_gpu_ops

    monkeypatch.setenv("XLA_FLAGS", flags)
    if agrees:
        deterministic_gpu_ops()
    else:
        with pytest.raises(RoboMorphError, match="sets them otherwise"):
            deterministic_gpu_ops()
    assert os.environ["XLA_FLAGS"] == flags  # nothing appended either way
