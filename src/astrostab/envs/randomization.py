"""Reset sampling: Table 4 ranges, Table 5 curriculum ranges, one Euler axis perturbed per reset."""

from __future__ import annotations

import functools

import torch

from astrostab.envs.config import RandomizationCfg
from astrostab.envs.curriculum import LevelParams
from astrostab.envs.math import quat_from_axis_angle


def _uniform(gen: torch.Generator, shape, lo, width) -> torch.Tensor:
    """lo + width * U[0, 1), float64, scaled in place: the float64 operations of lo + (hi - lo) * u in fewer ops."""
    return torch.rand(shape, generator=gen, dtype=torch.float64).mul_(width).add_(lo)


@functools.lru_cache(maxsize=64)
def _level_tensors(level: LevelParams) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-level constants of `sample_starts` (float64): tilt limit per Euler axis (rad), -v and 2 v per axis."""
    limit = torch.deg2rad(torch.tensor(level.euler_range_deg, dtype=torch.float64))
    lin = torch.tensor(level.lin_vel_range_mps, dtype=torch.float64)
    return limit, -lin, lin - (-lin)


_AXES = torch.eye(3, dtype=torch.float64)


def sample_starts(
    gen: torch.Generator,
    k: int,
    nominal_qpos: torch.Tensor,
    lower: torch.Tensor,
    upper: torch.Tensor,
    cfg: RandomizationCfg,
    level: LevelParams,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sample k initial states; returns qpos (k, 33), qvel (k, 32) float64 and the perturbed axis (k,).

    Table 4: joints +-0.1 rad around nominal, base x in [-1, 1] m, y and z offsets in [-0.1, 0.05] m,
    angular velocity +-0.05 rad/s per axis (base frame). Table 5: linear velocity per axis (world
    frame) and a tilt about one randomly chosen Euler axis, within the level's ranges.

    Runs on every reset with small k, so it is written for few tensor ops; the random draws (their
    order, shapes and dtype) define the episode starts of a seed and must not change.
    """
    f64 = torch.float64
    limit, lin_lo, lin_width = _level_tensors(level)
    qpos = nominal_qpos.to(f64).expand(k, -1).clone()
    qvel = torch.zeros(k, nominal_qpos.shape[0] - 1, dtype=f64)
    (x_lo, x_hi), (yz_lo, yz_hi) = cfg.base_pos_x_m, cfg.base_pos_yz_m
    qpos[:, 0] += _uniform(gen, k, x_lo, x_hi - x_lo)
    qpos[:, 1:3] += _uniform(gen, (k, 2), yz_lo, yz_hi - yz_lo)
    axis = torch.randint(0, 3, (k,), generator=gen)
    angle = _uniform(gen, k, -1.0, 2.0).mul_(limit[axis])
    qpos[:, 3:7] = quat_from_axis_angle(_AXES[axis], angle)
    j = cfg.joint_pos_rad
    joints = _uniform(gen, (k, lower.shape[0]), -j, j - (-j)).add_(qpos[:, 7:])
    lo, hi = lower.to(qpos.device, f64), upper.to(qpos.device, f64)  # the env's limits may be on its GPU
    torch.clamp(joints, lo, hi, out=qpos[:, 7:])
    qvel[:, 0:3] = _uniform(gen, (k, 3), lin_lo, lin_width)
    w = cfg.ang_vel_radps
    qvel[:, 3:6] = _uniform(gen, (k, 3), -w, w - (-w))
    if cfg.tilt_axis == "random":  # drawn last, so that every other start value is the one-axis draw's
        direction = torch.randn(k, 3, generator=gen, dtype=f64)
        direction /= torch.linalg.vector_norm(direction, dim=1, keepdim=True).clamp_min(1e-12)
        qpos[:, 3:7] = quat_from_axis_angle(direction, angle)
    return qpos, qvel, axis


def nominal_fallback(qpos: torch.Tensor, nominal_qpos: torch.Tensor) -> torch.Tensor:
    """Same base position and velocity, but upright with joints at nominal: contact-free by construction."""
    out = qpos.clone()
    out[:, 3:] = nominal_qpos[3:].to(qpos.dtype)
    return out



def place_goals(gen: torch.Generator, qpos: torch.Tensor, nominal_qpos: torch.Tensor, distance_m: float,
                x_limit_m: float, base_pos_x_m: tuple[float, float]) -> torch.Tensor:
    """Goals `distance_m` along x from the starts, in a random direction; returns them (k, 3), float64.

    The starts `qpos` (k, nq) move in place: centred opposite the goal, with Table 4's x spread shrunk so that
    start and goal stay within +-x_limit_m of the capsule's centre. The goal is on the capsule's long axis at
    the nominal base height and width (the base's y, z start offsets of Table 4 stay with the start).
    """
    k = qpos.shape[0]
    sign = torch.randint(0, 2, (k,), generator=gen).to(torch.float64).mul_(2.0).sub_(1.0)
    spread = max(abs(base_pos_x_m[0]), abs(base_pos_x_m[1]), 1e-9)
    shrink = min(1.0, max(0.0, (x_limit_m - distance_m / 2) / spread))
    x0 = float(nominal_qpos[0])
    offset = (qpos[:, 0] - x0) * shrink
    qpos[:, 0] = x0 - sign * (distance_m / 2) + offset
    goal = nominal_qpos[:3].to(torch.float64).expand(k, 3).clone()
    goal[:, 0] = qpos[:, 0] + sign * distance_m
    return goal
