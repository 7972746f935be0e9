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
from oracle_probe import per_start_cem, teacher_losses

import astrostab.teacher.rollouts as rollouts
from astrostab.envs.observations import relative_orientation
from astrostab.teacher.table import feedback_action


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
    env, q, v, _, base, won, lost = teacher_losses(cfg, teacher, args.friction, args.episodes)
    k = len(lost)
    print(f"teacher at friction x{args.friction:g}: {int(won.sum())} / {len(q)}; {k} lost", flush=True)
    for sw in args.switch:
        steps = round(sw / env.dt)
        rollouts.closed_loop = switched_loop(steps)
        t0 = time.time()
        _, best_fit = per_start_cem(env, q[lost], v[lost], base[lost], loop, args.rounds, args.population,
                                    args.elite, args.std, torch.Generator().manual_seed(38), first=base[lost])
        print(f"switch at {sw:g} s ({steps} policy steps): {int((best_fit >= 10).sum())} of {k} lost starts held by "
              f"some second offset; {time.time() - t0:.0f} s", flush=True)
    env.close()


if __name__ == "__main__":
    main()
