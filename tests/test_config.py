"""Typed config validation: presets, CLI overrides, from_dict round trips, and fail-before-sim."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

import astrostab.envs.env as env_module
from astrostab.config import ConfigError, apply_overrides, from_dict, to_dict, validate
from astrostab.envs.config import EnvCfg, SimCfg
from astrostab.tasks import make_env
from astrostab.tasks import recipes as stabilize

# ---------------------------------------------------------------- presets


@pytest.mark.parametrize("preset", ["paper", "cpu"])
@pytest.mark.parametrize("task", ["stabilize", "reorient"])
def test_every_task_offers_every_preset_and_make_env_accepts_it(task, preset):
    import astrostab
    from astrostab.tasks import get_task

    cfg = get_task(task).train_cfg(preset)
    assert isinstance(cfg.env, EnvCfg) and cfg.task == task
    assert validate(cfg) is cfg
    env = astrostab.make_env(task, num_envs=1, preset=preset)
    assert env.cfg == cfg.env and env.mdp is get_task(task).mdp
    env.close()


def test_unknown_task_or_preset_is_one_clear_error():
    import astrostab

    with pytest.raises(ValueError, match="unknown task 'walk'; known tasks"):
        astrostab.make_env("walk")
    with pytest.raises(ValueError, match="unknown preset 'fast' for task 'stabilize'; known presets"):
        astrostab.make_env("stabilize", preset="fast")


def test_removed_keys_load_at_their_default_and_fail_otherwise():
    """A config saved before options were retired loads when it held them at what the code now does."""
    from astrostab.tasks import paper
    from astrostab.train.config import REMOVED_KEYS, load_train_cfg

    old = to_dict(paper())
    del old["task"]
    old["env"]["target_attitude"] = "fixed"  # before tasks: the upright target is task reorient
    old["env"]["target_quat"] = [1.0, 0.0, 0.0, 0.0]
    old["env"]["rewards"]["action_magnitude"] = 0.0
    old["ppo"]["autocast"] = "off"
    assert load_train_cfg(old).task == "reorient"
    old["env"]["target_attitude"] = "start"
    assert load_train_cfg(old).task == "stabilize"
    old["ppo"]["autocast"] = "bf16"
    with pytest.raises(ConfigError, match=r"config key 'ppo\.autocast' = 'bf16' was removed"):
        load_train_cfg(old)
    assert "policy.actor_anchor_decay" in REMOVED_KEYS
    old["ppo"]["autocast"] = "off"
    for order in ("task", "feedback_first"):  # the stage's order, now always the feedback first
        old["teacher"].update(order=order, loop_refine=False)
        assert load_train_cfg(old).teacher.enabled is False
    old["teacher"]["order"] = "table_first"
    with pytest.raises(ConfigError, match=r"config key 'teacher\.order' = 'table_first' was removed"):
        load_train_cfg(old)


def test_a_config_saved_before_the_cone_key_keeps_the_pyramidal_cone():
    """The scene had pyramidal cones before `env.sim.cone`: an old run resumes and evaluates on its physics."""
    from astrostab.tasks import cpu
    from astrostab.train.config import load_train_cfg

    assert cpu().env.sim.cone == "elliptic"
    old = to_dict(cpu())
    del old["env"]["sim"]["cone"]
    assert load_train_cfg(old).env.sim.cone == "pyramidal"
    old["env"]["sim"]["cone"] = "elliptic"
    assert load_train_cfg(old).env.sim.cone == "elliptic"


def test_presets_are_fresh_copies():
    a, b = stabilize.paper_env(), stabilize.paper_env()
    a.sim.substeps = 5
    a.rewards.lin_vel_exp = 0.0
    assert b.sim.substeps == 10
    assert b.rewards.lin_vel_exp == 1.6
    assert stabilize.paper_env().sim.substeps == 10


def test_paper_preset_values():
    cfg = stabilize.paper_env()
    assert (cfg.sim.timestep_s, cfg.sim.substeps) == (0.001, 10)  # 1 kHz PD, 100 Hz policy
    assert (cfg.observations.actor_frames, cfg.observations.critic_frames) == (15, 3)  # Table 8
    assert cfg.terminations.episode_length_steps == 600  # Table 8
    assert cfg.actions.mode == "absolute"  # eq. (4)
    tr = cfg.terminal_rewards  # Section 4
    assert (tr.success, tr.collision, tr.out_of_bounds, tr.overspeed, tr.orientation_deviation, tr.time_out) == (
        130.0,
        -15.0,
        -15.0,
        -10.0,
        -15.0,
        -10.0,
    )


# ---------------------------------------------------------------- apply_overrides


def test_override_applies_and_copies():
    base = stabilize.paper_env()
    cfg = apply_overrides(base, ["sim.substeps=5", "rewards.lin_vel_exp=2", "curriculum.eta=0.5,0.7"])
    assert cfg.sim.substeps == 5
    assert cfg.rewards.lin_vel_exp == 2.0 and isinstance(cfg.rewards.lin_vel_exp, float)
    assert cfg.curriculum.eta == (0.5, 0.7)
    assert base.sim.substeps == 10  # the input is not modified
    assert base.curriculum.eta == (0.6, 0.6)


def test_override_edges_accepted():
    cfg = apply_overrides(
        stabilize.paper_env(),
        ["sim.substeps=1", "sim.substeps=100", "sim.timestep_s=0.01", "sim.num_threads=0", "curriculum.eta=0,1"],
    )
    assert (cfg.sim.substeps, cfg.sim.timestep_s, cfg.sim.num_threads, cfg.curriculum.eta) == (100, 0.01, 0, (0, 1))


def _error(overrides: list[str]) -> str:
    with pytest.raises(ConfigError) as info:
        apply_overrides(stabilize.paper_env(), overrides)
    return str(info.value)


@pytest.mark.parametrize(
    ("override", "key", "allowed"),
    [
        ("sim.substeps=-1", "'sim.substeps'", "[1, 100]"),  # negative
        ("sim.substeps=0", "'sim.substeps'", "[1, 100]"),  # below a closed lower bound
        ("sim.substeps=101", "'sim.substeps'", "[1, 100]"),  # above the upper bound
        ("sim.num_threads=-2", "'sim.num_threads'", "[0, 512]"),
        ("sim.timestep_s=0", "'sim.timestep_s'", "(0.0, 0.01]"),  # zero where open-lower
        ("sim.timestep_s=-0.001", "'sim.timestep_s'", "(0.0, 0.01]"),
        ("sim.timestep_s=0.02", "'sim.timestep_s'", "(0.0, 0.01]"),
        ("terminations.ang_vel_min_radps=0", "'terminations.ang_vel_min_radps'", "(0.0, inf]"),
        ("terminations.episode_length_steps=0", "'terminations.episode_length_steps'", "[1, 100000]"),
        ("rewards.lin_vel_rate=-4", "'rewards.lin_vel_rate'", "[0.0, inf]"),
        ("curriculum.eta=1.5,0.5", "'curriculum.eta[0]'", "[0.0, 1.0]"),
        ("curriculum.eta=0.5,-0.1", "'curriculum.eta[1]'", "[0.0, 1.0]"),
    ],
)
def test_override_out_of_range(override, key, allowed):
    msg = _error([override])
    assert key in msg
    assert allowed in msg


@pytest.mark.parametrize(
    ("override", "key", "allowed"),
    [
        ("sim.timestep_s=nan", "'sim.timestep_s'", "(0.0, 0.01]"),
        ("sim.timestep_s=inf", "'sim.timestep_s'", "(0.0, 0.01]"),
        ("sim.timestep_s=-inf", "'sim.timestep_s'", "(0.0, 0.01]"),
        ("rewards.lin_vel_exp=nan", "'rewards.lin_vel_exp'", "(-inf, inf]"),
        ("rewards.joint_acc=inf", "'rewards.joint_acc'", "(-inf, inf]"),
        ("terminal_rewards.success=nan", "'terminal_rewards.success'", "(-inf, inf]"),
    ],
)
def test_override_not_finite(override, key, allowed):
    msg = _error([override])
    assert key in msg
    assert "finite" in msg
    assert allowed in msg


@pytest.mark.parametrize(
    ("override", "key", "allowed"),
    [
        ("sim.substeps=abc", "'sim.substeps'", "[1, 100]"),  # a string for an int
        ("sim.substeps=2.5", "'sim.substeps'", "[1, 100]"),  # a float for an int
        ("sim.substeps=true", "'sim.substeps'", "[1, 100]"),  # a bool is not an int here
        ("sim.timestep_s=fast", "'sim.timestep_s'", "(0.0, 0.01]"),  # a string for a float
    ],
)
def test_override_wrong_type_names_key_and_range(override, key, allowed):
    msg = _error([override])
    assert key in msg
    assert allowed in msg  # the user should learn what is allowed, not only what is wrong


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("rewards.scale_by_dt=1", "'rewards.scale_by_dt'"),  # an int for a bool
        ("sim=3", "'sim'"),  # a number for a section
        ("curriculum.eta=0.5", "'curriculum.eta'"),  # a scalar for a pair
        ("curriculum.eta=0.5,0.5,0.5", "'curriculum.eta'"),  # three for a pair
    ],
)
def test_override_wrong_shape_names_key(override, key):
    assert key in _error([override])


def test_override_literal_lists_allowed_values():
    msg = _error(["actions.mode=relative"])
    assert "'actions.mode'" in msg
    assert "absolute" in msg and "residual" in msg


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("sim.bogus=1", "'sim.bogus'"),
        ("bogus=1", "'bogus'"),
        ("sim.substeps.x=1", "'sim.substeps.x'"),
        ("rewards.lin_vel=1", "'rewards.lin_vel'"),
    ],
)
def test_override_unknown_key(override, key):
    msg = _error([override])
    assert "unknown" in msg
    assert key in msg


def test_override_without_equals():
    assert "sim.substeps" in _error(["sim.substeps"])


def test_cross_field_checks():
    msg = _error(["terminations.ang_vel_min_radps=5"])  # w_min above w_max
    assert "'terminations.ang_vel_min_radps'" in msg and "'terminations.ang_vel_max_radps'" in msg
    msg = _error(["curriculum.lin_vel_range_init_mps=0.1,0.3,0.3"])  # init above max
    assert "'curriculum.lin_vel_range_init_mps'" in msg
    msg = _error(["randomization.base_pos_x_m=0.5,-0.5"])
    assert "'randomization.base_pos_x_m'" in msg
    assert "'target_quat'" in _error(["target_quat=1,1,0,0"])


def test_validate_catches_direct_assignment():
    cfg = stabilize.paper_env()
    cfg.sim.substeps = 0
    with pytest.raises(ConfigError, match=r"'sim\.substeps'.*\[1, 100\]"):
        validate(cfg)
    cfg = stabilize.paper_env()
    cfg.rewards.orientation_rate = math.nan
    with pytest.raises(ConfigError, match=r"'rewards\.orientation_rate'"):
        validate(cfg)


# ---------------------------------------------------------------- from_dict / to_dict


def test_from_dict_round_trip():
    overrides = ["sim.substeps=4", "actions.mode=residual", "curriculum.start_level=3"]
    cfg = apply_overrides(stabilize.paper_env(), overrides)
    back = from_dict(EnvCfg, to_dict(cfg))
    assert back == cfg
    assert back is not cfg


def test_from_dict_round_trip_through_json():
    cfg = stabilize.cpu_env()
    data = json.loads(json.dumps(to_dict(cfg)))  # tuples become lists, floats like 1.0 stay floats
    back = from_dict(EnvCfg, data)
    assert back == cfg
    assert isinstance(back.curriculum.eta, tuple)
    assert isinstance(back.sim, SimCfg)


def test_from_dict_unknown_key():
    data = to_dict(stabilize.paper_env())
    data["sim"]["bogus"] = 1
    with pytest.raises(ConfigError, match=r"unknown config key 'sim\.bogus'"):
        from_dict(EnvCfg, data)
    data = to_dict(stabilize.paper_env())
    data["extra_section"] = {}
    with pytest.raises(ConfigError, match=r"unknown config key 'extra_section'"):
        from_dict(EnvCfg, data)


def test_from_dict_missing_key():
    data = to_dict(stabilize.paper_env())
    del data["rewards"]["joint_acc"]
    with pytest.raises(ConfigError, match=r"missing config key 'rewards\.joint_acc'"):
        from_dict(EnvCfg, data)
    data = to_dict(stabilize.paper_env())
    del data["curriculum"]
    with pytest.raises(ConfigError, match=r"missing config key 'curriculum'"):
        from_dict(EnvCfg, data)


def test_from_dict_validates_values():
    data = to_dict(stabilize.paper_env())
    data["sim"]["substeps"] = -3
    with pytest.raises(ConfigError, match=r"'sim\.substeps'.*\[1, 100\]"):
        from_dict(EnvCfg, data)
    data = to_dict(stabilize.paper_env())
    data["terminations"] = 5
    with pytest.raises(ConfigError, match=r"'terminations'"):
        from_dict(EnvCfg, data)


def test_to_dict_is_plain_data():
    data = to_dict(stabilize.paper_env())
    assert set(data) == {f.name for f in dataclasses.fields(EnvCfg)}
    json.dumps(data)  # serializable


# ---------------------------------------------------------------- fail before the simulator is built


@pytest.fixture
def no_sim(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("sim built")

    monkeypatch.setattr(env_module, "make_sim", boom)


def test_no_sim_fixture_works(no_sim):
    with pytest.raises(AssertionError, match="sim built"):
        env_module.make_sim()


@pytest.mark.parametrize(
    ("section", "field", "value", "key"),
    [
        ("sim", "substeps", 0, "'sim.substeps'"),
        ("sim", "timestep_s", math.inf, "'sim.timestep_s'"),
        ("rewards", "lin_vel_exp", math.nan, "'rewards.lin_vel_exp'"),
        ("observations", "actor_frames", 0, "'observations.actor_frames'"),
        ("curriculum", "eta", (0.6, 2.0), "'curriculum.eta[1]'"),
    ],
)
def test_env_rejects_bad_config_before_sim(no_sim, section, field, value, key):
    cfg = stabilize.paper_env()
    setattr(getattr(cfg, section), field, value)
    with pytest.raises(ConfigError) as info:
        make_env(cfg=cfg, num_envs=2)
    assert key in str(info.value)


@pytest.mark.parametrize("num_envs", [0, -1, 2.0, True])
def test_env_rejects_bad_num_envs_before_sim(no_sim, num_envs):
    with pytest.raises(ConfigError, match="num_envs"):
        make_env(cfg=stabilize.paper_env(), num_envs=num_envs)


def test_env_good_config_reaches_sim(no_sim):
    # the counter-check: a valid config does get as far as building the simulator
    with pytest.raises(AssertionError, match="sim built"):
        make_env(cfg=stabilize.paper_env(), num_envs=2)


def test_only_keys_added_later_may_be_missing_from_a_saved_config():
    # a run saved before env.rewards.limb_wall_contact existed still loads; any other gap fails
    from astrostab.config import from_dict, to_dict
    from astrostab.tasks import cpu
    from astrostab.train.config import ADDED_KEYS, TrainCfg

    old = to_dict(cpu())
    del old["env"]["rewards"]["limb_wall_contact"]
    filled: list[str] = []
    cfg = from_dict(TrainCfg, old, filled=filled, fillable=ADDED_KEYS)
    assert filled == ["env.rewards.limb_wall_contact"] and cfg.env.rewards.limb_wall_contact == 0.0
    del old["env"]["rewards"]["lin_vel_exp"]
    with pytest.raises(ConfigError, match=r"'env\.rewards\.lin_vel_exp'"):
        from_dict(TrainCfg, old, filled=[], fillable=ADDED_KEYS)


def test_cpu_recipe_is_the_paper_plus_the_documented_differences():
    """`cpu` is Table 8 plus exactly the differences docs/paper-map.md lists (the shipped exp41 command)."""
    from astrostab.tasks import cpu, paper

    differences = [
        "env.sim.timestep_s=0.002", "env.sim.substeps=5", "env.actions.mode=residual",
        "env.actions.residual_center=brace", "env.actions.target_filter=0.95", "env.rewards.limb_wall_contact=0.5",
        "env.curriculum.reward_gate=false", "env.curriculum.min_success_rate=0.5",
        "env.curriculum.start_level=9", "runner.num_envs=256", "runner.num_steps_per_env=240",
        "runner.max_iterations=75", "runner.save_interval=25", "ppo.schedule=fixed", "ppo.learning_rate=3e-4",
        "ppo.lam=1.0", "ppo.use_clipped_value_loss=false", "ppo.critic_learning_rate=1e-3", "policy.init_std=0.3",
        "policy.final_std=0.2", "policy.std_anneal_iterations=200", "policy.std_lin_vel_ratio=5",
        "policy.std_cap_scales_lr=true", "policy.actor_output_gain=0",
    ]
    for task in ("stabilize", "reorient"):
        table = ["teacher.enabled=true", "teacher.mirror=true", "teacher.refine_below=0.85", "teacher.axes=0,1",
                 "teacher.feedback_gain=1.5", "teacher.feedback_damping_s=0.3", "teacher.bin_deg=10",
                 "teacher.rounds=5", "teacher.refine_rounds=4"]  # a coarser, shorter search than reorient's
        start = ["teacher.enabled=true", "teacher.mirror=true", "teacher.refine_below=0.85", "teacher.axes=0,1",
                 "teacher.feedback_gain=6", "teacher.feedback_damping_s=0.3",
                 "teacher.feedback_starts=1024",  # a fixed target: the feedback, then a table of the start's bins
                 "teacher.dagger_delay_steps=0,2", "teacher.delay_feedback_scale=0.7,",
                 "teacher.delay_feedback_damping_s=0.15,",  # DAgger under a delay, its feedback by delay (CTX1)
                 "teacher.dagger_friction_scale=0.4,1.2",  # and on a less grippy capsule (FDRC)
                 "runner.max_iterations=1"]  # PPO's first iteration, then the stage (SP1R's rule)
        own = differences + (table if task == "stabilize" else start)
        assert to_dict(validate(cpu(task))) == to_dict(apply_overrides(paper(task), own))
