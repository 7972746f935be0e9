"""Environment contract: shapes, frame order, determinism, randomized starts, faults, rsl_rl."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

import astrostab
from astrostab.envs.observations import ACTOR_FRAME_DIM, CRITIC_FRAME_DIM, actor_frame
from astrostab.envs.terminations import REASONS
from astrostab.tasks.recipes import paper_env as paper


def _random_actions(n, gen, std=0.3):
    return (torch.randn(n, 26, generator=gen) * std).clamp(-1, 1)


@pytest.fixture
def env():
    e = astrostab.make_env(num_envs=8, seed=3)
    yield e
    e.close()


def test_observation_sizes_1320_and_297(env):
    obs = env.get_observations()
    assert obs["actor"].shape == (8, 15 * 88) == (8, 1320)
    assert obs["critic"].shape == (8, 3 * 99) == (8, 297)
    obs, rew, dones, extras = env.step(torch.zeros(8, 26))
    assert obs["actor"].dtype == torch.float32 and rew.shape == (8,) and dones.shape == (8,)
    assert extras["time_outs"].shape == (8,)


def test_frames_are_stacked_oldest_to_newest_and_cleared_on_reset(env):
    obs = env.get_observations()
    # after reset only the newest frame is filled
    assert torch.all(obs["actor"][:, : -ACTOR_FRAME_DIM] == 0)
    assert torch.all(obs["critic"][:, : -CRITIC_FRAME_DIM] == 0)
    gen = torch.Generator().manual_seed(0)
    env.cfg.terminations.episode_length_steps = 10_000  # no resets in this test
    prev = env.get_observations()["actor"].clone()
    for _ in range(3):
        obs, _, dones, _ = env.step(_random_actions(8, gen))
        live = ~dones
        a = obs["actor"]
        # the old newest frame moved one slot towards the front
        torch.testing.assert_close(a[live, -2 * ACTOR_FRAME_DIM : -ACTOR_FRAME_DIM], prev[live, -ACTOR_FRAME_DIM:])
        expected = actor_frame(env.state, torch.zeros(8, ACTOR_FRAME_DIM), env.joint_nominal)
        torch.testing.assert_close(a[:, -ACTOR_FRAME_DIM:], expected)
        prev = a.clone()


def _trajectory(seed, steps=100, n=4):
    e = astrostab.make_env(num_envs=n, seed=seed)
    gen = torch.Generator().manual_seed(123)
    out = [e.get_observations()["actor"].clone()]
    for _ in range(steps):
        obs, _, _, _ = e.step(_random_actions(n, gen))
        out.append(obs["actor"].clone())
    e.close()
    return torch.stack(out)


def test_same_seed_identical_different_seed_different():
    a, b, c = _trajectory(7), _trajectory(7), _trajectory(8)
    assert torch.equal(a, b)
    assert not torch.allclose(a[0], c[0])


def test_same_result_with_one_and_two_threads():
    def run(threads):
        cfg = paper()
        cfg.sim.num_threads = threads
        e = astrostab.make_env(num_envs=6, seed=1, cfg=cfg)
        gen = torch.Generator().manual_seed(0)
        for _ in range(30):
            obs, _, _, _ = e.step(_random_actions(6, gen))
        e.close()
        return obs["critic"].clone()

    assert torch.equal(run(1), run(2))


def _quat_axis_angle(q):
    w, v = q[:, 0], q[:, 1:]
    return 2 * np.arccos(np.clip(np.abs(w), 0, 1)), v


@pytest.mark.parametrize("level", [1, "final"])
def test_randomized_starts_within_table4_and_level_ranges(level):
    e = astrostab.make_env(num_envs=512, seed=0)
    e.curriculum.pin(level)
    e.reset()
    p = e.curriculum.params
    qpos, qvel = e.sim.qpos.numpy(), e.sim.qvel.numpy()
    nominal = e.nominal_qpos.numpy()
    assert np.all(np.abs(qpos[:, 0] - nominal[0]) <= 1.0)
    dyz = qpos[:, 1:3] - nominal[1:3]
    assert np.all(dyz >= -0.1 - 1e-12) and np.all(dyz <= 0.05 + 1e-12)
    assert np.all(np.abs(qpos[:, 7:] - nominal[7:]) <= 0.1 + 1e-12)
    angle, vec = _quat_axis_angle(qpos[:, 3:7])
    assert np.all(np.count_nonzero(np.abs(vec) > 1e-12, axis=1) <= 1), "one Euler axis per reset"
    axis = np.argmax(np.abs(vec), axis=1)
    assert np.all(angle <= np.deg2rad(np.asarray(p.euler_range_deg))[axis] + 1e-9)
    assert len(set(axis.tolist())) == 3
    assert np.all(np.abs(qvel[:, 0:3]) <= np.asarray(p.lin_vel_range_mps) + 1e-12)
    assert np.all(np.abs(qvel[:, 3:6]) <= 0.05 + 1e-12)
    assert np.all(qvel[:, 6:] == 0)
    # independent check: no start touches the capsule
    model, data = e.model, mujoco.MjData(e.model)
    for i in range(0, 512, 4):
        data.qpos[:] = qpos[i]
        mujoco.mj_forward(model, data)
        bodies = {model.geom_bodyid[c.geom1] for c in data.contact[: data.ncon]} | {
            model.geom_bodyid[c.geom2] for c in data.contact[: data.ncon]
        }
        assert 0 not in bodies, f"start {i} touches the capsule"
    e.close()


def test_nan_actions_are_rejected_as_policy_error(env):
    a = torch.zeros(8, 26)
    a[2, 5] = float("nan")
    with pytest.raises(ValueError, match="from the policy"):
        env.step(a)
    a[2, 5] = float("inf")
    with pytest.raises(ValueError, match="from the policy"):
        env.step(a)


def test_nan_in_one_world_resets_only_that_world():
    def run(inject):
        e = astrostab.make_env(num_envs=6, seed=5)
        gen = torch.Generator().manual_seed(9)
        for _ in range(5):
            e.step(_random_actions(6, gen))
        if inject:
            e.sim.state[3, e.index.qvel.start + 8] = float("nan")
        obs, rew, dones, _ = e.step(_random_actions(6, gen))
        snap = (e.sim.state.copy(), obs["critic"].clone(), rew.clone(), dones.clone(), e.reason.clone())
        after = []
        for _ in range(100):
            obs, rew, _, _ = e.step(_random_actions(6, gen))
            after.append((e.sim.state[3].copy(), rew.clone()))
        e.close()
        return snap, after

    (state, crit, rew, dones, reason), after = run(True)
    (c_state, c_crit, c_rew, _, _), _ = run(False)
    assert bool(dones[3]) and REASONS[int(reason[3])] == "diverged"
    others = [0, 1, 2, 4, 5]
    assert np.array_equal(state[others], c_state[others])
    assert torch.equal(crit[others], c_crit[others]) and torch.equal(rew[others], c_rew[others])
    assert torch.isfinite(rew).all()
    assert all(np.isfinite(s).all() and torch.isfinite(r).all() for s, r in after)


def test_huge_velocity_divergence_resets_only_that_world():
    e = astrostab.make_env(num_envs=4, seed=2)
    e.sim.state[1, e.index.qvel.start + 6 : e.index.qvel.stop] = 1e12
    obs, rew, dones, _ = e.step(torch.zeros(4, 26))
    assert bool(dones[1]) and REASONS[int(e.reason[1])] == "diverged"
    assert not bool(dones[[0, 2, 3]].any())
    assert torch.isfinite(rew).all() and torch.isfinite(obs["actor"]).all()
    e.close()


def test_time_out_is_reported_separately(env):
    env.episode_length_buf[:] = env.max_episode_length - 1
    env.stable_steps[:] = 0
    _, _, dones, extras = env.step(torch.zeros(8, 26))
    to = extras["time_outs"]
    reasons = [REASONS[int(r)] for r in env.reason]
    assert all((r == "time_out") == bool(t) for r, t in zip(reasons, to, strict=True))
    assert bool(dones[to].all()) and int(to.sum()) > 0


def test_success_is_not_won_at_t0():
    # level 1 thresholds (0.25 m/s, 12 deg) hold at every start, yet the dwell window must pass first
    e = astrostab.make_env(num_envs=16, seed=0)
    for step in range(e.dwell_steps - 1):
        e.step(torch.zeros(16, 26))
        assert e.termination_counts["success"] == 0, f"success after {step + 1} steps"
    e.close()


def test_episode_logs_per_term_sums_and_reasons():
    e = astrostab.make_env(num_envs=8, seed=0)
    e.episode_length_buf[:] = e.max_episode_length - 1
    _, _, dones, extras = e.step(torch.zeros(8, 26))
    log = extras["log"]
    assert bool(dones.all())
    for name in ("lin_vel_exp", "ang_vel_exp", "orientation_exp", "joint_extension_exp", "dof_pos_limits",
                 "action_smoothness", "limb_large_contact", "joint_torques", "joint_vel", "joint_acc", "terminal"):
        assert log[f"Episode_Reward/{name}"].shape == (8,)
    for r in REASONS:
        assert f"Episode_Termination/{r}" in log
    assert "Curriculum/level" in log and "Metrics/success_rate_50" in log
    e.close()


def test_curriculum_state_saves_restores_and_pins():
    e = astrostab.make_env(num_envs=4, seed=0)
    e.curriculum.set_level(7)
    state = e.state_dict()
    f = astrostab.make_env(num_envs=4, seed=1)
    f.load_state_dict(state)
    assert f.curriculum.level == 7 and f.curriculum.params == e.curriculum.params
    f.curriculum.pin("final")
    assert f.curriculum.level == f.curriculum.max_level == 21 and f.curriculum.pinned
    e.close()
    f.close()


def test_gymnasium_vector_interface():
    from astrostab.envs.gym import GymVectorEnv

    g = GymVectorEnv(astrostab.make_env(num_envs=3, seed=0), autoreset_mode="same_step")
    obs, _ = g.reset(seed=1)
    assert obs["actor"].shape == (3, 1320) and g.single_action_space.shape == (26,)
    g.env.episode_length_buf[:] = g.env.max_episode_length - 1
    obs, rew, _, trunc, info = g.step(np.zeros((3, 26), np.float32))
    assert rew.shape == (3,) and trunc.any() and info["_final_obs"].any()
    assert info["final_obs"][int(np.flatnonzero(info["_final_obs"])[0])]["actor"].shape == (1320,)
    g.close()


def test_gymnasium_next_step_autoreset_returns_the_last_frame_then_a_fresh_start():
    """Gymnasium's default mode: the ending step returns the terminal observation; the next step returns a
    new episode's first observation with reward 0 and no flags, whatever the action."""
    import gymnasium
    from gymnasium.wrappers.vector import NormalizeObservation

    g = gymnasium.make_vec("astrostab/Stabilize-v0", num_envs=2, seed=0)
    assert g.metadata["autoreset_mode"] is gymnasium.vector.AutoresetMode.NEXT_STEP
    g.reset(seed=1)
    g.unwrapped.env.episode_length_buf[0] = g.unwrapped.env.max_episode_length - 1
    obs, rew, term, trunc, _ = g.step(np.zeros((2, 26), np.float32))
    assert trunc.tolist() == [True, False] and not term.any()
    env = g.unwrapped.env
    assert not np.array_equal(obs["actor"][0], env.get_observations()["actor"][0].numpy()), "the terminal frame"
    obs, rew, term, trunc, _ = g.step(np.ones((2, 26), np.float32))
    assert rew[0] == 0.0 and not trunc[0] and not term[0]
    assert int(env.episode_length_buf[0]) == 0, "a fresh episode, not stepped by the ignored action"
    np.testing.assert_array_equal(obs["critic"][0], env.get_observations()["critic"][0].numpy())
    g.close()
    wrapped = NormalizeObservation(gymnasium.make_vec("astrostab/Reorient-v0", num_envs=2, obs_group="actor"))
    obs, _ = wrapped.reset(seed=0)
    assert obs.shape == (2, 1320)
    wrapped.close()


def test_rsl_rl_runner_trains_two_iterations_on_8_envs(tmp_path):
    from rsl_rl.runners import OnPolicyRunner

    from astrostab.tasks import cpu
    from astrostab.train.config import rsl_rl_dict

    cfg = cpu()
    e = astrostab.make_env(num_envs=8, seed=0, cfg=cfg.env)
    runner = OnPolicyRunner(e, rsl_rl_dict(cfg), log_dir=str(tmp_path), device="cpu")
    before = [p.clone() for p in runner.alg.actor.parameters()]
    runner.learn(2)
    after = list(runner.alg.actor.parameters())
    assert runner.current_learning_iteration == 1
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert all(torch.isfinite(p).all() for p in after)
    e.close()


def test_success_rate_window_is_last_50_episodes(env):
    env.success_history.extend([True] * 60 + [False] * 25)
    assert env.success_rate == pytest.approx(25 / 50)
    assert math.isnan(astrostab.make_env(num_envs=1).success_rate)


def test_observation_acted_on_survives_the_next_step_like_rsl_rl_needs():
    # PPO.act(obs_t) keeps obs_t, env.step() runs, then process_env_step copies obs_t into storage:
    # the tensors behind obs_t must not change in that step (a bug once corrupted the oldest frame)
    e = astrostab.make_env(num_envs=4, seed=0)
    gen = torch.Generator().manual_seed(0)
    for _ in range(20):
        obs = e.get_observations()
        before = {k: v.clone() for k, v in obs.items()}
        e.step(_random_actions(4, gen))
        for k in before:
            assert torch.equal(obs[k], before[k]), f"{k} observation changed under the learner"
    e.close()


def test_final_observation_is_the_terminal_frame_pushed_and_changes_nothing_else():
    """keep_final_obs (Gymnasium, recording) returns the stack as it would be with the terminal frame pushed,
    and the trajectory with it on is bitwise the one with it off."""
    cfg = paper()
    cfg.terminations.episode_length_steps = 4  # time-outs every 4 steps
    envs = [astrostab.make_env(num_envs=4, seed=5, cfg=cfg) for _ in range(2)]
    envs[0].keep_final_obs = True
    gen = torch.Generator().manual_seed(1)
    prev = envs[0].get_observations()["actor"].clone()
    seen = 0
    for _ in range(9):
        a = _random_actions(4, gen)
        (obs0, rew0, done0, ex0), (obs1, rew1, done1, _) = (e.step(a) for e in envs)
        assert torch.equal(obs0["actor"], obs1["actor"]) and torch.equal(obs0["critic"], obs1["critic"])
        assert torch.equal(rew0, rew1) and torch.equal(done0, done1)
        if done0.any():
            ids = done0.nonzero().squeeze(-1)
            final = ex0["final_obs"]["actor"]
            assert torch.equal(final[:, :-ACTOR_FRAME_DIM], prev[ids, ACTOR_FRAME_DIM:])  # history shifted by one
            newest = final[:, -ACTOR_FRAME_DIM:]
            nominal = envs[0].joint_nominal
            assert torch.allclose(newest[:, :26], ex0["final_state"]["joint_pos"] - nominal)
            assert not torch.equal(newest, obs0["actor"][ids, -ACTOR_FRAME_DIM:])  # not the reset frame
            seen += 1
        prev = obs0["actor"].clone()
    assert seen == 2
    for e in envs:
        e.close()


def test_derive_for_all_envs_equals_derive_by_rows():
    """`derive` has a step-path form (all envs, written in place) and a reset form (rows): same values."""
    import copy
    import dataclasses

    from astrostab.envs.state import derive

    env = astrostab.make_env(num_envs=6, seed=2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(40):
        env.step(_random_actions(6, gen, std=0.6))
    env.sim.sensor[:, env.index.limb_found] = [[1.0, 0.0, 2.0, 0.0]] * 6  # contact columns non-zero too
    env.sim.sensor[:, env.index.torso_wall[0]] = 1.0
    rows = copy.deepcopy(env.state)
    derive(env.state, env.sim.qpos, env.sim.qvel, env.sim.sensordata, env.sensor_index)
    derive(rows, env.sim.qpos, env.sim.qvel, env.sim.sensordata, env.sensor_index, torch.arange(6))
    for f in dataclasses.fields(rows):
        assert torch.equal(getattr(env.state, f.name), getattr(rows, f.name)), f.name
    assert bool(env.state.torso_contact.all()) and env.state.limb_contact.sum() == 12
    env.close()


def test_success_gate_advances_only_on_a_complete_cohort_of_new_episodes():
    # ours (curriculum.reward_gate off): the gate reads the first episode every env starts, all ended
    cfg = paper()
    cfg.curriculum.reward_gate = False
    cfg.curriculum.min_success_rate = 0.5
    cfg.curriculum.check_interval_steps = 1
    cfg.curriculum.min_episodes = 1
    env = astrostab.make_env(num_envs=8, seed=0, cfg=cfg)
    zero = torch.zeros(8, 26)
    seen_rate, advanced_at = None, None
    for t in range(600):
        _, _, _, extras = env.step(zero)
        log = extras["log"]
        if "Curriculum/cohort_success_rate" in log:
            seen_rate = log["Curriculum/cohort_success_rate"]
        if "Curriculum/advanced" in log:
            advanced_at = t
            break
    assert advanced_at is not None, "the held-still robot never advanced from level 1"
    assert seen_rate is not None and seen_rate >= 0.5, "advanced without a complete cohort at the gate"
    assert env.curriculum.level == 2 and math.isnan(env.cohort.rate)  # the new level starts a new cohort
    # a checkpointed env continues the same cohort
    state = env.state_dict()
    twin = astrostab.make_env(num_envs=8, seed=0, cfg=cfg)
    twin.load_state_dict(state)
    assert twin.cohort.state_dict()["sampled"].equal(env.cohort.state_dict()["sampled"])
    env.close()
    twin.close()


def test_start_target_attitude_is_each_episodes_start_and_is_saved():
    cfg = paper()
    cfg.target_attitude = "start"
    e = astrostab.make_env(num_envs=16, seed=0, cfg=cfg)
    e.curriculum.pin(9)  # tilts of up to 25 degrees
    e.reset()
    start = torch.from_numpy(e.sim.qpos.numpy()[:, 3:7]).float()
    start = start / start.norm(dim=-1, keepdim=True)
    assert torch.allclose(e.state.target_quat, start, atol=1e-6)
    assert float(e.state.attitude_error.max()) < 1e-3, "dtheta is 0 at reset"
    assert float(e.state.target_quat[:, 0].min()) < math.cos(math.radians(5.0) / 2), "the starts are tilted"
    q_diff = e.get_observations()["actor"][:, -4:]
    assert torch.allclose(q_diff, torch.tensor([1.0, 0, 0, 0]).expand(16, 4), atol=1e-3)
    before = e.state.target_quat.clone()
    e._reset_envs(torch.tensor([3]))
    e._refresh_observations(torch.tensor([3]))
    changed = (e.state.target_quat - before).abs().sum(dim=-1) > 1e-6
    assert changed.tolist() == [i == 3 for i in range(16)], "only the reset world gets a new target"
    f = astrostab.make_env(num_envs=16, seed=1, cfg=cfg)
    f.load_state_dict(e.state_dict())
    assert torch.equal(f.state.target_quat, e.state.target_quat)
    assert torch.allclose(f.state.attitude_error, e.state.attitude_error)
    e.close()
    f.close()


def test_env_state_saved_before_a_reward_term_was_added_still_loads():
    e = astrostab.make_env(num_envs=4, seed=0)
    e.step(torch.zeros(4, 26))
    state = e.state_dict()
    old = state["episode_sums"]
    state["episode_sums"] = torch.cat([old[:-2], old[-1:]])  # as saved without the last added term's row
    f = astrostab.make_env(num_envs=4, seed=0)
    f.load_state_dict(state)
    assert torch.equal(f.episode_sums[:-2], old[:-2]) and torch.equal(f.episode_sums[-1], old[-1])
    assert not f.episode_sums[-2].any()
    e.close()
    f.close()
