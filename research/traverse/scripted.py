"""Scripted controllers for `traverse` (research, not shipped): brace offsets toward the goal, then the brace.

A periodic gait (`gait_actions`) or a push-recover stroke (`push_actions`) of the sagittal joints, one parameter
set per direction (searched by gait_search.py / push_search.py at the final level's starts), plays until the goal
is within `brake_m`, then action 0 (the brace). `ScriptedTraverse` reads only the actor's observation.
Run from the repository root with PYTHONPATH=src:research/traverse.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from astrostab.envs.observations import ACTOR_FRAME_DIM, frame_dims
from astrostab.robot import JOINT_NAMES

NUM_PARAMS = 10
"""Frequency, five amplitudes (hip, knee, ankle, shoulder, elbow pitch), three phases, the legs' antiphase."""

_J = {n: i for i, n in enumerate(JOINT_NAMES)}
_HIP = [_J["left_leg_hip_pitch"], _J["right_leg_hip_pitch"]]
_KNEE = [_J["left_leg_knee"], _J["right_leg_knee"]]
_ANKLE = [_J["left_leg_ankle_pitch"], _J["right_leg_ankle_pitch"]]
_SHOULDER = [_J["left_arm_shoulder_pitch"], _J["right_arm_shoulder_pitch"]]
_ELBOW = [_J["left_arm_elbow_pitch"], _J["right_arm_elbow_pitch"]]

GAIT_PLUS = (0.0,) * NUM_PARAMS
"""The +x gait's parameters (research/traverse/gait_search.py)."""
GAIT_MINUS = (0.0,) * NUM_PARAMS
"""The -x gait's parameters."""
BRAKE_M = 0.3
"""Brace once the goal is this close."""


def gait_actions(params: torch.Tensor, step: torch.Tensor, dt: float) -> torch.Tensor:
    """Actions (N, 26) of gaits `params` (N, 10), each entry in [-1, 1], at policy step `step` (N,)."""
    n = params.shape[0]
    freq = 0.3 + 0.45 * (params[:, 0] + 1.0)  # 0.3-1.2 Hz: the target filter passes up to ~1 Hz
    w = 2.0 * math.pi * freq * step.to(params.dtype) * dt
    amp, phase = params[:, 1:6], params[:, 6:9] * math.pi
    legs = torch.stack([torch.ones(n), torch.where(params[:, 9] > 0, -1.0, 1.0)], dim=1)  # (N, 2): left, right
    a = torch.zeros(n, 26, dtype=params.dtype)
    a[:, _HIP] = (amp[:, 0] * torch.sin(w)).unsqueeze(1) * legs
    a[:, _KNEE] = (amp[:, 1] * torch.sin(w + phase[:, 0])).unsqueeze(1) * legs
    a[:, _ANKLE] = (amp[:, 2] * torch.sin(w)).unsqueeze(1) * legs
    a[:, _SHOULDER] = (amp[:, 3] * torch.sin(w + phase[:, 1])).unsqueeze(1) * -legs
    a[:, _ELBOW] = (amp[:, 4] * torch.sin(w + phase[:, 2])).unsqueeze(1) * -legs
    return a.clamp(-1.0, 1.0)


PUSH_PARAMS = 12
"""Push offsets (hip, knee, ankle, shoulder, elbow pitch; both sides alike), recovery offsets (the same five),
the push's and the recovery's durations: a stroke repeated until the brake."""


def push_actions(params: torch.Tensor, step: torch.Tensor, dt: float) -> torch.Tensor:
    """Actions (N, 26) of push-recover strokes `params` (N, 12), entries in [-1, 1], at policy step `step` (N,)."""
    n = params.shape[0]
    push_s = 0.3 + 0.6 * (params[:, 10] + 1.0)  # 0.3-1.5 s
    recover_s = 0.3 + 0.6 * (params[:, 11] + 1.0)
    phase = torch.remainder(step.to(params.dtype) * dt, push_s + recover_s)
    offsets = torch.where((phase < push_s).unsqueeze(1), params[:, 0:5], params[:, 5:10])  # (N, 5)
    a = torch.zeros(n, 26, dtype=params.dtype)
    for col, joints in enumerate((_HIP, _KNEE, _ANKLE, _SHOULDER, _ELBOW)):
        a[:, joints] = offsets[:, col : col + 1]
    return a.clamp(-1.0, 1.0)


def attitude_feedback(a: torch.Tensor, q_diff: torch.Tensor, ang_vel: torch.Tensor, feedback: torch.Tensor,
                      damping_s: float) -> torch.Tensor:
    """`a` plus the teacher's linear attitude correction (26, 3) of 2 vec(q_diff) + damping_s w, clamped."""
    e = 2.0 * q_diff[:, 1:] * torch.where(q_diff[:, :1] < 0, -1.0, 1.0) + damping_s * ang_vel
    return (a + e @ feedback.T).clamp(-1.0, 1.0)


class ScriptedTraverse:
    """obs -> actions like an actor: the gait toward the goal's side, the brace within `brake_m` of it.

    A fresh episode is recognised by its frame stack (every frame but the newest is zero after a reset), which
    restarts the gait's phase; the direction is the sign of the goal's x in the base frame.
    """

    def __init__(self, dt: float, frames: int, kind: str = "push", plus=GAIT_PLUS, minus=GAIT_MINUS,
                 brake_m: float = BRAKE_M, feedback: torch.Tensor | None = None, damping_s: float = 0.3):
        self.dt, self.frames, self.brake_m = dt, frames, brake_m
        self.feedback, self.damping_s = feedback, damping_s
        self.actions = {"push": push_actions, "gait": gait_actions}[kind]
        self.dim = frame_dims(goal=True)[0]
        self.plus, self.minus = torch.tensor(plus), torch.tensor(minus)
        self.step: torch.Tensor | None = None

    def __call__(self, obs) -> torch.Tensor:
        x = obs["actor"] if not isinstance(obs, torch.Tensor) else obs
        newest = x[:, -self.dim:]
        goal = newest[:, ACTOR_FRAME_DIM:ACTOR_FRAME_DIM + 3]
        if self.step is None or self.step.shape[0] != x.shape[0]:
            self.step = torch.zeros(x.shape[0], dtype=torch.long)
        fresh = (x[:, -2 * self.dim:-self.dim] == 0).all(dim=-1) if self.frames > 1 else torch.zeros_like(self.step,
                                                                                                            dtype=bool)
        self.step = torch.where(fresh, 0, self.step)
        params = torch.where((goal[:, 0] >= 0).unsqueeze(1), self.plus, self.minus)
        a = self.actions(params, self.step, self.dt)
        self.step = self.step + 1
        far = torch.linalg.vector_norm(goal, dim=-1) > self.brake_m
        a = torch.where(far.unsqueeze(1), a, 0.0)
        if self.feedback is not None:
            a = attitude_feedback(a, newest[:, 84:88], newest[:, 52:55], self.feedback, self.damping_s)
        return a


def from_file(path, dt: float, frames: int, brake_m: float = BRAKE_M, feedback: torch.Tensor | None = None
              ) -> ScriptedTraverse:
    """The controller of a search's .npz (gait_search.py: 10 parameters, push_search.py: 12, or a `kind` entry)."""
    z = np.load(path)
    kind = str(z["kind"]) if "kind" in z.files else ("gait" if z["plus"].size == NUM_PARAMS else "push")
    return ScriptedTraverse(dt, frames, kind=kind, plus=tuple(z["plus"].tolist()), minus=tuple(z["minus"].tolist()),
                            brake_m=brake_m, feedback=feedback)
