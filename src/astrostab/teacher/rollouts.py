"""Batched rollouts from held starts: each start's first episode under a constant action or a closed loop."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from astrostab.envs import AstroEnv
from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.tasks import make_env
from astrostab.teacher.table import Loop, feedback_action


class StepMeter:
    """World-steps (env steps x worlds) of every env the stage builds, for its per-part throughput log."""

    def __init__(self) -> None:
        self._envs: list[AstroEnv] = []

    def make_env(self, task: str, cfg, num_envs: int, seed: int) -> AstroEnv:
        """`tasks.make_env`, counted from now until `reset`."""
        env = make_env(task, cfg=cfg, num_envs=num_envs, seed=seed)
        self._envs.append(env)
        return env

    def world_steps(self) -> int:
        """World-steps of the counted envs so far (closed ones included)."""
        return sum(e.common_step_counter * e.num_envs for e in self._envs)

    def reset(self) -> None:
        self._envs = []


METER = StepMeter()
"""The stage's meter: `stage.run_stage` reads it between parts."""


SUCCESS = REASONS.index("success")

def closed_loop(env: AstroEnv, actions: torch.Tensor, loop: Loop | None):
    """The constant `actions`, or (where `loop` is given) a policy: those actions plus the feedback of the state."""
    if loop is None:
        return actions
    feedback, damping = loop
    s = env.state
    return lambda obs: feedback_action(actions, relative_orientation(s), feedback, s.base_ang_vel, damping)

def first_episodes(env: AstroEnv, actions: torch.Tensor | Callable[[dict], torch.Tensor]
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(won, fitness) of each env's first episode from its held start under its constant action (or a policy of
    the observations). Fitness of a loss: -log of the smallest max(v / v_min, dtheta / theta_min, |w| / w_min) it
    reached, plus its longest calm run as a fraction of the dwell window; a win scores 10 and more (earlier is
    better)."""
    n = env.num_envs
    obs, _ = env.reset()
    p, s = env.curriculum.params, env.state
    v_min, th_min, w_min = p.lin_vel_min_mps, math.radians(p.attitude_min_deg), p.ang_vel_min_radps
    ended = torch.zeros(n, dtype=torch.bool)
    won = torch.zeros(n, dtype=torch.bool)
    end_step = torch.zeros(n)
    closest = torch.full((n,), math.inf)
    calm = torch.zeros(n, dtype=torch.long)
    for t in range(env.max_episode_length):
        obs, _, dones, _ = env.step(actions(obs) if callable(actions) else actions)
        live = ~ended
        now = torch.stack([s.lin_speed / v_min, s.attitude_error / th_min, s.ang_speed / w_min], -1).amax(-1)
        closest = torch.where(live, torch.minimum(closest, now), closest)
        calm = torch.where(live, torch.maximum(calm, env.stable_steps), calm)
        new = dones & live
        won |= new & (env.reason == SUCCESS)
        end_step[new] = t + 1
        ended |= dones
        if bool(ended.all()):
            break
    fit = -torch.log(closest) + calm.clamp_max(env.dwell_steps) / env.dwell_steps
    return won, torch.where(won, 11.0 - end_step / env.max_episode_length, fit)

def draw_pool(env: AstroEnv, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    env.hold_starts(None)
    qs, vs = [], []
    while sum(len(q) for q in qs) < n:
        env.reset()
        qs.append(torch.as_tensor(env.sim.qpos, dtype=torch.float64).cpu().clone())
        vs.append(torch.as_tensor(env.sim.qvel, dtype=torch.float64).cpu().clone())
    return torch.cat(qs)[:n], torch.cat(vs)[:n]

def hold(env: AstroEnv, q: torch.Tensor, v: torch.Tensor, actions: torch.Tensor, loop: Loop | None = None):
    env.hold_starts(q, v)
    return first_episodes(env, closed_loop(env, actions, loop))

def run_held(env: AstroEnv, q: torch.Tensor, v: torch.Tensor, actions: torch.Tensor, loop: Loop | None = None
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """(won, fitness) of any number of (start, constant action) pairs, as `first_episodes` scores them, streamed
    through the env: a world whose first episode ends takes the next pair at once, so that no world idles until
    the slowest episode of a batch ends (about half the world-steps of fixed batches, docs/experiments.md SP1)."""
    n, k = len(q), env.num_envs
    slot = torch.arange(k)  # the pair each world runs, -1 once no pair is left for it
    slot[slot >= n] = -1
    rows = torch.arange(k) % n  # worlds beyond the pairs hold copies and count for nothing
    act = actions[rows].clone()
    env.hold_starts(q[rows], v[rows])
    obs, _ = env.reset()
    policy = closed_loop(env, act, loop)
    p, s = env.curriculum.params, env.state
    v_min, th_min, w_min = p.lin_vel_min_mps, math.radians(p.attitude_min_deg), p.ang_vel_min_radps
    won, fit = torch.zeros(n, dtype=torch.bool), torch.zeros(n)
    closest, calm = torch.full((k,), math.inf), torch.zeros(k, dtype=torch.long)
    length = torch.zeros(k, dtype=torch.long)
    nxt = min(n, k)
    while bool((slot >= 0).any()):
        obs, _, dones, _ = env.step(policy(obs) if callable(policy) else policy)
        length += 1
        live = slot >= 0
        now = torch.stack([s.lin_speed / v_min, s.attitude_error / th_min, s.ang_speed / w_min], -1).amax(-1)
        closest = torch.where(live, torch.minimum(closest, now), closest)
        calm = torch.where(live, torch.maximum(calm, env.stable_steps), calm)
        ended = (dones & live).nonzero().squeeze(-1)
        if ended.numel() == 0:
            continue
        pair = slot[ended]
        w = env.reason[ended] == SUCCESS
        f = -torch.log(closest[ended]) + calm[ended].clamp_max(env.dwell_steps) / env.dwell_steps
        won[pair] = w
        fit[pair] = torch.where(w, 11.0 - length[ended].float() / env.max_episode_length, f)
        closest[ended], calm[ended], length[ended] = math.inf, 0, 0
        take = ended[: max(0, min(len(ended), n - nxt))]
        slot[ended[len(take):]] = -1
        if len(take):
            new = torch.arange(nxt, nxt + len(take))
            nxt += len(take)
            slot[take], act[take] = new, actions[new]
            env.hold_starts_at(take, q[new], v[new])
            env.reset_envs(take)
            obs = env.get_observations()
    return won, fit

def wins_of(env: AstroEnv, q: torch.Tensor, v: torch.Tensor, actions: torch.Tensor,
          loop: Loop | None = None) -> torch.Tensor:
    return run_held(env, q, v, actions, loop)[0]
