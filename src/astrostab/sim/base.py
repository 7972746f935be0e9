"""The simulation-backend interface the MDP is written against: batched state views, step, set state, probe.

A backend holds N worlds of the robot-and-capsule model. The MDP reads only `qpos`, `qvel` and `sensordata`
(torch views that stay valid for the backend's lifetime) and `diverged`, so any backend that fills them can
drive the same env (docs/architecture.md, "Add a backend").
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch


class SimBackend(Protocol):
    """What AstroEnv needs of a simulator; `astrostab.sim.rollout.RolloutSim` is the reference."""

    num_worlds: int
    dt: float
    """Seconds per `step()` (the policy step: timestep x substeps)."""
    qpos: torch.Tensor
    """(N, nq) view of every world's positions."""
    qvel: torch.Tensor
    """(N, nv) view of every world's velocities."""
    sensordata: torch.Tensor
    """(N, nsensordata) view of the sensors after the last substep."""
    diverged: torch.Tensor
    """(N,) bool: the world's physics failed during the last step."""

    def step(self, targets: torch.Tensor) -> torch.Tensor:
        """Hold joint targets (N, nu) for `substeps` physics steps; return `diverged`."""
        ...

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> None:
        """Put worlds `ids` at (k, nq) positions and (k, nv) velocities at time 0, with their sensors."""
        ...

    def probe_sensors(self, states: np.ndarray) -> np.ndarray:
        """Sensors (k, nsensordata) at k candidate full states, no world changed (contact-free resets)."""
        ...

    def set_world_fields(self, ids: np.ndarray, fields: dict[str, np.ndarray], recompute_constants: bool) -> None:
        """Give worlds `ids` their own values (k, ...) of the named MjModel fields (domain randomization)."""
        ...

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything needed to continue every world bit for bit."""
        ...

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore `state_dict()`."""
        ...

    def close(self) -> None:
        """Release threads or devices."""
        ...
