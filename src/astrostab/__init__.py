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


def make_env(
    task: str = "stabilize",
    num_envs: int = 1,
    seed: int = 0,
    device: str = "cpu",
    cfg=None,
    preset: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
):
    """A task's batched env (rsl_rl VecEnv) with the env config of `preset` (default: the task's recipe, `cpu`)
    and `key=value` overrides of it (`sim.substeps=10`); `cfg` (an EnvCfg) replaces both."""
    from astrostab.env import StabilizeEnv
    from astrostab.tasks import get_task

    t = get_task(task)
    if cfg is None:
        cfg = t.train_cfg(preset, [f"env.{o}" for o in overrides]).env
    return StabilizeEnv(cfg, num_envs=num_envs, seed=seed, device=device, task=t.name)


def _register_gymnasium() -> None:
    """`gymnasium.make_vec("astrostab/Stabilize-v0")` and `"astrostab/Reorient-v0"` once astrostab is imported
    (string entry points: registering imports neither torch nor MuJoCo)."""
    import gymnasium

    from astrostab.tasks import TASKS

    for task in TASKS.values():
        if task.gym_id not in gymnasium.registry:
            gymnasium.register(task.gym_id, vector_entry_point="astrostab.env.gym:make_vec", kwargs={"task": task.name})


_register_gymnasium()

__all__ = ["__version__", "make_env"]
