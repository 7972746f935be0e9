"""What a task declares to the env: its target attitude, reward terms and end terms (Isaac Lab's manager terms).

The env (`envs/env.py`) assembles whatever a task declares and knows no task itself. A term's kernel is a pure,
batched function `func(state, **params) -> (N,)`; `params(env)` builds its keyword arguments once, at
construction, from the env's config and buffers (so nothing is looked up on the step path). Buffers bound there
must be env attributes or MdpState fields that are only ever written in place (the compiled step reads them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

Params = Callable[[Any], dict[str, Any]]
"""env -> the kernel's keyword arguments, resolved once at construction."""


def no_params(env: Any) -> dict[str, Any]:
    """A kernel of the state alone."""
    return {}


@dataclass(frozen=True)
class TargetAttitude:
    """q_target of eq. (1): the attitude an episode starts in (`start`), or a fixed one (`fixed`, w x y z)."""

    mode: Literal["start", "fixed"]
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RewardTerm:
    """One reward row: weight from the flat config key `env.rewards.<name>` (dt-scaled), kernel `func`."""

    name: str
    func: Callable[..., Any]
    params: Params = no_params


@dataclass(frozen=True)
class DoneTerm:
    """One episode end: its flag kernel; terminal reward from `env.terminal_rewards.<name>`; a `time_out` is
    truncated (bootstrapped by PPO), every other end is terminated."""

    name: str
    func: Callable[..., Any]
    params: Params = no_params
    time_out: bool = False


@dataclass(frozen=True)
class MdpSpec:
    """A task's MDP. `terminations` is in priority order: where several hold in one step, the first names the
    end (a diverged world, flagged by the simulator, always comes first). `calm` is the per-step part of the
    success test that must hold for the dwell window (eq. (1)); the success term reads its count."""

    target: TargetAttitude
    rewards: tuple[RewardTerm, ...]
    terminations: tuple[DoneTerm, ...]
    calm: RewardTerm  # a (N,) bool kernel with its params; `name` is only a label
    goal: bool = False
    """Each episode draws a goal point (env.goal, the curriculum's goal distance) and both frames end with it,
    relative to the base in the base frame (3 more rows each)."""

    def __post_init__(self) -> None:
        names = [t.name for t in self.rewards]
        if len(set(names)) != len(names):
            raise ValueError(f"reward terms must be unique, got {names}")
        ends = [t.name for t in self.terminations]
        if len(set(ends)) != len(ends) or "diverged" in ends:
            raise ValueError(f"end terms must be unique and not 'diverged' (the simulator's), got {ends}")
        if sum(t.time_out for t in self.terminations) != 1:
            raise ValueError(f"exactly one end term must be the time-out, got {ends}")

    @property
    def end_priority(self) -> tuple[str, ...]:
        """End reasons in the order they are resolved (what the deployment contract states)."""
        return ("diverged", *(t.name for t in self.terminations))
