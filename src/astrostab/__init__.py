"""astrostab: a robot astronaut learns to stop drift and spin by bracing against the capsule walls."""

from __future__ import annotations

import os
import sys

__version__ = "0.1.0"

GOMP_SPINCOUNT = "20000"
"""Spin iterations of torch's idle OpenMP workers before they sleep (libgomp's own default: 300,000).

In a rollout, the policy's forward pass on T threads hands the cores straight to MuJoCo's rollout threads; with
libgomp's default the finished OpenMP worker keeps spinning on one of them for a while, and the env step that
follows took ~3 ms longer at 256 envs (benchmarks/README.md, session 11). libgomp reads the variable once, when
torch loads it, so it is set here, before astrostab imports torch, and only then: after `import torch` it would
no longer take effect, and the environment (which `astrostab bench` records) would claim it had. A GOMP_SPINCOUNT
or OMP_WAIT_POLICY of your own is left as it is. It only matters for torch builds on GNU OpenMP (the Linux x86
wheels), and only if nothing else loaded libgomp first.
"""
if "torch" not in sys.modules and "OMP_WAIT_POLICY" not in os.environ:
    os.environ.setdefault("GOMP_SPINCOUNT", GOMP_SPINCOUNT)


def make_env(task: str = "stabilize", num_envs: int = 1, seed: int = 0, device: str = "cpu", cfg=None,
             preset: str | None = None, overrides: list[str] | tuple[str, ...] = ()):
    """A task's batched env (rsl_rl VecEnv): `astrostab.tasks.make_env`, imported on first use so that
    `import astrostab` (and any layer below the tasks) loads no task."""
    from astrostab.tasks import make_env as task_env

    return task_env(task, num_envs=num_envs, seed=seed, device=device, cfg=cfg, preset=preset, overrides=overrides)


def gym_id(task: str) -> str:
    """The Gymnasium id of a task folder: `astrostab/<Name>-v0`."""
    return f"astrostab/{task.capitalize()}-v0"


def _register_gymnasium() -> None:
    """`gymnasium.make_vec("astrostab/Stabilize-v0")` etc. once astrostab is imported: one id per task folder,
    found on disk, so that registering imports no task (nor torch, nor MuJoCo)."""
    import pkgutil
    from pathlib import Path

    import gymnasium

    folder = Path(__file__).parent / "tasks"
    for info in pkgutil.iter_modules([str(folder)]):
        if info.ispkg and gym_id(info.name) not in gymnasium.registry:
            gymnasium.register(gym_id(info.name), vector_entry_point="astrostab.tasks:make_vec",
                               kwargs={"task": info.name})


_register_gymnasium()

__all__ = ["__version__", "gym_id", "make_env"]
