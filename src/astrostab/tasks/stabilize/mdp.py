"""The paper's MDP as declared terms: Table 2 rewards (weights `env.rewards.<name>`) and Section 3.1's ends.

`reorient` reuses these terms with another target; a new task may add terms of its own beside them.
"""

from __future__ import annotations

import torch

from astrostab.envs import rewards as rew
from astrostab.envs import terminations as term
from astrostab.envs.spec import DoneTerm, MdpSpec, RewardTerm, TargetAttitude


def _limb_ids(env) -> dict:
    # index tensors, read by one index_select: a strided view would change the norm's rounding
    return {"elbow_ids": torch.tensor(env.index.elbow_ids, device=env.device),
            "knee_ids": torch.tensor(env.index.knee_ids, device=env.device)}


REWARDS = (
    RewardTerm("lin_vel_exp", rew.lin_vel_exp, lambda env: {"rate": env.cfg.rewards.lin_vel_rate}),
    RewardTerm("ang_vel_exp", rew.ang_vel_exp, lambda env: {"rate": env.cfg.rewards.ang_vel_rate}),
    RewardTerm("orientation_exp", rew.orientation_exp, lambda env: {"rate": env.cfg.rewards.orientation_rate}),
    RewardTerm("joint_extension_exp", rew.joint_extension_exp, _limb_ids),
    RewardTerm("dof_pos_limits", rew.dof_pos_limits, lambda env: {"lower": env.joint_lower, "upper": env.joint_upper}),
    RewardTerm("action_smoothness", rew.action_smoothness),
    RewardTerm("limb_large_contact", rew.limb_large_contact, lambda env: {
        "threshold_n": env.cfg.rewards.contact_force_threshold_n, "clip_n": env.cfg.rewards.contact_force_clip_n}),
    RewardTerm("joint_torques", rew.joint_torques),
    RewardTerm("joint_vel", rew.joint_vel),
    RewardTerm("joint_acc", rew.joint_acc, lambda env: {"dt": env.dt}),
    RewardTerm("limb_wall_contact", rew.limb_wall_contact),  # ours: bracing (weight 0 in the paper preset)
)
"""Table 2 in table order, then our terms; this order is the order of the episode sums in a checkpoint."""

TERMINATIONS = (
    DoneTerm("collision", term.collision),
    DoneTerm("out_of_bounds", term.out_of_bounds, lambda env: {"lower": env.bounds_lower, "upper": env.bounds_upper}),
    DoneTerm("overspeed", term.overspeed, lambda env: {
        "lin_vel_max_mps": env.lin_vel_max, "ang_vel_max_radps": env.cfg.terminations.ang_vel_max_radps}),
    DoneTerm("orientation_deviation", term.orientation_deviation, lambda env: {"attitude_max_rad": env.attitude_max}),
    DoneTerm("success", term.stabilized_for_dwell, lambda env: {
        "calm_steps": env.stable_steps, "dwell_steps": env.dwell_steps, "window": env._ang_window,
        "ang_vel_min_radps": env.ang_vel_min}),
    DoneTerm("time_out", term.episode_time_out, lambda env: {
        "episode_length": env.episode_length_buf, "max_episode_length": env.max_episode_length}, time_out=True),
)
"""Section 3.1's conditions 1-6 in priority order: a failure in the same step beats success."""

CALM = RewardTerm("calm", term.calm, lambda env: {"lin_vel_min_mps": env.lin_vel_min,
                                                  "attitude_min_rad": env.attitude_min})
"""Eq. (1)'s velocity and attitude parts, which must hold for the dwell window."""

MDP = MdpSpec(target=TargetAttitude("start"), rewards=REWARDS, terminations=TERMINATIONS, calm=CALM)
"""q_target is each episode's start attitude."""
