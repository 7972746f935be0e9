"""Whether a weak bin of a policy file's teacher holds better with a neighbouring bin's offset (research): each
searched bin's final offset against its two neighbours' (same axis) on the bin's own held-out starts, the stage's
split (seed = the run's seed + 1), then the whole teacher with the winners on fresh first episodes.

    PYTHONPATH=src python research/reorient2/neighbour_probe.py POLICY.pt [--episodes 400] [--below 0.85]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from astrostab.teacher.search import _held_wins, _search_setup

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import search_inputs, teacher_wins  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--below", type=float, default=1.0, help="probe the bins whose own offset wins less than this")
    args = ap.parse_args()
    cfg, old, loop, max_deg, nb = search_inputs(args.policy)
    tc = cfg.teacher
    bins = [a * nb + i for a in tc.axes for i in range(nb)]
    sr = _search_setup(cfg, cfg.runner.seed + 1, max_deg, nb, bins)
    own = dict(zip(bins, _held_wins(sr, [(b, old[b]) for b in bins], loop), strict=True))
    probe = [b for b in bins if own[b] < args.below * len(sr.splits[b][1])]
    cands = [(b, n) for b in probe for n in (b - 1, b + 1) if n // nb == b // nb and n >= 0]
    wins = _held_wins(sr, [(b, old[n]) for b, n in cands], loop)
    sr.env.close()
    new = old.clone()
    best = {b: (own[b], b) for b in probe}
    for (b, n), w in zip(cands, wins, strict=True):
        print(f"bin {b}: own {own[b]}/{len(sr.splits[b][1])}, bin {n}'s offset {w}", flush=True)
        if w > best[b][0]:
            best[b] = (w, n)
    for b, (w, n) in best.items():
        if n != b:
            new[b] = old[n]
            print(f"bin {b}: bin {n}'s offset kept ({own[b]} -> {w})", flush=True)
    for name, table in (("file's table", old), ("with neighbours", new)):
        won = teacher_wins(cfg, table, loop[0], args.episodes)
        print(f"{name}: teacher {won}/{args.episodes} first episodes won", flush=True)


if __name__ == "__main__":
    main()
