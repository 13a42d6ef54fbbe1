"""A design's topology: the part of its MuJoCo model that MJX compiles as static structure.

Two designs of one topology differ only in numbers (link lengths, joint axes, masses,
ranges); with `SimConfig.model_in_state` they lower to the same XLA programs, so the
second one loads them from JAX's persistent cache instead of compiling (docs/benchmarks.md,
"Designs of one topology"). The coordinator uses the key to dispatch one design per
topology first (`robomorph.shared.coordination.dispatch.dispatch_evaluations`); a key that groups
too much or too little only changes that order, never a result.

`model_topology(model)` needs a loaded `mujoco.MjModel`; `design_topology(design,
terrain)` compiles and loads one. The key is the first 16 hex digits of a SHA-1 over the
model's sizes and structural index arrays (MJX_BRAX.md §3.4: what MJX keeps as numpy).
"""

from __future__ import annotations

import hashlib
from typing import Any

# MjModel fields that MJX keeps as static numpy structure, and the sizes.
STATIC_FIELDS = (
    "body_parentid", "jnt_type", "jnt_bodyid", "geom_type", "geom_bodyid", "geom_contype",
    "geom_conaffinity", "geom_condim", "actuator_trntype", "actuator_dyntype",
    "actuator_gaintype", "actuator_biastype", "actuator_trnid",
)  # fmt: skip
SIZES = ("nq", "nv", "nu", "nbody", "ngeom")
KEY_LENGTH = 16


def model_topology(model: Any) -> str:
    """The topology key of a loaded `mujoco.MjModel`."""
    import numpy as np

    h = hashlib.sha1()
    for name in SIZES + STATIC_FIELDS:
        h.update(name.encode())
        h.update(np.ascontiguousarray(getattr(model, name)).tobytes())
    return h.hexdigest()[:KEY_LENGTH]


def design_topology(design: Any, terrain: str = "flat") -> str:
    """The topology key of `design` (a parsed design) compiled on `terrain`."""
    import mujoco

    from robomorph.shared.compiler.design import compile_design
    from robomorph.shared.compiler.mjcf import CompileOptions

    xml = compile_design(design, terrain, CompileOptions(self_collisions=True))
    return model_topology(mujoco.MjModel.from_xml_string(xml))
