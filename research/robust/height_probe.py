"""Whether a brace offset that follows the start's height holds a slipperier capsule (research, session 38, HZ1):
a policy file's teacher with its bin's offset plus g (z0 - zc) / zs, z0 the start's base height (privileged),
g one 26-vector for every bin searched by CEM on the weak bins' starts at friction x0.5 and x1 together, then
judged on new starts of every bin at both frictions.

    PYTHONPATH=src python research/robust/height_probe.py POLICY.pt [--bins 0 4 8 9] [--rounds 4]
        [--population 16] [--std 0.2] [--starts 400]
"""

from __future__ import annotations

import argparse
import time

import torch
from delay_probe import file_teacher
from oracle_probe import held_env

from astrostab.teacher.rollouts import draw_pool, run_held
from astrostab.teacher.table import attitude_bin


def starts(cfg, teacher, n: int, seed: int):
    """n final-level starts of `seed` (the same at every friction), their bins and heights standardized by Table
    4's uniform range (`randomization.base_pos_yz_m`, about the qpos height at its centre)."""
    env = held_env(cfg, 1.0, n, seed)
    q, v = draw_pool(env, n)
    z0 = float(env.sim.model.qpos0[2]) if hasattr(env.sim, "model") else 0.0
    env.close()
    lo, hi = cfg.env.randomization.base_pos_yz_m
    z = (q[:, 2] - z0 - (lo + hi) / 2) / ((hi - lo) / 12 ** 0.5)
    print(f"start heights (seed {seed}): standardized mean {z.mean():+.2f}, std {z.std():.2f}", flush=True)
    return q, v, attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb), z.float()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--bins", type=int, nargs="+", default=[0, 4, 8, 9])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--std", type=float, default=0.2)
    ap.add_argument("--starts", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    loop = (teacher.feedback, teacher.damping)
    q, v, bins, z = starts(cfg, teacher, args.starts, seed=7)
    weak = torch.isin(bins, torch.tensor(args.bins))
    q, v, bins, z = q[weak], v[weak], bins[weak], z[weak]
    envs = {f: held_env(cfg, f, 256, seed=7) for f in (0.5, 1.0)}
    gen = torch.Generator().manual_seed(38)
    pop, n, dim = args.population, len(q), teacher.offsets.shape[1]
    mean, std = torch.zeros(dim), torch.full((dim,), args.std)
    t0 = time.time()
    for r in range(args.rounds):
        g = mean + std * torch.randn(pop, dim, generator=gen)
        g[0] = mean
        acts = (teacher.offsets[bins][None] + g[:, None] * z[None, :, None]).clamp(-1, 1).reshape(pop * n, dim)
        fit, wins = torch.zeros(pop), torch.zeros(pop, 2)
        for i, (f, env) in enumerate(envs.items()):
            w, ft = run_held(env, q.repeat(pop, 1), v.repeat(pop, 1), acts, loop)
            fit += ft.view(pop, n).mean(1)
            wins[:, i] = w.view(pop, n).sum(1).float()
        order = fit.argsort(descending=True)
        elite = g[order[: args.elite]]
        mean, std = elite.mean(0), elite.std(0).clamp_min(0.02)
        print(f"round {r + 1}: the mean (g = {g[0].norm():.2f}) wins {int(wins[0, 0])} / {int(wins[0, 1])} of {n} "
              f"at x0.5 / x1; the best {int(wins[order[0], 0])} / {int(wins[order[0], 1])}; {time.time() - t0:.0f} s",
              flush=True)
    for e in envs.values():
        e.close()
    print("g (action units per standard deviation of the start height):",
          " ".join(f"{x:+.2f}" for x in mean.tolist()), flush=True)
    q, v, bins, z = starts(cfg, teacher, args.starts, seed=11)
    for f in (0.5, 1.0):
        env = held_env(cfg, f, 256, seed=11)
        w0, _ = run_held(env, q, v, teacher.offsets[bins], loop)
        w1, _ = run_held(env, q, v, (teacher.offsets[bins] + mean * z[:, None]).clamp(-1, 1), loop)
        wk0, wk1 = torch.isin(bins, torch.tensor(args.bins)) & w0, torch.isin(bins, torch.tensor(args.bins)) & w1
        print(f"new starts (seed 11) at friction x{f:g}: the teacher {int(w0.sum())} / {len(q)}, with the height term "
              f"{int(w1.sum())} (weak bins {int(wk0.sum())} -> {int(wk1.sum())})", flush=True)
        env.close()


if __name__ == "__main__":
    main()
