"""Which half of a teacher makes the difference between two runs (research): each run's table under each run's
feedback (-k pinv(J)), the whole teacher on the same fresh first episodes (final level, seed 1).

    PYTHONPATH=src python research/reorient2/pair_probe.py A_POLICY.pt B_POLICY.pt [--episodes 400]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import search_inputs, teacher_wins  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    runs = {"A": search_inputs(args.a), "B": search_inputs(args.b)}
    cfg = runs["A"][0]
    for t in "AB":
        for j in "AB":
            won = teacher_wins(cfg, runs[t][1], runs[j][2][0], args.episodes)
            print(f"{t}'s table, {j}'s feedback: {won}/{args.episodes} first episodes won", flush=True)


if __name__ == "__main__":
    main()
