"""The teacher itself: a brace offset per bin of the start attitude, plus a linear attitude feedback."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from astrostab.envs.observations import relative_orientation
from astrostab.envs.state import MdpState
from astrostab.train.checkpoint import atomic_write
from astrostab.train.config import TeacherCfg


def bins_per_axis(tc: TeacherCfg, max_deg: float) -> int:
    return max(1, math.ceil(2.0 * max_deg / tc.bin_deg - 1e-9))

def attitude_bin(quat_wxyz: torch.Tensor, bin_deg: float, max_deg: float, nb: int) -> torch.Tensor:
    """Bin axis * nb + angle bin of each one-axis start rotation (the largest of x, y, z names the axis)."""
    quat_wxyz = quat_wxyz * torch.where(quat_wxyz[:, :1] < 0, -1.0, 1.0)  # q and -q are the same attitude
    xyz = quat_wxyz[:, 1:]
    axis = xyz.abs().argmax(dim=1)
    angle = 2.0 * torch.rad2deg(torch.atan2(xyz.gather(1, axis[:, None])[:, 0], quat_wxyz[:, 0]))
    return axis * nb + ((angle + max_deg) / bin_deg).floor().long().clamp(0, nb - 1)

def mirror_partner(b: int, nb: int) -> int | None:
    """The bin that the left-right mirror maps bin b onto: roll and yaw angles change sign; pitch bins have none."""
    axis, i = divmod(b, nb)
    return None if axis == 1 else axis * nb + nb - 1 - i

def attitude_error_vector(q_diff: torch.Tensor) -> torch.Tensor:
    """(N, 3) rad: the small-angle rotation vector 2 vec(q_diff) of the actor's q_diff = q_target^-1 q_base."""
    return 2.0 * q_diff[:, 1:] * torch.where(q_diff[:, :1] < 0, -1.0, 1.0)

def feedback_action(base: torch.Tensor, q_diff: torch.Tensor, feedback: torch.Tensor,
                    ang_vel: torch.Tensor | None = None, damping: float = 0.0) -> torch.Tensor:
    """`base` plus the linear correction of the observed attitude error and `damping` s of body rate, clamped."""
    e = attitude_error_vector(q_diff)
    if ang_vel is not None and damping:
        e = e + damping * ang_vel
    return (base + e @ feedback.T).clamp(-1.0, 1.0)

Loop = tuple[torch.Tensor, float]
"""(feedback (26, 3), damping s): the teacher's attitude feedback, added to a search's constant actions."""

class TiltTable:
    """The teacher: a brace offset (action space) per attitude bin, read from the episode's target attitude (or,
    `by_start`, its start attitude), plus (where `feedback` is given, (26, 3)) a linear correction of what the actor
    observes: the attitude error in q_diff, with `damping` seconds of the body's angular velocity added so that the
    correction damps its turn."""

    def __init__(self, offsets: torch.Tensor, bin_deg: float, max_deg: float, feedback: torch.Tensor | None = None,
                 damping: float = 0.0, by_start: bool = False):
        self.offsets, self.bin_deg, self.max_deg = offsets, bin_deg, max_deg
        self.feedback, self.damping = feedback, damping
        self.by_start = by_start  # the bin of the start's attitude (a fixed target tells no starts apart)
        self.nb = offsets.shape[0] // 3
        self.delayed: list[Loop] = []  # the feedback and damping per delay step 1, 2, ... (privileged)

    def teach_delays(self, tc: TeacherCfg) -> None:
        """`delayed` from the config: the feedback times `delay_feedback_scale`'s k-th entry, with that step's
        damping (none without a feedback)."""
        self.delayed = [] if self.feedback is None else [
            (scale * self.feedback, d) for scale, d in zip(tc.delay_feedback_scale, tc.delay_feedback_damping_s,
                                                           strict=True)]

    def __call__(self, target_quat: torch.Tensor, q_diff: torch.Tensor | None = None,
                 ang_vel: torch.Tensor | None = None) -> torch.Tensor:
        a = self.offsets[attitude_bin(target_quat, self.bin_deg, self.max_deg, self.nb)]
        if self.feedback is None or q_diff is None:
            return a
        return feedback_action(a, q_diff, self.feedback, ang_vel, self.damping)

    def act(self, s: MdpState, start_quat: torch.Tensor | None = None,
            delays: torch.Tensor | None = None) -> torch.Tensor:
        """The teacher's action; where `delays` (each world's action delay, policy steps) is given and `delayed`
        is set, a world with a delay of k >= 1 gets the feedback of `delayed`'s k-th entry (the last for more)."""
        key = start_quat if self.by_start else s.target_quat
        if self.feedback is None:
            return self(key)
        base, q_diff = self(key), relative_orientation(s)
        a = feedback_action(base, q_diff, self.feedback, s.base_ang_vel, self.damping)
        if delays is None:
            return a
        for k, (feedback, damping) in enumerate(self.delayed, start=1):
            late = (delays >= k) if k == len(self.delayed) else (delays == k)
            a = torch.where(late[:, None], feedback_action(base, q_diff, feedback, s.base_ang_vel, damping), a)
        return a

class SavedTable(NamedTuple):
    offsets: torch.Tensor  # what the teacher holds: the search's results, after the mirror pass if `mirrored`
    searched: torch.Tensor  # each bin's search result (kept offset or the brace), before any mirror pass
    done: list[int]
    bin_deg: float
    max_deg: float
    mirrored: bool
    refined: list[int]  # bins the refinement has looked at (refined or not)
    held_wins: torch.Tensor  # per bin: held-out starts its searched offset wins (-1: not recorded)

def load_table(path: Path) -> SavedTable:
    """A teacher_table.npz (one saved before the mirror pass existed: searched = offsets, not mirrored); a
    one-line ValueError for anything else."""
    try:
        with np.load(path) as saved:
            offsets, done = saved["offsets"], [int(b) for b in saved["done"]]
            bin_deg, max_deg = float(saved["bin_deg"]), float(saved["max_deg"])
            searched = saved.get("searched", offsets)
            mirrored = bool(saved.get("mirrored", False))
            refined = [int(b) for b in saved.get("refined", [])]
            held_wins = saved.get("held_wins", np.full(len(offsets), -1))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ValueError(f"teacher table {path}: not a teacher_table.npz ({type(e).__name__}: {e})") from None
    t = torch.from_numpy
    return SavedTable(t(offsets).float(), t(searched).float(), done, bin_deg, max_deg, mirrored, refined,
                      t(np.asarray(held_wins)).long())

def save_table(path: Path, offsets: torch.Tensor, searched: torch.Tensor, done: list[int], bin_deg: float,
                max_deg: float, mirrored: bool, refined: list[int], held_wins: torch.Tensor) -> None:
    atomic_write(path, lambda f: np.savez(f, offsets=offsets.numpy(), searched=searched.numpy(),
                                          done=np.array(sorted(done)), bin_deg=bin_deg, max_deg=max_deg,
                                          mirrored=mirrored, refined=np.array(sorted(refined), dtype=np.int64),
                                          held_wins=held_wins.numpy()))
