"""Task `traverse`'s MDP: `stabilize`'s terms, with the lin-vel row tracking an approach toward the goal and
success also needing the base at the goal (the paper's Section 5 "wide-range movement", ours throughout)."""

from __future__ import annotations

from astrostab.envs import rewards as rew
from astrostab.envs import terminations as term
from astrostab.envs.spec import MdpSpec, RewardTerm, TargetAttitude
from astrostab.tasks.stabilize.mdp import REWARDS as STABILIZE_REWARDS
from astrostab.tasks.stabilize.mdp import TERMINATIONS

APPROACH = RewardTerm("lin_vel_exp", rew.approach_vel_exp, lambda env: {
    "rate": env.cfg.rewards.lin_vel_rate, "cruise_mps": env.cfg.goal.cruise_mps,
    "gain_per_s": env.cfg.goal.approach_gain_per_s})
"""Table 2's "Lin. vel. tracking" row with the approach command instead of 0 (the same row, weight and gate)."""

PROGRESS = RewardTerm("goal_progress", rew.goal_progress, lambda env: {
    "cruise_mps": env.cfg.goal.cruise_mps, "radius_m": env.cfg.goal.radius_m})
"""Ours: the speed toward the goal, which standing braced does not earn."""

REWARDS = (*(APPROACH if t.name == "lin_vel_exp" else t for t in STABILIZE_REWARDS), PROGRESS)

CALM = RewardTerm("calm_at_goal", term.calm_at_goal, lambda env: {
    "lin_vel_min_mps": env.lin_vel_min, "attitude_min_rad": env.attitude_min, "radius_m": env.cfg.goal.radius_m})
"""Eq. (1)'s velocity and attitude parts, at the goal, which must hold for the dwell window."""

MDP = MdpSpec(target=TargetAttitude("start"), rewards=REWARDS, terminations=TERMINATIONS, calm=CALM, goal=True)
"""q_target is each episode's start attitude, as `stabilize`; the goal point is drawn with each start."""

