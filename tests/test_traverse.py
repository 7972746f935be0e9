"""Task `traverse`: the goal drawn with each start, the goal rows of both frames, success only at the goal."""

from __future__ import annotations

import math

import gymnasium
import pytest
import torch
from torch.testing import assert_close

import astrostab
from astrostab.config import ConfigError
from astrostab.envs import rewards as rew
from astrostab.envs import terminations as term
from astrostab.envs.math import quat_rotate_inverse
from astrostab.envs.observations import frame_dims
from astrostab.envs.state import allocate
from astrostab.tasks import cpu, get_task

IDENTITY = torch.tensor([1.0, 0.0, 0.0, 0.0])


def _env(level: int = 21, n: int = 16, seed: int = 5, extra: tuple[str, ...] = ()):
    return astrostab.make_env("traverse", num_envs=n, seed=seed,
                              overrides=[f"curriculum.start_level={level}", "curriculum.enabled=false", *extra])


def test_goal_is_the_levels_distance_along_x_and_both_stay_inside():
    env = _env()
    try:
        s, nominal = env.state, env.nominal_qpos.float()
        assert env.curriculum.params.goal_distance_m == 2.5 and env.curriculum.max_level == 21
        dx = s.goal_pos[:, 0] - s.base_pos[:, 0]
        assert_close(dx.abs(), torch.full((16,), 2.5), atol=1e-5, rtol=0)
        assert (dx > 0).any() and (dx < 0).any()  # both directions drawn
        assert bool((s.goal_pos[:, 0].abs() <= 1.5 + 1e-5).all() and (s.base_pos[:, 0].abs() <= 1.5 + 1e-5).all())
        assert_close(s.goal_pos[:, 1:], nominal[1:3].expand(16, 2))  # on the capsule's long axis
        assert_close(s.goal_dist, torch.linalg.vector_norm(s.goal_pos - s.base_pos, dim=-1))
        env.reset()  # a new draw of every start moves the goals with them
        assert_close((env.state.goal_pos[:, 0] - env.state.base_pos[:, 0]).abs(), torch.full((16,), 2.5),
                     atol=1e-5, rtol=0)
    finally:
        env.close()


def test_level_one_has_its_goal_at_the_start_and_table_4_spread():
    env = _env(level=1, n=64)
    try:
        s = env.state
        assert_close(s.goal_pos[:, 0], s.base_pos[:, 0], atol=1e-6, rtol=0)
        assert float(s.base_pos[:, 0].abs().max()) > 0.5  # Table 4's x spread is kept when the goal is near
    finally:
        env.close()


def test_both_frames_end_with_the_goal_in_the_base_frame():
    env = _env(n=4)
    try:
        a_dim, c_dim = frame_dims(goal=True)
        assert (a_dim, c_dim) == (91, 102)
        obs, *_ = env.step(torch.zeros(4, 26))
        assert obs["actor"].shape == (4, 15 * 91) and obs["critic"].shape == (4, 3 * 102)
        s = env.state
        expected = quat_rotate_inverse(s.base_quat, s.goal_pos - s.base_pos)
        newest_actor, newest_critic = obs["actor"][:, -a_dim:], obs["critic"][:, -c_dim:]
        assert_close(newest_actor[:, 88:91], expected)
        assert_close(newest_critic[:, :a_dim], newest_actor)  # the critic starts with the actor's frame
        assert_close(newest_critic[:, 91:94], s.base_lin_vel)  # then Table 1's privileged rows
        assert_close(newest_critic[:, 98:102], s.target_quat)
    finally:
        env.close()


def test_a_frame_without_the_goal_is_refused_and_stabilize_has_none():
    with pytest.raises(ConfigError, match=r"env\.observations\.goal"):
        _env(extra=("observations.goal=false",))
    with pytest.raises(ConfigError, match=r"env\.observations\.goal"):
        astrostab.make_env("stabilize", num_envs=1, overrides=["observations.goal=true"])
    env = astrostab.make_env("stabilize", num_envs=2)
    try:
        assert env.get_observations()["actor"].shape == (2, 15 * 88)
        assert torch.equal(env.state.goal_pos, torch.zeros(2, 3))
    finally:
        env.close()


def test_calm_far_from_the_goal_is_not_success():
    s = allocate(3, 26, IDENTITY, "cpu")
    s.goal_dist[:] = torch.tensor([0.1, 0.15, 0.2])
    calm = term.calm_at_goal(s, lin_vel_min_mps=0.02, attitude_min_rad=0.1, radius_m=0.15)
    assert calm.tolist() == [True, True, False]
    s.lin_speed[0] = 0.03
    assert term.calm_at_goal(s, 0.02, 0.1, 0.15).tolist() == [False, True, False]


def test_approach_command_tracks_cruise_far_and_zero_at_the_goal():
    s = allocate(3, 26, IDENTITY, "cpu")
    s.goal_b[:] = torch.tensor([[2.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    s.goal_dist[:] = torch.linalg.vector_norm(s.goal_b, dim=-1)
    s.base_lin_vel[:] = torch.tensor([[0.3, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    r = rew.approach_vel_exp(s, rate=4.0, cruise_mps=0.3, gain_per_s=0.6)
    assert_close(r, torch.tensor([1.0, math.exp(-4.0 * 0.06), 1.0]))  # at 0.1 m the command is 0.6 * 0.1
    s.base_lin_vel[0] = 0.0  # standing still far from the goal loses the cruise speed's worth
    assert math.isclose(float(rew.approach_vel_exp(s, 4.0, 0.3, 0.6)[0]), math.exp(-1.2), rel_tol=1e-6)


def test_goal_progress_pays_speed_toward_the_goal_only():
    s = allocate(4, 26, IDENTITY, "cpu")
    s.goal_b[:] = torch.tensor([[2.0, 0.0, 0.0], [2.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    s.goal_dist[:] = torch.linalg.vector_norm(s.goal_b, dim=-1)
    s.base_lin_vel[:] = torch.tensor([[0.15, 0.1, 0.0], [0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.3, 0.0, 0.0]])
    r = rew.goal_progress(s, cruise_mps=0.3, radius_m=0.15)
    # half the cruise toward it (the sideways part earns nothing), still, away (clipped), inside the radius
    assert_close(r, torch.tensor([0.5, 0.0, -1.0, 0.0]))


def test_zero_policy_succeeds_only_where_the_goal_is_at_the_start():
    for level, expect in ((1, True), (6, False)):
        env = _env(level=level, n=8, extra=("terminations.episode_length_steps=300",))
        try:
            ended = torch.zeros(8, dtype=torch.bool)
            success = torch.zeros(8, dtype=torch.bool)
            for _ in range(300):
                _, _, dones, _ = env.step(torch.zeros(8, 26))
                first = dones & ~ended
                success |= first & (env.reason == 0)
                ended |= dones
            assert bool(ended.all())
            assert bool(success.all()) if expect else not bool(success.any())
        finally:
            env.close()


def test_state_dict_keeps_the_goals():
    env = _env(n=4)
    try:
        env.step(torch.zeros(4, 26))
        state = env.state_dict()
        goals = env.state.goal_pos.clone()
        env.reset()
        assert not torch.equal(env.state.goal_pos, goals)
        env.load_state_dict(state)
        assert torch.equal(env.state.goal_pos, goals)
        assert_close(env.state.goal_dist, torch.linalg.vector_norm(goals - env.state.base_pos, dim=-1))
    finally:
        env.close()


def test_held_starts_are_refused_for_a_task_with_a_goal():
    env = _env(n=2)
    try:
        with pytest.raises(ValueError, match="goal"):
            env.hold_starts(torch.zeros(2, env.index.nq, dtype=torch.float64),
                            torch.zeros(2, env.index.nv, dtype=torch.float64))
    finally:
        env.close()


def test_registered_in_gymnasium_and_the_registry():
    assert get_task("traverse").gym_id == astrostab.gym_id("traverse") == "astrostab/Traverse-v0"
    cfg = cpu("traverse")
    assert cfg.env.observations.goal and not cfg.teacher.enabled and cfg.env.terminations.episode_length_steps == 1500
    env = gymnasium.make_vec("astrostab/Traverse-v0", num_envs=2)
    try:
        obs, _ = env.reset(seed=0)
        assert obs["actor"].shape == (2, 15 * 91) and obs["critic"].shape == (2, 3 * 102)
        assert env.single_observation_space["actor"].shape == (15 * 91,)
    finally:
        env.close()


def test_a_goal_beyond_the_limit_is_refused():
    with pytest.raises(ConfigError, match="goal_distance_max_m"):
        _env(extra=("goal.x_limit_m=1.0",))


def test_the_video_frame_draws_the_goal():
    """`astrostab play` and eval videos show the goal: the frame differs from the bare one by a green sphere."""
    import numpy as np

    from astrostab.render import FrameMaker

    env = _env(level=11, n=1, seed=0)
    frames = FrameMaker(env, 160, 120, "follow", fast=True)
    try:
        frames.contacts = False
        qpos, qvel, force = frames.world_state(0)
        bare = frames.render(qpos, [], qvel, force).astype(int)
        marked = frames.render(qpos, [], qvel, force, env.state.goal_pos[0].double().numpy()).astype(int)
        changed = np.abs(marked - bare).sum(axis=-1) > 0
        assert changed.sum() > 50  # the sphere covers pixels
        greener = (marked[..., 1] - marked[..., 0])[changed].mean() > (bare[..., 1] - bare[..., 0])[changed].mean()
        assert greener
    finally:
        frames.close()
        env.close()
