"""Test session set-up: headless rendering, and a MuJoCo log kept out of the working tree."""

from __future__ import annotations

import os

# MuJoCo picks its GL backend when it is first imported: headless EGL, before any test imports it.
os.environ.setdefault("MUJOCO_GL", "egl")


import pytest


@pytest.fixture(autouse=True, scope="session")
def _no_teacher_stage():
    """The cpu preset of every task runs the teacher stage (minutes) after PPO; tests of PPO, resume and the
    CLI, module-scoped fixtures included, stop at PPO's last iteration. Tests marked `teacher_stage` get the
    real stage back (below)."""
    from astrostab import teacher

    mp = pytest.MonkeyPatch()
    mp.setattr(teacher, "run_stage", lambda *a, **k: None)
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def _real_teacher_stage_when_marked(request, monkeypatch):
    if request.node.get_closest_marker("teacher_stage"):
        from astrostab import teacher

        monkeypatch.setattr(teacher, "run_stage", REAL_RUN_STAGE)


def _real_run_stage():
    from astrostab import teacher

    return teacher.run_stage


REAL_RUN_STAGE = _real_run_stage()


@pytest.fixture
def one_thread():
    """Torch on one thread for the test (renders and small rollouts beside MuJoCo's threads)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
