"""DAgger from the scripted stroke + attitude feedback (scripted.py) into a traverse run's actor (research).

The run's latest checkpoint gets the distilled actor (the critic, optimizer and curriculum as they were), so that
`astrostab train --task traverse --resume RUN` continues PPO from the scripted prior. Copy the run first.

    PYTHONPATH=src:research/traverse python research/traverse/distill_scripted.py RUN \
        research/traverse/push_fb.npz --levels 3 5 7 9 --rounds 3
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from scripted import from_file

import astrostab
from astrostab.envs.terminations import REASONS
from astrostab.train.checkpoint import LATEST, POLICY_KEYS, latest_checkpoint, load_checkpoint, save_checkpoint
from astrostab.train.policy import load_policy

SUCCESS = REASONS.index("success")


@torch.no_grad()
def collect(env, expert, actor, use_expert: bool, every: int) -> tuple[torch.Tensor, torch.Tensor, int, int]:
    """One rollout of `env.max_episode_length` steps by the expert or the student; every `every`-th step's
    (actor obs, expert action)."""
    obs = env.get_observations()
    xs, ys, wins, ends = [], [], 0, 0
    for t in range(env.max_episode_length):
        label = expert(obs)
        if t % every == 0:
            xs.append(obs["actor"].clone())
            ys.append(label.clone())
        obs, _, dones, _ = env.step(label if use_expert else actor(obs))
        ends += int(dones.sum())
        wins += int((dones & (env.reason == SUCCESS)).sum())
    return torch.cat(xs), torch.cat(ys), wins, ends


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run", type=Path)
    ap.add_argument("params", help="the stroke's .npz (push_search.py)")
    ap.add_argument("--levels", type=int, nargs="+", default=[3, 5, 7, 9])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--rounds", type=int, default=3, help="student rounds after the expert's")
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--brake", type=float, default=0.15)
    ap.add_argument("--seed", type=int, default=5)
    a = ap.parse_args()
    ckpt, full = latest_checkpoint(a.run)
    actor, _, _ = load_policy(ckpt)
    fb = load_checkpoint("src/astrostab/assets/policies/stabilize.pt", POLICY_KEYS)["teacher_feedback"].float()
    envs = [astrostab.make_env("traverse", num_envs=a.envs, seed=a.seed + i, overrides=[
        f"curriculum.start_level={lv}", "curriculum.enabled=false", f"terminations.episode_length_steps={a.steps}"])
        for i, lv in enumerate(a.levels)]
    xs, ys = [], []
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(a.seed)
    for r in range(a.rounds + 1):
        actor.eval()
        for lv, env in zip(a.levels, envs, strict=True):
            expert = from_file(a.params, env.dt, env.cfg.observations.actor_frames, brake_m=a.brake, feedback=fb)
            env.reset()
            x, y, wins, ends = collect(env, expert, actor, r == 0, a.every)
            xs.append(x)
            ys.append(y)
            print(f"round {r} level {lv}: {'expert' if r == 0 else 'student'} won {wins}/{ends}", flush=True)
        x, y = torch.cat(xs), torch.cat(ys)
        if r == 0:
            actor.obs_normalizer.train()
            actor.obs_normalizer.update(x)  # the goal rows span farther than PPO's first levels showed them
        actor.train()
        for _ in range(a.epochs):
            for idx in torch.randperm(x.shape[0], generator=gen).split(4096):
                loss = torch.nn.functional.mse_loss(actor.mlp(actor.obs_normalizer(x[idx])), y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
        print(f"round {r}: {x.shape[0]} samples, loss {loss.item():.4f}", flush=True)
    actor.eval()
    full["actor_state_dict"] = actor.state_dict()
    for path in {ckpt, a.run / LATEST}:  # the rolling file too, so that --resume cannot pick the old actor
        if path.is_file():
            save_checkpoint(full, path)
            print(f"wrote the distilled actor into {path}")
    for env in envs:
        env.close()


if __name__ == "__main__":
    main()
