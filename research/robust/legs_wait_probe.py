"""Whether a catch with the hands first holds a slipperier capsule (research, session 38, LW1): BT1 found that the
feet land at 0.1-0.3 s while the arms are still swinging up to the brace (0.5 s), and that at friction x0.5 the
lost episodes' feet slide off before the hands arrive. Here a policy file's teacher holds the legs where they start
(their joint positions in action units, plus `--knee` on both knees) until `--wait` seconds, then its bin's offset;
the feedback on throughout. Starts of one bin (or all) of seed 1, friction x0.5 and x1.

    PYTHONPATH=src python research/robust/legs_wait_probe.py POLICY.pt [--bin 9] [--wait 0.15 0.25 0.35 0.5]
        [--knee 0 0.5]
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import file_teacher
from oracle_probe import held_env
from switch_probe import switched_loop

import astrostab.teacher.rollouts as rollouts
from astrostab.robot import JOINT_NAMES, posture_targets
from astrostab.teacher.rollouts import draw_pool, run_held
from astrostab.teacher.table import attitude_bin


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--bin", type=int, default=9, help="-1: every bin")
    ap.add_argument("--wait", type=float, nargs="+", default=[0.15, 0.25, 0.35, 0.5])
    ap.add_argument("--knee", type=float, nargs="+", default=[0.0, 0.5])
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    loop = (teacher.feedback, teacher.damping)
    scale = cfg.env.actions.residual_scale_rad
    legs = [i for i, n in enumerate(JOINT_NAMES) if "_leg_" in n]
    knees = [JOINT_NAMES.index(f"{s}_leg_knee") for s in ("left", "right")]
    env = held_env(cfg, 1.0, args.episodes)
    q, v = draw_pool(env, args.episodes)
    brace = torch.as_tensor(posture_targets(env.index, cfg.env.actions.residual_center), dtype=torch.float32)
    env.close()
    bins = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb)
    if args.bin >= 0:
        q, v, bins = q[bins == args.bin], v[bins == args.bin], bins[bins == args.bin]
    base = teacher.offsets[bins]
    start_act = ((q[:, 7:].float() - brace) / scale).clamp(-1, 1)
    what = "every bin" if args.bin < 0 else f"bin {args.bin}"
    for f in (0.5, 1.0):
        env = held_env(cfg, f, min(256, len(q)))
        rollouts.closed_loop = switched_loop(0)
        w0, _ = run_held(env, q, v, torch.cat([base, base], -1), loop)
        print(f"{what}, friction x{f:g}: the teacher {int(w0.sum())} / {len(q)}", flush=True)
        for knee in args.knee:
            first = base.clone()
            first[:, legs] = start_act[:, legs]
            first[:, knees] = (first[:, knees] + knee).clamp(-1, 1)
            for wait in args.wait:
                rollouts.closed_loop = switched_loop(round(wait / env.dt))
                w, _ = run_held(env, q, v, torch.cat([first, base], -1), loop)
                print(f"  legs held where they start (knees {knee:+g}) for {wait:g} s: {int(w.sum())}", flush=True)
        env.close()


if __name__ == "__main__":
    main()
