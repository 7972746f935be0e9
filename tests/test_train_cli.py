"""The pipeline as commands: train smoke test, resume continuity, eval JSON and determinism, CLI errors."""

from __future__ import annotations

import json

import pytest
import torch

from astrostab.cli import main
from astrostab.tasks import make_env
from astrostab.train.checkpoint import checkpoints_in, load_checkpoint

TINY = ["--set", "runner.num_steps_per_env=8", "--set", "runner.save_interval=1", "--num-envs", "4"]


def _train(run_dir, iterations, *extra, preset="paper"):
    return main(["train", "--preset", preset, "--seed", "3", "--iterations", str(iterations), "--run-dir",
                 str(run_dir), *TINY, *extra])


def _rows(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_train_smoke_writes_checkpoints_config_and_finite_metrics(tmp_path):
    run = tmp_path / "run"
    assert _train(run, 2) == 0
    assert [p.name for p in checkpoints_in(run)] == ["model_0.pt", "model_1.pt"]
    payload = load_checkpoint(run / "model_1.pt")
    assert payload["iter"] == 2 and "curriculum" in payload["env_state"]
    rows = _rows(run)
    assert [r["iteration"] for r in rows] == [0, 1]
    assert all(torch.isfinite(torch.tensor(list(r["losses"].values()))).all() for r in rows)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["runner"]["num_envs"] == 4 and cfg["runner"]["seed"] == 3
    assert (run / "git_commit.txt").read_text().strip()
    assert not list(run.glob(".*.tmp")), "no temporary checkpoint files left behind"


@pytest.mark.parametrize("preset", ["cpu", "paper"])  # paper: episodes end (and envs reset) inside the run
def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path, preset):
    straight, split = tmp_path / "straight", tmp_path / "split"
    assert _train(straight, 4, preset=preset) == 0
    assert _train(split, 2, preset=preset) == 0
    assert main(["train", "--resume", str(split), "--iterations", "4"]) == 0
    assert [r["iteration"] for r in _rows(split)] == [0, 1, 2, 3]
    steps = [r["env_steps"] for r in _rows(split)]
    assert steps == sorted(steps) and steps[-1] == 4 * 4 * 8, "env steps continue across the resume"
    walls = [r["wall_s"] for r in _rows(split)]
    assert walls == sorted(walls), "the clock continues across the resume"
    assert "(resumed)" in (split / "git_commit.txt").read_text()
    a, b = load_checkpoint(straight / "model_3.pt"), load_checkpoint(split / "model_3.pt")
    for key in ("actor_state_dict", "critic_state_dict"):
        for name, tensor in a[key].items():
            assert torch.equal(tensor, b[key][name]), f"{key}.{name} differs after resume"
    assert a["env_state"]["curriculum"] == b["env_state"]["curriculum"]
    assert torch.equal(a["env_state"]["sim_state"], b["env_state"]["sim_state"])
    for key, value in a["env_state"].items():  # filter state, start targets, dwell windows: every buffer
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, b["env_state"][key]), f"env_state.{key} differs after resume"


def test_resume_applies_a_new_fixed_learning_rate(tmp_path):
    run = tmp_path / "run"
    fixed = ["--set", "ppo.schedule=fixed", "--set", "ppo.learning_rate=1e-4"]
    assert _train(run, 2, *fixed) == 0
    assert main(["train", "--resume", str(run), "--iterations", "3", "--set", "ppo.learning_rate=3e-5"]) == 0
    # rsl_rl's load restores the saved optimizer's 1e-4; the override must win
    assert [r["learning_rate"] for r in _rows(run)] == [1e-4, 1e-4, 3e-5]


def test_std_anneal_schedule_sets_the_rollout_std_each_iteration(tmp_path):
    from astrostab.train.config import PolicyCfg, scheduled_std

    cfg = PolicyCfg(init_std=0.3, final_std=0.1, std_anneal_iterations=4)
    assert [round(scheduled_std(cfg, i), 6) for i in (0, 2, 4, 9)] == [0.3, 0.2, 0.1, 0.1]
    assert scheduled_std(PolicyCfg(), 5) is None, "final_std 0 leaves the std to PPO"
    run = tmp_path / "run"
    anneal = ["--set", "policy.init_std=0.3", "--set", "policy.final_std=0.1",
              "--set", "policy.std_anneal_iterations=2"]
    assert _train(run, 3, *anneal) == 0
    # the logged std is the one each iteration collected with
    assert [round(r["action_std"], 6) for r in _rows(run)] == [0.3, 0.2, 0.1]
    assert all(r["learning_rate"] > 0 for r in _rows(run))


def test_std_cap_follows_the_levels_velocity_threshold(tmp_path, capsys):
    from astrostab.train.config import PolicyCfg, scheduled_std

    cfg = PolicyCfg(init_std=0.3, final_std=0.2, std_anneal_iterations=4, std_lin_vel_ratio=5.0)
    assert scheduled_std(cfg, 4, 0.04) == pytest.approx(0.2), "level 8 (v_min 0.04): the cap 0.2 does not bind"
    assert scheduled_std(cfg, 4, 0.01) == pytest.approx(0.05), "level 9 (v_min 0.01): capped at 5 x 0.01"
    assert scheduled_std(cfg, 0, 0.25) == pytest.approx(0.3)
    run = tmp_path / "run"
    sets = ["--set", "policy.init_std=0.3", "--set", "policy.final_std=0.2", "--set", "policy.std_lin_vel_ratio=5",
            "--set", "env.curriculum.start_level=9"]
    assert _train(run, 2, *sets) == 0
    assert [round(r["action_std"], 6) for r in _rows(run)] == [0.05, 0.05]
    # a cap on a learned std is a config error naming both keys
    assert main(["train", "--preset", "cpu", "--set", "policy.final_std=0", "--set", "policy.std_lin_vel_ratio=5",
                 "--iterations", "1", "--run-dir", str(tmp_path / "bad")]) != 0
    err = capsys.readouterr().err
    assert "policy.std_lin_vel_ratio" in err and "policy.final_std" in err


def test_learning_rate_follows_the_std_cap(tmp_path, capsys):
    from astrostab.train.config import PolicyCfg, scheduled_learning_rate

    cfg = PolicyCfg(init_std=0.3, final_std=0.2, std_anneal_iterations=4, std_lin_vel_ratio=5.0,
                    std_cap_scales_lr=True)
    assert scheduled_learning_rate(cfg, 1e-4, 4, 0.04) == pytest.approx(1e-4), "level 8: the cap does not bind"
    assert scheduled_learning_rate(cfg, 1e-4, 4, 0.01) == pytest.approx(2.5e-5), "level 9: 1e-4 x 0.05 / 0.2"
    run = tmp_path / "run"
    sets = ["--set", "ppo.schedule=fixed", "--set", "ppo.learning_rate=1e-4", "--set", "policy.init_std=0.3",
            "--set", "policy.final_std=0.2", "--set", "policy.std_lin_vel_ratio=5",
            "--set", "policy.std_cap_scales_lr=true", "--set", "env.curriculum.start_level=9"]
    assert _train(run, 2, *sets) == 0
    rows = _rows(run)
    assert [round(r["action_std"], 6) for r in rows] == [0.05, 0.05]
    uncapped = [0.3, 0.3 - 0.1 / 100]  # paper(): PolicyCfg's 100-iteration anneal
    assert [r["learning_rate"] for r in rows] == pytest.approx([1e-4 * 0.05 / u for u in uncapped])
    # it scales a fixed rate: with the adaptive schedule it is a config error naming both keys
    assert main(["train", "--preset", "cpu", "--set", "ppo.schedule=adaptive", "--set", "ppo.critic_learning_rate=0",
                 "--iterations", "1", "--run-dir", str(tmp_path / "bad")]) != 0
    err = capsys.readouterr().err
    assert "policy.std_cap_scales_lr" in err and "ppo.schedule" in err


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    run = tmp_path_factory.mktemp("ck")
    assert _train(run, 1) == 0
    return run / "model_0.pt"


def test_eval_json_schema_and_determinism(tmp_path, checkpoint, capsys):
    args = ["eval", "--checkpoint", str(checkpoint), "--seeds", "42", "603", "--episodes", "2", "--level", "1",
            "--record", str(tmp_path / "rec")]
    assert main([*args, "--json", str(tmp_path / "a.json")]) == 0
    assert main([*args, "--json", str(tmp_path / "b.json")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    assert a == json.loads((tmp_path / "b.json").read_text())
    assert list(a) == ["level", "final_level", "thresholds", "init_ranges", "policy", "seeds"]
    assert a["level"] == 1 and a["final_level"] is False and a["policy"] == "trained"
    for seed in ("42", "603"):
        s = a["seeds"][seed]
        assert s["episodes"] == 2 and s["success_rate"] == s["successes"] / 2
        assert sum(s["reasons"].values()) == 2
    import numpy as np

    ep = np.load(tmp_path / "rec" / "seed_42" / "episode_000.npz")
    t = ep["t"].shape[0]
    assert ep["base_quat"].shape == (t, 4) and ep["joint_pos"].shape == (t, 26) and ep["target_quat"].shape == (4,)
    assert ep["base_lin_vel"].shape == ep["base_ang_vel"].shape == ep["base_pos"].shape == (t, 3)
    assert str(ep["reason"]) in a["seeds"]["42"]["reasons"]
    out = capsys.readouterr().out
    assert "seed" in out and "42" in out


def test_zero_policy_baseline_runs(tmp_path, checkpoint):
    assert main(["eval", "--checkpoint", str(checkpoint), "--seeds", "42", "--episodes", "3", "--level", "1",
                 "--policy", "zero", "--json", str(tmp_path / "z.json")]) == 0
    z = json.loads((tmp_path / "z.json").read_text())
    # level 1 starts inside its thresholds and the zero policy holds still: it must succeed
    assert z["policy"] == "zero" and z["seeds"]["42"]["success_rate"] == 1.0


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda p: None, "does not exist"),
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: p.write_bytes(b"PK\x03\x04" + b"\x00" * 64), "corrupt"),
        (lambda p: p.write_bytes(bytes(range(256)) * 8), "unknown format"),
    ],
)
def test_cli_bad_checkpoint_is_one_line_and_nonzero(tmp_path, capsys, make, needle):
    path = tmp_path / "model_0.pt"
    make(path)
    assert main(["eval", "--checkpoint", str(path)]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and needle in err


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--num-envs", "many"],
        ["eval"],
        ["eval", "--checkpoint", "x.pt", "--level", "hard"],
        ["train", "--set", "ppo.gamma=2"],
        ["train", "--set", "nope.key=1"],
        ["frobnicate"],
    ],
)
def test_cli_bad_flags_are_one_line_and_nonzero(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    assert code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err


def test_ship_card_names_every_commit_and_the_episodes_evaluated(tmp_path, checkpoint):
    from astrostab.train.ship import ship

    (checkpoint.parent / "git_commit.txt").write_text("aaa111\nbbb222 (resumed)\n")
    ev = {"level": 2, "seeds": {"42": {"episodes": 7, "successes": 3, "success_rate": 3 / 7}}}
    zero = {"level": 2, "seeds": {"42": {"episodes": 7, "successes": 1, "success_rate": 1 / 7}}}
    (tmp_path / "ev.json").write_text(json.dumps(ev))
    (tmp_path / "zero.json").write_text(json.dumps(zero))
    _, card = ship(checkpoint, tmp_path / "p.pt", tmp_path / "ev.json", tmp_path / "zero.json")
    text = card.read_text()
    assert "commit `aaa111`, `bbb222 (resumed)`" in text
    assert "7 deterministic runs per seed" in text and "| 42 | 43% (3/7) | 14% |" in text


@pytest.mark.parametrize("name", ["demo", "policies/reorient.pt"])
def test_shipped_policy_loads_with_a_complete_config(name):
    """`make demo` loads it: a key added to the config since it was shipped must be filled in the file,
    not warned about on every demo (the weights stay as shipped)."""
    import warnings

    from astrostab.cli import _shipped
    from astrostab.robot import ASSETS
    from astrostab.train.policy import load_policy

    path = _shipped("stabilize") if name == "demo" else ASSETS / name
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, _, payload = load_policy(path)
    stored = json.loads(path.with_suffix(".json").read_text())
    assert stored == json.loads(json.dumps(payload["config"])), "the .json beside it is the checkpoint's config"


def test_actor_output_gain_zero_starts_at_the_action_maps_centre():
    from astrostab.tasks import cpu, make_env
    from astrostab.train.runner import Runner

    cfg = cpu()
    cfg.runner.num_envs, cfg.policy.actor_output_gain = 4, 0.0
    env = make_env(cfg=cfg.env, num_envs=4, seed=0)
    try:
        runner = Runner(env, cfg, log_dir=None)
        obs = env.get_observations()
        with torch.no_grad():
            assert torch.equal(runner.alg.actor(obs), torch.zeros(4, 26)), "the untrained mean is action 0"
            cfg.policy.actor_output_gain = 1.0
            assert runner.alg.actor.mlp[-1].weight.abs().sum() == 0
            default = Runner(env, cfg, log_dir=None)
            assert float(default.alg.actor(obs).abs().max()) > 1e-3, "rsl_rl's init is not action 0"
    finally:
        env.close()


def _actor_weights(payload):
    return {k: v for k, v in payload["actor_state_dict"].items() if k.startswith("mlp.")}


def test_train_without_flags_is_the_stabilize_cpu_recipe(tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--seed", "3", "--iterations", "1", "--run-dir", str(run), *TINY]) == 0
    payload = load_checkpoint(run / "model_0.pt")
    assert payload["config"]["task"] == "stabilize" and payload["config"]["runner"]["max_iterations"] == 1
    groups = payload["optimizer_state_dict"]["param_groups"]
    assert [g["lr"] for g in groups][1] == 1e-3, "the critic steps in its own group at 1e-3"
    assert payload["env_state"]["curriculum"]["level"] >= 9, "the preset's curriculum starts at level 9"


def test_critic_learning_rate_gets_its_own_group_and_survives_resumes(tmp_path, capsys):
    run = tmp_path / "run"
    fixed = ["--set", "ppo.schedule=fixed", "--set", "ppo.learning_rate=1e-4"]
    assert _train(run, 1, *fixed) == 0  # one group, as rsl_rl builds it
    assert len(load_checkpoint(run / "model_0.pt")["optimizer_state_dict"]["param_groups"]) == 1
    # switched on at a resume: the saved moments are split into actor and critic groups
    assert main(["train", "--resume", str(run), "--iterations", "2", "--set", "ppo.critic_learning_rate=3e-3"]) == 0
    groups = load_checkpoint(run / "model_1.pt")["optimizer_state_dict"]["param_groups"]
    assert [g["lr"] for g in groups] == [1e-4, 3e-3]
    n_actor = len(_actor_weights(load_checkpoint(run / "model_1.pt")))
    assert len(groups[0]["params"]) >= n_actor and len(groups[1]["params"]) > 0
    # and off again: merged back into one group at the actor's rate
    assert main(["train", "--resume", str(run), "--iterations", "3", "--set", "ppo.critic_learning_rate=0"]) == 0
    groups = load_checkpoint(run / "model_2.pt")["optimizer_state_dict"]["param_groups"]
    assert [g["lr"] for g in groups] == [1e-4]
    # the adaptive schedule writes one rate into every group: a config error naming both keys
    assert _train(tmp_path / "bad", 1, "--set", "ppo.critic_learning_rate=1e-3") != 0
    err = capsys.readouterr().err
    assert "ppo.critic_learning_rate" in err and "ppo.schedule" in err


def test_critic_learning_rate_moves_the_critic_faster(tmp_path):
    fixed = ["--set", "ppo.schedule=fixed", "--set", "ppo.learning_rate=1e-6"]
    slow, fast = tmp_path / "slow", tmp_path / "fast"
    assert _train(slow, 1, *fixed) == 0
    assert _train(fast, 1, *fixed, "--set", "ppo.critic_learning_rate=1e-2") == 0

    def critic(run):
        return {k: v for k, v in load_checkpoint(run / "model_0.pt")["critic_state_dict"].items()
                if k.startswith("mlp.")}

    def actor(run):
        return _actor_weights(load_checkpoint(run / "model_0.pt"))

    a_slow, a_fast = actor(slow), actor(fast)
    assert all(torch.allclose(a_slow[k], a_fast[k]) for k in a_slow), "the actor's rate is unchanged"
    c_slow, c_fast = critic(slow), critic(fast)
    moved = sum((c_fast[k] - c_slow[k]).abs().sum() for k in c_slow)
    assert moved > 1.0, "the critic moved much further at 1e-2 than at 1e-6"


def test_critic_probe_reads_a_training_checkpoint(tmp_path, monkeypatch, capsys):
    """benchmarks/critic_probe.py (P8) runs on a training checkpoint and prints V against the return."""
    import runpy
    import sys
    from pathlib import Path

    run = tmp_path / "run"
    assert _train(run, 1) == 0
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "critic_probe.py"
    monkeypatch.setattr(sys, "argv", ["critic_probe.py", "--checkpoint", str(run / "model_0.pt"), "--level", "1",
                                      "--envs", "2"])
    runpy.run_path(str(script), run_name="__main__")
    out = capsys.readouterr().out
    assert "explained variance" in out and "mean V" in out


def test_stored_transition_keeps_the_observation_the_action_was_taken_on():
    """An env that resets in the step after `act` must not change the observation rsl_rl stores for that step
    (the frame stacks' views share frames with the next window, which a reset zeroes)."""
    import contextlib
    import io

    from astrostab.tasks import cpu
    from astrostab.train.runner import Runner

    cfg = cpu("stabilize")
    cfg.runner.num_envs, cfg.runner.num_steps_per_env = 4, 4
    env = make_env(cfg=cfg.env, num_envs=4, seed=0)
    with contextlib.redirect_stdout(io.StringIO()):
        alg = Runner(env, cfg, log_dir=None).alg
    obs = env.get_observations()
    with torch.inference_mode():
        for step in range(2):
            if step == 1:
                env.episode_length_buf[:2] = env.max_episode_length - 1  # envs 0 and 1 time out in this step
            seen = obs.clone()
            actions = alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            alg.process_env_step(obs, rewards, dones, extras)
            for group in ("actor", "critic"):
                assert torch.equal(alg.storage.observations[group][step], seen[group]), (step, group)
    assert dones[:2].all() and not dones[2:].any()
    env.close()
