"""The XML contract of `compile_links`, checked in native MuJoCo (and `mjx.put_model`)."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from robomorph.shared.compiler import TERRAINS, CompileOptions, compile_links, link_masses
from robomorph.shared.compiler.checks import load_model, rest_self_contacts
from robomorph.shared.compiler.mjcf import RG_TO_MJ, root_position
from robomorph.shared.errors import CompileError
from robomorph.shared.grammar.robot import link_frames

GEOM = mujoco.mjtObj.mjOBJ_GEOM


def _model(links, terrain="flat", **opts) -> tuple[str, mujoco.MjModel]:
    xml = compile_links(links, terrain, CompileOptions(**opts))
    return xml, mujoco.MjModel.from_xml_string(xml)


def _robot_geoms(m: mujoco.MjModel) -> list[int]:
    names = [mujoco.mj_id2name(m, GEOM, g) or "" for g in range(m.ngeom)]
    return [g for g, n in enumerate(names) if n.startswith("geom")]


def _geom_bottom_and_front(m, d, g) -> tuple[float, float]:
    """Lowest z and largest x of a capsule/sphere geom."""
    pos, r = d.geom_xpos[g], m.geom_size[g, 0]
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1]
        ends = [pos + axis, pos - axis]
    else:
        assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        ends = [pos]
    return min(e[2] for e in ends) - r, max(e[0] for e in ends) + r


def test_loads_steps_and_puts_mjx(design_links, terrain, self_collisions):
    from mujoco import mjx

    _, m = _model(design_links, terrain, self_collisions=self_collisions)
    mjx.put_model(m)  # raises NotImplementedError for unsupported collision pairs
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(200):
        d.ctrl[:] = rng.uniform(-1.0, 1.0, m.nu)
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0


def test_deterministic(design_links, terrain):
    a = compile_links(design_links, terrain, CompileOptions())
    b = compile_links([dataclasses.replace(lk) for lk in design_links], terrain)
    assert a == b


def test_rest_pose_touches_ground_front_at_origin(design_links, terrain):
    _, m = _model(design_links, terrain)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    ext = [_geom_bottom_and_front(m, d, g) for g in _robot_geoms(m)]
    assert min(z for z, _ in ext) == pytest.approx(1e-3, abs=1e-7)
    assert max(x for _, x in ext) == pytest.approx(0.0, abs=1e-7)
    # At rest, nothing of the robot touches the terrain but the ground under it.
    mujoco.mj_step(m, d)
    for c in d.contact[: d.ncon]:
        assert c.dist > -2e-3


def test_names_structure_and_frames(design_links):
    links = design_links
    _, m = _model(links)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    root = m.joint("root")
    assert root.type[0] == mujoco.mjtJoint.mjJNT_FREE and root.qposadr[0] == 0
    assert m.body(root.bodyid[0]).name == "link0"
    frames = link_frames(links)
    origin = root_position(links)
    hinges = [lk for lk in links if lk.joint_type == "hinge"]
    assert m.njnt == 1 + len(hinges)
    for lk, (pos, rot) in zip(links, frames, strict=True):
        body = m.body(f"link{lk.index}")
        assert m.geom(f"geom{lk.index}").bodyid[0] == body.id
        assert np.allclose(d.xpos[body.id], RG_TO_MJ @ pos + origin, atol=1e-8)
        assert np.allclose(d.xmat[body.id].reshape(3, 3), RG_TO_MJ @ rot, atol=1e-8)
        if lk.index > 0:
            assert m.body(body.parentid[0]).name == f"link{lk.parent}"
        if lk.joint_type == "hinge":
            j = m.joint(f"joint{lk.index}")
            assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE and j.bodyid[0] == body.id
            axis = np.array(lk.joint_axis) / np.linalg.norm(lk.joint_axis)
            assert np.allclose(j.axis, axis) and np.allclose(j.pos, 0.0)
            assert j.limited[0] == 0
        else:
            assert body.jntnum[0] == (1 if lk.index == 0 else 0)


@pytest.mark.parametrize("actuation", ["position", "torque"])
def test_actuators(design_links, actuation):
    links = design_links
    _, m = _model(links, actuation=actuation)
    hinges = [lk for lk in links if lk.joint_type == "hinge"]
    assert m.nu == len(hinges) > 0
    assert np.all(m.actuator_ctrllimited == 1)
    assert np.allclose(m.actuator_ctrlrange, [[-1.0, 1.0]] * m.nu)
    for a, lk in enumerate(hinges):  # link order
        act = m.actuator(a)
        assert act.name == f"act{lk.index}"
        assert m.joint(act.trnid[0]).name == f"joint{lk.index}"
        if lk.control_mode == "velocity":
            kv, speed = CompileOptions().wheel_kv, CompileOptions().wheel_speed
            assert act.gainprm[0] == pytest.approx(kv * speed)
            assert np.allclose(act.biasprm[:3], [0.0, 0.0, -kv])
            assert act.forcelimited[0] == 1
            assert np.allclose(act.forcerange, [-lk.torque, lk.torque])
        elif actuation == "position":  # PD servo: kp (range u - q) - kv qdot, capped
            o = CompileOptions()
            assert act.gaintype[0] == mujoco.mjtGain.mjGAIN_FIXED
            assert act.gainprm[0] == pytest.approx(o.servo_kp * o.servo_range)
            assert act.biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE
            assert np.allclose(act.biasprm[:3], [0.0, -o.servo_kp, -o.servo_kv])
            assert act.forcelimited[0] == 1
            assert np.allclose(act.forcerange, [-lk.torque, lk.torque])
            assert act.gear[0] == pytest.approx(1.0)
        else:
            assert act.gear[0] == pytest.approx(lk.torque)
            assert act.gaintype[0] == mujoco.mjtGain.mjGAIN_FIXED
            assert act.biastype[0] == mujoco.mjtBias.mjBIAS_NONE


def _servos(m: mujoco.MjModel) -> list[int]:
    """The position servos (bias -kp q); wheels' velocity servos have no position term."""
    return [a for a in range(m.nu) if m.actuator_biasprm[a, 1] != 0.0]


def test_position_servo_holds_each_joint_at_its_target(get_links):
    """Without gravity or contacts, a constant control u brings every servo joint to
    u × servo_range from its rest angle (0) and keeps it there; under the explicit
    Euler integrator the gains are stable (no growth, no divergence)."""
    xml = compile_links(list(get_links("flat")), "flat", CompileOptions(servo_range=0.5))
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.gravity[:] = 0.0
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    acts = _servos(m)
    assert acts
    d = mujoco.MjData(m)
    u = np.linspace(-0.8, 0.8, m.nu)
    d.ctrl[:] = u
    for _ in range(2000):  # 10 s
        mujoco.mj_step(m, d)
    for a in acts:
        q = d.qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]]
        assert q == pytest.approx(0.5 * u[a], abs=0.02)
    assert np.all(np.isfinite(d.qvel)) and np.max(np.abs(d.qvel[6:])) < 1e-2


def test_torque_motor_joints_are_not_pulled_back(get_links):
    """The same constant control under torque motors spins the joints away: no target."""
    xml = compile_links(list(get_links("flat")), "flat", CompileOptions(actuation="torque"))
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.gravity[:] = 0.0
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    d = mujoco.MjData(m)
    d.ctrl[:] = 0.5
    for _ in range(400):
        mujoco.mj_step(m, d)
    assert np.max(np.abs(d.qpos[7:])) > 1.0


def test_head_site_at_base_link_com(design_links):
    _, m = _model(design_links)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    site = m.site("head")
    assert m.body(site.bodyid[0]).name == "link0"
    assert np.allclose(d.site_xpos[site.id], d.xipos[m.body("link0").id], atol=1e-9)
    assert m.camera("track").mode[0] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM


def test_masses(design_links):
    links = design_links
    _, m = _model(links)
    body = [lk for lk in links if abs(lk.radius - 0.045) < 1e-6]
    assert sum(m.body(f"link{lk.index}").mass[0] for lk in body) == pytest.approx(0.45)
    assert link_masses(links) == pytest.approx([m.body(f"link{lk.index}").mass[0] for lk in links])
    for lk in links:
        mass = m.body(f"link{lk.index}").mass[0]
        if lk.shape == "cylinder":
            assert mass == pytest.approx(0.05)
        elif lk not in body:
            assert mass == pytest.approx(lk.length)  # 1 kg/m limb links


def test_collision_bits(design_links, self_collisions):
    _, m = _model(design_links, "ridged", self_collisions=self_collisions)
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, GEOM, g)
        if name.startswith("terrain_"):
            assert (m.geom_contype[g], m.geom_conaffinity[g], m.geom_priority[g]) == (0, 1, 1)
        elif name.startswith("geom"):
            assert m.geom_contype[g] == 1
            assert m.geom_conaffinity[g] == (1 if self_collisions else 0)
            assert int(m.geom_type[g]) in (
                mujoco.mjtGeom.mjGEOM_CAPSULE,
                mujoco.mjtGeom.mjGEOM_SPHERE,
            )
        else:
            assert name.startswith("visual")
            assert (m.geom_contype[g], m.geom_conaffinity[g]) == (0, 0)


def test_solver_options(get_links):
    _, m = _model(get_links("frozen"))
    assert m.opt.timestep == pytest.approx(0.005)
    assert np.allclose(m.opt.gravity, [0.0, 0.0, -9.81])
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert (m.opt.iterations, m.opt.ls_iterations) == (1, 4)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    for j in range(1, m.njnt):
        assert m.dof_damping[m.jnt_dofadr[j]] == pytest.approx(CompileOptions().joint_damping)
        assert m.dof_armature[m.jnt_dofadr[j]] == pytest.approx(CompileOptions().joint_armature)


@pytest.mark.parametrize("terrain_name, mu", [("frozen", 0.05), ("flat", 1.0), ("ridged", 1.0)])
def test_effective_friction_is_the_terrains(get_links, terrain_name, mu):
    _, m = _model(get_links("frozen"), terrain_name)
    d = mujoco.MjData(m)
    for _ in range(100):
        mujoco.mj_step(m, d)
    terrain = [
        c for c in d.contact[: d.ncon]
        if (mujoco.mj_id2name(m, GEOM, c.geom1) or "").startswith("terrain_")
        or (mujoco.mj_id2name(m, GEOM, c.geom2) or "").startswith("terrain_")
    ]  # fmt: skip
    assert terrain
    for c in terrain:
        assert c.friction[0] == pytest.approx(mu)
        assert c.friction[1] == pytest.approx(mu)  # pyramidal: both tangent directions


def test_mjx_pruning_numerics(get_links):
    links = get_links("ridged")
    n = len(links)
    for name, t in TERRAINS.items():
        for sc in (False, True):
            root = ET.fromstring(compile_links(links, name, CompileOptions(self_collisions=sc)))
            numerics = {e.get("name"): int(e.get("data")) for e in root.iter("numeric")}
            if t.pairs_per_robot_geom is None or sc:
                assert numerics == {}
            else:
                assert numerics == {
                    "max_geom_pairs": t.pairs_per_robot_geom * n,
                    "max_contact_points": t.contacts_per_robot_geom * n,
                }


def test_wheels(get_links):
    links = get_links("wheels")
    wheels = [lk for lk in links if lk.shape == "cylinder"]
    assert len(wheels) == 4 and all(lk.control_mode == "velocity" for lk in wheels)
    _, m = _model(links)
    for lk in wheels:
        g, v = m.geom(f"geom{lk.index}"), m.geom(f"visual{lk.index}")
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and g.size[0] == pytest.approx(0.1)
        assert np.allclose(g.pos, [lk.length, 0.0, 0.0]) and g.group[0] == 3
        assert np.allclose(m.body(f"link{lk.index}").ipos, [lk.length / 2, 0.0, 0.0])  # disc COM
        assert v.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER and v.group[0] == 1
        assert (v.contype[0], v.conaffinity[0]) == (0, 0)
        assert m.dof_damping[m.joint(f"joint{lk.index}").dofadr[0]] == 0.0
    # The velocity servo spins a free wheel at 5 u rad/s (gravity off, robot floating).
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[2] += 1.0
    for a in range(m.nu):
        d.ctrl[a] = 0.6 if m.actuator(a).biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE else 0.0
    for _ in range(400):
        mujoco.mj_step(m, d)
    for lk in wheels:
        qvel = d.qvel[m.joint(f"joint{lk.index}").dofadr[0]]
        assert qvel == pytest.approx(3.0, rel=0.05)


def test_wheel_collider_clears_its_limb(get_links):
    """The sphere sits on the wheel's outer face: no exclusions needed, and for wheel legs
    with every limb joint type it overlaps nothing at rest unless the real cylinder does."""
    links = get_links("wheels")
    root = ET.fromstring(compile_links(links, "flat", CompileOptions(self_collisions=True)))
    assert not list(root.iter("exclude"))
    for joint in range(14, 20):
        for length in (8, 9):
            legs = get_links([0, 7, 6, 2, 4, 16, 8, joint, length, 20])
            real = {(a, b) for a, b, _ in rest_self_contacts(legs)}
            simulated = {(a, b) for a, b, _ in rest_self_contacts(legs, wheels="sphere")}
            assert real or not simulated, (joint, length, simulated)


def test_no_self_contacts_at_rest(design_links):
    """RoboGrammar's designs pass its presimulate check: nothing overlaps at rest."""
    assert rest_self_contacts(design_links) == []
    assert rest_self_contacts(design_links, wheels="sphere") == []


def test_rest_self_contacts_finds_overlapping_wheels(get_links):
    # Two wheel legs on neighbouring segments: the 0.1 m wheels, 0.15 m apart, overlap.
    links = get_links([0, 7, 1, 1, 6, 10, 10, 2, 2, 3, 16, 8, 20, 16, 8, 20])
    found = rest_self_contacts(links)
    assert found and all(links[a].shape == links[b].shape == "cylinder" for a, b, _ in found)
    assert all(depth == pytest.approx(0.05, abs=1e-3) for *_, depth in found)


def test_names_never_come_from_design_text(get_links):
    links = [dataclasses.replace(lk, node='x"><evil/>', label="<b>") for lk in get_links("frozen")]
    xml = compile_links(links, "flat")
    assert "evil" not in xml and "<b>" not in xml
    assert xml == compile_links(get_links("frozen"), "flat")


def test_errors(get_links):
    links = get_links("frozen")

    def code(fn) -> str:
        with pytest.raises(CompileError) as info:
            fn()
        return info.value.code

    assert code(lambda: compile_links([], "flat")) == "empty_design"
    assert code(lambda: compile_links(links, "lava")) == "unknown_terrain"
    nonterminal = dataclasses.replace(links[3], shape="none")
    assert code(lambda: compile_links([*links[:3], nonterminal, *links[4:]])) == "incomplete_design"
    untyped = dataclasses.replace(links[3], joint_type="none")
    assert code(lambda: compile_links([*links[:3], untyped, *links[4:]])) == "incomplete_design"
    bad = dataclasses.replace(links[3], length=float("nan"))
    assert code(lambda: compile_links([*links[:3], bad, *links[4:]])) == "invalid_link"
    orphan = dataclasses.replace(links[3], parent=7)
    assert code(lambda: compile_links([*links[:3], orphan, *links[4:]])) == "invalid_link"
    mode = dataclasses.replace(links[1], control_mode="force")
    assert code(lambda: compile_links([links[0], mode, *links[2:]])) == "invalid_link"
    assert code(lambda: CompileOptions(timestep=0.0)) == "invalid_option"
    assert code(lambda: CompileOptions(iterations=0)) == "invalid_option"
    assert code(lambda: CompileOptions(solver="Euler")) == "invalid_option"
    assert code(lambda: CompileOptions(actuation="velocity")) == "invalid_option"
    assert code(lambda: CompileOptions(servo_kp=0.0)) == "invalid_option"
    assert code(lambda: CompileOptions(servo_range=-1.0)) == "invalid_option"
    # kv dt / armature >= 1: the explicit damping term would grow instead of damp
    with pytest.raises(CompileError, match="unstable under the explicit Euler"):
        CompileOptions(servo_kv=1.0)
    CompileOptions(servo_kv=1.0, actuation="torque")  # no servo: nothing to refuse
    assert code(lambda: load_model("<mujoco><worldbody><geom/></mujoco>")) == "mujoco_rejected"


def test_terrain_seed_changes_only_the_terrain(get_links):
    links = get_links("frozen")
    a = compile_links(links, "ridged", CompileOptions(terrain_seed=0))
    b = compile_links(links, "ridged", CompileOptions(terrain_seed=1))
    assert a != b

    def strip(xml: str) -> list[str]:
        return [line for line in xml.splitlines() if "terrain_ridge" not in line]

    assert strip(a) == strip(b)
