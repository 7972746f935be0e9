"""env.compile_mdp: the TorchInductor-compiled step computes what the eager step computes."""

import dataclasses

import pytest
import torch

from astrostab.config import ConfigError
from astrostab.tasks import cpu, make_env, paper


def _pair(preset, num_envs=16, seed=3):
    envs = []
    for compiled in (False, True):
        cfg = preset().env
        cfg.compile_mdp = compiled
        cfg.terminations.episode_length_steps = 50  # time-outs as well as failures within the test
        envs.append(make_env(cfg=cfg, num_envs=num_envs, seed=seed))
    return envs


@pytest.mark.parametrize("preset", [paper, cpu], ids=["paper", "cpu"])
def test_compiled_step_matches_eager(preset):
    """Same seed and actions: observations and rewards agree to float32 rounding, episode ends exactly,
    across resets and a curriculum level change (the thresholds are graph inputs, not constants)."""
    eager, compiled = _pair(preset)
    assert torch.equal(eager.get_observations()["critic"], compiled.get_observations()["critic"])
    gen = torch.Generator().manual_seed(0)
    ends = 0
    with torch.inference_mode():
        for i in range(120):
            if i == 60:
                for e in (eager, compiled):
                    e.curriculum.set_level(e.curriculum.max_level)
            a = torch.randn(16, 26, generator=gen).clamp(-1.0, 1.0)  # wild: episodes end by several reasons
            (oe, re, de, xe), (oc, rc, dc, xc) = eager.step(a), compiled.step(a)
            torch.testing.assert_close(oc["actor"], oe["actor"], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(oc["critic"], oe["critic"], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(rc, re, rtol=1e-5, atol=1e-5)
            assert torch.equal(dc, de) and torch.equal(xc["time_outs"], xe["time_outs"]), f"step {i}"
            assert torch.equal(compiled.reason[dc], eager.reason[de])
            ends += int(de.sum())
    assert ends > 0, "no episode ended: the reset path was not compared"
    assert eager.termination_counts == compiled.termination_counts
    torch.testing.assert_close(compiled.episode_sums, eager.episode_sums, rtol=1e-4, atol=1e-4)


def test_compiled_step_refuses_a_rebound_tensor():
    cfg = cpu().env
    cfg.compile_mdp = True
    env = make_env(cfg=cfg, num_envs=4, seed=0)
    state = env.state
    env.state = dataclasses.replace(state)  # the same tensors in a new holder
    with pytest.raises(RuntimeError, match=r"env.state or env.sim was replaced"), torch.inference_mode():
        env.step(torch.zeros(4, 26))
    env.state = state
    env.stable_steps = env.stable_steps.clone()  # a new tensor the compiled code has never seen
    with pytest.raises(RuntimeError, match=r"stable_steps.*was replaced after compilation"), torch.inference_mode():
        env.step(torch.zeros(4, 26))


def test_evaluation_env_is_eager_whatever_the_run_trained_with():
    """Table 3 figures reproduce bitwise: the eval env ignores the checkpoint's compile_mdp."""
    from astrostab.eval.protocol import make_eval_env

    train = cpu()
    train.env.compile_mdp = True
    env = make_eval_env(train, seed=42, level="final", max_level_reached=0)
    assert env._fused == {} and not env.cfg.compile_mdp
    assert train.env.compile_mdp, "the run's own config is left as it was"


def test_compile_mdp_must_be_a_bool():
    cfg = cpu().env
    cfg.compile_mdp = "yes"
    with pytest.raises(ConfigError, match="compile_mdp"):
        make_env(cfg=cfg, num_envs=2)
