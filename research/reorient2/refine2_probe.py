"""Whether a second refinement lifts the bins still weak after the stage (research): each bin of a policy file's
table below `--below` of its held-out starts is searched again by the refinement's CEM (its rounds, starts and
std) from its final offset and, for a roll bin, also from its mirror partner's mirrored offset, with generators
the stage never used; a result is kept where it wins more of the bin's held-out starts (the stage's split), then
the whole teacher with and without on fresh first episodes.

    PYTHONPATH=src python research/reorient2/refine2_probe.py POLICY.pt [--below 0.85] [--episodes 400]
        [--feedback J.npz] [--no-mirror]

With --feedback, every rollout (the bins' check, the CEM, the teacher) runs the feedback of that file's J
(-k pinv(J), the file's k and tau) in place of the policy file's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from astrostab.robot import MIRROR_PERM, MIRROR_SIGN, NUM_JOINTS
from astrostab.teacher.search import _cem_all, _held_wins, _Job
from astrostab.teacher.table import mirror_partner

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import search_inputs, teacher_wins, weak_bins  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--below", type=float, default=0.85)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--no-mirror", action="store_true", help="refine from the bin's own offset only")
    ap.add_argument("--state", default="/tmp/refine2_state.pt")
    ap.add_argument("--feedback", help="a teacher_feedback.npz whose J replaces the file's")
    args = ap.parse_args()
    cfg, old, loop, max_deg, nb = search_inputs(args.policy)
    if args.feedback:
        import numpy as np

        jac = torch.from_numpy(np.load(args.feedback)["jacobian"]).float()
        loop = (-cfg.teacher.feedback_gain * torch.linalg.pinv(jac), loop[1])
    tc, seed = cfg.teacher, cfg.runner.seed + 1
    sr, own, weak = weak_bins(cfg, old, loop, max_deg, nb, args.below, seed)
    perm, sign = list(MIRROR_PERM), torch.tensor(MIRROR_SIGN)
    jobs, t0 = {}, time.time()
    for b in weak:  # key: (bin, start); the CEM's jobs are keyed by an int, so 2 b + (0 own, 1 mirror)
        g = torch.Generator().manual_seed(seed * 1009 + b + 2_000_006)
        jobs[2 * b] = _Job(sr.splits[b][2], old[b].clone(), torch.full((NUM_JOINTS,), tc.init_std), g)
        p = mirror_partner(b, nb)
        if p is not None and not args.no_mirror:
            g = torch.Generator().manual_seed(seed * 1009 + b + 3_000_009)
            jobs[2 * b + 1] = _Job(sr.splits[b][2], old[p][perm] * sign, torch.full((NUM_JOINTS,), tc.init_std), g)
    Path(args.state).unlink(missing_ok=True)
    means = _cem_all(sr, jobs, tc, tc.refine_rounds, tc.refine_starts, loop, Path(args.state), "refine2",
                     lambda m: print(m, flush=True), t0)
    keys = list(means)
    wins = _held_wins(sr, [(k // 2, means[k]) for k in keys], loop)
    sr.env.close()
    new, best = old.clone(), dict(own)
    for k, w in zip(keys, wins, strict=True):
        b = k // 2
        print(f"bin {b} from its {'mirror partner' if k % 2 else 'own offset'}: {w}/{len(sr.splits[b][1])} "
              f"(now {own[b]})", flush=True)
        if w > best[b]:
            best[b], new[b] = w, means[k]
    print(f"held-out starts of the weak bins: {sum(own[b] for b in weak)} -> {sum(best[b] for b in weak)}; "
          f"{time.time() - t0:.0f} s", flush=True)
    for name, table in (("file's table", old), ("second refinement", new)):
        won = teacher_wins(cfg, table, loop[0], args.episodes)
        print(f"{name}: teacher {won}/{args.episodes} first episodes won", flush=True)


if __name__ == "__main__":
    main()
