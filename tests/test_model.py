"""Model structure: the paper's 26-joint layout, the capsule, zero gravity, clearance, reach and eq. (5)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from astrostab.robot import (
    ARM_JOINTS,
    CAPSULE_INTERIOR_M,
    JOINT_NAMES,
    LEG_JOINTS,
    export_xml,
    load_model,
    nominal_qpos,
    resolve_index,
)


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def index(model):
    return resolve_index(model)


def _names(model, obj, n):
    return [mujoco.mj_id2name(model, obj, i) for i in range(n)]


def test_26_hinge_joints_in_paper_layout(model):
    # Section 3.2: arm = shoulder 3 + elbow 2 + wrist 2; leg = hip 3 + knee 1 + ankle 2
    assert model.njnt == 27 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert all(t == mujoco.mjtJoint.mjJNT_HINGE for t in model.jnt_type[1:])
    assert _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)[1:] == list(JOINT_NAMES)
    for side in ("left", "right"):
        arm = [n for n in JOINT_NAMES if n.startswith(f"{side}_arm_")]
        leg = [n for n in JOINT_NAMES if n.startswith(f"{side}_leg_")]
        assert len(arm) == 7 and len(leg) == 6
        assert sum("shoulder" in n for n in arm) == 3 and sum("elbow" in n for n in arm) == 2
        assert sum("wrist" in n for n in arm) == 2
        assert sum("hip" in n for n in leg) == 3 and sum("knee" in n for n in leg) == 1
        assert sum("ankle" in n for n in leg) == 2
    assert len(ARM_JOINTS) == 7 and len(LEG_JOINTS) == 6


def test_actuators_are_force_limited_position_servos(model, index):
    assert model.nu == 26
    assert np.all(model.actuator_forcelimited == 1)
    assert np.all(index.kp > 0) and np.all(index.kd > 0) and np.all(index.torque_limit > 0)
    # position servo: gain kp on ctrl, bias -kp on q and -kd on qdot
    np.testing.assert_array_equal(model.actuator_biasprm[:, 1], -model.actuator_gainprm[:, 0])


def test_capsule_interior_is_4_0_by_1_5_by_1_8(model):
    pos = {}
    for name in ("floor", "ceiling", "left", "right", "front", "back"):
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"wall_{name}")
        assert model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_PLANE
        pos[name] = model.geom_pos[gid]
    length = pos["front"][0] - pos["back"][0]
    width = pos["left"][1] - pos["right"][1]
    height = pos["ceiling"][2] - pos["floor"][2]
    np.testing.assert_allclose((length, width, height), CAPSULE_INTERIOR_M, atol=1e-12)


def test_zero_gravity_and_1khz_physics(model):
    np.testing.assert_array_equal(model.opt.gravity, 0.0)
    assert model.opt.timestep == pytest.approx(0.001)


def _contacts_at(model, qpos):
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    return data, [
        (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom1),
         mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom2))
        for c in data.contact[: data.ncon]
    ]


def test_mid_range_pose_touches_nothing(model, index):
    # eq. (4) maps action 0 to the middle of each range: that pose must be collision-free
    _, contacts = _contacts_at(model, nominal_qpos(model, index))
    assert contacts == []


def _pose(model, index, **joints):
    qpos = nominal_qpos(model, index)
    for name, value in joints.items():
        j = JOINT_NAMES.index(name)
        assert index.joint_lower[j] <= value <= index.joint_upper[j], name
        qpos[7 + j] = value
    return qpos


@pytest.mark.parametrize(
    ("wall", "limb", "joints"),
    [
        ("floor", "foot", {f"{s}_leg_{j}": 0.0 for s in ("left", "right") for j in LEG_JOINTS}),
        ("ceiling", "hand", {"left_arm_shoulder_pitch": -3.0, "left_arm_shoulder_roll": 0.0,
                             "left_arm_elbow_pitch": 0.0}),
        ("left", "hand", {"left_arm_shoulder_pitch": 0.0, "left_arm_shoulder_roll": 1.5,
                          "left_arm_elbow_pitch": 0.0}),
        ("right", "hand", {"right_arm_shoulder_pitch": 0.0, "right_arm_shoulder_roll": -1.5,
                           "right_arm_elbow_pitch": 0.0}),
        ("left", "foot", {"left_leg_hip_pitch": 0.0, "left_leg_hip_roll": 1.0, "left_leg_knee": 0.0}),
        ("right", "foot", {"right_leg_hip_pitch": 0.0, "right_leg_hip_roll": -1.0, "right_leg_knee": 0.0}),
    ],
)
def test_limbs_reach_each_wall_within_joint_ranges(model, index, wall, limb, joints):
    data, contacts = _contacts_at(model, _pose(model, index, **joints))
    touching = {frozenset(c) for c in contacts}
    assert any(f"wall_{wall}" in c and any(limb in g for g in c) for c in touching), contacts
    # the bracing sensors see it too (sensors are computed in mj_forward)
    assert data.sensordata[index.limb_wall].sum() >= 1


def test_actuators_produce_eq5_within_force_limits(model, index):
    # eq. (5): tau = Kp (q_tar - q) - Kd qdot, clipped to the torque limit
    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model, index)
    data.qpos[7:] += rng.uniform(-0.3, 0.3, 26)
    data.qvel[6:] = rng.uniform(-3, 3, 26)
    data.ctrl[:] = rng.uniform(index.joint_lower, index.joint_upper)
    mujoco.mj_forward(model, data)
    q, qd = data.qpos[7:], data.qvel[6:]
    expected = np.clip(index.kp * (data.ctrl - q) - index.kd * qd, -index.torque_limit, index.torque_limit)
    np.testing.assert_allclose(data.actuator_force, expected, rtol=1e-12, atol=1e-9)
    assert np.any(np.abs(expected) == index.torque_limit), "the draw should saturate at least one joint"
    sensed = data.sensordata[index.torque]
    np.testing.assert_allclose(sensed, expected, rtol=1e-12, atol=1e-9)


def test_exported_mjcf_is_self_contained(tmp_path, model):
    out = export_xml(tmp_path / "astrostab.xml")
    other = mujoco.MjModel.from_xml_path(str(out))
    assert (other.nq, other.nu, other.nsensordata, other.ngeom) == (model.nq, model.nu, model.nsensordata, model.ngeom)
    np.testing.assert_array_equal(other.jnt_range, model.jnt_range)
    assert "<include" not in out.read_text()


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
def test_the_env_simulates_the_configured_friction_cone(cone):
    from astrostab.robot import CONES
    from astrostab.tasks import get_task, make_env

    cfg = get_task("stabilize").cpu().env
    cfg.sim.cone, cfg.sim.num_threads = cone, 1
    env = make_env("stabilize", cfg=cfg, num_envs=1, seed=0)
    assert env.model.opt.cone == CONES[cone] == env.sim.model.opt.cone
    env.close()
