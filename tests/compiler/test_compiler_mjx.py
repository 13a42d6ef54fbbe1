"""One compiled design stepped by MJX under jax.jit (compiles XLA: tens of seconds)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robomorph.shared.compiler import CompileOptions, compile_links


@pytest.mark.slow
def test_mjx_jit_step_flat(get_links):
    import jax
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_string(compile_links(get_links("wheels"), "flat", CompileOptions()))
    mx = mjx.put_model(m)
    dx = mjx.make_data(mx)

    @jax.jit
    def rollout(dx, ctrls):
        def body(d, u):
            d = mjx.step(mx, d.replace(ctrl=u))
            return d, d.qpos[2]

        return jax.lax.scan(body, dx, ctrls)

    ctrls = np.random.default_rng(0).uniform(-1.0, 1.0, (20, m.nu)).astype(np.float32)
    dx, heights = rollout(dx, ctrls)
    qpos = np.asarray(dx.qpos)
    assert np.all(np.isfinite(qpos)) and np.all(np.isfinite(np.asarray(dx.qvel)))
    assert np.all(np.isfinite(np.asarray(heights)))
    # It rests on the ground: the root neither sinks through the floor nor flies off.
    z0 = m.body("link0").pos[2]
    assert abs(float(qpos[2]) - z0) < 0.05
