"""Which half of a teacher makes the difference between two runs (research): each run's table under each run's
feedback (-k pinv(J)), the whole teacher on the same fresh first episodes (final level, seed 1).

    PYTHONPATH=src python research/reorient2/pair_probe.py A_POLICY.pt B_POLICY.pt [--episodes 400]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from astrostab.envs.terminations import REASONS
from astrostab.teacher.table import TiltTable

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import first_ends, search_inputs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    runs = {"A": search_inputs(args.a), "B": search_inputs(args.b)}
    cfg, _, _, max_deg, _ = runs["A"]
    tc, win = cfg.teacher, REASONS.index("success")
    for t in "AB":
        for j in "AB":
            teacher = TiltTable(runs[t][1], tc.bin_deg, max_deg, runs[j][2][0], tc.feedback_damping_s, by_start=True)
            reason, _ = first_ends(cfg, lambda env, obs, x=teacher: x.act(env.state, env.start_quat), 0, 1.0,
                                   args.episodes)
            print(f"{t}'s table, {j}'s feedback: {int((reason == win).sum())}/{args.episodes} first episodes won",
                  flush=True)


if __name__ == "__main__":
    main()
