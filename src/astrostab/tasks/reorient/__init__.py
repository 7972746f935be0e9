"""Task `reorient` (the paper's future work, Section 5): stop the drift and spin and turn upright.

The same robot, capsule, MDP and curriculum as `stabilize`; only q_target differs: upright and aligned with
the capsule, so that at reset Δθ is the start tilt of Table 5 (up to 25°) and the robot must re-orient.
"""

from astrostab.tasks.base import TargetAttitude, Task

TASK = Task(
    name="reorient",
    summary="stop the drift and spin and turn upright, capsule-aligned (the paper's future work)",
    target=TargetAttitude("fixed", (1.0, 0.0, 0.0, 0.0)),
    gym_id="astrostab/Reorient-v0",
    shipped_policy="policies/reorient.pt",
)
