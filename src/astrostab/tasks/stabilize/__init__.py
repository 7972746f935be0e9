"""Task `stabilize`, the paper's: stop the drift and spin and keep the attitude the episode starts in.

q_target is each episode's start attitude (docs/paper-map.md gives the paper's reasons: Table 1 feeds it to
the critic per episode, Section 5 lists reorientation as future work, Section 3.1 sets the objective).
"""

from astrostab.tasks.base import TargetAttitude, Task

TASK = Task(
    name="stabilize",
    summary="stop the drift and spin, keep the start attitude (the paper's task)",
    target=TargetAttitude("start"),
    gym_id="astrostab/Stabilize-v0",
    shipped_policy="policies/stabilize.pt",
)
