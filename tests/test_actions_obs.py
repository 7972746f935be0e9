"""Eq. (4) action map, the residual map, frame stacks and the Table 1 actor/critic frames."""

from __future__ import annotations

import math

import pytest
import torch
from torch.testing import assert_close

from astrostab.envs.actions import absolute_targets, residual_targets
from astrostab.envs.observations import (
    ACTOR_FRAME_DIM,
    CRITIC_FRAME_DIM,
    FrameStack,
    actor_frame,
    critic_frame,
    relative_orientation,
)
from astrostab.envs.state import allocate
from astrostab.robot import NUM_JOINTS, load_model, resolve_index


@pytest.fixture(scope="module")
def limits():
    idx = resolve_index(load_model())
    lower = torch.tensor(idx.joint_lower, dtype=torch.float32)
    upper = torch.tensor(idx.joint_upper, dtype=torch.float32)
    assert lower.shape == upper.shape == (NUM_JOINTS,)
    assert bool((upper > lower).all())
    return lower, upper


# ---------------------------------------------------------------- eq. (4)


def test_absolute_targets_ends_and_middle(limits):
    lower, upper = limits
    a = torch.stack([torch.full((26,), -1.0), torch.zeros(26), torch.ones(26)])
    q = absolute_targets(a, lower, upper)
    assert q.shape == (3, 26)
    assert_close(q[0], lower)  # a = -1 -> theta_min
    assert_close(q[1], 0.5 * (lower + upper))  # a = 0 -> mid-range
    assert_close(q[2], upper)  # a = +1 -> theta_max


def test_absolute_targets_known_joints(limits):
    lower, upper = limits
    # left knee range [0, 2.6]: a = 0.5 -> 1.3 * 0.5 + 1.3 = 1.95 ; left shoulder pitch [-3, 1]: a = -0.5 -> -2
    a = torch.zeros(1, 26)
    a[0, 17] = 0.5
    a[0, 0] = -0.5
    q = absolute_targets(a, lower, upper)
    assert_close(q[0, 17], torch.tensor(1.95))
    assert_close(q[0, 0], torch.tensor(-2.0))
    # left elbow pitch [-2.4, 0] at a = 0 -> -1.2
    assert_close(q[0, 3], torch.tensor(-1.2))


def test_absolute_targets_is_linear_per_joint(limits):
    lower, upper = limits
    a = torch.linspace(-1.0, 1.0, 26).unsqueeze(0)
    # eq. (4): (max - min) / 2 * a + (max + min) / 2, written joint by joint
    rows = zip(a[0].tolist(), lower.tolist(), upper.tolist(), strict=True)
    expected = torch.tensor([[(u - lo) / 2 * x + (u + lo) / 2 for x, lo, u in rows]])
    assert_close(absolute_targets(a, lower, upper), expected)


def test_residual_targets_clips_to_range(limits):
    lower, upper = limits
    nominal = 0.5 * (lower + upper)
    a = torch.stack([torch.zeros(26), torch.full((26,), 0.15), torch.ones(26), torch.full((26,), -1.0)])
    q = residual_targets(a, nominal, 3.2, lower, upper)
    assert_close(q[0], nominal)  # a = 0 -> the nominal pose
    # a = 0.15 at scale 3.2 -> nominal + 0.48: clipped only where the half-range is below 0.48,
    # i.e. the ankle rolls (range [-0.4, 0.4], nominal 0 -> 0.4); the left knee goes 1.3 -> 1.78
    assert_close(q[1], torch.minimum(nominal + 0.48, upper))
    assert_close(q[1, [19, 25]], torch.tensor([0.4, 0.4]))
    assert_close(q[1, 17], torch.tensor(1.78))
    assert int((q[1] == upper).sum()) == 2
    assert_close(q[2], upper)  # 3.2 rad exceeds every half-range (largest is 2.0)
    assert_close(q[3], lower)


def test_residual_targets_small_scale_unclipped(limits):
    lower, upper = limits
    nominal = 0.5 * (lower + upper)
    a = torch.ones(2, 26)
    a[1] = -1.0
    q = residual_targets(a, nominal, 0.2, lower, upper)
    # every half-range is >= 0.4 (ankle roll [-0.4, 0.4]), so +-0.2 never clips
    assert_close(q[0], nominal + 0.2)
    assert_close(q[1], nominal - 0.2)
    assert bool(((q >= lower) & (q <= upper)).all())


def test_brace_posture_reaches_floor_and_ceiling_and_centres_the_residual_map():
    import mujoco

    import astrostab
    from astrostab.envs.config import EnvCfg
    from astrostab.robot import JOINT_NAMES, POSTURES, posture_targets

    model = load_model()
    idx = resolve_index(model)
    brace = posture_targets(idx, "brace")
    assert set(POSTURES["brace"]) <= set(JOINT_NAMES)
    assert bool(((brace >= idx.joint_lower) & (brace <= idx.joint_upper)).all())
    # at the nominal base pose, the braced hands rise above the ceiling and the feet below the floor:
    # the posture really wedges (the contacts then stop it short)
    data = mujoco.MjData(model)
    data.qpos[:7] = [0, 0, 0.03, 1, 0, 0, 0]
    data.qpos[7:] = brace
    mujoco.mj_kinematics(model, data)
    top = {g: data.geom_xpos[model.geom(g).id][2] for g in ("left_hand", "right_hand")}
    low = {g: data.geom_xpos[model.geom(g).id][2] for g in ("left_foot", "right_foot")}
    assert min(top.values()) > 0.9 - 0.1 and max(low.values()) < -0.9 + 0.1, (top, low)
    cfg = EnvCfg()
    cfg.actions.mode, cfg.actions.residual_center = "residual", "brace"
    env = astrostab.make_env(num_envs=2, seed=0, cfg=cfg)
    assert_close(env._targets(torch.zeros(2, 26)), torch.tensor(brace, dtype=torch.float32).expand(2, -1))
    env.close()


# ---------------------------------------------------------------- FrameStack


def _frames():
    f1 = torch.tensor([[1.0, 2.0], [10.0, 20.0]])
    f2 = torch.tensor([[3.0, 4.0], [30.0, 40.0]])
    f3 = torch.tensor([[5.0, 6.0], [50.0, 60.0]])
    f4 = torch.tensor([[7.0, 8.0], [70.0, 80.0]])
    return f1, f2, f3, f4


def test_frame_stack_starts_zero():
    st = FrameStack(2, 3, 2, "cpu")
    assert st.current.shape == (2, 6)
    assert_close(st.current, torch.zeros(2, 6))


def test_frame_stack_order_oldest_to_newest():
    f1, f2, f3, _ = _frames()
    st = FrameStack(2, 3, 2, "cpu")
    st.push(f1)
    # after one push: two zero frames, then f1 newest
    assert_close(st.current, torch.tensor([[0.0, 0, 0, 0, 1, 2], [0.0, 0, 0, 0, 10, 20]]))
    st.push(f2)
    out = st.push(f3)
    expected = torch.tensor([[1.0, 2, 3, 4, 5, 6], [10.0, 20, 30, 40, 50, 60]])
    assert_close(out, expected)
    assert_close(st.current, expected)


def test_frame_stack_fourth_push_drops_oldest():
    f1, f2, f3, f4 = _frames()
    st = FrameStack(2, 3, 2, "cpu")
    for f in (f1, f2, f3):
        st.push(f)
    st.push(f4)
    assert_close(st.current, torch.tensor([[3.0, 4, 5, 6, 7, 8], [30.0, 40, 50, 60, 70, 80]]))


def test_frame_stack_push_copies_frame():
    f1, f2, _, _ = _frames()
    st = FrameStack(2, 3, 2, "cpu")
    st.push(f1)
    f1.fill_(-99.0)  # the caller reuses its frame buffer
    st.push(f2)
    assert_close(st.current[:, 2:4], torch.tensor([[1.0, 2.0], [10.0, 20.0]]))


@pytest.mark.parametrize("capacity", [6, 7, 12])
def test_frame_stack_returned_tensor_valid_until_second_push(capacity):
    # rsl_rl acts on obs_t, steps the env (one push), then copies obs_t into its storage; at every
    # capacity down to the smallest allowed (2 x frames), across the moves to the buffer's front
    st = FrameStack(2, 3, 2, "cpu", capacity=capacity)
    history = [torch.zeros(2, 2)] * 3
    prev = st.current
    for k in range(1, 3 * capacity):
        snapshot = prev.clone()
        frame = torch.full((2, 2), float(k))
        out = st.push(frame)
        assert torch.equal(prev, snapshot), f"push {k} overwrote the observation before it"
        history = [*history[1:], frame]
        assert torch.equal(out, torch.cat(history, dim=-1)), f"push {k}: wrong frames or order"
        prev = out


def test_frame_stack_rejects_capacity_below_two_stacks():
    with pytest.raises(ValueError, match="capacity must be >= 2 \\* frames = 6, got 5"):
        FrameStack(2, 3, 2, "cpu", capacity=5)


def test_frame_stack_order_survives_many_wraps_and_load():
    st = FrameStack(2, 3, 2, "cpu")
    frames = [torch.full((2, 2), float(k)) for k in range(1, 11)]
    for f in frames:
        st.push(f)
    # the last three frames, oldest first: 8, 9, 10
    assert_close(st.current, torch.tensor([[8.0, 8, 9, 9, 10, 10]] * 2))
    other = FrameStack(2, 3, 2, "cpu")
    other.load(st.current.clone())
    assert_close(other.current, st.current)
    other.push(torch.full((2, 2), 11.0))
    assert_close(other.current, torch.tensor([[9.0, 9, 10, 10, 11, 11]] * 2))


def test_frame_stack_reset_only_given_envs():
    f1, f2, f3, f4 = _frames()
    st = FrameStack(2, 3, 2, "cpu")
    for f in (f1, f2, f3):
        st.push(f)
    st.reset(torch.tensor([1]), torch.tensor([[-1.0, -2.0]]))
    # env 0 keeps its history; env 1 is cleared with the reset frame as its newest
    assert_close(st.current, torch.tensor([[1.0, 2, 3, 4, 5, 6], [0.0, 0, 0, 0, -1, -2]]))
    st.push(f4)
    assert_close(st.current, torch.tensor([[3.0, 4, 5, 6, 7, 8], [0.0, 0, -1, -2, 70, 80]]))


def test_frame_stack_reset_all_envs():
    f1, f2, _, _ = _frames()
    st = FrameStack(2, 3, 2, "cpu")
    st.push(f1)
    st.push(f2)
    st.reset(torch.tensor([0, 1]), torch.tensor([[9.0, 8.0], [7.0, 6.0]]))
    assert_close(st.current, torch.tensor([[0.0, 0, 0, 0, 9, 8], [0.0, 0, 0, 0, 7, 6]]))


def test_frame_stack_single_frame():
    f1, f2, _, _ = _frames()
    st = FrameStack(2, 1, 2, "cpu")
    st.push(f1)
    st.push(f2)
    assert_close(st.current, f2)


# ---------------------------------------------------------------- Table 1 frames


def _q(axis, deg) -> torch.Tensor:
    h = math.radians(deg) / 2
    return torch.tensor([math.cos(h), *(math.sin(h) * a for a in axis)])


def _filled_state():
    """3 envs with recognizable values in every field the frames read."""
    n = 3
    s = allocate(n, 26, torch.tensor([1.0, 0.0, 0.0, 0.0]), "cpu")
    j = torch.arange(26, dtype=torch.float32)
    for e in range(n):
        s.joint_pos[e] = 1.0 + 0.01 * j + e  # 1.00, 1.01, ...
        s.joint_vel[e] = 2.0 + 0.01 * j + e
        s.actions[e] = -0.5 + 0.01 * j + 0.1 * e
        s.last_actions[e] = 7.0  # not observed: Table 1 "last action" is the one just applied
        s.base_ang_vel[e] = torch.tensor([3.1, 3.2, 3.3]) + e
        s.base_lin_vel[e] = torch.tensor([5.1, 5.2, 5.3]) + e
    s.limb_contact[:] = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]])
    # env 0: base yawed 90 deg, target upright -> euler (0, 0, pi/2), q_diff = base
    # env 1: base = target = 90 deg about x -> euler (pi/2, 0, 0), q_diff = identity
    # env 2: base = -(60 deg about y) (w < 0), target upright -> euler (0, pi/3, 0), q_diff = +(60 deg about y)
    s.base_quat[0] = _q((0.0, 0.0, 1.0), 90.0)
    s.base_quat[1] = _q((1.0, 0.0, 0.0), 90.0)
    s.target_quat[1] = _q((1.0, 0.0, 0.0), 90.0)
    s.base_quat[2] = -_q((0.0, 1.0, 0.0), 60.0)
    return s


def test_frame_dims():
    assert (ACTOR_FRAME_DIM, CRITIC_FRAME_DIM) == (88, 99)
    # Table 1: 26 + 26 + 3 + 3 + 26 + 4 = 88 ; + 3 + 4 + 4 = 99
    assert ACTOR_FRAME_DIM == 26 + 26 + 3 + 3 + 26 + 4
    assert ACTOR_FRAME_DIM + 3 + 4 + 4 == CRITIC_FRAME_DIM


def test_actor_frame_table1_slices():
    s = _filled_state()
    nominal = 0.5 * torch.arange(26, dtype=torch.float32)
    out = torch.full((3, 88), float("nan"))
    ret = actor_frame(s, out, nominal)
    assert ret is out
    assert bool(torch.isfinite(out).all())  # every one of the 88 columns written
    assert_close(out[:, 0:26], s.joint_pos - nominal)  # joint position from nominal
    assert_close(out[0, 0:3], torch.tensor([1.0, 1.01 - 0.5, 1.02 - 1.0]))
    assert_close(out[:, 26:52], s.joint_vel)
    assert_close(out[:, 52:55], torch.tensor([[3.1, 3.2, 3.3], [4.1, 4.2, 4.3], [5.1, 5.2, 5.3]]))
    euler = torch.tensor([[0.0, 0.0, math.pi / 2], [math.pi / 2, 0.0, 0.0], [0.0, math.pi / 3, 0.0]])
    assert_close(out[:, 55:58], euler, atol=1e-6, rtol=1e-6)
    assert_close(out[:, 58:84], s.actions)
    assert not bool((out[:, 58:84] == 7.0).any())
    q_diff = torch.stack([_q((0.0, 0.0, 1.0), 90.0), torch.tensor([1.0, 0.0, 0.0, 0.0]), _q((0.0, 1.0, 0.0), 60.0)])
    assert_close(out[:, 84:88], q_diff, atol=1e-6, rtol=1e-6)


def test_critic_frame_table1_slices():
    s = _filled_state()
    nominal = torch.zeros(26)
    actor = actor_frame(s, torch.zeros(3, 88), nominal)
    out = torch.full((3, 99), float("nan"))
    ret = critic_frame(s, actor, out)
    assert ret is out
    assert bool(torch.isfinite(out).all())
    assert_close(out[:, 0:88], actor)
    assert_close(out[:, 88:91], torch.tensor([[5.1, 5.2, 5.3], [6.1, 6.2, 6.3], [7.1, 7.2, 7.3]]))
    assert_close(out[:, 91:95], s.limb_contact)
    target = torch.stack([torch.tensor([1.0, 0.0, 0.0, 0.0]), _q((1.0, 0.0, 0.0), 90.0), torch.tensor([1.0, 0, 0, 0])])
    assert_close(out[:, 95:99], target)


def test_relative_orientation_is_target_inverse_times_base():
    s = allocate(3, 26, torch.tensor([1.0, 0.0, 0.0, 0.0]), "cpu")
    # target 90 deg about z, base 30 deg about z -> q_diff = -60 deg about z (w > 0 kept)
    s.target_quat[0] = _q((0.0, 0.0, 1.0), 90.0)
    s.base_quat[0] = _q((0.0, 0.0, 1.0), 30.0)
    # target 0, base 270 deg about x (w < 0) -> flipped to -90 deg about x
    s.base_quat[1] = _q((1.0, 0.0, 0.0), 270.0)
    # non-commuting case: target 90 deg about x, base 90 deg about z (c = s = sqrt(1/2))
    # conj(t) * b = (c, -s, 0, 0) * (c, 0, 0, s) = (c^2, -s c, s^2, c s) = (0.5, -0.5, 0.5, 0.5)
    # (the other order, b * conj(t), would give (0.5, -0.5, -0.5, 0.5))
    s.target_quat[2] = _q((1.0, 0.0, 0.0), 90.0)
    s.base_quat[2] = _q((0.0, 0.0, 1.0), 90.0)
    q = relative_orientation(s)
    assert_close(q[2], torch.tensor([0.5, -0.5, 0.5, 0.5]), atol=1e-6, rtol=1e-6)
    assert_close(q[0], _q((0.0, 0.0, 1.0), -60.0), atol=1e-6, rtol=1e-6)
    assert_close(q[1], _q((1.0, 0.0, 0.0), -90.0), atol=1e-6, rtol=1e-6)
    assert bool((q[:, 0] >= 0).all())


def test_sensor_columns_read_as_views_give_the_gathered_values():
    """The step path reads evenly spaced sensor columns as slices; they must equal the index gather."""
    import numpy as np

    from astrostab.envs.state import columns, take

    x = torch.arange(60.0).reshape(2, 30)
    for idx in ([3, 4, 5], [10, 14, 18, 22], [7], [3, 10], [1, 2, 4]):
        sel = columns(np.array(idx))
        assert isinstance(sel, slice) == (idx != [1, 2, 4])
        assert torch.equal(take(x, sel), x[:, idx])


@pytest.mark.parametrize("n", [1, 7, 100, 256, 1000])
def test_batched_quaternion_maths_is_bitwise_the_textbook_formula(n):
    """quat_mul and quat_to_euler_xyz are written as few batched ops; they must round exactly like the
    per-component formulas (a changed last bit would change every trajectory after it)."""
    from astrostab.envs.math import quat_mul, quat_to_euler_xyz

    def mul_ref(a, b):
        aw, ax, ay, az = a.unbind(-1)
        bw, bx, by, bz = b.unbind(-1)
        return torch.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], dim=-1)

    def euler_ref(q):
        w, x, y, z = q.unbind(-1)
        roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
        yaw = torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return torch.stack([roll, pitch, yaw], dim=-1)

    gen = torch.Generator().manual_seed(n)
    for dtype in (torch.float32, torch.float64):
        a, b = (torch.nn.functional.normalize(torch.randn(n, 4, generator=gen, dtype=dtype), dim=-1) for _ in "ab")
        assert torch.equal(quat_mul(a, b), mul_ref(a, b))
        assert torch.equal(quat_mul(a[:1], b), mul_ref(a[:1].expand_as(b), b))  # broadcasting
        assert torch.equal(quat_to_euler_xyz(a), euler_ref(a))
