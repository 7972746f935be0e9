"""Table 2 reward kernels on hand-built batched MdpStates, checked against hand-computed numbers."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from torch.testing import assert_close

from astrostab.envs import rewards as rew
from astrostab.envs.config import RewardCfg
from astrostab.envs.state import MdpState, allocate
from astrostab.robot import load_model, resolve_index

IDENTITY = torch.tensor([1.0, 0.0, 0.0, 0.0])
E = math.e


def _state(n: int) -> MdpState:
    return allocate(n, 26, IDENTITY, "cpu")


def _t(values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float32)


@functools.lru_cache(maxsize=1)
def _index():
    return resolve_index(load_model())


@pytest.fixture(scope="module")
def index():
    return _index()


@pytest.fixture(scope="module")
def limits(index):
    lower = torch.tensor(index.joint_lower, dtype=torch.float32)
    upper = torch.tensor(index.joint_upper, dtype=torch.float32)
    return lower, upper


# ---------------------------------------------------------------- Table 2 constants


def test_terms_are_table2_rows_in_order():
    assert rew.TERMS == (
        "lin_vel_exp",
        "ang_vel_exp",
        "orientation_exp",
        "joint_extension_exp",
        "dof_pos_limits",
        "action_smoothness",
        "limb_large_contact",
        "joint_torques",
        "joint_vel",
        "joint_acc",
    )
    for name in rew.TERMS:
        assert callable(getattr(rew, name)), name


def test_reward_cfg_defaults_are_table2():
    c = RewardCfg()
    # Table 2 "Reward Scale (mu_i)" column, sign included
    scales = {
        "lin_vel_exp": 1.6,
        "ang_vel_exp": 1.9,
        "orientation_exp": 2.3,
        "joint_extension_exp": 1.8,
        "dof_pos_limits": -0.8,
        "action_smoothness": -0.05,
        "limb_large_contact": -0.02,
        "joint_torques": -1e-6,
        "joint_vel": -1e-4,
        "joint_acc": -1e-8,
    }
    assert set(scales) == set(rew.TERMS)
    for name, mu in scales.items():
        assert getattr(c, name) == mu, name
    # kernel constants: exp(-4 ||v||), exp(-3.5 ||w||), exp(-4 dtheta), clamp(||F|| - 350, 0, 100)
    assert (c.lin_vel_rate, c.ang_vel_rate, c.orientation_rate) == (4.0, 3.5, 4.0)
    assert (c.contact_force_threshold_n, c.contact_force_clip_n) == (350.0, 100.0)


# ---------------------------------------------------------------- exponential tracking terms


def test_lin_vel_exp():
    s = _state(4)
    s.lin_speed[:] = _t([0.0, 0.25, 1.0, 2.0])
    # exp(-4 * [0, 0.25, 1, 2]) = [1, e^-1, e^-4, e^-8]
    assert_close(rew.lin_vel_exp(s, rate=4.0), _t([1.0, E**-1, E**-4, E**-8]))


def test_lin_vel_exp_reads_lin_speed_only():
    s = _state(2)
    s.lin_speed[:] = _t([0.5, 0.5])
    s.ang_speed[:] = _t([0.0, 100.0])
    s.attitude_error[:] = _t([0.0, 3.0])
    # exp(-4 * 0.5) = e^-2 for both envs, whatever the angular speed or attitude
    assert_close(rew.lin_vel_exp(s, rate=4.0), _t([E**-2, E**-2]))


def test_ang_vel_exp():
    s = _state(4)
    s.ang_speed[:] = _t([0.0, 2.0 / 7.0, 1.0, 4.0])
    # exp(-3.5 * [0, 2/7, 1, 4]) = [1, e^-1, e^-3.5, e^-14]
    assert_close(rew.ang_vel_exp(s, rate=3.5), _t([1.0, E**-1, E**-3.5, E**-14]))


def test_orientation_exp():
    s = _state(4)
    s.attitude_error[:] = _t([0.0, 0.25, math.pi / 4, math.pi])
    # exp(-4 * [0, 0.25, pi/4, pi]) = [1, e^-1, e^-pi, e^-4pi]
    assert_close(rew.orientation_exp(s, rate=4.0), _t([1.0, E**-1, E**-math.pi, E ** (-4 * math.pi)]))


def test_joint_extension_exp_uses_elbow_pitch_and_knees(index):
    elbow = torch.tensor(index.elbow_ids)
    knee = torch.tensor(index.knee_ids)
    # the paper's elbow-flexion and knee joints (left, right)
    assert elbow.tolist() == [3, 10]
    assert knee.tolist() == [17, 23]
    s = _state(4)
    # env 0: fully extended (all four at 0) -> e^0 + e^0 = 2
    # env 1: elbows (-0.3, -0.4) -> ||.|| = 0.5 ; knees (0, 0)       -> e^-0.5 + 1
    # env 2: elbows (0, 0)       ; knees (0.6, 0.8) -> ||.|| = 1.0   -> 1 + e^-1
    # env 3: elbows (-1.2, -1.6) -> 2.0 ; knees (1.5, 2.0) -> 2.5, other joints large but ignored
    s.joint_pos[1, [3, 10]] = _t([-0.3, -0.4])
    s.joint_pos[2, [17, 23]] = _t([0.6, 0.8])
    s.joint_pos[3] = 5.0
    s.joint_pos[3, [3, 10]] = _t([-1.2, -1.6])
    s.joint_pos[3, [17, 23]] = _t([1.5, 2.0])
    expected = _t([2.0, E**-0.5 + 1.0, 1.0 + E**-1, E**-2.0 + E**-2.5])
    assert_close(rew.joint_extension_exp(s, elbow, knee), expected)


def test_joint_extension_exp_ignores_elbow_roll(index):
    elbow = torch.tensor(index.elbow_ids)
    knee = torch.tensor(index.knee_ids)
    s = _state(1)
    s.joint_pos[0, [4, 11]] = 1.0  # elbow roll joints: not part of "theta_elbow"
    assert_close(rew.joint_extension_exp(s, elbow, knee), _t([2.0]))


# ---------------------------------------------------------------- dof pos limits


def test_dof_pos_limits_inside_at_and_outside(limits):
    lower, upper = limits
    s = _state(4)
    # env 0: every joint just inside its range -> 0
    s.joint_pos[0] = lower + 0.01
    s.joint_pos[0, 5] = upper[5] - 0.01
    # env 1: every joint exactly on a limit (alternating lower/upper) -> 0 (ReLU(0) = 0)
    s.joint_pos[1] = torch.where(torch.arange(26) % 2 == 0, lower, upper)
    # env 2: left elbow pitch 0.1 above its upper limit 0.0 and left knee 0.2 below its lower limit 0.0,
    #        everything else at mid-range -> 0.1 + 0.2 = 0.3
    s.joint_pos[2] = 0.5 * (lower + upper)
    s.joint_pos[2, 3] = upper[3] + 0.1
    s.joint_pos[2, 17] = lower[17] - 0.2
    # env 3: every joint 0.05 above its upper limit -> 26 * 0.05 = 1.3
    s.joint_pos[3] = upper + 0.05
    assert_close(rew.dof_pos_limits(s, lower, upper), _t([0.0, 0.0, 0.3, 1.3]), atol=1e-5, rtol=1e-5)


def test_dof_pos_limits_uses_real_ranges(limits):
    lower, upper = limits
    # left shoulder pitch range [-3.0, 1.0], left knee [0.0, 2.6]
    assert (float(lower[0]), float(upper[0])) == (-3.0, 1.0)
    assert (float(lower[17]), float(upper[17])) == pytest.approx((0.0, 2.6))
    s = _state(3)
    s.joint_pos[:] = 0.5 * (lower + upper)
    s.joint_pos[0, 0] = -3.5  # 0.5 below -3.0
    s.joint_pos[1, 0] = 1.25  # 0.25 above 1.0
    s.joint_pos[2, 0] = 0.99  # inside
    assert_close(rew.dof_pos_limits(s, lower, upper), _t([0.5, 0.25, 0.0]))


# ---------------------------------------------------------------- regularization terms


def test_action_smoothness():
    s = _state(4)
    # env 0: constant actions a_t = a_{t-1} = a_{t-2} = 0.3 -> second difference 0
    s.actions[0] = s.last_actions[0] = s.last_last_actions[0] = 0.3
    # env 1: constant velocity ramp (0.1, 0.2, 0.3) -> 0.3 - 0.4 + 0.1 = 0
    s.last_last_actions[1], s.last_actions[1], s.actions[1] = 0.1, 0.2, 0.3
    # env 2: joint 0: a_t=1, a_{t-1}=0, a_{t-2}=0 -> 1 ; joint 1: a_t=0, a_{t-1}=1, a_{t-2}=0 -> -2
    #        ||(1, -2)|| = sqrt(5)
    s.actions[2, 0] = 1.0
    s.last_actions[2, 1] = 1.0
    # env 3: bang-bang: a_t = 1, a_{t-1} = -1, a_{t-2} = 1 on all 26 joints -> 4 per joint, ||.|| = 4 sqrt(26)
    s.actions[3], s.last_actions[3], s.last_last_actions[3] = 1.0, -1.0, 1.0
    expected = _t([0.0, 0.0, math.sqrt(5.0), 4.0 * math.sqrt(26.0)])
    assert_close(rew.action_smoothness(s), expected, atol=1e-6, rtol=1e-6)


def test_limb_large_contact_threshold_and_clip():
    s = _state(4)
    # clamp(F - 350, 0, 100) per limb, summed over the 4 limbs
    s.limb_force[0] = _t([349.0, 350.0, 400.0, 450.0])  # 0 + 0 + 50 + 100           = 150
    s.limb_force[1] = _t([500.0, 0.0, 0.0, 0.0])  # 150 clipped to 100                = 100
    s.limb_force[2] = _t([351.0, 349.5, 1000.0, 360.0])  # 1 + 0 + 100 + 10           = 111
    s.limb_force[3] = _t([0.0, 100.0, 200.0, 300.0])  # all below 350                  = 0
    expected = _t([150.0, 100.0, 111.0, 0.0])
    assert_close(rew.limb_large_contact(s, threshold_n=350.0, clip_n=100.0), expected)


def test_limb_large_contact_single_limb_edges():
    s = _state(5)
    s.limb_force[:, 2] = _t([349.0, 350.0, 400.0, 450.0, 500.0])
    # [0, 0, 50, 100, 100]
    assert_close(rew.limb_large_contact(s, 350.0, 100.0), _t([0.0, 0.0, 50.0, 100.0, 100.0]))


def test_joint_torques_l2():
    s = _state(3)
    s.joint_torque[0, 0], s.joint_torque[0, 25] = 3.0, -4.0  # ||(3, -4)|| = 5
    s.joint_torque[1] = 2.0  # sqrt(26 * 4) = 2 sqrt(26)
    # env 2: zero torque -> 0
    assert_close(rew.joint_torques(s), _t([5.0, 2.0 * math.sqrt(26.0), 0.0]))


def test_joint_vel_l2():
    s = _state(3)
    s.joint_vel[0, 1], s.joint_vel[0, 2], s.joint_vel[0, 3] = 1.0, -2.0, 2.0  # sqrt(1 + 4 + 4) = 3
    s.joint_vel[1, 7], s.joint_vel[1, 20] = 6.0, 8.0  # 10
    s.joint_vel_prev[2] = 50.0  # previous velocity is not part of this term -> 0
    assert_close(rew.joint_vel(s), _t([3.0, 10.0, 0.0]))


def test_joint_acc_uses_dt():
    dt = 0.01
    s = _state(4)
    # env 0: qdot - qdot_prev = (0.01, 0.02) -> acc (1, 2) rad/s^2 -> 1 + 4 = 5
    s.joint_vel[0, 0], s.joint_vel[0, 1] = 0.51, 0.02
    s.joint_vel_prev[0, 0] = 0.5
    # env 1: 0.1 change on 3 joints -> 10^2 * 3 = 300
    s.joint_vel_prev[1, 4:7] = 0.1
    # env 2: constant nonzero velocity -> no acceleration -> 0
    s.joint_vel[2] = 3.0
    s.joint_vel_prev[2] = 3.0
    # env 3: change of 1 on all 26 joints -> (1 / 0.01)^2 * 26 = 260000
    s.joint_vel[3] = 1.0
    expected = _t([5.0, 300.0, 0.0, 260000.0])
    assert_close(rew.joint_acc(s, dt=dt), expected, rtol=1e-4, atol=1e-3)


def test_joint_acc_scales_with_inverse_dt_squared():
    s = _state(1)
    s.joint_vel[0, 0] = 0.02
    # (0.02 / 0.01)^2 = 4 ; (0.02 / 0.02)^2 = 1
    assert_close(rew.joint_acc(s, dt=0.01), _t([4.0]))
    assert_close(rew.joint_acc(s, dt=0.02), _t([1.0]))


# ---------------------------------------------------------------- all terms together


def _params(index, lower, upper) -> dict:
    """The kernel parameters the env passes (Table 2 constants)."""
    return {
        "lin_vel_exp": {"rate": 4.0},
        "ang_vel_exp": {"rate": 3.5},
        "orientation_exp": {"rate": 4.0},
        "joint_extension_exp": {"elbow_ids": torch.tensor(index.elbow_ids), "knee_ids": torch.tensor(index.knee_ids)},
        "dof_pos_limits": {"lower": lower, "upper": upper},
        "limb_large_contact": {"threshold_n": 350.0, "clip_n": 100.0},
        "joint_acc": {"dt": 0.01},
    }


def test_every_term_on_one_mixed_batch(index, limits):
    lower, upper = limits
    s = _state(3)
    # env 0: the calm, on-target, mid-range, extended-ish robot
    # env 1: moving, rotated, one joint past its limit, hard contact
    # env 2: zero state except limbs/joints set to their exact limits
    s.joint_pos[:] = 0.5 * (lower + upper)
    s.joint_pos[:, [3, 10, 17, 23]] = 0.0  # elbow pitch and knees extended (0 is inside both ranges)
    s.lin_speed[:] = _t([0.0, 0.5, 0.25])
    s.ang_speed[:] = _t([0.0, 1.0, 2.0 / 7.0])
    s.attitude_error[:] = _t([0.0, 0.5, 0.25])
    s.joint_pos[1, 0] = upper[0] + 0.4  # +0.4 past left shoulder pitch upper limit
    s.actions[1, 0] = 1.0  # second difference (1, 0, ...) -> 1
    s.limb_force[1] = _t([420.0, 0.0, 0.0, 0.0])  # 70
    s.joint_torque[1, 0:2] = _t([30.0, 40.0])  # 50
    s.joint_vel[1, 0:2] = _t([0.3, 0.4])  # ||qdot|| = 0.5, acc = (30, 40) -> 2500
    s.limb_force[2] = 350.0  # exactly on the threshold -> 0
    expected = {
        "lin_vel_exp": [1.0, E**-2, E**-1],
        "ang_vel_exp": [1.0, E**-3.5, E**-1],
        "orientation_exp": [1.0, E**-2, E**-1],
        "joint_extension_exp": [2.0, 2.0, 2.0],
        "dof_pos_limits": [0.0, 0.4, 0.0],
        "action_smoothness": [0.0, 1.0, 0.0],
        "limb_large_contact": [0.0, 70.0, 0.0],
        "joint_torques": [0.0, 50.0, 0.0],
        "joint_vel": [0.0, 0.5, 0.0],
        "joint_acc": [0.0, 2500.0, 0.0],
    }
    assert set(expected) == set(rew.TERMS)
    params = _params(index, lower, upper)
    for name in rew.TERMS:
        value = getattr(rew, name)(s, **params.get(name, {}))
        assert value.shape == (3,), name
        assert value.dtype == torch.float32, name
        assert_close(value, _t(expected[name]), rtol=1e-5, atol=1e-5, msg=lambda m, n=name: f"{n}: {m}")


def test_rewards_finite_on_extreme_batch(index, limits):
    lower, upper = limits
    g = torch.Generator().manual_seed(0)
    n = 64
    s = _state(n)
    for name in (
        "joint_pos",
        "joint_vel",
        "joint_vel_prev",
        "joint_torque",
        "actions",
        "last_actions",
        "last_last_actions",
    ):
        getattr(s, name).copy_(torch.randn(getattr(s, name).shape, generator=g) * 100.0)
    s.limb_force.copy_(torch.rand(n, 4, generator=g) * 1e5)
    s.lin_speed.copy_(torch.rand(n, generator=g) * 50.0)
    s.ang_speed.copy_(torch.rand(n, generator=g) * 50.0)
    s.attitude_error.copy_(torch.rand(n, generator=g) * math.pi)
    s.lin_speed[0] = s.ang_speed[0] = s.attitude_error[0] = 0.0
    params = _params(index, lower, upper)
    for name in rew.TERMS:
        value = getattr(rew, name)(s, **params.get(name, {}))
        assert value.shape == (n,), name
        assert bool(torch.isfinite(value).all()), name
    # bounded terms stay in their ranges
    lv = rew.lin_vel_exp(s, 4.0)  # may underflow to 0 at 50 m/s, never negative or above 1
    assert bool(((lv >= 0.0) & (lv <= 1.0)).all())
    assert float(lv[0]) == 1.0
    je = rew.joint_extension_exp(s, **params["joint_extension_exp"])
    assert bool(((je >= 0.0) & (je <= 2.0)).all())
    llc = rew.limb_large_contact(s, 350.0, 100.0)
    assert bool(((llc >= 0.0) & (llc <= 400.0)).all())


def test_rewards_finite_after_sanitize_of_diverged_env(index, limits):
    lower, upper = limits
    s = _state(3)
    s.lin_speed[:] = _t([0.25, float("nan"), 0.25])
    s.joint_vel[1] = float("inf")
    s.joint_torque[1, 0] = float("-inf")
    s.limb_force[1] = float("nan")
    s.head_contact[:] = torch.tensor([True, True, False])
    s.sanitize_(torch.tensor([False, True, False]))
    # the diverged env is zeroed, the others untouched
    assert_close(s.lin_speed, _t([0.25, 0.0, 0.25]))
    assert s.head_contact.tolist() == [True, False, False]
    assert_close(s.target_quat, IDENTITY.expand(3, 4))
    params = _params(index, lower, upper)
    for name in rew.TERMS:
        value = getattr(rew, name)(s, **params.get(name, {}))
        assert bool(torch.isfinite(value).all()), name
    assert_close(rew.lin_vel_exp(s, 4.0), _t([E**-1, 1.0, E**-1]))


def test_limb_wall_contact_counts_limbs_on_the_walls():
    # ours (not Table 2): one point per hand/foot on a wall -> [0, 1, 4]
    s = allocate(3, 26, torch.tensor([1.0, 0, 0, 0]), "cpu")
    s.limb_wall[1, 2] = 1.0
    s.limb_wall[2] = 1.0
    torch.testing.assert_close(rew.limb_wall_contact(s), torch.tensor([0.0, 1.0, 4.0]))
    assert "limb_wall_contact" in rew.ALL_TERMS and "limb_wall_contact" not in rew.TERMS


def test_the_declared_paper_mdp_lists_the_kernel_modules_terms_in_its_order():
    """Episode-sum rows (checkpoints, pins) follow the declaration: it must stay Table 2's order, then ours."""
    from astrostab.tasks.stabilize.mdp import MDP

    assert tuple(t.name for t in MDP.rewards) == rew.ALL_TERMS
    assert all(t.func is getattr(rew, t.name) for t in MDP.rewards)
