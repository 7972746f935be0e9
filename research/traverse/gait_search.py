"""CEM over a periodic residual gait (tasks/traverse/scripted.py GAIT_PARAMS) that moves the braced robot along
+x and along -x at the final level's starts, holding its attitude: the scripted baseline's gait.

    PYTHONPATH=src:research/traverse python research/traverse/gait_search.py \
        --generations 12 --out research/traverse/gait.npz
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from scripted import NUM_PARAMS, gait_actions

import astrostab


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--population", type=int, default=128)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--elite", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="research/traverse/gait.npz")
    a = ap.parse_args()
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(a.seed)
    pop = a.population
    n = 2 * pop  # the first half searches +x, the second -x
    env = astrostab.make_env("traverse", num_envs=n, seed=a.seed, overrides=[
        "curriculum.start_level=21", "curriculum.enabled=false", f"terminations.episode_length_steps={a.steps + 10}"])
    mean = torch.zeros(2, NUM_PARAMS)
    std = torch.full((2, NUM_PARAMS), 0.6)
    direction = torch.cat([torch.ones(pop), -torch.ones(pop)])
    best = [(-1e9, None), (-1e9, None)]
    for g in range(a.generations):
        t0 = time.time()
        params = (mean.repeat_interleave(pop, 0) + std.repeat_interleave(pop, 0) * torch.randn(n, NUM_PARAMS,
                  generator=gen)).clamp(-1, 1)
        env.reset()
        x0 = env.state.base_pos[:, 0].clone()
        alive = torch.ones(n, dtype=torch.bool)
        for t in range(a.steps):
            _, _, dones, _ = env.step(gait_actions(params, torch.full((n,), t), env.dt))
            alive &= ~dones
        dx = (env.state.base_pos[:, 0] - x0) * direction
        fitness = torch.where(alive, dx - 0.5 * env.state.attitude_error - 0.2 * env.state.lin_speed, -1.0)
        for d in range(2):
            f = fitness[d * pop:(d + 1) * pop]
            p = params[d * pop:(d + 1) * pop]
            top = torch.argsort(f, descending=True)[: a.elite]
            mean[d], std[d] = p[top].mean(0), p[top].std(0).clamp_min(0.05)
            if float(f[top[0]]) > best[d][0]:
                best[d] = (float(f[top[0]]), p[top[0]].clone())
        print(f"gen {g:2d} | +x best {float(fitness[:pop].max()):+.3f} alive {int(alive[:pop].sum()):3d} | "
              f"-x best {float(fitness[pop:].max()):+.3f} alive {int(alive[pop:].sum()):3d} | {time.time() - t0:.0f} s",
              flush=True)
    np.savez(a.out, plus=best[0][1].numpy(), minus=best[1][1].numpy(), plus_fitness=best[0][0],
             minus_fitness=best[1][0], mean_plus=mean[0].numpy(), mean_minus=mean[1].numpy())
    print("wrote", a.out, "fitness +x", best[0][0], "-x", best[1][0])


if __name__ == "__main__":
    main()
