"""Design fitness in simulation: paper §Experimental Setup (eq. 1-2).

Public API:
  evaluate_xml(train_xml, eval_xml, config, *, seed, progress_fn=None) -> EvaluationResult
  SimConfig, preset(name, **overrides), preset_names()
  EvaluationResult (and its parts in robomorph.shared.sim.result; `Trajectory`: rollout 0's qpos)
  controller_names()  -- sac, ppo, mppi, zero, ... (one module each in controllers/)
  has_gpu()           -- whether JAX sees a GPU (starts JAX with this package's flags)
  gpu_in_a_child()    -- the same, asked in a fresh interpreter (this process's JAX stays unstarted)
  gpu_plugin_installed() -- whether JAX has a GPU plugin to find one with (no JAX started)
  deterministic_gpu_ops() -- repeatable GPU trainings (XLA's deterministic ops), before JAX starts
  LocomotionEnv       -- the MJX environment (robomorph.shared.sim.env; imports JAX)

Importing this package does not import JAX; `evaluate_xml` and `LocomotionEnv` load it
on first use. It does set one XLA CPU flag before JAX starts (see `_xla_cpu_flags`):
import `robomorph.shared.sim` before running any JAX computation.
"""

from __future__ import annotations

import logging
import os
import sys
from importlib import metadata

from robomorph.shared.errors import RoboMorphError
from robomorph.shared.sim.config import PRESETS, SimConfig, preset, preset_names
from robomorph.shared.sim.controllers import controller_names
from robomorph.shared.sim.result import EvaluationResult, Trajectory

_FUSION_EMITTERS_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _xla_bool_flag(flags: str, flag: str) -> bool | str | None:
    """What XLA_FLAGS sets the boolean XLA flag of `flag` (`--xla_...`, any `=value` of it
    ignored) to: None where it is absent, True or False as XLA reads it (a bare flag, or
    `=true`/`=1`/`=false`/`=0` in any case; the last one wins), else the value itself,
    which XLA would abort on."""
    name = flag.partition("=")[0]
    value = None
    for token in flags.split():
        key, eq, text = token.partition("=")
        if key != name:
            continue
        low = text.lower()
        if not eq or low in ("true", "1"):
            value = True
        elif low in ("false", "0"):
            value = False
        else:
            value = text
    return value


def _xla_cpu_flags() -> None:
    """Turn off XLA:CPU's fusion emitters on jaxlib 0.7-0.10 unless XLA_FLAGS mentions them.

    With them on, MJX on a CPU slows down ~10x per level of kinematic-tree depth: a
    7-deep chain's batched kinematics took 600 ms instead of 1.2 ms and compiled 2-4x
    slower (jaxlib 0.10.2, measured here; the same chain model as jax-ml/jax#33761), and
    RoboGrammar robots are such chains. jaxlib 0.11.2 no longer knows the flag and XLA
    aborts on an unknown flag (checked on the GPU image), hence the version window. XLA
    reads XLA_FLAGS once, when its first backend starts: this must run before that.
    """
    try:
        major, minor = (int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    unset = _xla_bool_flag(flags, _FUSION_EMITTERS_FLAG) is None
    if (0, 7) <= (major, minor) < (0, 11) and unset:
        _append_xla_flag(
            _FUSION_EMITTERS_FLAG,
            f"JAX's backend started before robomorph.shared.sim was imported, so {_FUSION_EMITTERS_FLAG} "
            "has no effect in this process: MJX on a CPU compiles and runs slower, and its "
            "trainings differ from those of a process that imports robomorph.shared.sim first",
        )


def _append_xla_flag(flag: str, too_late: str) -> None:
    """Add `flag` to XLA_FLAGS, for this process's JAX and every process started from it;
    log `too_late` where this process's JAX already read its flags (it reads them once)."""
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()
    if _jax_backend_started():
        logging.getLogger(__name__).warning(too_late)


def _jax_backend_started() -> bool:
    """Whether this process already started a JAX backend (and so read XLA_FLAGS)."""
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # a private API: say nothing where it moved
        return False


_xla_cpu_flags()

DETERMINISTIC_GPU_FLAG = "--xla_gpu_deterministic_ops=true"


def gpu_ops_deterministic(flags: str) -> bool:
    """Whether XLA, given these XLA_FLAGS (e.g. a result's `versions.xla_flags`), runs
    its deterministic GPU ops."""
    return _xla_bool_flag(flags, DETERMINISTIC_GPU_FLAG) is True


def deterministic_gpu_ops() -> None:
    """Make GPU trainings repeatable: XLA's deterministic ops (no atomics in its
    reductions and scatters, whose order varies from run to run) for this process's JAX
    and every evaluator process started after this (they inherit XLA_FLAGS). Without it
    two trainings of one design with one seed on one card differ (0.1214 and 0.1201;
    with it 0.1276 both times, and likewise for a second design), at 15-25 % more
    training time (docs/benchmarks.md, "Deterministic GPU trainings"). On a CPU, trainings repeat anyway.
    Results record XLA_FLAGS (`versions.xla_flags`), so each says whether it ran so."""
    flags = os.environ.get("XLA_FLAGS", "")
    already = _xla_bool_flag(flags, DETERMINISTIC_GPU_FLAG)
    if already is True:
        return
    if already is not None:
        raise RoboMorphError(
            f"deterministic GPU ops asked for, but XLA_FLAGS sets them otherwise ({flags!r})",
            code="bad_arguments",
        )
    _append_xla_flag(
        DETERMINISTIC_GPU_FLAG,
        "JAX's backend started before deterministic GPU ops were asked for: this "
        "process keeps its flags; evaluator processes started from now on use them",
    )


def has_gpu() -> bool:
    """Whether JAX sees a GPU. Ask here rather than calling `jax.devices()` first thing:
    that starts JAX's backend, and XLA reads XLA_FLAGS only then, once; from this module
    the flag above is already in place (a `robomorph run` that asked JAX before importing
    robomorph.shared.sim compiled and trained with the fusion emitters on: docs/results.md,
    "Reproducing a CPU run")."""
    try:
        import jax

        return any(d.platform == "gpu" for d in jax.devices())
    except Exception:  # no usable backend: no GPU
        return False


def gpu_plugin_installed() -> bool:
    """Whether JAX could find a GPU at all: jaxlib itself runs on the CPU only, and JAX
    reaches a GPU through a PJRT plugin (jax-cuda12-plugin, the ROCm one), which it finds
    as a module of the `jax_plugins` namespace package, an entry point of the
    `jax_plugins` group, or a path in PJRT_NAMES_AND_LIBRARY_PATHS (jax/_src/xla_bridge.py,
    `discover_pjrt_plugins`). Looked up without importing JAX or any plugin."""
    import importlib.util
    import pkgutil

    if os.environ.get("PJRT_NAMES_AND_LIBRARY_PATHS"):
        return True
    if metadata.entry_points(group="jax_plugins"):
        return True
    try:
        spec = importlib.util.find_spec("jax_plugins")
    except (ImportError, ValueError):
        return False
    paths = spec.submodule_search_locations if spec else None
    return bool(paths) and any(True for _ in pkgutil.iter_modules(list(paths)))


def gpu_in_a_child(timeout_s: float = 180.0) -> bool:
    """Whether JAX, started the way evaluator processes start it (a fresh interpreter
    with this process's environment, so its CUDA_VISIBLE_DEVICES), finds a GPU. Asked in
    a child so that this process never starts JAX: a started JAX preallocates most of
    the GPU's memory for the life of the process (and a Celery worker forks). No answer
    in time, or any failure: no GPU. Where no GPU plugin is installed the answer is no
    without asking (starting JAX in a child takes 4-7 s)."""
    import subprocess

    if not gpu_plugin_installed():
        return False

    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    code = "import sys, robomorph.shared.sim as s; sys.exit(0 if s.has_gpu() else 3)"
    try:
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, timeout=timeout_s,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as exc:
        logging.getLogger(__name__).warning("could not ask JAX for a GPU (%s): taken as none", exc)
        return False
    return done.returncode == 0


def __getattr__(name: str):
    if name == "evaluate_xml":
        from robomorph.shared.sim.evaluate import evaluate_xml

        return evaluate_xml
    if name == "LocomotionEnv":
        from robomorph.shared.sim.env import LocomotionEnv

        return LocomotionEnv
    raise AttributeError(name)


__all__ = [
    "PRESETS",
    "EvaluationResult",
    "LocomotionEnv",
    "SimConfig",
    "Trajectory",
    "controller_names",
    "evaluate_xml",
    "preset",
    "preset_names",
]
