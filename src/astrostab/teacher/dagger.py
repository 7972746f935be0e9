"""DAgger: the paper's actor regressed on the teacher's action in the states the student itself visits."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import torch
from rsl_rl.models import MLPModel

from astrostab.envs import AstroEnv
from astrostab.envs.config import EnvCfg
from astrostab.teacher.rollouts import METER, SUCCESS
from astrostab.teacher.table import TiltTable
from astrostab.train.config import TeacherCfg, TrainCfg


@torch.no_grad()
def _collect(env: AstroEnv, actor: MLPModel, teacher: TiltTable, tc: TeacherCfg, use_teacher: bool,
             xs: torch.Tensor, ys: torch.Tensor) -> tuple[int, int]:
    """One rollout of the teacher or the student; every `sample_every`-th step's (actor obs, label) into xs, ys."""
    obs = env.get_observations()
    n, row, wins, ends = env.num_envs, 0, 0, 0
    for t in range(tc.dagger_steps):
        keep = t % tc.sample_every == 0
        label = teacher.act(env.state, env.start_quat, env.domain.delays) if keep or use_teacher else None
        if keep:
            xs[row : row + n], ys[row : row + n] = obs["actor"], label
            row += n
        obs, _, dones, _ = env.step(label if use_teacher else actor(obs))
        ends += int(dones.sum())
        wins += int((dones & (env.reason == SUCCESS)).sum())
    return wins, ends


def dagger_env_cfg(cfg: TrainCfg) -> EnvCfg:
    """The env DAgger's worlds run: the run's own, with the teacher stage's delay and friction draws where set
    (the student learns to act on what a delay or a slipperier capsule does; the teacher stays nominal)."""
    tc = cfg.teacher
    if tc.dagger_delay_steps[1] == 0 and tc.dagger_friction_scale == (1.0, 1.0):
        return cfg.env
    env_cfg = copy.deepcopy(cfg.env)
    if tc.dagger_delay_steps[1] > 0:
        env_cfg.domain.action_delay_steps = tc.dagger_delay_steps
    if tc.dagger_friction_scale != (1.0, 1.0):
        env_cfg.domain.friction_scale = tc.dagger_friction_scale
    return env_cfg


def distill(cfg: TrainCfg, actor: MLPModel, teacher: TiltTable, seed: int,
            log: Callable[[str], None] = print) -> MLPModel:
    """DAgger: round 0 rolls out the teacher, later rounds the student; the actor's mean is regressed (MSE) on
    the teacher's action over all rounds so far. The observation normaliser stays as PPO left it. The worlds draw
    `teacher.dagger_delay_steps` of action delay and `teacher.dagger_friction_scale` where set (`dagger_env_cfg`),
    and the teacher reads each world's delay."""
    tc = cfg.teacher
    env = METER.make_env(cfg.task, dagger_env_cfg(cfg), num_envs=tc.dagger_envs, seed=seed)
    env.curriculum.pin("final")
    env.reset()
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=tc.learning_rate)
    gen = torch.Generator().manual_seed(seed)
    per_round = tc.dagger_envs * math.ceil(tc.dagger_steps / tc.sample_every)
    rounds = tc.dagger_rounds + 1
    xs = torch.empty(rounds * per_round, env.get_observations()["actor"].shape[1])
    ys = torch.empty(rounds * per_round, env.num_actions)
    for r in range(rounds):
        actor.eval()
        sl = slice(r * per_round, (r + 1) * per_round)
        wins, ends = _collect(env, actor, teacher, tc, r == 0, xs[sl], ys[sl])
        log(f"teacher: DAgger round {r}, {'teacher' if r == 0 else 'student'} won {wins}/{ends} episodes")
        n = (r + 1) * per_round
        actor.train()
        for _ in range(tc.epochs):
            for idx in torch.randperm(n, generator=gen).split(tc.batch_size):
                pred = actor.mlp(actor.obs_normalizer(xs[idx]))
                loss = torch.nn.functional.mse_loss(pred, ys[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
    actor.eval()
    env.close()
    return actor
