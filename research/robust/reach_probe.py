"""A teacher that reaches again with a limb the walls have let go (research, session 37, RCH1): the policy file's
teacher (table plus feedback), and where a hand or foot has no contact after `--after` s its elbow or knee is
straightened by `r` of the way to straight (privileged: the contact flags are the critic's rows, not the actor's).
First episodes of seed 1, final level, per friction scale and reach.

    PYTHONPATH=src python research/robust/reach_probe.py POLICY.pt [--reach 0 0.5 1] [--frictions 1 0.5]
        [--after 0.4] [--episodes 200] [--aim]

--aim moves the free limb's shoulder or hip pitch by --reach (action units, signed) instead (RCH2).
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import file_teacher
from fail_time import trace

from astrostab.envs.terminations import REASONS
from astrostab.robot import JOINT_NAMES, POSTURES, SIDES

SCALE_RAD = 0.5  # the residual map's half-width (the shipped presets')


def reach_teacher(teacher, reach: float, after_s: float, aim: bool = False):
    """`teacher.act` plus, for each limb without contact after `after_s`, its bend joint moved `reach` of the
    way from the brace toward straight (action space); with `aim`, its shoulder or hip pitch moved by `reach`
    (action units, signed) instead."""
    if aim:
        joints = [JOINT_NAMES.index(f"{s}_arm_shoulder_pitch") for s in SIDES]
        joints += [JOINT_NAMES.index(f"{s}_leg_hip_pitch") for s in SIDES]
        straight = torch.ones(4)
    else:
        joints = [JOINT_NAMES.index(f"{s}_arm_elbow_pitch") for s in SIDES]
        joints += [JOINT_NAMES.index(f"{s}_leg_knee") for s in SIDES]  # LIMBS order: hands, then feet
        straight = torch.tensor([-POSTURES["brace"][JOINT_NAMES[j]] / SCALE_RAD for j in joints])

    def act(env, obs):
        a = teacher.act(env.state, env.start_quat)
        if reach == 0:
            return a
        free = (env.state.limb_contact < 0.5) & (env.episode_length_buf[:, None] >= round(after_s / env.dt))
        a[:, joints] = torch.where(free, a[:, joints] + reach * straight, a[:, joints]).clamp(-1.0, 1.0)
        return a

    return act


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--reach", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--frictions", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--after", type=float, default=0.4)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--aim", action="store_true", help="move the free limb's shoulder or hip pitch by --reach")
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    for f in args.frictions:
        for r in args.reach:
            reason, *_ = trace(cfg, reach_teacher(teacher, r, args.after, args.aim), f, args.episodes)
            ends = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
            kind = "aim" if args.aim else "reach"
            print(f"friction x{f:g}, {kind} {r:g} after {args.after:g} s: {ends.get('success', 0)}/{args.episodes}"
                  f" success; {ends}", flush=True)


if __name__ == "__main__":
    main()
