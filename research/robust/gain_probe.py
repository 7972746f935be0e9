"""Whether a softer or stiffer limb holds the catch on a slipperier capsule (research, session 38, GN1): a policy
file's teacher (or student) on the first episodes of seed 1 at the final level, friction x0.5, under the robot's kp
and kd scaled (every actuator), so that a compliant catch can be told from a posture.

    PYTHONPATH=src python research/robust/gain_probe.py POLICY.pt [--mode teacher|student] [--kp 1 0.8]
        [--kd 1 0.5] [--frictions 0.5] [--episodes 200] [--filter 0.95 0.8]
"""

from __future__ import annotations

import argparse
import time

import torch
from delay_probe import file_teacher, first_ends, policy_act

from astrostab.envs.terminations import REASONS


def wins(cfg, act, friction: float, kp: float, kd: float, torque: float, episodes: int, seed: int = 1,
         target_filter: float | None = None) -> int:
    """First episodes of `seed` won under one friction, kp, kd and torque-limit scale (and, where given, another
    low-pass on the joint targets, `actions.target_filter`)."""
    def edit(env_cfg):
        d = env_cfg.domain
        d.kp_scale, d.kd_scale, d.torque_limit_scale = (kp,) * 2, (kd,) * 2, (torque,) * 2
        if target_filter is not None:
            env_cfg.actions.target_filter = target_filter

    reason, _ = first_ends(cfg, act, 0, friction, episodes, seed, edit)
    return int((reason == REASONS.index("success")).sum())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--mode", choices=("teacher", "student"), default="teacher")
    ap.add_argument("--frictions", type=float, nargs="+", default=[0.5])
    ap.add_argument("--kp", type=float, nargs="+", default=[1.0])
    ap.add_argument("--kd", type=float, nargs="+", default=[1.0])
    ap.add_argument("--torque", type=float, nargs="+", default=[1.0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--filter", type=float, nargs="+", default=[None])
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, teacher, _, _ = file_teacher(args.policy)
    act = policy_act(args.mode, actor, teacher)
    for f in args.frictions:
        for kp in args.kp:
            for kd in args.kd:
                for tq in args.torque:
                    for tf in args.filter:
                        t0 = time.time()
                        n = wins(cfg, act, f, kp, kd, tq, args.episodes, target_filter=tf)
                        print(f"friction x{f:g} kp x{kp:g} kd x{kd:g} torque x{tq:g}"
                              + ("" if tf is None else f" target filter {tf:g}")
                              + f", {args.mode}: {n} / {args.episodes} ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
