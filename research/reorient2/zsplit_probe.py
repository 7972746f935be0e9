"""Whether a bin's posture should depend on where the start floats between floor and ceiling (research): each
weak bin of a policy file's table is split at its pool's median start height (root z) into a low and a high
half, each half searched by the refinement's CEM from the bin's offset on its own starts, and kept where it
wins more of that half's held-out starts; then the whole teacher with and without on fresh first episodes.

    PYTHONPATH=src python research/reorient2/zsplit_probe.py POLICY.pt [--below 0.85] [--episodes 400]
        [--starts 32] [--rounds 6] [--out ZTABLE.pt]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.robot import NUM_JOINTS
from astrostab.teacher.search import _cem_all, _held_wins, _Job, _Search
from astrostab.teacher.table import attitude_bin, feedback_action

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import first_ends, search_inputs, weak_bins  # noqa: E402


def z_teacher_wins(cfg, ztable: torch.Tensor, thr: torch.Tensor, loop, episodes: int, seed: int = 1,
                   friction: float = 1.0) -> tuple[int, torch.Tensor, torch.Tensor]:
    """First episodes won by the teacher whose offset is ztable[2 b + high] (b the start's bin, high: the start's
    base z above the bin's threshold), feedback on top; also each world's win and start bin."""
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = ztable.shape[0] // 6
    offs = []

    def act(env, obs):
        s = env.state
        if not offs:  # the first call sees the state at reset
            b = attitude_bin(env.start_quat, tc.bin_deg, max_deg, nb)
            offs.append(ztable[2 * b + (s.base_pos[:, 2] > thr[b]).long()])
        return feedback_action(offs[0], relative_orientation(s), loop[0], s.base_ang_vel, loop[1])

    reason, start = first_ends(cfg, act, 0, friction, episodes, seed)
    won = reason == REASONS.index("success")
    return int(won.sum()), won, attitude_bin(start, tc.bin_deg, max_deg, nb)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--below", type=float, default=0.85)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--starts", type=int, default=None, help="starts per candidate (default: refine_starts)")
    ap.add_argument("--rounds", type=int, default=None, help="CEM rounds (default: refine_rounds)")
    ap.add_argument("--friction", type=float, default=1.0, help="friction scale of the final evaluation")
    ap.add_argument("--state", default="/tmp/zsplit_state.pt")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    cfg, old, loop, max_deg, nb = search_inputs(args.policy)
    tc, seed = cfg.teacher, cfg.runner.seed + 1
    sr, _, weak = weak_bins(cfg, old, loop, max_deg, nb, args.below, seed)
    pool_z = sr.pool[0][:, 2].float()
    pool_bin = attitude_bin(sr.pool[0][:, 3:7].float(), tc.bin_deg, max_deg, nb)
    thr = torch.zeros(3 * nb)
    for b in range(3 * nb):
        if int((pool_bin == b).sum()):
            thr[b] = pool_z[pool_bin == b].median()
    splits = {}
    for b in weak:  # key 2 b + half (0 low, 1 high); the stage's held-out / search split of the bin, halved by z
        gen, held, search = sr.splits[b]
        for h in (0, 1):
            keep = lambda ix: ix[(pool_z[ix] > thr[b]) == bool(h)]  # noqa: E731
            splits[2 * b + h] = (gen, keep(held), keep(search))
    zs = _Search(sr.env, sr.pool, splits)
    base = _held_wins(zs, [(k, old[k // 2]) for k in splits], loop)
    jobs, t0 = {}, time.time()
    for k in splits:
        g = torch.Generator().manual_seed(seed * 1009 + k + 4_000_037)
        jobs[k] = _Job(splits[k][2], old[k // 2].clone(), torch.full((NUM_JOINTS,), tc.init_std), g)
    Path(args.state).unlink(missing_ok=True)
    means = _cem_all(zs, jobs, tc, args.rounds or tc.refine_rounds, args.starts or tc.refine_starts, loop,
                     Path(args.state), "zsplit", lambda m: print(m, flush=True), t0)
    wins = _held_wins(zs, [(k, means[k]) for k in splits], loop)
    sr.env.close()
    ztable = old.repeat_interleave(2, 0)
    for k, w0, w in zip(splits, base, wins, strict=True):
        b, h = divmod(k, 2)
        print(f"bin {b} {'high' if h else 'low'} (z {'>' if h else '<='} {thr[b]:.3f}): bin's offset {w0}, "
              f"own search {w} of {len(splits[k][1])} held-out" + (" (kept)" if w > w0 else ""), flush=True)
        if w > w0:
            ztable[k] = means[k]
    print(f"held-out starts of the weak bins: {sum(base)} -> {sum(max(a, b) for a, b in zip(base, wins))} of "
          f"{sum(len(splits[k][1]) for k in splits)}; {time.time() - t0:.0f} s", flush=True)
    if args.out:
        torch.save({"ztable": ztable, "thr": thr, "table": old}, args.out)
    for name, zt in (("file's table", old.repeat_interleave(2, 0)), ("split by start height", ztable)):
        n, won, b = z_teacher_wins(cfg, zt, thr, loop, args.episodes, friction=args.friction)
        per = ", ".join(f"{k}: {int(won[b == k].sum())}/{int((b == k).sum())}" for k in weak)
        print(f"{name}: teacher {n}/{args.episodes} first episodes won; weak bins {per}", flush=True)


if __name__ == "__main__":
    main()
