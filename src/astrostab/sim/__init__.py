"""Batched simulation backends behind one interface (`SimBackend`), chosen by `env.sim.backend`."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import torch

from astrostab.robot import RobotIndex
from astrostab.sim.base import SimBackend
from astrostab.sim.rollout import RolloutSim


def _warp(model, index, num_worlds, substeps, nthread, device="cpu", world_fields=()) -> SimBackend:
    from astrostab.sim.warp import WarpSim  # imported on use: warp-lang is an optional dependency

    return WarpSim(model, index, num_worlds, substeps, nthread, device, world_fields=world_fields)


def _rollout(model, index, num_worlds, substeps, nthread, device="cpu", world_fields=()) -> SimBackend:
    if torch.device(device).type != "cpu":  # the MDP reads the backend's arrays on the env's device
        raise ValueError(f"the rollout backend steps native MuJoCo on CPU threads; device {device!r} needs 'warp'")
    return RolloutSim(model, index, num_worlds, substeps, nthread)  # its worlds copy the model on first write


BACKENDS: dict[str, Callable[..., SimBackend]] = {"rollout": _rollout, "warp": _warp}
"""Backend name -> constructor(model, index, num_worlds, substeps, nthread, device, world_fields)."""


def make_sim(cfg, model: mujoco.MjModel, index: RobotIndex, num_worlds: int, device: str = "cpu",
             world_fields: tuple[str, ...] = ()) -> SimBackend:
    """The backend `cfg.backend` (a SimCfg) with N worlds of `model`, its state on `device` where it can be;
    `world_fields`: the MjModel fields each world will get its own values of (domain randomization)."""
    if cfg.backend not in BACKENDS:
        raise ValueError(f"unknown simulation backend {cfg.backend!r}; known backends: {sorted(BACKENDS)}")
    return BACKENDS[cfg.backend](model, index, num_worlds, cfg.substeps, cfg.num_threads, device,
                                 world_fields=world_fields)


__all__ = ["BACKENDS", "RolloutSim", "SimBackend", "make_sim"]
