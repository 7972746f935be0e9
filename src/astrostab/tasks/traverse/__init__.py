"""Task `traverse` (the paper's future work, Section 5, "wide-range movement"): cross the capsule along its long
axis to a goal point and stop there, braced, in the start attitude.

The same robot, capsule and Table 2 terms as `stabilize`; the goal (env.goal) is drawn with each start, its
distance grown by the curriculum up to 2.5 m, and both frames carry it in the base frame. Every choice here is
ours (docs/paper-map.md, "Task traverse").
"""

from astrostab.tasks.base import Task
from astrostab.tasks.recipes import cpu_base
from astrostab.tasks.traverse.mdp import MDP
from astrostab.train.config import TrainCfg


def cpu() -> TrainCfg:
    """The shared 2-core PPO recipe without a teacher stage, 15 s episodes, the curriculum from level 1 (goal
    distance 0) and the issue's success thresholds at the final level (0.02 m/s, 10 deg)."""
    cfg = cpu_base("traverse")
    cfg.teacher.enabled = False
    e = cfg.env
    e.terminations.episode_length_steps = 1500
    e.observations.goal = True
    c = e.curriculum
    c.start_level = 1
    c.lin_vel_threshold_min_mps = (0.02, 1.0)
    c.attitude_threshold_min_deg = (10.0, 30.0)
    cfg.runner.max_iterations = 400
    return cfg


TASK = Task(
    name="traverse",
    summary="cross the capsule to a goal up to 2.5 m away and stop there braced (the paper's future work)",
    mdp=MDP,
    gym_id="astrostab/Traverse-v0",
    cpu=cpu,
)
