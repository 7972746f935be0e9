"""Table 1 observation frames and the frame stacks of Table 8 (actor 15 x 88, critic 3 x 99).

A task with a goal (MdpSpec.goal) appends the goal in the base frame to the actor's 88 (91), and the critic's
privileged rows follow the actor's (102)."""

from __future__ import annotations

import torch

from astrostab.envs.math import quat_conjugate, quat_mul, quat_to_euler_xyz
from astrostab.envs.state import MdpState

ACTOR_FRAME_DIM = 88
CRITIC_FRAME_DIM = 99
GOAL_DIM = 3
"""goal - base position in the base frame (m), after Table 1's rows, for tasks with a goal."""


def frame_dims(goal: bool = False) -> tuple[int, int]:
    """(actor, critic) frame sizes: Table 1's 88 and 99, plus the goal's 3 rows each for a task with a goal."""
    extra = GOAL_DIM if goal else 0
    return ACTOR_FRAME_DIM + extra, CRITIC_FRAME_DIM + extra


def relative_orientation(s: MdpState) -> torch.Tensor:
    """q_diff = q_target^-1 * q_base, sign fixed to w >= 0 (identity when on target), (N, 4)."""
    q = quat_mul(quat_conjugate(s.target_quat), s.base_quat)
    return torch.where(q[:, :1] < 0, -q, q)


def actor_frame(s: MdpState, out: torch.Tensor, nominal_joint_pos: torch.Tensor) -> torch.Tensor:
    """Write one actor frame (N, 88) into `out` in Table 1 order; a wider `out` (91) also gets the goal."""
    torch.sub(s.joint_pos, nominal_joint_pos, out=out[:, 0:26])  # joint position (from nominal), 26
    out[:, 26:52] = s.joint_vel  # joint velocity, 26
    out[:, 52:55] = s.base_ang_vel  # base angular velocity, 3
    out[:, 55:58] = quat_to_euler_xyz(s.base_quat)  # base Euler angles, 3
    out[:, 58:84] = s.actions  # last action (the one just applied), 26
    out[:, 84:88] = relative_orientation(s)  # relative orientation q_diff, 4
    if out.shape[1] > ACTOR_FRAME_DIM:
        out[:, 88:91] = s.goal_b  # ours: the goal relative to the base, base frame, 3
    return out


def critic_frame(s: MdpState, actor: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """Write one critic frame (N, 99, or 102 with a goal): the actor frame plus privileged rows of Table 1."""
    a = actor.shape[1]
    out[:, 0:a] = actor  # the actor's 88 (91)
    out[:, a : a + 3] = s.base_lin_vel  # base linear velocity, 3
    out[:, a + 3 : a + 7] = s.limb_contact  # limb contact detection, 4
    out[:, a + 7 : a + 11] = s.target_quat  # target orientation, 4
    return out


class FrameStack:
    """History of the last `frames` frames, flattened oldest to newest: (N, frames * dim).

    A sliding window over a wider buffer of `capacity` frames: a push writes one frame after the
    window and moves the window by one frame, so it copies `dim` numbers per env instead of
    shifting the whole history (at 256 envs x 15 x 88 that shift was ~1.3 MB, the step's largest
    copy). When the window reaches the end of the buffer, its newest `frames - 1` frames move to
    the front once. `current` is therefore a strided view (row stride `capacity * dim`), which
    `BatchedEnv.get_observations` copies into contiguous tensors for its consumers.

    The values of a tensor returned by `push`/`current` survive the next push (a move to the front
    writes frames [0, frames), which a window at the end never overlaps while capacity >= 2 * frames),
    but not a `reset` in the next step: it zeroes the history of the reset envs in the new window,
    which shares all but one frame with the old one. A consumer that keeps an observation across a
    step must copy it (BatchedEnv.get_observations does, for every consumer).
    """

    def __init__(self, num_envs: int, frames: int, dim: int, device: str, capacity: int = 0):
        capacity = capacity or 4 * frames
        if capacity < 2 * frames:
            raise ValueError(f"FrameStack capacity must be >= 2 * frames = {2 * frames}, got {capacity}")
        self.num_envs, self.frames, self.dim, self.capacity = num_envs, frames, dim, capacity
        self._buf = torch.zeros(num_envs, capacity * dim, device=device)
        self._end = frames  # the window is frames [end - frames, end) of the buffer
        self._view = self._window()

    def _window(self) -> torch.Tensor:
        d = self.dim
        return self._buf[:, (self._end - self.frames) * d : self._end * d]

    @property
    def current(self) -> torch.Tensor:
        return self._view

    def push(self, frame: torch.Tensor) -> torch.Tensor:
        """Append the newest frame (N, dim), dropping the oldest."""
        d, keep = self.dim, self.frames - 1
        if self._end == self.capacity:  # move the newest frames - 1 to the front, once per capacity - frames
            self._buf[:, : keep * d] = self._buf[:, (self._end - keep) * d : self._end * d]
            self._end = keep
        self._buf[:, self._end * d : (self._end + 1) * d] = frame
        self._end += 1
        self._view = self._window()
        return self._view

    def reset(self, ids: torch.Tensor, frame: torch.Tensor) -> None:
        """Clear the history of envs `ids` and put `frame` (k, dim) as their newest frame."""
        buf = self.current
        buf[ids] = 0.0
        buf[ids, -self.dim :] = frame

    def load(self, stacked: torch.Tensor) -> None:
        """Set the whole history from a flattened (N, frames * dim) stack (e.g. a checkpoint)."""
        self.current.copy_(stacked)
