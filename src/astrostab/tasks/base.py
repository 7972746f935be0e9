"""What makes a task: its target attitude, its presets, its shipped policy and its Gymnasium id."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from astrostab.config import apply_overrides
from astrostab.train.config import RECIPES, TrainCfg


@dataclass(frozen=True)
class TargetAttitude:
    """q_target of eq. (1): the attitude an episode starts in (`start`), or a fixed one (`fixed`, w x y z)."""

    mode: Literal["start", "fixed"]
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Task:
    """One task on the shared robot, capsule and MDP: everything that differs between tasks lives here."""

    name: str
    summary: str
    target: TargetAttitude
    gym_id: str
    shipped_policy: str | None = None
    """The best policy of the task, relative to astrostab/assets (beside it, its .md card)."""
    presets: dict[str, Callable[[str], TrainCfg]] = field(default_factory=lambda: dict(RECIPES))
    default_preset: str = "cpu"

    def train_cfg(self, preset: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> TrainCfg:
        """A fresh, validated TrainCfg of `preset` (default: the task's best recipe) with `key=value` overrides."""
        name = preset or self.default_preset
        if name not in self.presets:
            raise ValueError(f"unknown preset {name!r} for task {self.name!r}; known presets: {sorted(self.presets)}")
        return apply_overrides(self.presets[name](self.name), list(overrides))
