"""Whether the joint targets' low-pass starting at the brace instead of mid-range holds a slipperier capsule
(research, session 38, FI1): BT1 found the arms reach the ceiling only at 0.5 s, after the feet; with
`actions.target_filter` 0.95 the targets themselves ramp from mid-range toward the brace over ~0.2 s. Here the
filter's state at reset is mid-range + share x (brace - mid-range) (share 0: as shipped), a policy file's teacher
(or student), first episodes of seed 1 at the final level, friction x0.5 and x1.

    PYTHONPATH=src python research/robust/filter_init_probe.py POLICY.pt [--share 0 0.5 1] [--mode teacher|student]
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import file_teacher, policy_act
from gain_probe import wins

from astrostab.envs.env import AstroEnv

SHARE = [0.0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--mode", choices=("teacher", "student"), default="teacher")
    ap.add_argument("--share", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--frictions", type=float, nargs="+", default=[0.5, 1.0])
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    orig = AstroEnv._reset_envs

    def reset_envs(self, ids, *a, **k):
        out = orig(self, ids, *a, **k)
        self._targets_buf[ids] = self.joint_nominal + SHARE[0] * (self.action_center - self.joint_nominal)
        return out

    AstroEnv._reset_envs = reset_envs
    actor, cfg, teacher, _, _ = file_teacher(args.policy)
    act = policy_act(args.mode, actor, teacher)
    for f in args.frictions:
        for share in args.share:
            SHARE[0] = share
            n = wins(cfg, act, f, 1.0, 1.0, 1.0, args.episodes)
            print(f"friction x{f:g}, filter state at reset {share:g} of the way to the brace, {args.mode}: "
                  f"{n} / {args.episodes}", flush=True)


if __name__ == "__main__":
    main()
