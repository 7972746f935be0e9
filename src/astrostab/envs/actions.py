"""Action maps: policy output a in [-1, 1]^26 -> joint position targets (rad)."""

from __future__ import annotations

import torch


def absolute_targets(actions: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Eq. (4): q_tar = (q_max - q_min) / 2 * a + (q_max + q_min) / 2; a = 0 is the mid-range pose."""
    return 0.5 * (upper - lower) * actions + 0.5 * (upper + lower)


def residual_targets(
    actions: torch.Tensor, nominal: torch.Tensor, scale_rad: float, lower: torch.Tensor, upper: torch.Tensor
) -> torch.Tensor:
    """Ours: q_tar = q_nominal + scale * a, clipped to the joint range (a smaller, centred action space)."""
    return torch.clamp(nominal + scale_rad * actions, lower, upper)
