"""Physics sanity: free-float momentum conservation and a reference push against a wall."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from astrostab.robot import load_model, nominal_qpos, resolve_index


def _momenta(model, data):
    mujoco.mj_subtreeVel(model, data)
    mass = model.body_subtreemass[1]
    return mass * data.subtree_linvel[1].copy(), data.subtree_angmom[1].copy()


@pytest.mark.parametrize(("timestep", "ang_tol"), [(0.001, 0.015), (0.002, 0.03)])
def test_momentum_is_conserved_in_free_float(timestep, ang_tol):
    # internal PD torques cannot change the robot's total linear or angular momentum (zero g, no contact).
    # Both drift only by the integrator's error: measured over 1 s of random 100 Hz targets with
    # implicitfast, linear 0.57 % / 1.1 % and angular 0.9 % / 1.9 % at 1 ms / 2 ms; with RK4 both
    # are ~1e-5, and at 0.1 ms 10x smaller: integration error, not a modelling term (armature, damping).
    model = load_model(timestep_s=timestep)
    index = resolve_index(model)
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model, index)
    data.qvel[0:3] = [0.05, -0.03, 0.02]
    data.qvel[3:6] = [0.1, -0.2, 0.05]
    rng = np.random.default_rng(0)
    mujoco.mj_forward(model, data)
    p0, l0 = _momenta(model, data)
    for k in range(int(1.0 / timestep)):
        if k % int(0.01 / timestep) == 0:  # new targets at 100 Hz, as the policy would send
            data.ctrl[:] = np.clip(index.joint_mid + rng.normal(0, 0.3, 26), index.joint_lower, index.joint_upper)
        mujoco.mj_step(model, data)
        assert data.ncon == 0 or all(model.geom_bodyid[c.geom1] != 0 and model.geom_bodyid[c.geom2] != 0
                                     for c in data.contact[: data.ncon]), "the robot must not touch a wall"
    mujoco.mj_forward(model, data)
    p1, l1 = _momenta(model, data)
    assert np.linalg.norm(p1 - p0) <= ang_tol * np.linalg.norm(p0)
    assert np.linalg.norm(l1 - l0) <= ang_tol * np.linalg.norm(l0)


def _reference_push(model, seconds: float = 0.4):
    """Drift down at 0.3 m/s with straight legs into the floor; (wall impulse, momentum before, after)."""
    index = resolve_index(model)
    data = mujoco.MjData(model)
    data.qpos[:] = nominal_qpos(model, index)
    data.qvel[2] = -0.3  # drifting down at 0.3 m/s
    ctrl = index.joint_mid.copy()
    ctrl[14:] = 0.0  # both legs straight: the feet reach below the floor
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    p0, _ = _momenta(model, data)
    impulse = np.zeros(3)
    force = np.zeros(6)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        for i in range(data.ncon):
            c = data.contact[i]
            if model.geom_bodyid[c.geom1] == 0 or model.geom_bodyid[c.geom2] == 0:
                mujoco.mj_contactForce(model, data, i, force)
                world = c.frame.reshape(3, 3).T @ force[:3]
                sign = 1.0 if model.geom_bodyid[c.geom2] != 0 else -1.0  # force acts on geom2 in MuJoCo
                impulse += sign * world * model.opt.timestep
    mujoco.mj_forward(model, data)
    p1, _ = _momenta(model, data)
    return impulse, p0, p1


def test_reference_push_against_the_floor():
    # the straight legs pressed into the floor: the floor's normal force balances the net momentum change
    impulse, p0, p1 = _reference_push(load_model())
    assert impulse[2] > 0.1, "the floor must push the robot up"
    # Newton: the change in momentum equals the wall impulse (no gravity, no other external force)
    np.testing.assert_allclose(p1 - p0, impulse, atol=0.02 * np.linalg.norm(impulse) + 1e-3)
    assert p1[2] > p0[2], "the push slowed the downward drift"


def test_2ms_timestep_keeps_the_reference_push():
    # the 2 ms lever (sim.timestep_s=0.002, substeps 5) must leave the contact dynamics of the push
    # unchanged: the same wall impulse and final momentum as at the paper's 1 ms, within 5 %
    ref, _, p_ref = _reference_push(load_model())
    got, _, p_got = _reference_push(load_model(timestep_s=0.002))
    np.testing.assert_allclose(got, ref, atol=0.05 * np.linalg.norm(ref))
    np.testing.assert_allclose(p_got, p_ref, atol=0.05 * np.linalg.norm(ref))
