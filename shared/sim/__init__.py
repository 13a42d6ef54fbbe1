"""Design fitness in simulation: paper §Experimental Setup (eq. 1-2).

Public API:
  evaluate_xml(train_xml, eval_xml, config, *, seed, progress_fn=None) -> EvaluationResult
  SimConfig, preset(name, **overrides), preset_names()
  EvaluationResult (and its parts in shared.sim.result)
  controller_names()  -- sac, ppo, mppi, zero, ... (one module each in controllers/)
  LocomotionEnv       -- the MJX environment (shared.sim.env; imports JAX)

Importing this package does not import JAX; `evaluate_xml` and `LocomotionEnv` load it
on first use. It does set one XLA CPU flag before JAX starts (see `_xla_cpu_flags`).
"""

from __future__ import annotations

import os
from importlib import metadata

from shared.sim.config import PRESETS, SimConfig, preset, preset_names
from shared.sim.controllers import controller_names
from shared.sim.result import EvaluationResult


def _xla_cpu_flags() -> None:
    """Turn off XLA:CPU's fusion emitters (jaxlib 0.7 to 0.11) unless XLA_FLAGS says
    otherwise. With them, MJX on a CPU slows down ~10x per level of kinematic-tree depth:
    a 7-deep chain's batched kinematics took 600 ms instead of 1.2 ms, compiled 2-4x
    slower, and RoboGrammar robots are such chains (measured here; jax-ml/jax#33761).
    Only read when XLA starts, so it must run before the first JAX computation."""
    try:
        major, minor = (int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if (0, 7) <= (major, minor) < (0, 12) and "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_cpu_use_fusion_emitters=false".strip()


_xla_cpu_flags()


def __getattr__(name: str):
    if name == "evaluate_xml":
        from shared.sim.evaluate import evaluate_xml

        return evaluate_xml
    if name == "LocomotionEnv":
        from shared.sim.env import LocomotionEnv

        return LocomotionEnv
    raise AttributeError(name)


__all__ = [
    "PRESETS",
    "EvaluationResult",
    "LocomotionEnv",
    "SimConfig",
    "controller_names",
    "evaluate_xml",
    "preset",
    "preset_names",
]
