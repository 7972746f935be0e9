"""Whether the residual map's half-width limits a teacher (research): a policy file's table and feedback moved to
`--scale` rad (offsets and feedback rescaled so that the joint targets are the same where nothing clamps), its weak
bins refined again by the stage's CEM at that scale, then the file's teacher, the rescaled one and the refined one
on the same first episodes.

    PYTHONPATH=src python research/reorient2/scale_probe.py POLICY.pt [--scale 1.0] [--below 0.85]
        [--episodes 1000]
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import torch

from astrostab.robot import NUM_JOINTS
from astrostab.teacher.search import _cem_all, _held_wins, _Job

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import search_inputs, teacher_wins, weak_bins  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--below", type=float, default=0.85)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--state", default="/tmp/scale_probe_state.pt")
    args = ap.parse_args()
    cfg, old, loop, max_deg, nb = search_inputs(args.policy)
    tc, seed = cfg.teacher, cfg.runner.seed + 1
    r = cfg.env.actions.residual_scale_rad / args.scale
    wide = copy.deepcopy(cfg)
    wide.env.actions.residual_scale_rad = args.scale
    moved, wloop = old * r, (loop[0] * r, loop[1])
    print(f"at {args.scale} rad:", flush=True)
    sr, own, weak = weak_bins(wide, moved, wloop, max_deg, nb, args.below, seed)
    jobs, t0 = {}, time.time()
    for b in weak:
        g = torch.Generator().manual_seed(seed * 1009 + b + 5_000_011)
        jobs[b] = _Job(sr.splits[b][2], moved[b].clone(), torch.full((NUM_JOINTS,), tc.init_std), g)
    Path(args.state).unlink(missing_ok=True)
    means = _cem_all(sr, jobs, tc, tc.refine_rounds, tc.refine_starts, wloop, Path(args.state), "scale",
                     lambda m: print(m, flush=True), t0)
    wins = _held_wins(sr, [(b, means[b]) for b in weak], wloop)
    sr.env.close()
    new = moved.clone()
    for b, w in zip(weak, wins, strict=True):
        print(f"bin {b}: rescaled {own[b]}, refined {w} of {len(sr.splits[b][1])} held-out"
              + (" (kept)" if w > own[b] else ""), flush=True)
        if w > own[b]:
            new[b] = means[b]
    print(f"{time.time() - t0:.0f} s", flush=True)
    for name, c, table, fb in (("file's teacher", cfg, old, loop[0]), (f"rescaled to {args.scale} rad", wide, moved,
                                wloop[0]), (f"refined at {args.scale} rad", wide, new, wloop[0])):
        print(f"{name}: {teacher_wins(c, table, fb, args.episodes)}/{args.episodes} first episodes won", flush=True)


if __name__ == "__main__":
    main()
