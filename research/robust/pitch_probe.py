"""Whether re-angling the limbs holds `stabilize`'s steepest pitch-forward bin on a slipperier capsule (research,
session 38, PT1): a policy file's teacher on one bin's starts, its offset plus dh on both hip pitches and ds on
both shoulder pitches (action units), a grid, at friction x0.5 and x1.

    PYTHONPATH=src python research/robust/pitch_probe.py POLICY.pt [--bin 9] [--grid -0.8 -0.4 0 0.4 0.8]
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import file_teacher
from oracle_probe import held_env

from astrostab.robot import JOINT_NAMES
from astrostab.teacher.rollouts import draw_pool, run_held
from astrostab.teacher.table import attitude_bin


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--bin", type=int, default=9)
    ap.add_argument("--grid", type=float, nargs="+", default=[-0.8, -0.4, 0.0, 0.4, 0.8])
    ap.add_argument("--episodes", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    loop = (teacher.feedback, teacher.damping)
    hips = [JOINT_NAMES.index(f"{s}_leg_hip_pitch") for s in ("left", "right")]
    shoulders = [JOINT_NAMES.index(f"{s}_arm_shoulder_pitch") for s in ("left", "right")]
    env = held_env(cfg, 1.0, args.episodes)
    q, v = draw_pool(env, args.episodes)
    env.close()
    sel = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb) == args.bin
    q, v = q[sel], v[sel]
    n, g = len(q), args.grid
    acts = []
    for dh in g:
        for ds in g:
            a = teacher.offsets[args.bin].clone()
            a[hips] += dh
            a[shoulders] += ds
            acts.append(a.clamp(-1, 1))
    acts = torch.stack(acts)
    res = {}
    for f in (0.5, 1.0):
        env = held_env(cfg, f, 256)
        w, _ = run_held(env, q.repeat(len(acts), 1), v.repeat(len(acts), 1), acts.repeat_interleave(n, 0), loop)
        res[f] = w.view(len(acts), n).sum(1)
        env.close()
    print(f"bin {args.bin}: {n} starts of seed 1; wins at friction x0.5 / x1 (rows dh on the hip pitches, columns ds "
          f"on the shoulder pitches, action units)", flush=True)
    print("dh \\ ds " + " ".join(f"{x:>9g}" for x in g), flush=True)
    for i, dh in enumerate(g):
        row = [f"{int(res[0.5][i * len(g) + j]):>4d}/{int(res[1.0][i * len(g) + j]):<4d}" for j in range(len(g))]
        print(f"{dh:>7g} " + " ".join(row), flush=True)


if __name__ == "__main__":
    main()
