"""Curriculum of Tables 5-7 (Algorithm 1).

Every level moves all ranges and thresholds by one increment, clipped, so the parameters of
level c are a pure function of c: R_s(c) = clip(R_s(1) + (c - 1) dR_s, max) and
R_g(c) = clip(R_g(1) - (c - 1) dR_g, min). The final level C is the first level at which every
range is at its maximum and every threshold at its minimum (21 for the paper's tables).
The level advances when the mean per-step reward of the lin-vel and orientation terms, over the
episodes completed since the last check, reaches eta * mu for both (Algorithm 1, line 12).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from astrostab.envs.config import CurriculumCfg


@dataclass(frozen=True)
class LevelParams:
    """Reset ranges (Table 5) and success/failure thresholds (Table 6) of one curriculum level."""

    level: int
    lin_vel_range_mps: tuple[float, float, float]  # +- per axis x, y, z (world frame)
    euler_range_deg: tuple[float, float, float]  # +- per axis roll, pitch, yaw
    lin_vel_min_mps: float  # success v_min
    lin_vel_max_mps: float  # overspeed v_max
    attitude_min_deg: float  # success theta_min
    attitude_max_deg: float  # failure theta_max
    ang_vel_min_radps: float  # success w_min (ours)
    goal_distance_m: float = 0.0  # start-to-goal distance (ours; tasks with a goal)

    @property
    def attitude_min_rad(self) -> float:
        return math.radians(self.attitude_min_deg)

    @property
    def attitude_max_rad(self) -> float:
        return math.radians(self.attitude_max_deg)


def _steps_to_limit(start, limit, step) -> int:
    start, limit = np.atleast_1d(start), np.atleast_1d(limit)
    gap = np.abs(np.asarray(limit, float) - np.asarray(start, float))
    if step <= 0:
        return 0 if np.all(gap == 0) else 10**9
    return int(np.max(np.ceil(gap / step - 1e-9)))


def final_level(cfg: CurriculumCfg, ang_vel_min_radps: float = 0.1, goal: bool = False) -> int:
    """C: the first level at which every Table 5 range is at max and every Table 6 threshold at min (and, for a
    task with a goal, the goal distance at its max)."""
    steps = [
        _steps_to_limit(cfg.ang_vel_threshold_init_radps, ang_vel_min_radps, cfg.ang_vel_threshold_step_radps),
        _steps_to_limit(cfg.lin_vel_range_init_mps, cfg.lin_vel_range_max_mps, cfg.lin_vel_range_step_mps),
        _steps_to_limit(cfg.euler_range_init_deg, cfg.euler_range_max_deg, cfg.euler_range_step_deg),
    ]
    for i in range(2):
        steps.append(
            _steps_to_limit(
                cfg.lin_vel_threshold_init_mps[i], cfg.lin_vel_threshold_min_mps[i], cfg.lin_vel_threshold_step_mps[i]
            )
        )
        steps.append(
            _steps_to_limit(
                cfg.attitude_threshold_init_deg[i],
                cfg.attitude_threshold_min_deg[i],
                cfg.attitude_threshold_step_deg[i],
            )
        )
    if goal:
        steps.append(_steps_to_limit(cfg.goal_distance_init_m, cfg.goal_distance_max_m, cfg.goal_distance_step_m))
    return 1 + max(steps)


def level_params(cfg: CurriculumCfg, level: int, ang_vel_min_radps: float = 0.1) -> LevelParams:
    """Parameters of curriculum level `level` (1-based), by Algorithm 1 lines 13-14."""
    k = level - 1
    w = max(cfg.ang_vel_threshold_init_radps - k * cfg.ang_vel_threshold_step_radps, ang_vel_min_radps)
    lin = np.minimum(np.add(cfg.lin_vel_range_init_mps, k * cfg.lin_vel_range_step_mps), cfg.lin_vel_range_max_mps)
    eul = np.minimum(np.add(cfg.euler_range_init_deg, k * cfg.euler_range_step_deg), cfg.euler_range_max_deg)
    v = np.maximum(
        np.subtract(cfg.lin_vel_threshold_init_mps, np.multiply(k, cfg.lin_vel_threshold_step_mps)),
        cfg.lin_vel_threshold_min_mps,
    )
    th = np.maximum(
        np.subtract(cfg.attitude_threshold_init_deg, np.multiply(k, cfg.attitude_threshold_step_deg)),
        cfg.attitude_threshold_min_deg,
    )
    d = min(cfg.goal_distance_init_m + k * cfg.goal_distance_step_m, cfg.goal_distance_max_m)
    r = lambda a: tuple(round(float(x), 10) for x in a)  # noqa: E731  (drop float noise of the sums)
    return LevelParams(level, r(lin), r(eul), *r(v[:1]), *r(v[1:]), *r(th[:1]), *r(th[1:]), *r([w]), *r([d]))


class Curriculum:
    """Level state of Algorithm 1; `record()` episodes, `maybe_advance()` once per env step."""

    def __init__(self, cfg: CurriculumCfg, reward_scales: tuple[float, float], ang_vel_min_radps: float = 0.1,
                 goal: bool = False):
        self.cfg = cfg
        self.ang_vel_min_radps = ang_vel_min_radps  # final-level w_min (terminations.ang_vel_min_radps)
        self.max_level = final_level(cfg, ang_vel_min_radps, goal)
        self.reward_scales = reward_scales  # effective per-step scales mu of [lin-vel, orientation]
        self.level = min(cfg.start_level, self.max_level)
        self.max_level_reached = self.level
        self.pinned = not cfg.enabled
        self._sum = np.zeros(2)
        self._episodes = 0
        self._steps = 0
        self.last_statistic = np.zeros(2)
        self.params = level_params(cfg, self.level, ang_vel_min_radps)

    @property
    def thresholds(self) -> np.ndarray:
        """eta * mu: what the mean per-step [lin-vel, orientation] reward must reach."""
        return np.multiply(self.cfg.eta, self.reward_scales)

    def record(self, per_step_reward: np.ndarray) -> None:
        """Add finished episodes' mean per-step [lin-vel, orientation] rewards, shape (k, 2)."""
        self._sum += per_step_reward.sum(axis=0)
        self._episodes += per_step_reward.shape[0]

    def maybe_advance(self, success_rate: float = math.nan) -> bool:
        """Count one env step; every `check_interval_steps` apply Algorithm 1 line 12. True if the level rose.

        `success_rate` (a `SuccessCohort` rate; NaN while none is complete) gates the advance only when
        `min_success_rate` > 0 (ours); with `reward_gate` off (ours) it is the only test.
        """
        self._steps += 1
        if self.pinned or self._steps < self.cfg.check_interval_steps or self._episodes < self.cfg.min_episodes:
            return False
        self.last_statistic = self._sum / self._episodes
        self._sum[:] = 0.0
        self._episodes = 0
        self._steps = 0
        gate = self.cfg.min_success_rate
        succeeded = gate <= 0.0 or (not math.isnan(success_rate) and success_rate >= gate)
        rewarded = not self.cfg.reward_gate or bool(np.all(self.last_statistic >= self.thresholds))
        if self.level < self.max_level and succeeded and rewarded:
            self.set_level(self.level + 1)
            return True
        return False

    def set_level(self, level: int) -> None:
        """Move to `level` (clipped to [1, C])."""
        self.level = int(min(max(level, 1), self.max_level))
        self.max_level_reached = max(self.max_level_reached, self.level)
        self.params = level_params(self.cfg, self.level, self.ang_vel_min_radps)

    def pin(self, level: int | str) -> None:
        """Fix the level for evaluation: an int, "final" (C) or "max-reached"."""
        if level == "final":
            level = self.max_level
        elif level == "max-reached":
            level = self.max_level_reached
        elif not isinstance(level, int):
            raise ValueError(f"curriculum level must be an int, 'final' or 'max-reached', got {level!r}")
        if not 1 <= level <= self.max_level:
            raise ValueError(f"curriculum level {level} does not exist: levels are 1 to {self.max_level} (final)")
        self.set_level(level)
        self.pinned = True

    def state_dict(self) -> dict:
        """Everything needed to resume: level, best level, pin and the partial statistics window."""
        return {
            "level": self.level,
            "max_level_reached": self.max_level_reached,
            "pinned": self.pinned,
            "sum": self._sum.tolist(),
            "episodes": self._episodes,
            "steps": self._steps,
        }

    def load_state_dict(self, state: dict) -> None:
        self.set_level(int(state["level"]))
        self.max_level_reached = int(state["max_level_reached"])
        self.pinned = bool(state["pinned"])
        self._sum = np.asarray(state["sum"], dtype=float)
        self._episodes = int(state["episodes"])
        self._steps = int(state["steps"])


class SuccessCohort:
    """An unbiased success rate for the curriculum's success gate: the first episode each env starts.

    The paper's metric (the last 50 completed episodes) misleads a gate twice: right after a level
    change it still holds episodes of the easier level, and the first episodes to end at a new level
    are the short ones, i.e. the quick successes (with it, a gate once climbed from level 8 to 10 in four
    iterations without a new success). A cohort takes the first episode that every one of the
    N envs starts after it opened and reports successes / N once all N have ended; the next cohort
    opens at once. Each env's episodes are i.i.d. at a fixed level and policy, so the rate is the
    per-episode success probability, whatever the episode lengths.
    """

    def __init__(self, num_envs: int, device: str = "cpu"):
        self.num_envs = num_envs
        self._sampled = torch.zeros(num_envs, dtype=torch.bool, device=device)  # env's cohort episode began
        self._member = torch.zeros(num_envs, dtype=torch.bool, device=device)  # current episode is that one
        self._ended = 0
        self._successes = 0
        self.rate = math.nan
        """Success rate of the last complete cohort since `restart()`, NaN until one is complete."""

    def restart(self) -> None:
        """Forget every cohort (the level changed): the next episode each env starts opens a new one."""
        self._open()
        self.rate = math.nan

    def _open(self) -> None:
        self._sampled.zero_()
        self._member.zero_()
        self._ended = self._successes = 0

    def started(self, ids: torch.Tensor) -> None:
        """Envs `ids` begin an episode: each env's first since the cohort opened joins it."""
        new = ids[~self._sampled[ids]]
        self._sampled[new] = True
        self._member[new] = True

    def ended(self, ids: torch.Tensor, success: torch.Tensor) -> float | None:
        """Envs `ids` ended their episodes, `success` (k,) bool; the cohort's rate when this completed it."""
        member = self._member[ids]
        self._ended += int(member.sum())
        self._successes += int((member & success).sum())
        self._member[ids] = False
        if self._ended < self.num_envs:
            return None
        self.rate = self._successes / self.num_envs
        self._open()
        return self.rate

    def state_dict(self) -> dict:
        return {
            "sampled": self._sampled.clone(),
            "member": self._member.clone(),
            "ended": self._ended,
            "successes": self._successes,
            "rate": self.rate,
        }

    def load_state_dict(self, state: dict) -> None:
        self._sampled.copy_(state["sampled"])
        self._member.copy_(state["member"])
        self._ended, self._successes = int(state["ended"]), int(state["successes"])
        self.rate = float(state["rate"])
