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
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.teacher.table import TiltTable, attitude_bin, bins_per_axis
from astrostab.train.policy import load_policy

sys.path.insert(0, str(Path(__file__).parent))
from delay_probe import policy_act  # noqa: E402


@torch.no_grad()
def first_ends_with_starts(cfg, act, friction: float, episodes: int, seed: int):
    """Each world's first end reason, its start attitude and its start state (base-frame v, w; world position)."""
    env_cfg = eval_env_cfg(cfg.env)
    env_cfg.domain.friction_scale = (friction, friction)
    env = make_env(cfg.task, cfg=env_cfg, num_envs=episodes, seed=seed)
    try:
        env.curriculum.pin("final")
        obs, _ = env.reset()
        s = env.state
        start = env.start_quat.clone()
        x0 = {"v": s.base_lin_vel.clone(), "w": s.base_ang_vel.clone(), "p": s.base_pos.clone()}
        ended = torch.zeros(episodes, dtype=torch.bool)
        reason = torch.full((episodes,), -1)
        for _ in range(env.max_episode_length):
            obs, _, dones, _ = env.step(act(env, obs))
            first = dones & ~ended
            reason[first] = env.reason[first]
            ended |= dones
            if bool(ended.all()):
                break
        return reason, start, x0
    finally:
        env.close()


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
    actor, cfg, _ = load_policy(args.policy)
    payload = torch.load(args.policy, weights_only=True)
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = bins_per_axis(tc, max_deg)
    teacher = TiltTable(payload["teacher_table"], tc.bin_deg, max_deg, payload["teacher_feedback"],
                        tc.feedback_damping_s, by_start=True)
    if args.load:
        saved = torch.load(args.load, weights_only=True)
        reason, start, x0 = saved["reason"], saved["start"], {k: saved[k] for k in ("v", "w", "p")}
        args.episodes = len(reason)
    else:
        reason, start, x0 = first_ends_with_starts(cfg, policy_act(args.mode, actor, teacher), args.friction,
                                                   args.episodes, args.seed)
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
