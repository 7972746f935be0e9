"""Task `reorient` (the paper's future work, Section 5): stop the drift and spin and turn upright.

The same robot, capsule, MDP terms and curriculum as `stabilize`; only q_target differs: upright and aligned
with the capsule, so that at reset the attitude error is the start tilt of Table 5 (up to 25 deg).
"""

import dataclasses

from astrostab.envs.spec import TargetAttitude
from astrostab.tasks.base import Task
from astrostab.tasks.recipes import cpu_base
from astrostab.tasks.stabilize.mdp import MDP as STABILIZE_MDP
from astrostab.train.config import TrainCfg

MDP = dataclasses.replace(STABILIZE_MDP, target=TargetAttitude("fixed", (1.0, 0.0, 0.0, 0.0)))


def cpu() -> TrainCfg:
    """The shared 2-core recipe with a strong feedback toward the fixed target first, identified on more
    starts, then postures per start bin searched with it in the loop (docs/experiments.md). One PPO iteration:
    PPO never leaves level 9 here, and DAgger from its first iteration's actor does as well as from its 75th.
    DAgger's worlds draw 0-2 policy steps of action delay, and a delayed world is taught with a lower, less
    damped feedback, since a delay undoes the strong one (CTX1), and a friction scale of 0.4-1.2, so that the
    student also catches on a less grippy capsule (FDRC)."""
    cfg = cpu_base("reorient")
    t = cfg.teacher
    t.feedback_gain, t.feedback_starts = 6.0, 1024
    t.dagger_delay_steps, t.delay_feedback_scale, t.delay_feedback_damping_s = (0, 2), (0.7,), (0.15,)
    t.dagger_friction_scale = (0.4, 1.2)
    cfg.runner.max_iterations = 1
    return cfg


TASK = Task(
    name="reorient",
    summary="stop the drift and spin and turn upright, capsule-aligned (the paper's future work)",
    mdp=MDP,
    gym_id="astrostab/Reorient-v0",
    cpu=cpu,
    shipped_policy="policies/reorient.pt",
    teacher=True,
)
