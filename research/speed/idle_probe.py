"""Probe: how much of a teacher-search batch steps worlds whose first episode has already ended?

python research/speed/idle_probe.py TASK TABLE FEEDBACK GAIN [--worlds 256] [--seed 5] [--noise 0.2]
Holds `worlds` final-level pool starts under their bin's offset plus CEM-like noise, with the feedback on, and
prints the share of world-steps after each world's first episode ended (what a live-worlds-only step would save).
"""
import argparse
import time

import numpy as np
import torch

from astrostab.tasks import get_task, make_env
from astrostab.teacher.rollouts import closed_loop, draw_pool
from astrostab.teacher.table import attitude_bin, load_table

torch.set_num_threads(1)
ap = argparse.ArgumentParser()
ap.add_argument("task")
ap.add_argument("table")
ap.add_argument("feedback")
ap.add_argument("gain", type=float)
ap.add_argument("--worlds", type=int, default=256)
ap.add_argument("--seed", type=int, default=5)
ap.add_argument("--noise", type=float, default=0.2)
args = ap.parse_args()

cfg = get_task(args.task).cpu()
tab = load_table(args.table)
with np.load(args.feedback) as f:
    K = -args.gain * torch.linalg.pinv(torch.from_numpy(f["jacobian"]).float())
nb = tab.offsets.shape[0] // 3
env = make_env(args.task, cfg=cfg.env, num_envs=args.worlds, seed=args.seed)
env.curriculum.pin("final")
q, v = draw_pool(env, args.worlds)
b = attitude_bin(q[:, 3:7].float(), tab.bin_deg, tab.max_deg, nb)
gen = torch.Generator().manual_seed(args.seed)
for noise in (0.0, args.noise):
    off = (tab.offsets[b] + noise * torch.randn(args.worlds, 26, generator=gen)).clamp(-1, 1)
    env.hold_starts(q, v)
    obs, _ = env.reset()
    act = closed_loop(env, off, (K, cfg.teacher.feedback_damping_s))
    ended = torch.zeros(args.worlds, dtype=torch.bool)
    end = torch.zeros(args.worlds)
    won = torch.zeros(args.worlds, dtype=torch.bool)
    t0, steps = time.time(), 0
    for t in range(env.max_episode_length):
        obs, _, dones, _ = env.step(act(obs))
        steps += 1
        new = dones & ~ended
        end[new] = t + 1
        won |= new & (env.reason == 0)
        ended |= dones
        if bool(ended.all()):
            break
    end[~ended] = steps
    live = float(end.sum()) / (steps * args.worlds)
    print(f"{args.task} noise {noise}: {int(won.sum())}/{args.worlds} won; batch ran {steps} steps; "
          f"mean first episode {float(end.mean()):.0f} steps (wins {float(end[won].mean()):.0f}, "
          f"losses {float(end[~won].mean()):.0f}); live share {live:.2f}, idle {1 - live:.2f}; "
          f"{time.time() - t0:.1f} s", flush=True)
