"""The task registry: each task folder declares its MDP, presets and shipped policy (mjlab's one registry).

Add a task: a folder here with a `TASK = Task(...)` (see stabilize/), then one line below; docs/architecture.md.
"""

from __future__ import annotations

from astrostab.config import ConfigError
from astrostab.envs.config import EnvCfg
from astrostab.envs.env import AstroEnv
from astrostab.tasks.base import Task
from astrostab.tasks.reorient import TASK as REORIENT
from astrostab.tasks.stabilize import TASK as STABILIZE
from astrostab.tasks.traverse import TASK as TRAVERSE
from astrostab.train.config import TrainCfg

TASKS: dict[str, Task] = {t.name: t for t in (STABILIZE, REORIENT, TRAVERSE)}
DEFAULT_TASK = "stabilize"


def get_task(name: str) -> Task:
    """The registered task `name`, or a ConfigError naming the known ones."""
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}; known tasks: {sorted(TASKS)}")
    return TASKS[name]


def check(cfg: TrainCfg) -> Task:
    """The config's task, after its rules on `cfg` hold."""
    if cfg.task not in TASKS:
        raise ConfigError(f"config key 'task' = {cfg.task!r}; allowed values {sorted(TASKS)}")
    task = TASKS[cfg.task]
    task.check(cfg)
    return task


def make_env(task: str = DEFAULT_TASK, num_envs: int = 1, seed: int = 0, device: str = "cpu",
             cfg: EnvCfg | None = None, preset: str | None = None,
             overrides: list[str] | tuple[str, ...] = ()) -> AstroEnv:
    """A task's batched env (rsl_rl VecEnv) with the env config of `preset` (default: the task's recipe, `cpu`)
    and `key=value` overrides of it (`sim.substeps=10`); `cfg` (an EnvCfg) replaces both."""
    t = get_task(task)
    if cfg is None:
        cfg = t.train_cfg(preset, [f"env.{o}" for o in overrides]).env
    return t.make_env(cfg, num_envs=num_envs, seed=seed, device=device)


def cpu(task: str = DEFAULT_TASK) -> TrainCfg:
    """A fresh copy of `task`'s best recipe."""
    return get_task(task).train_cfg("cpu")


def paper(task: str = DEFAULT_TASK) -> TrainCfg:
    """A fresh copy of Table 8's recipe for `task`."""
    return get_task(task).train_cfg("paper")


def make_vec(num_envs: int = 1, task: str = DEFAULT_TASK, preset: str | None = None, seed: int = 0,
             autoreset_mode="next_step", render_mode: str | None = None, obs_group: str | None = None, **_: object):
    """Gymnasium's vector entry point of the registered ids (`max_episode_steps` is the task's own, ignored)."""
    from astrostab.envs.gym import GymVectorEnv

    env = make_env(task, num_envs=num_envs, seed=seed, preset=preset)
    return GymVectorEnv(env, autoreset_mode=autoreset_mode, render_mode=render_mode, obs_group=obs_group)


__all__ = ["DEFAULT_TASK", "TASKS", "Task", "check", "cpu", "get_task", "make_env", "make_vec", "paper"]
