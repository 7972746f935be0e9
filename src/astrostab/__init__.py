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


def make_env(task: str = "stabilize", num_envs: int = 1, seed: int = 0, device: str = "cpu", cfg=None, preset="paper"):
    """Build a task's batched env (rsl_rl VecEnv). `cfg` overrides the preset's env config."""
    from astrostab.env import StabilizeEnv
    from astrostab.tasks import TASKS

    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {sorted(TASKS)}")
    module = TASKS[task]
    if cfg is None:
        if preset not in module.PRESETS:
            raise ValueError(f"unknown preset {preset!r}; known presets: {sorted(module.PRESETS)}")
        cfg = module.PRESETS[preset]()
    return StabilizeEnv(cfg, num_envs=num_envs, seed=seed, device=device)


__all__ = ["__version__", "make_env"]
