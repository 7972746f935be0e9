"""The two recipes every task starts from: `paper` (Table 8 as written) and `cpu` (the best 2-core recipe).

Every value of `cpu_base()` that differs from `paper()` is listed, with its reason, in docs/paper-map.md; a
task's folder adds its own settings (its teacher stage) on top.
"""

from __future__ import annotations

from astrostab.envs.config import EnvCfg
from astrostab.train.config import TrainCfg


def paper_env() -> EnvCfg:
    """The paper's environment, as faithful as the paper allows."""
    return EnvCfg()


def cpu_env() -> EnvCfg:
    """The environment of the 2-core recipe; every difference from `paper_env()` is in docs/paper-map.md.

    A residual map centred on the brace posture behind a low-pass filter, so that action 0 braces;
    2 ms physics (5 substeps, the policy still at 100 Hz), checked against 1 ms in tests/test_physics.py;
    a bracing reward; the curriculum from level 9, gated on a success cohort.
    """
    cfg = EnvCfg()
    cfg.sim.timestep_s, cfg.sim.substeps = 0.002, 5
    a = cfg.actions
    a.mode, a.residual_scale_rad, a.residual_center, a.target_filter = "residual", 0.5, "brace", 0.95
    cfg.rewards.limb_wall_contact = 0.5
    c = cfg.curriculum
    c.reward_gate, c.min_success_rate, c.start_level = False, 0.5, 9
    return cfg


def paper(task: str) -> TrainCfg:
    """Table 8 exactly: 4096 envs, 60 steps, 2 epochs, lr 1e-6, gamma 0.994, lambda 0.9, entropy 0.001."""
    return TrainCfg(task=task, env=paper_env())


def cpu_base(task: str) -> TrainCfg:
    """The 2-core recipe: 256 envs started at the brace, small annealed noise capped by the level's v_min,
    GAE's lambda at 1 and a critic that fits (unclipped value loss at its own rate); 75 iterations; then the
    teacher stage with the attitude feedback, the mirror pass and the refinement of weak bins (roll, pitch)."""
    cfg = TrainCfg(task=task, env=cpu_env())
    r, p, a = cfg.runner, cfg.policy, cfg.ppo
    r.num_envs, r.num_steps_per_env, r.max_iterations, r.save_interval = 256, 240, 75, 25
    a.schedule, a.learning_rate, a.lam = "fixed", 3e-4, 1.0
    a.use_clipped_value_loss, a.critic_learning_rate = False, 1e-3
    p.init_std, p.final_std, p.std_anneal_iterations = 0.3, 0.2, 200
    p.std_lin_vel_ratio, p.std_cap_scales_lr = 5.0, True
    p.actor_output_gain = 0.0
    t = cfg.teacher
    t.enabled, t.feedback_damping_s = True, 0.3
    # yaw bins lost to the brace when searched, so only roll and pitch are
    t.mirror, t.refine_below, t.axes = True, 0.85, (0, 1)
    return cfg
