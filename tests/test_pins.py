"""Behaviours pinned before the layout refactor: termination priority, reward assembly, dwell, Gymnasium adapter.

Each test drives the env's own step parts on hand-set batched states, so that a refactor which changes what
they compute fails here even where the physics-level tests stay green.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

import astrostab
from astrostab.envs import rewards as rew
from astrostab.envs import terminations as term
from astrostab.tasks import make_env


@pytest.fixture
def env():
    e = make_env(cfg=_recipe_env(), num_envs=4, seed=3)
    yield e
    e.close()


def _recipe_env():
    """The env config of the shipped stabilize recipe."""
    from astrostab.tasks import cpu

    return cpu().env


def _calm(env) -> None:
    """Put every env in a state that triggers nothing: centred, still, on target, touching nothing."""
    s = env.state
    for name in ("base_pos", "base_lin_vel", "base_ang_vel", "lin_speed", "ang_speed", "attitude_error"):
        getattr(s, name).zero_()
    s.head_contact.zero_()
    s.torso_contact.zero_()
    env.sim.diverged.zero_()
    env.episode_length_buf.fill_(10)
    env.stable_steps.zero_()
    env._ang_window.zero_()


def _reasons(env) -> list[str]:
    return [term.REASONS[i] if i >= 0 else "-" for i in env.reason.tolist()]


def test_failure_beats_success_in_the_same_step_and_only_its_terminal_reward_is_paid(env):
    _calm(env)
    env.stable_steps.fill_(env.dwell_steps - 1)  # this step completes the dwell: success fires in every env
    env.state.head_contact[1] = True  # + collision
    env.state.base_pos[2, 0] = 9.0  # + out of bounds
    env.episode_length_buf[3] = env.max_episode_length - 1  # + the 600th step: success, not time-out
    time_outs, dones = env._evaluate()
    assert _reasons(env) == ["success", "collision", "out_of_bounds", "success"]
    assert dones.all() and not time_outs.any()
    tr = env.cfg.terminal_rewards
    terminal = env.episode_sums[-1].tolist()
    assert terminal == pytest.approx([tr.success, tr.collision, tr.out_of_bounds, tr.success])


def test_time_out_alone_is_a_truncation_with_its_terminal_reward(env):
    _calm(env)
    env.state.lin_speed.fill_(1e-3 + env.curriculum.params.lin_vel_min_mps)  # not calm: no success
    env.episode_length_buf.fill_(env.max_episode_length - 1)
    time_outs, dones = env._evaluate()
    assert time_outs.all() and dones.all()
    assert _reasons(env) == ["time_out"] * 4
    assert env.episode_sums[-1].tolist() == pytest.approx([env.cfg.terminal_rewards.time_out] * 4)


def test_success_lands_exactly_at_the_dwell_th_calm_step(env):
    _calm(env)
    assert env.dwell_steps == 20  # 0.2 s at 100 Hz
    for k in range(1, env.dwell_steps + 1):
        _, dones = env._evaluate()
        assert bool(dones.any()) == (k == env.dwell_steps), f"calm step {k}"
    assert _reasons(env) == ["success"] * 4


def test_reward_assembly_against_a_hand_computed_value():
    cfg = _recipe_env()
    cfg.rewards.joint_vel = 0.0  # a zero-scale term is dropped from the step
    cfg.rewards.lin_vel_rate = 2.0  # kernel parameters are wired from the config
    env = make_env(cfg=cfg, num_envs=2, seed=0)
    try:
        _calm(env)
        s = env.state
        s.lin_speed[:] = torch.tensor([0.1, 0.3])
        s.ang_speed[:] = torch.tensor([0.2, 0.0])
        s.attitude_error[:] = torch.tensor([0.05, 0.0])
        s.limb_wall[:] = torch.tensor([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
        s.joint_vel.fill_(1.0)
        env.sim.diverged[1] = True  # a diverged world earns nothing (and ends with its own reason)
        before = env.episode_sums.clone()
        env._evaluate()
        names = [name for _, name, _, _ in env._terms]
        assert "joint_vel" not in names
        r, dt = cfg.rewards, env.dt
        expected = {
            "lin_vel_exp": r.lin_vel_exp * math.exp(-2.0 * 0.1),
            "ang_vel_exp": r.ang_vel_exp * math.exp(-r.ang_vel_rate * 0.2),
            "orientation_exp": r.orientation_exp * math.exp(-r.orientation_rate * 0.05),
            "limb_wall_contact": r.limb_wall_contact * 2.0,
        }
        rows = {name: rew.ALL_TERMS.index(name) for name in expected}
        for name, value in expected.items():  # mu * dt * r_i, Table 2 with the dt convention
            assert float(env.episode_sums[rows[name], 0] - before[rows[name], 0]) == pytest.approx(value * dt, rel=1e-5)
        total_0 = sum(float(env.episode_sums[i, 0] - before[i, 0]) for i in range(len(rew.ALL_TERMS)))
        assert float(env.rew_buf[0]) == pytest.approx(total_0, rel=1e-6)
        assert float(env.rew_buf[1]) == pytest.approx(cfg.terminal_rewards.diverged)
        assert float((env.episode_sums[:-1, 1] - before[:-1, 1]).abs().sum()) == 0.0
        # Algorithm 1's statistic: each finished episode's mean per-step lin-vel and orientation reward
        env.reason[0] = term.REASONS.index("time_out")
        env.curriculum._sum[:] = 0.0
        sums = env.episode_sums[[rows["lin_vel_exp"], rew.ALL_TERMS.index("orientation_exp")], 0]
        env._finish_episodes(torch.tensor([0]))
        length = float(env.episode_length_buf[0])
        assert length == 11
        np.testing.assert_allclose(env.curriculum._sum, (sums / length).numpy(), rtol=1e-6)
    finally:
        env.close()


def test_gymnasium_adapter_matches_the_wrapped_env_step_for_step():
    from astrostab.envs.gym import GymVectorEnv

    twin = astrostab.make_env("stabilize", num_envs=3, seed=5)
    g = GymVectorEnv(astrostab.make_env("stabilize", num_envs=3, seed=5), autoreset_mode="same_step")
    g.reset(seed=11)
    twin.generator.manual_seed(11)
    twin.reset()
    gen = torch.Generator().manual_seed(0)
    twin.keep_final_obs = True
    saw_end = False
    for t in range(120):
        if t == 60:
            g.env.episode_length_buf[1] = g.env.max_episode_length - 1
            twin.episode_length_buf[1] = twin.max_episode_length - 1
        a = torch.randn(3, 26, generator=gen).mul_(0.3).clamp_(-1, 1)
        obs, r, terminated, truncated, info = g.step(a.numpy())
        t_obs, t_r, t_done, t_extras = twin.step(a)
        np.testing.assert_array_equal(obs["actor"], t_obs["actor"].numpy())
        np.testing.assert_array_equal(r, t_r.numpy())
        tout = t_extras["time_outs"].numpy()
        np.testing.assert_array_equal(truncated, tout)
        np.testing.assert_array_equal(terminated, t_done.numpy() & ~tout)
        if t_done.any():
            saw_end = True
            ids = np.flatnonzero(t_done.numpy())
            assert info["_final_obs"].tolist() == t_done.tolist()
            for j, i in enumerate(ids):  # final_obs per index, not per position among the finished
                np.testing.assert_array_equal(info["final_obs"][i]["actor"], t_extras["final_obs"]["actor"][j].numpy())
    assert saw_end
    g.close()
    twin.close()


def test_gymnasium_reset_seed_is_reproducible():
    from astrostab.envs.gym import GymVectorEnv

    g = GymVectorEnv(astrostab.make_env("stabilize", num_envs=2, seed=0))
    a, _ = g.reset(seed=7)
    g.step(np.zeros((2, 26), np.float32))
    b, _ = g.reset(seed=7)
    c, _ = g.reset(seed=8)
    np.testing.assert_array_equal(a["critic"], b["critic"])
    assert not np.array_equal(a["critic"], c["critic"])
    g.close()


GOLDEN_DIR = Path(__file__).parent / "data"
GOLDEN_KEYS = ("base_pos", "base_quat", "joint_pos")
GOLDEN_EVERY = 10  # every 10th step of each trajectory is kept (~40 KB a policy)


def golden_record(name: str, record_dir: Path) -> dict[str, np.ndarray]:
    """4 final-level episodes of a shipped policy on seed 42: end reasons, lengths, subsampled trajectories."""
    from astrostab.eval.protocol import evaluate
    from astrostab.robot import ASSETS
    from astrostab.train.policy import load_policy

    actor, cfg, _ = load_policy(ASSETS / "policies" / name)
    evaluate(cfg, actor, seeds=(42,), episodes=4, level="final", max_level_reached=1, record_dir=record_dir)
    out: dict[str, np.ndarray] = {}
    for i, f in enumerate(sorted(record_dir.glob("seed_42/*.npz"))):
        d = np.load(f)
        out[f"ep{i}_reason"], out[f"ep{i}_length"] = np.array(str(d["reason"])), np.array(len(d["t"]))
        for k in GOLDEN_KEYS:
            out[f"ep{i}_{k}"] = d[k][::GOLDEN_EVERY].astype(np.float32)
    return out


@pytest.mark.parametrize("name", ["stabilize.pt", "reorient.pt"])
def test_shipped_policies_evaluate_exactly_as_before(name, tmp_path):
    """A refactor must not change what a shipped policy does: the same end reasons at the same steps and the
    same trajectories to 1e-3 (a tolerance, not a hash: MuJoCo's float64 results differ in the last bits
    between CPUs, which a hash of rounded values turned into a failure on another machine).

    Regenerate after a deliberate change (say why in the commit): python tests/test_pins.py"""
    got = golden_record(name, tmp_path)
    want = dict(np.load(GOLDEN_DIR / f"golden_{Path(name).stem}.npz"))
    assert sorted(got) == sorted(want)
    for key in sorted(want):
        if key.endswith(("_reason", "_length")):
            assert got[key] == want[key], (key, got[key], want[key])
        else:
            np.testing.assert_allclose(got[key], want[key], atol=1e-3, err_msg=key)


if __name__ == "__main__":  # write the golden files from the current code
    import tempfile

    GOLDEN_DIR.mkdir(exist_ok=True)
    for policy in ("stabilize.pt", "reorient.pt"):
        with tempfile.TemporaryDirectory() as tmp:
            np.savez_compressed(GOLDEN_DIR / f"golden_{Path(policy).stem}.npz", **golden_record(policy, Path(tmp)))
