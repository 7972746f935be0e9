"""Domain randomization (env.domain): off is bit for bit off, draws scale the defaults, each names what it changes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import astrostab
from astrostab.config import ConfigError
from astrostab.envs.domain import FIELD_SCALES

N, STEPS = 4, 12
PRIMARY = ("body_mass", "body_inertia", "body_ipos", "geom_friction", "actuator_gainprm", "actuator_biasprm",
           "actuator_forcerange", "dof_damping", "jnt_stiffness", "geom_size", "body_pos")


_OPEN: list = []


@pytest.fixture(autouse=True)
def _close_envs():
    yield
    while _OPEN:
        _OPEN.pop().close()


def _env(*overrides: str, n: int = N, seed: int = 5):
    env = astrostab.make_env(num_envs=n, seed=seed, overrides=list(overrides))
    _OPEN.append(env)
    return env


def _rollout(env, steps: int = STEPS, record: bool = False):
    """(observations, sim states) of `steps` steps under fixed random actions; with `record`, the targets and the
    base velocity each sim.step received."""
    gen = torch.Generator().manual_seed(0)
    sent, real_step = [], env.sim.step
    if record:
        def step(targets):
            sent.append((targets.clone(), env.sim.qvel[:, 0:3].clone()))
            return real_step(targets)
        env.sim.step = step
    obs, states = [], []
    for _ in range(steps):
        o, _, _, _ = env.step((torch.randn(env.num_envs, 26, generator=gen) * 0.3).clamp(-1, 1))
        obs.append(o["actor"].clone())
        states.append(env.sim.state.copy())
    return obs, states, sent


def _same(a, b) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a[0], b[0], strict=True)) and all(
        np.array_equal(x, y) for x, y in zip(a[1], b[1], strict=True))


def test_a_zero_width_randomization_is_bit_for_bit_none_and_draws_nothing():
    plain = _env()
    gen0 = plain.domain.generator.get_state()
    ref = _rollout(plain)
    assert torch.equal(plain.domain.generator.get_state(), gen0), "nothing drawn where nothing is on"
    assert plain.sim._models is plain.sim._probe_models, "no per-world models where no field is drawn"
    zero = _env("domain.mass_scale=1,1", "domain.friction_scale=1,1", "domain.kp_scale=1,1",
                "domain.action_delay_steps=0,0", "domain.push_mps=0,0", "domain.push_window_s=0.1,0.2")
    assert _same(_rollout(zero), ref)
    # every field written at a scale of exactly 1 (through the per-world models and mj_setConst): still the same
    forced, plain = _env(), _env()
    forced.domain.scaled = list(FIELD_SCALES)
    forced.reset(), plain.reset()
    assert forced.sim._models is not forced.sim._probe_models
    assert _same(_rollout(forced), _rollout(plain))


def test_scales_come_from_the_defaults_and_a_second_reset_does_not_compound():
    env = _env("domain.mass_scale=1.15,1.15", "domain.friction_scale=0.4,0.6")
    default = env.model
    for _ in range(2):
        env.reset()
        for m in env.sim._models:
            assert np.allclose(m.body_mass, default.body_mass * 1.15, rtol=1e-12, atol=0)
            assert np.allclose(m.body_inertia, default.body_inertia * 1.15, rtol=1e-12, atol=0)
            ratio = m.geom_friction[:, 0] / default.geom_friction[:, 0]
            assert np.all((ratio >= 0.4) & (ratio <= 0.6)) and np.ptp(ratio) < 1e-12, "one draw per world"
            assert np.array_equal(m.geom_friction[:, 1:], default.geom_friction[:, 1:]), "sliding friction only"
    draws = [m.geom_friction[0, 0] for m in env.sim._models]
    assert len(set(draws)) == N, "each world its own draw"


@pytest.mark.parametrize(("override", "changed"), [
    ("domain.mass_scale=1.2,1.2", {"body_mass", "body_inertia"}),
    ("domain.com_offset_m=0.02", {"body_ipos"}),
    ("domain.friction_scale=0.5,0.5", {"geom_friction"}),
    ("domain.kp_scale=0.8,0.8", {"actuator_gainprm", "actuator_biasprm"}),
    ("domain.kd_scale=1.3,1.3", {"actuator_biasprm"}),
    ("domain.torque_limit_scale=0.7,0.7", {"actuator_forcerange"}),
])
def test_each_model_field_randomization_changes_what_it_names_and_nothing_else(override, changed):
    env = _env(override)
    d = env.model
    for m in env.sim._models:
        differs = {f for f in PRIMARY if not np.array_equal(getattr(m, f), getattr(d, f))}
        assert differs == changed, override
    m = env.sim._models[0]
    if "kp" in override:
        assert np.allclose(m.actuator_gainprm[:, 0], 0.8 * d.actuator_gainprm[:, 0])
        assert np.allclose(m.actuator_biasprm[:, 1], 0.8 * d.actuator_biasprm[:, 1])
        assert np.array_equal(m.actuator_biasprm[:, 2], d.actuator_biasprm[:, 2]), "kd untouched"
    if "kd" in override:
        assert np.allclose(m.actuator_biasprm[:, 2], 1.3 * d.actuator_biasprm[:, 2])
    if "com" in override:
        moved = np.nonzero(np.any(m.body_ipos != d.body_ipos, axis=1))[0]
        assert moved.tolist() == [int(d.jnt_bodyid[0])], "the torso's centre of mass only"
        assert np.abs(m.body_ipos - d.body_ipos).max() <= 0.02


def test_a_delay_of_k_steps_sends_each_target_exactly_k_steps_later():
    _, _, plain = _rollout(_env("domain.action_delay_steps=0,0"), record=True)
    _, _, late = _rollout(_env("domain.action_delay_steps=2,2"), record=True)
    nominal = _env().joint_nominal
    for t in range(STEPS):
        if t < 2:
            assert torch.equal(late[t][0], nominal.expand(N, -1)), "the first k steps hold the start target"
        else:
            assert torch.equal(late[t][0], plain[t - 2][0])
    mixed = _env("domain.action_delay_steps=0,3", n=64)
    assert set(mixed.domain.delays.tolist()) == {0, 1, 2, 3}


def test_observation_noise_is_on_the_actors_named_columns_only_and_the_critic_reads_clean_values():
    plain, noisy = _env(), _env("domain.noise_ang_vel_radps=0.05")
    a, b = plain.get_observations(), noisy.get_observations()
    diff = (a["actor"] - b["actor"]).view(N, 15, 88)[:, -1]
    assert torch.equal(a["critic"], b["critic"])
    assert bool((diff[:, 52:55] != 0).all()) and float(diff[:, 52:55].abs().max()) <= 0.05
    diff[:, 52:55] = 0
    assert not bool(diff.any())


def test_a_push_kicks_the_base_velocity_once_by_its_size_at_its_time():
    kw = ("domain.push_mps=0.2,0.2", "domain.push_window_s=0.05,0.05")
    _, _, plain = _rollout(_env(), record=True)
    env = _env(*kw)
    step = int(env.domain.push_step[0])
    assert step == round(0.05 / env.dt) and bool((env.domain.push_step == step).all())
    _, _, pushed = _rollout(env, record=True)
    for t in range(step):
        assert torch.equal(pushed[t][1], plain[t][1]), "nothing before the push"
    kick = pushed[step][1] - plain[step][1]
    assert torch.allclose(kick.norm(dim=1), torch.full((N,), 0.2, dtype=kick.dtype), atol=1e-9)
    assert torch.allclose(kick, env.domain.push_vel.to(kick.dtype), atol=1e-9)


def test_a_resumed_randomized_env_continues_bit_for_bit():
    kw = ("domain.mass_scale=0.8,1.2", "domain.action_delay_steps=0,2", "domain.noise_joint_vel_radps=0.1",
          "domain.push_mps=0.1,0.2", "domain.push_window_s=0.0,0.2")
    a = _env(*kw)
    _rollout(a, steps=5)
    saved = a.state_dict()
    b = _env(*kw, seed=99)
    b.load_state_dict(saved)
    for m, n in zip(a.sim._models, b.sim._models, strict=True):
        assert np.array_equal(m.body_mass, n.body_mass)
    assert _same(_rollout(a), _rollout(b))


def test_model_fields_on_the_warp_backend_and_reversed_ranges_are_one_line_errors():
    with pytest.raises(ConfigError, match=r"env\.domain\.mass_scale.*warp"):
        _env("sim.backend=warp", "domain.mass_scale=0.9,1.1")
    with pytest.raises(ConfigError, match=r"domain\.kp_scale.*low <= high"):
        _env("domain.kp_scale=1.2,0.8")


def test_a_random_axis_tilt_keeps_every_start_value_and_the_tilt_angle_of_the_one_axis_draw():
    from astrostab.envs.config import RandomizationCfg
    from astrostab.envs.math import quat_angle_diff
    from astrostab.envs.randomization import sample_starts

    env = _env()
    env.curriculum.pin("final")
    args = (env.nominal_qpos, env.joint_lower, env.joint_upper)
    a, va, _ = sample_starts(torch.Generator().manual_seed(1), 256, *args, RandomizationCfg(), env.curriculum.params)
    b, vb, _ = sample_starts(torch.Generator().manual_seed(1), 256, *args, RandomizationCfg(tilt_axis="random"),
                             env.curriculum.params)
    assert torch.equal(a[:, :3], b[:, :3]) and torch.equal(a[:, 7:], b[:, 7:]) and torch.equal(va, vb)
    upright = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand(256, 4)
    assert torch.allclose(quat_angle_diff(a[:, 3:7], upright), quat_angle_diff(b[:, 3:7], upright), atol=1e-9)
    axes = b[:, 4:7] / b[:, 4:7].norm(dim=1, keepdim=True)
    assert float(((axes.abs() > 0.2).sum(1) >= 2).float().mean()) > 0.5, "most tilts mix the Euler axes"
