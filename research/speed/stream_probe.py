"""Probe SP1: fixed batches (the search before SP1) against streamed rollouts on the same pairs, one process.

python research/speed/stream_probe.py TASK TABLE FEEDBACK GAIN [--pairs 1024] [--worlds 256] [--noise 0.1]
Each pair is a final-level pool start with its bin's offset plus CEM-like noise, the feedback on; prints each
way's wall time and world-steps, and whether the two agree on every pair's result.
"""
import argparse
import time

import numpy as np
import torch

from astrostab.tasks import get_task, make_env
from astrostab.teacher.rollouts import draw_pool, hold, run_held
from astrostab.teacher.table import attitude_bin, load_table

ap = argparse.ArgumentParser()
ap.add_argument("task")
ap.add_argument("table")
ap.add_argument("feedback")
ap.add_argument("gain", type=float)
ap.add_argument("--pairs", type=int, default=1024)
ap.add_argument("--worlds", type=int, default=256)
ap.add_argument("--noise", type=float, default=0.1)
ap.add_argument("--seed", type=int, default=5)
args = ap.parse_args()

cfg = get_task(args.task).cpu()
tab = load_table(args.table)
with np.load(args.feedback) as f:
    loop = (-args.gain * torch.linalg.pinv(torch.from_numpy(f["jacobian"]).float()), cfg.teacher.feedback_damping_s)
nb = tab.offsets.shape[0] // 3
env = make_env(args.task, cfg=cfg.env, num_envs=args.worlds, seed=args.seed)
env.curriculum.pin("final")
q, v = draw_pool(env, args.pairs)
b = attitude_bin(q[:, 3:7].float(), tab.bin_deg, tab.max_deg, nb)
gen = torch.Generator().manual_seed(args.seed)
acts = (tab.offsets[b] + args.noise * torch.randn(args.pairs, 26, generator=gen)).clamp(-1, 1)

c0, t0 = env.common_step_counter, time.time()
won_b, fit_b = [], []
for s in range(0, args.pairs, args.worlds):
    w, f = hold(env, q[s : s + args.worlds], v[s : s + args.worlds], acts[s : s + args.worlds], loop)
    won_b.append(w)
    fit_b.append(f)
won_b, fit_b = torch.cat(won_b), torch.cat(fit_b)
tb, sb = time.time() - t0, (env.common_step_counter - c0) * args.worlds
c0, t0 = env.common_step_counter, time.time()
won_s, fit_s = run_held(env, q, v, acts, loop)
ts, ss = time.time() - t0, (env.common_step_counter - c0) * args.worlds
print(f"{args.task}: {args.pairs} pairs, {args.worlds} worlds, noise {args.noise}: {int(won_b.sum())} won")
print(f"  fixed batches: {tb:.1f} s, {sb:,} world-steps")
print(f"  streamed:      {ts:.1f} s, {ss:,} world-steps  ({ts / tb:.2f}x the time, {ss / sb:.2f}x the steps)")
print(f"  same wins: {torch.equal(won_b, won_s)}, same fitness: {torch.equal(fit_b, fit_s)}, "
      f"max |fitness difference| {float((fit_b - fit_s).abs().max()):.2e}")
