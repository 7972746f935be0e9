"""Which start variables (beyond the attitude bin) decide a teacher's or student's failures (research): first
episodes at the final level, success per bin split by the sign of each start velocity and position component.

    PYTHONPATH=src python research/robust/start_split.py POLICY.pt [--mode teacher|student] [--friction 1.0]
        [--episodes 1000] [--seed 1] [--bins 0 9 ...]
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


def recording_start(act):
    """`act` that also records, on its first call (the state at reset), each world's start state: base-frame v and
    w, world position."""
    x0 = {}

    def wrapped(env, obs):
        if not x0:
            s = env.state
            x0.update(v=s.base_lin_vel.clone(), w=s.base_ang_vel.clone(), p=s.base_pos.clone())
        return act(env, obs)
    return wrapped, x0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--mode", choices=("teacher", "student", "zero"), default="teacher")
    ap.add_argument("--friction", type=float, default=1.0)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--bins", type=int, nargs="*", default=None)
    ap.add_argument("--save", default=None, help="write reasons, start attitudes and start states (torch.save)")
    ap.add_argument("--load", default=None, help="read a --save file instead of running the episodes")
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, teacher, max_deg, nb = file_teacher(args.policy)
    tc = cfg.teacher
    if args.load:
        saved = torch.load(args.load, weights_only=True)
        reason, start, x0 = saved["reason"], saved["start"], {k: saved[k] for k in ("v", "w", "p")}
        args.episodes = len(reason)
    else:
        act, x0 = recording_start(policy_act(args.mode, actor, teacher))
        reason, start = first_ends(cfg, act, 0, args.friction, args.episodes, args.seed)
    win = reason == REASONS.index("success")
    if args.save:
        torch.save({"reason": reason, "start": start, **x0}, args.save)
    b = attitude_bin(start, tc.bin_deg, max_deg, nb)
    print(f"{cfg.task} {args.mode} friction x{args.friction:g}: {int(win.sum())}/{args.episodes} success")
    bins = args.bins if args.bins is not None else range(3 * nb)
    rows = [("all", torch.ones_like(win))] + [(f"bin {k}", b == k) for k in bins]
    for name, m in rows:
        n = int(m.sum())
        if not n:
            continue
        line = [f"{name:>7}: {int(win[m].sum()):4d}/{n:4d}"]
        for key in ("v", "w", "p"):
            for ax in range(3):
                pos = m & (x0[key][:, ax] > 0)
                neg = m & (x0[key][:, ax] <= 0)
                line.append(f"{key}{'xyz'[ax]}+ {int(win[pos].sum())}/{int(pos.sum())} "
                            f"-{int(win[neg].sum())}/{int(neg.sum())}")
        print(" | ".join(line), flush=True)
    print("success by quartile of the start's base z (lowest first), world frame:")
    for name, m in rows:
        if int(m.sum()) >= 8:
            z = x0["p"][m, 2].contiguous()
            q = torch.bucketize(z, torch.quantile(z, torch.tensor([0.25, 0.5, 0.75])))
            print(f"  {name:>7} (n {int(m.sum())}): " + " / ".join(f"{win[m][q == i].float().mean():.0%}"
                                                                   for i in range(4)), flush=True)


if __name__ == "__main__":
    main()
