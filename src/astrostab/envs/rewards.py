"""Table 2 reward terms: one small pure function per row, (MdpState, params) -> (N,).

The sign and weight live in RewardCfg (Table 2 "reward scale"); kernels here are unweighted.
"""

from __future__ import annotations

import torch

from astrostab.envs.state import Columns, MdpState, take


def lin_vel_exp(s: MdpState, rate: float) -> torch.Tensor:
    """Reward a still base: exp(-4 ||v^b||_2) (Table 2 "Lin. vel. tracking")."""
    return torch.exp(-rate * s.lin_speed)


def approach_vel_exp(s: MdpState, rate: float, cruise_mps: float, gain_per_s: float) -> torch.Tensor:
    """Track the approach velocity toward the goal: exp(-rate ||v^b - v*||), v* along the goal direction at
    min(cruise, gain * distance), so 0 at the goal (ours: `lin_vel_exp` with a moving command, tasks with a goal)."""
    speed = torch.clamp(s.goal_dist * gain_per_s, max=cruise_mps)
    command = s.goal_b * (speed / s.goal_dist.clamp_min(1e-6)).unsqueeze(-1)
    return torch.exp(-rate * torch.linalg.vector_norm(s.base_lin_vel - command, dim=-1))


def goal_progress(s: MdpState, cruise_mps: float, radius_m: float) -> torch.Tensor:
    """Reward speed toward the goal, v^b . goal_b / |goal_b| / cruise clipped to [-1, 1], 0 within the radius
    (ours, tasks with a goal: standing still earns nothing, where `approach_vel_exp` pays most of its scale)."""
    toward = (s.base_lin_vel * s.goal_b).sum(dim=-1) / s.goal_dist.clamp_min(1e-6)
    return torch.where(s.goal_dist > radius_m, (toward / cruise_mps).clamp(-1.0, 1.0), 0.0)


def ang_vel_exp(s: MdpState, rate: float) -> torch.Tensor:
    """Reward a non-spinning base: exp(-3.5 ||w^b||_2) (Table 2 "Ang. vel. tracking")."""
    return torch.exp(-rate * s.ang_speed)


def orientation_exp(s: MdpState, rate: float) -> torch.Tensor:
    """Reward the target attitude: exp(-4 dtheta), dtheta of eq. (1) (Table 2 "Orientation tracking")."""
    return torch.exp(-rate * s.attitude_error)


def joint_extension_exp(s: MdpState, elbow_ids: Columns, knee_ids: Columns) -> torch.Tensor:
    """Reward extended elbows and knees: exp(-||q_elbow||) + exp(-||q_knee||) (Table 2 "Joint tracking")."""
    elbow = torch.linalg.vector_norm(take(s.joint_pos, elbow_ids), dim=-1)
    knee = torch.linalg.vector_norm(take(s.joint_pos, knee_ids), dim=-1)
    return torch.exp(-elbow) + torch.exp(-knee)


def dof_pos_limits(s: MdpState, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Penalize joints beyond their limits: sum ReLU(q - q_max) + ReLU(q_min - q) (Table 2 "Dof pos limits")."""
    return (torch.relu(s.joint_pos - upper) + torch.relu(lower - s.joint_pos)).sum(dim=-1)


def action_smoothness(s: MdpState) -> torch.Tensor:
    """Penalize jerky actions: ||a_t - 2 a_{t-1} + a_{t-2}||_2 (Table 2 "Action smoothness")."""
    return torch.linalg.vector_norm(s.actions - 2.0 * s.last_actions + s.last_last_actions, dim=-1)


def limb_large_contact(s: MdpState, threshold_n: float, clip_n: float) -> torch.Tensor:
    """Penalize hard limb impacts: sum clamp(||F_i|| - 350, 0, 100) (Table 2 "Limb large contact")."""
    return torch.clamp(s.limb_force - threshold_n, 0.0, clip_n).sum(dim=-1)


def joint_torques(s: MdpState) -> torch.Tensor:
    """Penalize effort: ||tau||_2 (Table 2 "Joint torques")."""
    return torch.linalg.vector_norm(s.joint_torque, dim=-1)


def joint_vel(s: MdpState) -> torch.Tensor:
    """Penalize fast joints: ||qdot||_2 (Table 2 "Joint dof vel")."""
    return torch.linalg.vector_norm(s.joint_vel, dim=-1)


def joint_acc(s: MdpState, dt: float) -> torch.Tensor:
    """Penalize joint accelerations: ||(qdot_t - qdot_{t-1}) / dt||^2 (Table 2 "Joint dof acc.", humanoid-gym form)."""
    return torch.square((s.joint_vel - s.joint_vel_prev) / dt).sum(dim=-1)


def limb_wall_contact(s: MdpState) -> torch.Tensor:
    """Reward bracing: number of hands and feet touching the capsule walls (ours, not in Table 2)."""
    return s.limb_wall.sum(dim=-1)


TERMS = (
    "lin_vel_exp",
    "ang_vel_exp",
    "orientation_exp",
    "joint_extension_exp",
    "dof_pos_limits",
    "action_smoothness",
    "limb_large_contact",
    "joint_torques",
    "joint_vel",
    "joint_acc",
)
"""Table 2 rows in table order; each name is both the function here and its RewardCfg scale."""

EXTRA_TERMS = ("limb_wall_contact",)
"""Our optional terms (scale 0 in the paper preset)."""

SAVED_TERMS_BEFORE_NAMES = (*TERMS, "limb_wall_contact", "action_magnitude", "orientation_fine_exp")
"""Rows of the episode sums in env states saved before they carried their term names (terms were only ever
appended, so such a state holds the first rows - 1 of these); the last two are retired."""

ALL_TERMS = TERMS + EXTRA_TERMS
