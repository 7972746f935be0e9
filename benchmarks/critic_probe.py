"""How well does a training checkpoint's critic predict the return? (prints figures; not a test)

Runs the checkpoint's policy mean plus white noise of `--noise` std (training samples its actions that way)
on `--envs` envs pinned at `--level`, for each env's first episode, and compares the critic's value V(s_t)
with the discounted return G_t actually collected (gamma from the checkpoint's config; a time-out is
bootstrapped with the critic's value of the step's observation, as rsl_rl's PPO does). A critic that fits
has mean V close to mean G and an explained variance 1 - Var(G - V) / Var(G) near 1; GAE with lambda < 1
leans on it (the advantage is mostly r + gamma V(s') - V(s)), lambda = 1 only uses it as a baseline.

    python benchmarks/critic_probe.py --checkpoint runs/RUN/model_50.pt --level 21
"""

from __future__ import annotations

import argparse

import torch

from astrostab.tasks import make_env
from astrostab.train.checkpoint import load_checkpoint
from astrostab.train.policy import build_critic, deterministic_actions, load_policy


@torch.inference_mode()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", required=True, help="a training checkpoint (with the critic)")
    ap.add_argument("--level", type=int, required=True)
    ap.add_argument("--noise", type=float, default=0.05, help="action noise std (training's at level 21: 0.05)")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, _ = load_policy(args.checkpoint)
    critic = build_critic(cfg)
    critic.load_state_dict(load_checkpoint(args.checkpoint)["critic_state_dict"])
    critic.eval()
    n, gamma = args.envs, cfg.ppo.gamma
    env = make_env(cfg.task, cfg=cfg.env, num_envs=n, seed=args.seed)
    env.curriculum.pin(args.level)
    obs, _ = env.reset()
    gen = torch.Generator().manual_seed(args.seed)
    values, rewards, alive = [], [], []
    ended = torch.zeros(n, dtype=torch.bool)
    for _ in range(env.max_episode_length):
        values.append(critic(obs).squeeze(-1))
        a = deterministic_actions(actor, obs) + args.noise * torch.randn(n, env.num_actions, generator=gen)
        obs, rew, dones, extras = env.step(a)
        rew = rew.clone()
        outs = extras["time_outs"].bool() & dones & ~ended
        rew[outs] += gamma * values[-1][outs]  # rsl_rl's PPO: r += gamma * V(s_t) on a time-out
        rewards.append(torch.where(ended, 0.0, rew))
        alive.append(~ended)
        ended |= dones
        if bool(ended.all()):
            break
    v, r, m = torch.stack(values), torch.stack(rewards), torch.stack(alive)
    g = torch.zeros_like(r)
    acc = torch.zeros(n)
    for t in range(len(r) - 1, -1, -1):
        acc = r[t] + gamma * acc
        g[t] = acc
    v, g = v[m], g[m]
    ev = 1.0 - (g - v).var() / g.var()
    print(f"critic of {args.checkpoint} at level {args.level}, noise std {args.noise}, {n} episodes, "
          f"{int(m.sum())} steps:")
    print(f"  mean V {v.mean():.1f}, mean G {g.mean():.1f}; std V {v.std():.1f}, std G {g.std():.1f}; "
          f"RMS(G - V) {(g - v).pow(2).mean().sqrt():.1f}; explained variance {ev:.2f}")
    env.close()


if __name__ == "__main__":
    main()
