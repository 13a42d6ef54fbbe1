"""Properties over sampled, mutated and crossed designs: each checks, compiles, loads in
MuJoCo and MJX (`mjx.put_model`), and steps 200 physics steps without NaN, on every
terrain, with self-collisions off and on."""

import random

import mujoco
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mujoco import mjx

from robomorph.shared.compiler import CompileOptions, compile_design, terrain_names
from robomorph.shared.design import crossover_designs, mutate_design, sample_design, validate_design


def designs_from(seed: int):
    rng = random.Random(seed)
    a, b = sample_design(rng), sample_design(rng)
    return {"sampled": a, "mutated": mutate_design(a, rng), "crossed": crossover_designs(a, b, rng)}


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1))
def test_operator_outputs_compile_load_and_step_everywhere(seed):
    rng = np.random.default_rng(seed)
    for kind, design in designs_from(seed).items():
        validate_design(design)
        for terrain in terrain_names():
            for collisions in (False, True):
                xml = compile_design(design, terrain, CompileOptions(self_collisions=collisions))
                model = mujoco.MjModel.from_xml_string(xml)
                mjx.put_model(model)
                data = mujoco.MjData(model)
                for _ in range(200):
                    data.ctrl[:] = rng.uniform(-1, 1, model.nu)
                    mujoco.mj_step(model, data)
                assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all(), (
                    kind,
                    terrain,
                    collisions,
                )
