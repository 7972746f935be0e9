"""Section 3.1 terminations and the success test of eq. (1): pure functions (MdpState, params) -> (N,) bool."""

from __future__ import annotations

import torch

from astrostab.envs.state import MdpState


def collision(s: MdpState) -> torch.Tensor:
    """Terminate when the head or torso touches the capsule (condition 1)."""
    return s.head_contact | s.torso_contact


def out_of_bounds(s: MdpState, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Terminate when the torso position leaves [p_min, p_max] on any axis (condition 2)."""
    return ((s.base_pos < lower) | (s.base_pos > upper)).any(dim=-1)


def overspeed(s: MdpState, lin_vel_max_mps: float, ang_vel_max_radps: float) -> torch.Tensor:
    """Terminate when ||v^b|| >= v_max or ||w^b|| >= w_max (condition 3)."""
    return (s.lin_speed >= lin_vel_max_mps) | (s.ang_speed >= ang_vel_max_radps)


def orientation_deviation(s: MdpState, attitude_max_rad: float) -> torch.Tensor:
    """Terminate when dtheta >= theta_max (condition 4)."""
    return s.attitude_error >= attitude_max_rad


def time_out(episode_length: torch.Tensor, max_episode_length: int) -> torch.Tensor:
    """Truncate when the episode has run its maximum number of steps (condition 5)."""
    return episode_length >= max_episode_length


def calm(s: MdpState, lin_vel_min_mps: float, attitude_min_rad: float) -> torch.Tensor:
    """The velocity and attitude parts of eq. (1): ||v^b|| <= v_min and dtheta <= theta_min, now."""
    return (s.lin_speed <= lin_vel_min_mps) & (s.attitude_error <= attitude_min_rad)


def calm_at_goal(s: MdpState, lin_vel_min_mps: float, attitude_min_rad: float, radius_m: float) -> torch.Tensor:
    """`calm` with the base within `radius_m` of the goal (ours: the success test of a task with a goal)."""
    return calm(s, lin_vel_min_mps, attitude_min_rad) & (s.goal_dist <= radius_m)


def mean_ang_speed(window: torch.Tensor) -> torch.Tensor:
    """||w|| of eq. (1) judged over the dwell window: its mean, (N, K) -> (N,), so one calm sample is not enough."""
    return window.mean(dim=-1)


def stabilized(
    calm_steps: torch.Tensor, dwell_steps: int, ang_speed: torch.Tensor, ang_vel_min_radps: float
) -> torch.Tensor:
    """Success (condition 6): eq. (1) held for `dwell_steps` steps, with ||w|| (filtered or not) <= w_min."""
    return (calm_steps >= dwell_steps) & (ang_speed <= ang_vel_min_radps)


def episode_time_out(s: MdpState, episode_length: torch.Tensor, max_episode_length: int) -> torch.Tensor:
    """`time_out` as an end term of the state (the episode counter is the env's)."""
    return time_out(episode_length, max_episode_length)


def stabilized_for_dwell(
    s: MdpState, calm_steps: torch.Tensor, dwell_steps: int, window: torch.Tensor, ang_vel_min_radps: torch.Tensor
) -> torch.Tensor:
    """Success as an end term: `stabilized` with ||w|| judged by its mean over the dwell window."""
    return stabilized(calm_steps, dwell_steps, mean_ang_speed(window), ang_vel_min_radps)


REASONS = ("success", "collision", "out_of_bounds", "overspeed", "orientation_deviation", "time_out", "diverged")
"""Episode end reasons, in the order the env resolves them (a failure in the same step beats success)."""
