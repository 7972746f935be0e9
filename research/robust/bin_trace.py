"""How one start bin's episodes go at friction x0.5 against x1 (research, session 38, BT1): a policy file's teacher on
that bin's starts of seed 1, the won and lost episodes' signed attitude error (base frame, deg), shoulder and hip
pitch (rad) and each limb's wall contact and force over the first 1.5 s.

    PYTHONPATH=src python research/robust/bin_trace.py POLICY.pt [--bin 9] [--frictions 1 0.5]
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import file_teacher
from oracle_probe import held_env

from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.robot import JOINT_NAMES
from astrostab.teacher.rollouts import draw_pool
from astrostab.teacher.table import attitude_bin, attitude_error_vector, feedback_action

MARKS_S = (0.0, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5)


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--bin", type=int, default=9)
    ap.add_argument("--frictions", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    env = held_env(cfg, 1.0, args.episodes)
    q, v = draw_pool(env, args.episodes)
    env.close()
    sel = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb) == args.bin
    q, v = q[sel], v[sel]
    n = len(q)
    base = teacher.offsets[args.bin].expand(n, -1)
    sh = [JOINT_NAMES.index(f"{s}_arm_shoulder_pitch") for s in ("left", "right")]
    hp = [JOINT_NAMES.index(f"{s}_leg_hip_pitch") for s in ("left", "right")]
    for f in args.frictions:
        env = held_env(cfg, f, n)
        env.hold_starts(q, v)
        env.reset()
        s = env.state
        marks = {round(m / env.dt): m for m in MARKS_S}
        rec, ended, reason = {}, torch.zeros(n, dtype=torch.bool), torch.full((n,), -1)
        for t in range(env.max_episode_length + 1):
            if t in marks:
                e = torch.rad2deg(attitude_error_vector(relative_orientation(s)))
                rec[marks[t]] = (e.clone(), s.joint_pos[:, sh].mean(1).clone(), s.joint_pos[:, hp].mean(1).clone(),
                                 s.limb_wall.clone(), s.limb_force.clone(), ended.clone())
            if t == env.max_episode_length:
                break
            act = feedback_action(base, relative_orientation(s), teacher.feedback, s.base_ang_vel, teacher.damping)
            _, _, dones, _ = env.step(act)
            first = dones & ~ended
            reason[first] = env.reason[first]
            ended |= dones
        env.close()
        won = reason == REASONS.index("success")
        print(f"bin {args.bin}, friction x{f:g}: {int(won.sum())} / {n} won; ends "
              f"{ {REASONS[i]: int((reason == i).sum()) for i in set(reason.tolist())} }", flush=True)
        for name, g in (("won", won), ("lost", ~won)):
            if not bool(g.any()):
                continue
            print(f"  {name} ({int(g.sum())}): t s | error roll pitch yaw deg | shoulder, hip pitch rad | walls LH RH LF "
                  f"RF | force N LH RH LF RF", flush=True)
            for m, (e, shp, hip, wall, force, gone) in rec.items():
                k = g & ~gone
                if not bool(k.any()):
                    continue
                ev = e[k].mean(0).tolist()
                print(f"    {m:4.2f} ({int(k.sum()):2d}) | {ev[0]:+5.1f} {ev[1]:+5.1f} {ev[2]:+5.1f} | "
                      f"{shp[k].mean():+.2f} {hip[k].mean():+.2f} | "
                      + " ".join(f"{x:.2f}" for x in wall[k].mean(0).tolist()) + " | "
                      + " ".join(f"{x:5.0f}" for x in force[k].mean(0).tolist()), flush=True)


if __name__ == "__main__":
    main()
