"""How much exploration noise does a trained policy tolerate at a level? (prints figures; not a test)

Runs a checkpoint's policy mean plus white Gaussian noise of each std (what rsl_rl samples during
training) on `--envs` envs pinned at `--level`, and reports the success fraction of the first
episode each env plays (a cohort, so quick successes do not bias it). If training's std gives
about 0 while std 0 gives a useful rate, the curriculum gate never sees what the policy can do.

    python benchmarks/policy_noise_probe.py --checkpoint src/astrostab/assets/policies/reorient.pt \
        --level 9 --stds 0 0.05 0.1 0.2
"""

from __future__ import annotations

import argparse

import torch

from astrostab.env import StabilizeEnv
from astrostab.env.terminations import REASONS
from astrostab.eval.policy import deterministic_actions, load_policy


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--level", type=int, required=True)
    ap.add_argument("--stds", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    actor, cfg, _ = load_policy(args.checkpoint)
    torch.set_num_threads(1)
    print(f"{args.checkpoint}: level {args.level}, first episode of each of {args.envs} envs, seed {args.seed}")
    for std in args.stds:
        env = StabilizeEnv(cfg.env, num_envs=args.envs, seed=args.seed, task=cfg.task)
        env.curriculum.max_level_reached = args.level
        env.curriculum.pin(args.level)
        env.reset()
        obs = env.get_observations()
        gen = torch.Generator().manual_seed(args.seed)
        first = torch.full((args.envs,), -1, dtype=torch.long)
        for _ in range(env.max_episode_length + 1):
            actions = deterministic_actions(actor, obs)
            obs, _, dones, _ = env.step(actions + std * torch.randn(actions.shape, generator=gen))
            new = dones.bool() & (first < 0)
            first[new] = env.reason[new].long()
            if bool((first >= 0).all()):
                break
        counts = {r: int((first == i).sum()) for i, r in enumerate(REASONS) if bool((first == i).any())}
        print(f"std {std:4.2f}: success {counts.get('success', 0) / args.envs:6.1%}  {counts}", flush=True)
        env.close()


if __name__ == "__main__":
    main()
