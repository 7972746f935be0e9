"""The teacher stage (ours): a privileged teacher found by search on batched rollouts, distilled into the
paper's actor by DAgger. docs/architecture.md and docs/experiments.md tell why and how well.

The open-loop brace loses the starts rotated in roll or pitched forward: bracing pulls the body toward the
capsule's axes, away from the attitude it must hold. One brace offset per bin of the start attitude wins most
of them (`search`); the teacher also corrects the attitude error the actor observes, through the identified
response of the braced attitude to the posture (`identify`); DAgger regresses the actor on the teacher's action
in the states the student itself visits (`dagger`); `stage` plans and runs the parts.
"""

from astrostab.teacher.dagger import distill
from astrostab.teacher.identify import FEEDBACK_FILE, PROBES, identify_feedback
from astrostab.teacher.rollouts import closed_loop, first_episodes, run_held, wins_of
from astrostab.teacher.search import TABLE_FILE, search_table
from astrostab.teacher.stage import STUDENT_FILE, current_student, describe_plan, estimate, plan, run_stage, scaled
from astrostab.teacher.table import TiltTable, attitude_bin, attitude_error_vector, load_table, mirror_partner

__all__ = [
    "FEEDBACK_FILE", "PROBES", "STUDENT_FILE", "TABLE_FILE", "TiltTable", "attitude_bin",
    "attitude_error_vector", "closed_loop", "current_student", "describe_plan", "distill", "estimate",
    "first_episodes", "identify_feedback", "load_table", "mirror_partner", "plan", "run_held",
    "run_stage", "scaled", "search_table", "wins_of",
]
