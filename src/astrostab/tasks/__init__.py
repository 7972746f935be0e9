"""The task registry: each task pairs its target attitude with its presets (mjlab's one registry of tasks).

Add a task: a folder here with a `TASK = Task(...)` (see stabilize/), then one line below; docs/architecture.md.
"""

from __future__ import annotations

from astrostab.tasks.base import TargetAttitude, Task
from astrostab.tasks.reorient import TASK as REORIENT
from astrostab.tasks.stabilize import TASK as STABILIZE

TASKS: dict[str, Task] = {t.name: t for t in (STABILIZE, REORIENT)}
DEFAULT_TASK = "stabilize"


def get_task(name: str) -> Task:
    """The registered task `name`, or a ValueError naming the known ones."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known tasks: {sorted(TASKS)}")
    return TASKS[name]


__all__ = ["DEFAULT_TASK", "TASKS", "TargetAttitude", "Task", "get_task"]
