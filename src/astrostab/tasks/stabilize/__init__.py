"""Task `stabilize`, the paper's: stop the drift and spin and keep the attitude the episode starts in.

q_target is each episode's start attitude (docs/paper-map.md gives the paper's reasons: Table 1 feeds it to
the critic per episode, Section 5 lists reorientation as future work, Section 3.1 sets the objective).
"""

from astrostab.tasks.base import Task
from astrostab.tasks.recipes import cpu_base
from astrostab.tasks.stabilize.mdp import MDP
from astrostab.train.config import TrainCfg


def cpu() -> TrainCfg:
    """The shared 2-core recipe with the feedback identified under the brace first, then postures per 10 deg bin
    searched with it in the loop: the open-loop table's result in half its time (docs/experiments.md, TR1)."""
    cfg = cpu_base("stabilize")
    t = cfg.teacher
    t.feedback_gain, t.bin_deg, t.rounds, t.refine_rounds = 1.5, 10.0, 5, 4
    return cfg


TASK = Task(
    name="stabilize",
    summary="stop the drift and spin, keep the start attitude (the paper's task)",
    mdp=MDP,
    gym_id="astrostab/Stabilize-v0",
    cpu=cpu,
    shipped_policy="policies/stabilize.pt",
    teacher=True,
)
