"""Whether a catch that changes its brace after the first contacts could hold the starts a policy file's teacher
loses on a slipperier capsule (research, session 38, OR2): OR1's per-start search, but each candidate takes over
from the bin's offset only at `--switch` seconds (the teacher's feedback on throughout), so that the time left to
react after the first contacts (0.25-0.5 s, FT37) can be read from how many lost starts still hold.

    PYTHONPATH=src python research/robust/switch_probe.py POLICY.pt [--switch 0 0.15 0.3 0.5] [--friction 0.5]
"""

from __future__ import annotations

import argparse
import time

import torch
from delay_probe import file_teacher
from oracle_probe import held_env

import astrostab.teacher.rollouts as rollouts
from astrostab.envs.observations import relative_orientation
from astrostab.teacher.rollouts import draw_pool, run_held
from astrostab.teacher.table import attitude_bin, feedback_action


def switched_loop(steps: int):
    """rollouts.closed_loop for 52-wide actions: the first 26 before `steps` policy steps, the last 26 after."""
    def closed(env, actions, loop):
        feedback, damping = loop
        s = env.state

        def policy(obs):
            late = (env.episode_length_buf >= steps)[:, None]
            base = torch.where(late, actions[:, 26:], actions[:, :26])
            return feedback_action(base, relative_orientation(s), feedback, s.base_ang_vel, damping)
        return policy
    return closed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--switch", type=float, nargs="+", default=[0.0, 0.15, 0.3, 0.5])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--population", type=int, default=32)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--std", type=float, default=0.3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    loop = (teacher.feedback, teacher.damping)
    env = held_env(cfg, args.friction, args.episodes)
    q, v = draw_pool(env, args.episodes)
    bins = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb)
    base = teacher.offsets[bins]
    won, _ = run_held(env, q, v, base, loop)
    lost = (~won).nonzero().squeeze(-1)
    k, pop, dim = len(lost), args.population, base.shape[1]
    print(f"teacher at friction x{args.friction:g}: {int(won.sum())} / {len(q)}; {k} lost", flush=True)
    for sw in args.switch:
        steps = round(sw / env.dt)
        rollouts.closed_loop = switched_loop(steps)
        gen = torch.Generator().manual_seed(38)
        mean, std = base[lost].clone(), torch.full((k, dim), args.std)
        best_fit = torch.full((k,), -1e9)
        t0 = time.time()
        for _ in range(args.rounds):
            cand = (mean[:, None] + std[:, None] * torch.randn(k, pop, dim, generator=gen)).clamp(-1, 1)
            cand[:, 0] = mean
            first = base[lost][:, None].expand(-1, pop, -1)
            acts = torch.cat([first, cand], -1).reshape(k * pop, 2 * dim)
            _, fit = run_held(env, q[lost].repeat_interleave(pop, 0), v[lost].repeat_interleave(pop, 0), acts, loop)
            fit = fit.view(k, pop)
            best_fit = torch.maximum(best_fit, fit.max(1).values)
            elite = cand.gather(1, fit.argsort(1, descending=True)[:, : args.elite, None].expand(-1, -1, dim))
            mean, std = elite.mean(1), elite.std(1).clamp_min(0.05)
        print(f"switch at {sw:g} s ({steps} policy steps): {int((best_fit >= 10).sum())} of {k} lost starts held by "
              f"some second offset; {time.time() - t0:.0f} s", flush=True)
    env.close()


if __name__ == "__main__":
    main()
