"""Batched simulation backends behind one interface (`SimBackend`), chosen by `env.sim.backend`."""

from __future__ import annotations

from collections.abc import Callable

import mujoco

from astrostab.robot import RobotIndex
from astrostab.sim.base import SimBackend
from astrostab.sim.rollout import RolloutSim

BACKENDS: dict[str, Callable[..., SimBackend]] = {"rollout": RolloutSim}
"""Backend name -> constructor(model, index, num_worlds, substeps, nthread)."""


def make_sim(cfg, model: mujoco.MjModel, index: RobotIndex, num_worlds: int) -> SimBackend:
    """The backend `cfg.backend` (a SimCfg) with N worlds of `model`."""
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown simulation backend {cfg.backend!r}; known backends: {sorted(BACKENDS)}")
    return BACKENDS[cfg.backend](model, index, num_worlds, cfg.substeps, cfg.num_threads)


__all__ = ["BACKENDS", "RolloutSim", "SimBackend", "make_sim"]
