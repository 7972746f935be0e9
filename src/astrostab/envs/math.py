"""Batched quaternion maths (w, x, y, z), torch, device-agnostic."""

from __future__ import annotations

import functools

import torch


@functools.cache
def _on(table: torch.Tensor, device: torch.device, dtype: torch.dtype | None = None) -> torch.Tensor:
    """A module table on `device`, copied once per device (a copy per call would wait on a GPU every step)."""
    return table.to(device, dtype)


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    """Conjugate (inverse for unit quaternions) of (..., 4)."""
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


# Hamilton product as 16 pairwise products a_i b_j (one outer product) and, per output component, the
# left-to-right sum p0 + s1 p1 + s2 p2 + s3 p3 of four of them: the exact operations of the textbook formula
# (a - b == a + (-1) b in IEEE arithmetic), in 6 tensor ops instead of 28.
_QMUL_PICK = torch.tensor(
    [[0, 5, 10, 15], [1, 4, 11, 14], [2, 7, 8, 13], [3, 6, 9, 12]]
).T.reshape(-1)  # flat (i, j) -> 4 i + j; row k of the 4 x 4 table = the k-th product of every component
_QMUL_SIGN = torch.tensor(
    [[1.0, 1.0, 1.0, 1.0], [-1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, -1.0], [-1.0, -1.0, 1.0, 1.0]]
)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b of (..., 4) quaternions."""
    outer = (a.unsqueeze(-1) * b.unsqueeze(-2)).flatten(-2)  # (..., 16): a_i b_j at 4 i + j
    pick, sign = _on(_QMUL_PICK, a.device), _on(_QMUL_SIGN, a.device, a.dtype)
    terms = torch.index_select(outer, -1, pick).unflatten(-1, (4, 4)) * sign
    return ((terms[..., 0, :] + terms[..., 1, :]) + terms[..., 2, :]) + terms[..., 3, :]


def quat_rotate_inverse(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Express world-frame vectors v (..., 3) in the frame of orientation q (..., 4)."""
    w = q[..., :1]
    u = -q[..., 1:]
    t = 2.0 * torch.linalg.cross(u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u, t, dim=-1)


# Euler angles from five sums of two products of q q^T (one outer product), left operand (w x, x x, w y, w z, y y)
# plus sign times right operand (y z, y y, z x, x y, z z): roll = atan2(2 s0, 1 - 2 s1), pitch = asin(2 s2),
# yaw = atan2(2 s3, 1 - 2 s4). The same float operations as the per-component formula, in 12 tensor ops.
_EULER_LEFT = torch.tensor([1, 5, 2, 3, 10])  # flat 4 i + j of q_i q_j: wx, xx, wy, wz, yy
_EULER_RIGHT = torch.tensor([11, 10, 13, 6, 15])  # yz, yy, zx, xy, zz
_EULER_SIGN = torch.tensor([1.0, 1.0, -1.0, 1.0, 1.0])


def quat_to_euler_xyz(q: torch.Tensor) -> torch.Tensor:
    """Roll, pitch, yaw (rad) of (..., 4), the Z-Y-X convention of IMUs and legged_gym."""
    flat = q.reshape(-1, 4)
    outer = (flat.unsqueeze(-1) * flat.unsqueeze(-2)).flatten(-2).T  # (16, M): row 4 i + j = q_i q_j
    left = torch.index_select(outer, 0, _on(_EULER_LEFT, q.device))  # (5, M), each row contiguous
    right = torch.index_select(outer, 0, _on(_EULER_RIGHT, q.device)) * _on(_EULER_SIGN, q.device, q.dtype)[:, None]
    s = 2.0 * (left + right)
    roll = torch.atan2(s[0], 1.0 - s[1])
    pitch = torch.asin(torch.clamp(s[2], -1.0, 1.0))
    yaw = torch.atan2(s[3], 1.0 - s[4])
    return torch.stack([roll, pitch, yaw], dim=-1).reshape(*q.shape[:-1], 3)


def quat_from_axis_angle(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Quaternion (..., 4) of a rotation by `angle` (...) about unit `axis` (..., 3)."""
    half = 0.5 * angle.unsqueeze(-1)
    return torch.cat([torch.cos(half), axis * torch.sin(half)], dim=-1)


def quat_angle_diff(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Eq. (1): minimal rotation angle in [0, pi] between unit quaternions a and b, (...)."""
    dot = torch.abs(torch.sum(a * b, dim=-1))
    return 2.0 * torch.acos(torch.clamp(dot, 0.0, 1.0))
