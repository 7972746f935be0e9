"""Which start-attitude bins a policy file's teacher or student loses at a friction scale, beside nominal
(research): the failures per bin of the teacher's table, first episodes at the final level.

    PYTHONPATH=src python research/robust/friction_bins.py POLICY.pt [--mode teacher|student|zero]
        [--frictions 1 0.5] [--episodes 400] [--seed 1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from astrostab.envs.terminations import REASONS
from astrostab.teacher.table import attitude_bin

sys.path.insert(0, str(Path(__file__).parent))
from delay_probe import file_teacher, first_ends, policy_act  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--mode", choices=("teacher", "student", "zero"), default="teacher")
    ap.add_argument("--frictions", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, teacher, max_deg, nb = file_teacher(args.policy)
    tc = cfg.teacher
    act = policy_act(args.mode, actor, teacher)
    win = REASONS.index("success")
    for f in args.frictions:
        reason, start = first_ends(cfg, act, 0, f, args.episodes, args.seed)
        b = attitude_bin(start, tc.bin_deg, max_deg, nb)
        print(f"{cfg.task} {args.mode} friction x{f:g}: {int((reason == win).sum())}/{args.episodes} success")
        for k in range(3 * nb):
            m = b == k
            if int(m.sum()):
                lost = {REASONS[i]: int((reason[m] == i).sum()) for i in range(len(REASONS))
                        if i != win and int((reason[m] == i).sum())}
                print(f"  bin {k:2d}: {int((reason[m] == win).sum()):3d}/{int(m.sum()):3d} won; lost {lost}",
                      flush=True)


if __name__ == "__main__":
    main()
