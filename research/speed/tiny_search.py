"""Probe: one task's teacher search at a given scale, timed, its table written to OUT (old/new code side by side).

PYTHONPATH=<tree>/src python research/speed/tiny_search.py TASK SCALE OUT [--loop FEEDBACK.npz GAIN]
"""
import argparse
import time
from pathlib import Path

import numpy as np
import torch

from astrostab.tasks import get_task
from astrostab.teacher.rollouts import METER
from astrostab.teacher.search import search_table
from astrostab.teacher.stage import scaled

ap = argparse.ArgumentParser()
ap.add_argument("task")
ap.add_argument("scale", type=float)
ap.add_argument("out")
ap.add_argument("--loop", nargs=2)
args = ap.parse_args()
cfg = get_task(args.task).cpu()
cfg.teacher.scale = args.scale
cfg = scaled(cfg)
loop = None
if args.loop:
    with np.load(args.loop[0]) as f:
        loop = (-float(args.loop[1]) * torch.linalg.pinv(torch.from_numpy(f["jacobian"]).float()),
                cfg.teacher.feedback_damping_s)
out = Path(args.out)
out.unlink(missing_ok=True)
METER.reset()
t0 = time.time()
table = search_table(cfg, out, seed=4, log=print, loop=loop)
dt = time.time() - t0
print(f"search: {dt:.1f} s, {METER.world_steps():,} world-steps, {METER.world_steps() / dt:,.0f} steps/s")
