"""A catch that reacts to what the actor sees (research, session 38, RT1): a policy file's teacher, plus per weak bin
a rescue offset R that takes over from the bin's offset T as the observed attitude error grows from `--on` to
`--full` degrees (offset = (1 - w) T + w R, w a ramp of |2 vec(q_diff)|, the feedback on throughout; a function
of Table 1's q_diff and the start bin, as the teacher's table already is), R searched per bin by CEM on that
bin's starts at friction x0.5 and x1 together, then judged on new starts of every bin at both frictions.

    PYTHONPATH=src python research/robust/rescue_probe.py POLICY.pt [--bins 0 4 8 9] [--on 4] [--full 8]
        [--rounds 4] [--population 16] [--std 0.3] [--starts 400]
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from delay_probe import file_teacher
from height_probe import starts
from oracle_probe import held_env

import astrostab.teacher.rollouts as rollouts
from astrostab.envs.observations import relative_orientation
from astrostab.teacher.rollouts import run_held
from astrostab.teacher.table import attitude_error_vector, feedback_action


def rescue_loop(on_rad: float, full_rad: float):
    """rollouts.closed_loop for 52-wide actions [T, R]: T blended into R by the observed attitude error."""
    def closed(env, actions, loop):
        feedback, damping = loop
        s = env.state

        def policy(obs):
            q_diff = relative_orientation(s)
            err = attitude_error_vector(q_diff).norm(dim=1, keepdim=True)
            w = ((err - on_rad) / (full_rad - on_rad)).clamp(0.0, 1.0)
            base = (1 - w) * actions[:, :26] + w * actions[:, 26:]
            return feedback_action(base, q_diff, feedback, s.base_ang_vel, damping)
        return policy
    return closed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--bins", type=int, nargs="+", default=[0, 4, 8, 9])
    ap.add_argument("--on", type=float, default=4.0)
    ap.add_argument("--full", type=float, default=8.0)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--std", type=float, default=0.3)
    ap.add_argument("--starts", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    loop = (teacher.feedback, teacher.damping)
    rollouts.closed_loop = rescue_loop(math.radians(args.on), math.radians(args.full))
    T = teacher.offsets
    q, v, bins, _ = starts(cfg, teacher, args.starts, seed=7)
    weak = torch.isin(bins, torch.tensor(args.bins))
    q, v, bins = q[weak], v[weak], bins[weak]
    envs = {f: held_env(cfg, f, 256, seed=7) for f in (0.5, 1.0)}
    gen = torch.Generator().manual_seed(38)
    pop, n, dim = args.population, len(q), T.shape[1]
    R = T.clone()  # rescue offsets; bins not searched keep R = T (no change)
    mean = {b: T[b].clone() for b in args.bins}
    std = {b: torch.full((dim,), args.std) for b in args.bins}
    t0 = time.time()
    for r in range(args.rounds):
        cand = {b: mean[b] + std[b] * torch.randn(pop, dim, generator=gen) for b in args.bins}
        for b in args.bins:
            cand[b][0] = mean[b]
        rescue = torch.stack([cand[int(b)] for b in bins], 1).clamp(-1, 1)  # (pop, n, dim)
        acts = torch.cat([T[bins][None].expand(pop, -1, -1), rescue], -1).reshape(pop * n, 2 * dim)
        fit, wins = torch.zeros(pop, n), torch.zeros(pop, n, 2)
        for i, env in enumerate(envs.values()):
            w, ft = run_held(env, q.repeat(pop, 1), v.repeat(pop, 1), acts, loop)
            fit += ft.view(pop, n)
            wins[..., i] = w.view(pop, n).float()
        line = []
        for b in args.bins:
            m = bins == b
            f = fit[:, m].mean(1)
            order = f.argsort(descending=True)
            elite = cand[b][order[: args.elite]]
            mean[b], std[b] = elite.mean(0), elite.std(0).clamp_min(0.05)
            wb = wins[:, m].sum(1)
            line.append(f"bin {b}: mean {int(wb[0, 0])}/{int(wb[0, 1])}, best {int(wb[order[0], 0])}/"
                        f"{int(wb[order[0], 1])} of {int(m.sum())}")
        print(f"round {r + 1} (x0.5/x1): " + "; ".join(line) + f"; {time.time() - t0:.0f} s", flush=True)
    for e in envs.values():
        e.close()
    for b in args.bins:
        R[b] = mean[b].clamp(-1, 1)
    q, v, bins, _ = starts(cfg, teacher, args.starts, seed=11)
    wk = torch.isin(bins, torch.tensor(args.bins))
    for f in (0.5, 1.0):
        env = held_env(cfg, f, 256, seed=11)
        w0, _ = run_held(env, q, v, torch.cat([T[bins], T[bins]], -1), loop)
        w1, _ = run_held(env, q, v, torch.cat([T[bins], R[bins]], -1), loop)
        print(f"new starts (seed 11) at friction x{f:g}: the teacher {int(w0.sum())} / {len(q)}, with the rescue "
              f"{int(w1.sum())} (weak bins {int((w0 & wk).sum())} -> {int((w1 & wk).sum())} of {int(wk.sum())})",
              flush=True)
        env.close()


if __name__ == "__main__":
    main()
