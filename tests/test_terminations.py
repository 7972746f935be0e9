"""Section 3.1 terminations and the eq. (1) success test at their threshold edges, on batched states."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.testing import assert_close

from astrostab.envs import terminations as term
from astrostab.envs.config import CurriculumCfg, TerminationCfg
from astrostab.envs.curriculum import level_params
from astrostab.envs.math import quat_angle_diff, quat_from_axis_angle, quat_mul
from astrostab.envs.state import MdpState, allocate
from astrostab.robot import CAPSULE_INTERIOR_M

IDENTITY = torch.tensor([1.0, 0.0, 0.0, 0.0])


def _state(n: int) -> MdpState:
    return allocate(n, 26, IDENTITY, "cpu")


def _t(values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float32)


def _b(values) -> list[bool]:
    return [bool(v) for v in values]


# ---------------------------------------------------------------- condition 1: collision


def test_collision_head_or_torso():
    s = _state(4)
    # env 0: head only, env 1: torso only, env 2: neither, env 3: both
    s.head_contact[:] = torch.tensor([True, False, False, True])
    s.torso_contact[:] = torch.tensor([False, True, False, True])
    out = term.collision(s)
    assert out.dtype == torch.bool
    assert out.tolist() == [True, True, False, True]


def test_collision_ignores_limb_contact():
    s = _state(2)
    s.limb_contact[:] = 1.0  # hands and feet on the wall are the point of the task
    s.limb_force[:] = 1000.0
    assert term.collision(s).tolist() == [False, False]


# ---------------------------------------------------------------- condition 2: out of bounds


@pytest.fixture
def bounds():
    half = torch.tensor(CAPSULE_INTERIOR_M, dtype=torch.float32) / 2
    assert half.tolist() == pytest.approx([2.0, 0.75, 0.9])  # paper Section 4: 4.0 x 1.5 x 1.8 m
    return -half, half


def test_out_of_bounds_inside_and_on_bound(bounds):
    lower, upper = bounds
    s = _state(5)
    s.base_pos[:] = _t(
        [
            [0.0, 0.0, 0.0],  # centre
            [2.0, 0.75, 0.9],  # on the upper corner: p in [p_min, p_max] -> inside
            [-2.0, -0.75, -0.9],  # on the lower corner -> inside
            [1.99, -0.74, 0.89],  # just inside
            [-2.0, 0.75, 0.0],  # on two bounds
        ]
    )
    assert term.out_of_bounds(s, lower, upper).tolist() == [False] * 5


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_out_of_bounds_just_outside_each_axis(bounds, axis, sign):
    lower, upper = bounds
    limit = (2.0, 0.75, 0.9)[axis]
    s = _state(3)
    # env 0: 1 cm outside on this axis only; env 1: on the bound; env 2: 1 cm inside
    s.base_pos[0, axis] = sign * (limit + 0.01)
    s.base_pos[1, axis] = sign * limit
    s.base_pos[2, axis] = sign * (limit - 0.01)
    assert term.out_of_bounds(s, lower, upper).tolist() == [True, False, False]


def test_out_of_bounds_mixed_batch(bounds):
    lower, upper = bounds
    s = _state(4)
    s.base_pos[:] = _t([[2.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -0.8, 0.0], [0.0, 0.0, 0.95]])
    assert term.out_of_bounds(s, lower, upper).tolist() == [True, False, True, True]


# ---------------------------------------------------------------- condition 3: overspeed


def test_overspeed_linear_edge():
    v_max, w_max = 5.0, math.pi  # Table 6 level 1 v_max; w_max well away from these speeds
    s = _state(4)
    s.lin_speed[:] = _t([5.0, 4.999, 5.001, 0.0])
    # ||v|| >= v_max: at -> True, just below -> False, above -> True
    assert term.overspeed(s, v_max, w_max).tolist() == [True, False, True, False]


def test_overspeed_angular_edge():
    cfg = TerminationCfg()
    w_max = cfg.ang_vel_max_radps
    s = _state(4)
    s.ang_speed[:] = _t([w_max, w_max - 1e-3, w_max + 1e-3, 0.0])
    assert term.overspeed(s, 5.0, w_max).tolist() == [True, False, True, False]


def test_overspeed_either_norm():
    s = _state(4)
    s.lin_speed[:] = _t([1.0, 0.5, 0.5, 1.0])
    s.ang_speed[:] = _t([0.5, 2.0, 0.5, 2.0])
    # v_max = 1.0, w_max = 2.0: lin only, ang only, neither, both
    assert term.overspeed(s, 1.0, 2.0).tolist() == [True, True, False, True]


# ---------------------------------------------------------------- condition 4: orientation deviation


def test_orientation_deviation_edge():
    theta_max = math.radians(60.0)  # Table 6 level 1 theta_max
    s = _state(4)
    s.attitude_error[:] = _t([theta_max, theta_max - 1e-4, theta_max + 1e-4, 0.0])
    assert term.orientation_deviation(s, theta_max).tolist() == [True, False, True, False]


def test_orientation_deviation_final_level_threshold():
    p = level_params(CurriculumCfg(), 21)
    assert p.attitude_max_deg == 30.0
    s = _state(2)
    s.attitude_error[:] = _t([math.radians(29.9), math.radians(30.0)])
    assert term.orientation_deviation(s, p.attitude_max_rad).tolist() == [False, True]


# ---------------------------------------------------------------- condition 5: time out


def test_time_out_edge():
    # Table 8: 600-step episodes; the counter is the number of steps taken so far
    length = torch.tensor([0, 599, 600, 601])
    assert term.time_out(length, 600).tolist() == [False, False, True, True]


# ---------------------------------------------------------------- condition 6: eq. (1) success


def test_calm_edges():
    p = level_params(CurriculumCfg(), 1)
    v_min, th_min = p.lin_vel_min_mps, p.attitude_min_rad  # 0.25 m/s, 12 deg
    assert (v_min, p.attitude_min_deg) == (0.25, 12.0)
    s = _state(5)
    s.lin_speed[:] = _t([0.25, 0.2501, 0.1, 0.1, 0.0])
    s.attitude_error[:] = _t([th_min, 0.1, th_min + 1e-4, th_min - 1e-4, 0.0])
    # <= on both: at both thresholds, lin just above, attitude just above, both inside, zero
    assert term.calm(s, v_min, th_min).tolist() == [True, False, False, True, True]


def test_calm_ignores_angular_speed():
    s = _state(1)
    s.ang_speed[:] = 10.0  # ||w|| is judged by `stabilized` (instant or window mean)
    assert term.calm(s, 0.25, 0.2).tolist() == [True]


def test_stabilized_dwell_counting():
    dwell, w_min = 20, 0.1
    calm_steps = torch.tensor([19, 20, 21, 0])
    ang = _t([0.0, 0.0, 0.0, 0.0])
    # must have been calm for at least 20 steps
    assert term.stabilized(calm_steps, dwell, ang, w_min).tolist() == [False, True, True, False]


def test_stabilized_angular_edge():
    dwell, w_min = 20, 0.1
    calm_steps = torch.tensor([20, 20, 20, 19])
    ang = _t([w_min, w_min + 1e-4, w_min - 1e-4, 0.0])
    # at w_min -> True, just above -> False, below -> True, below but dwell short -> False
    assert term.stabilized(calm_steps, dwell, ang, w_min).tolist() == [True, False, True, False]


def test_stabilized_dwell_from_config():
    # 0.2 s dwell at a 100 Hz policy (10 x 1 ms) is 20 steps
    cfg = TerminationCfg()
    dwell = max(1, round(cfg.success_dwell_s / (10 * 0.001)))
    assert dwell == 20
    calm_steps = torch.tensor([19, 20])
    assert term.stabilized(calm_steps, dwell, _t([0.0, 0.0]), cfg.ang_vel_min_radps).tolist() == [False, True]


def test_env_dwell_counter_restarts_when_a_step_is_not_calm():
    """The env's own counter (not a copy of it): a non-calm step in the streak restarts the dwell."""
    import astrostab

    env = astrostab.make_env(num_envs=2, seed=0)
    try:
        s = env.state
        for name in ("base_pos", "lin_speed", "ang_speed", "attitude_error"):
            getattr(s, name).zero_()
        s.head_contact.zero_()
        s.torso_contact.zero_()
        env.episode_length_buf.zero_()
        env.stable_steps.zero_()
        env._ang_window.zero_()
        for k in range(env.dwell_steps + 1):
            s.lin_speed[1] = 1.0 if k == 3 else 0.0  # env 1 is too fast once, at step 3
            env._evaluate()
        assert env.stable_steps.tolist() == [env.dwell_steps + 1, env.dwell_steps - 3]
        assert env.reason.tolist()[1] == -1  # env 1 has not held eq. (1) for the dwell yet
    finally:
        env.close()


def test_reasons_order():
    assert term.REASONS == (
        "success",
        "collision",
        "out_of_bounds",
        "overspeed",
        "orientation_deviation",
        "time_out",
        "diverged",
    )


# ---------------------------------------------------------------- eq. (1) attitude error


def _axis_angle(axis, deg) -> torch.Tensor:
    f64 = torch.float64
    return quat_from_axis_angle(torch.tensor(axis, dtype=f64), torch.tensor(math.radians(deg), dtype=f64))


def test_quat_angle_diff_known_rotations():
    ident = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    s = math.sqrt(0.5)
    a = torch.stack(
        [
            torch.tensor([s, s, 0.0, 0.0], dtype=torch.float64),  # 90 deg about x
            torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64),  # 180 deg about z
            ident,  # identical
            -ident,  # same rotation, other sign
            _axis_angle([0.0, 1.0, 0.0], 30.0),
        ]
    )
    b = torch.stack([ident, ident, ident, ident, _axis_angle([0.0, 1.0, 0.0], 100.0)])
    expected = torch.tensor([math.pi / 2, math.pi, 0.0, 0.0, math.radians(70.0)], dtype=torch.float64)
    assert_close(quat_angle_diff(a, b), expected, atol=1e-7, rtol=1e-7)


def test_quat_angle_diff_sign_invariance():
    q = _axis_angle([0.0, 0.0, 1.0], 37.0)
    r = _axis_angle([1.0, 0.0, 0.0], -20.0)
    # q and -q are the same attitude: 0 apart, and equally far from any r
    assert_close(quat_angle_diff(q, -q), torch.tensor(0.0, dtype=torch.float64))
    assert_close(quat_angle_diff(q, r), quat_angle_diff(-q, r))
    assert_close(quat_angle_diff(q, r), quat_angle_diff(q, -r))
    assert_close(quat_angle_diff(q, r), quat_angle_diff(r, q))


def test_quat_angle_diff_is_eq1_and_in_range():
    g = torch.Generator().manual_seed(3)
    a = torch.randn(256, 4, generator=g, dtype=torch.float64)
    b = torch.randn(256, 4, generator=g, dtype=torch.float64)
    a = a / a.norm(dim=-1, keepdim=True)
    b = b / b.norm(dim=-1, keepdim=True)
    d = quat_angle_diff(a, b)
    # eq. (1) written out: 2 acos(clamp(|q_base . q_target|, 0, 1))
    eq1 = 2.0 * np.arccos(np.clip(np.abs((a * b).sum(-1).numpy()), 0.0, 1.0))
    np.testing.assert_allclose(d.numpy(), eq1, atol=1e-12)
    assert bool(((d >= 0.0) & (d <= math.pi)).all())
    # and it is the angle of the relative rotation b^-1 a: |w| of it = cos(dtheta / 2)
    conj_b = torch.cat([b[:, :1], -b[:, 1:]], dim=-1)
    rel = quat_mul(conj_b, a)
    assert_close(torch.cos(d / 2), rel[:, 0].abs(), atol=1e-9, rtol=1e-9)


def test_quat_angle_diff_clamps_rounding():
    # a dot product a hair above 1 (float rounding) must give 0, not NaN
    q = torch.tensor([[1.0000001, 0.0, 0.0, 0.0]], dtype=torch.float32)
    d = quat_angle_diff(q, IDENTITY.expand(1, 4))
    assert bool(torch.isfinite(d).all())
    assert float(d[0]) == 0.0

