"""CEM over a push-glide-brace script (push offsets P for T1 s, then glide offsets G) toward +x and -x at the
final level's starts, scored by the progress toward a 2.5 m goal after `--steps`, alive and upright.

    PYTHONPATH=src:research/traverse python research/traverse/push_search.py \
        --generations 10 --out research/traverse/push.npz
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from scripted import PUSH_PARAMS, attitude_feedback, push_actions

import astrostab
from astrostab.envs.observations import relative_orientation
from astrostab.train.checkpoint import POLICY_KEYS, load_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--generations", type=int, default=10)
    ap.add_argument("--population", type=int, default=128)
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--elite", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="research/traverse/push.npz")
    ap.add_argument("--feedback", action="store_true", help="stabilize.pt's attitude feedback on top")
    ap.add_argument("--repeats", type=int, default=1, help="starts per candidate")
    ap.add_argument("--set", nargs="*", default=[], help="env overrides, e.g. actions.residual_scale_rad=1.0")
    a = ap.parse_args()
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(a.seed)
    pop = a.population
    n = 2 * pop * a.repeats
    fb = None
    if a.feedback:
        fb = load_checkpoint("src/astrostab/assets/policies/stabilize.pt", POLICY_KEYS)["teacher_feedback"].float()
    env = astrostab.make_env("traverse", num_envs=n, seed=a.seed, overrides=[
        "curriculum.start_level=21", "curriculum.enabled=false", f"terminations.episode_length_steps={a.steps + 10}",
        *a.set])
    mean = torch.zeros(2, PUSH_PARAMS)
    std = torch.full((2, PUSH_PARAMS), 0.6)
    direction = torch.cat([torch.ones(pop), -torch.ones(pop)]).repeat(a.repeats)
    best = [(-1e9, None), (-1e9, None)]
    for g in range(a.generations):
        t0 = time.time()
        cand = (mean.repeat_interleave(pop, 0) + std.repeat_interleave(pop, 0) * torch.randn(2 * pop, PUSH_PARAMS,
                generator=gen)).clamp(-1, 1)
        params = cand.repeat(a.repeats, 1)
        env.reset()
        x0 = env.state.base_pos[:, 0].clone()
        alive = torch.ones(n, dtype=torch.bool)
        for t in range(a.steps):
            act = push_actions(params, torch.full((n,), t), env.dt)
            if fb is not None:
                act = attitude_feedback(act, relative_orientation(env.state), env.state.base_ang_vel, fb, 0.3)
            _, _, dones, _ = env.step(act)
            alive &= ~dones
        dx = (env.state.base_pos[:, 0] - x0) * direction
        progress = torch.minimum(dx, torch.full_like(dx, 2.5))
        fitness = torch.where(alive, progress - 0.5 * env.state.attitude_error, -1.0)
        fitness = fitness.view(a.repeats, 2 * pop).mean(0)  # each candidate's mean over its starts
        params = cand
        alive = alive.view(a.repeats, 2 * pop).all(0)
        for d in range(2):
            f, p = fitness[d * pop:(d + 1) * pop], params[d * pop:(d + 1) * pop]
            top = torch.argsort(f, descending=True)[: a.elite]
            mean[d], std[d] = p[top].mean(0), p[top].std(0).clamp_min(0.05)
            if float(f[top[0]]) > best[d][0]:
                best[d] = (float(f[top[0]]), p[top[0]].clone())
        v = env.state.lin_speed[: 2 * pop]
        print(f"gen {g:2d} | +x best {float(fitness[:pop].max()):+.3f} alive {int(alive[:pop].sum()):3d} | "
              f"-x best {float(fitness[pop:].max()):+.3f} alive {int(alive[pop:].sum()):3d} | "
              f"speed of the best {float(v[int(fitness[:pop].argmax())]):.2f}, "
              f"{float(v[pop + int(fitness[pop:].argmax())]):.2f} m/s | {time.time() - t0:.0f} s", flush=True)
    np.savez(a.out, plus=best[0][1].numpy(), minus=best[1][1].numpy(), plus_fitness=best[0][0],
             minus_fitness=best[1][0], mean_plus=mean[0].numpy(), mean_minus=mean[1].numpy())
    print("wrote", a.out, "fitness +x", best[0][0], "-x", best[1][0])


if __name__ == "__main__":
    main()
