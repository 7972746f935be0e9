"""Whether the weak bins of a policy file's teacher have offsets that hold on a less grippy capsule (research):
the teacher's CEM refinement run again from the file's offsets with the search's worlds at a friction scale,
then the whole teacher (old and new offsets) on fresh first episodes at each friction.

    PYTHONPATH=src python research/robust/friction_search.py POLICY.pt [--bins 0 4 8 9] [--friction 0.5 0.5]
        [--rounds 4] [--starts 32] [--episodes 400]
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import torch

from astrostab.teacher.search import _cem_all, _held_wins, _Job, _search_setup

sys.path.insert(0, str(Path(__file__).parent))
from delay_probe import search_inputs, teacher_wins  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--bins", type=int, nargs="+", default=[0, 4, 8, 9])
    ap.add_argument("--friction", type=float, nargs=2, default=[0.5, 0.5])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--starts", type=int, default=32)
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    cfg, old, loop, max_deg, nb = search_inputs(args.policy)
    tc = cfg.teacher
    low = copy.deepcopy(cfg)
    low.env.domain.friction_scale = tuple(args.friction)
    sr = _search_setup(low, args.seed, max_deg, nb, args.bins)
    before = _held_wins(sr, [(b, old[b]) for b in args.bins], loop)
    jobs = {b: _Job(sr.splits[b][2], old[b].clone(), torch.full_like(old[b], tc.init_std),
                    torch.Generator().manual_seed(args.seed * 1009 + b)) for b in args.bins}
    state = Path(f"/tmp/friction_search_{args.seed}.pt")
    state.unlink(missing_ok=True)
    means = _cem_all(sr, jobs, tc, args.rounds, args.starts, loop, state, "probe", print, time.time())
    after = _held_wins(sr, [(b, means[b]) for b in args.bins], loop)
    sr.env.close()
    nominal = _search_setup(cfg, args.seed, max_deg, nb, args.bins)
    n_before = _held_wins(nominal, [(b, old[b]) for b in args.bins], loop)
    n_after = _held_wins(nominal, [(b, means[b]) for b in args.bins], loop)
    nominal.env.close()
    for i, b in enumerate(args.bins):
        m = len(sr.splits[b][1])
        print(f"bin {b}: held-out at friction {args.friction}: file's offset {before[i]}/{m}, searched {after[i]}/{m}; "
              f"nominal: {n_before[i]}/{len(nominal.splits[b][1])} -> {n_after[i]}", flush=True)
    new = old.clone()
    for b in args.bins:
        new[b] = means[b]
    torch.save({"offsets": new}, f"/tmp/friction_search_{args.seed}_table.pt")
    for name, table in (("file's table", old), ("searched table", new)):
        for f in (1.0, 0.5):
            won = teacher_wins(cfg, table, loop[0], args.episodes, f)
            print(f"{name}, friction x{f:g}: {won}/{args.episodes} success", flush=True)


if __name__ == "__main__":
    main()
