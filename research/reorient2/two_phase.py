"""Probe: does a second posture, latched once the body is near upright, win reorient's pitch-forward starts?

python research/reorient2/two_phase.py BINS N SEED [--switch-deg D ...] [--cone elliptic]
R603's table and J (research/results), gain 6, damping 0.3; held final-level starts of the given 5-deg bins.
"""
import argparse
import math
import sys
import time

import numpy as np
import torch

from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.tasks import get_task, make_env
from astrostab.teacher.rollouts import draw_pool
from astrostab.teacher.table import attitude_bin, feedback_action, load_table

torch.set_num_threads(1)
ap = argparse.ArgumentParser()
ap.add_argument("bins", type=lambda s: [int(x) for x in s.split(",")])
ap.add_argument("n", type=int)
ap.add_argument("seed", type=int)
ap.add_argument("--switch-deg", type=float, nargs="*", default=[4.0, 7.0, 10.0])
ap.add_argument("--cone", default="pyramidal")
args = ap.parse_args()

cfg = get_task("reorient").cpu()
cfg.env.sim.backend = "rollout"
cfg.env.sim.cone = args.cone
tab = load_table("research/results/teacher_table_r603.npz")
with np.load("research/results/teacher_feedback_r603.npz") as f:
    J = torch.from_numpy(f["jacobian"]).float()
K = -6.0 * torch.linalg.pinv(J)
damp = 0.3
nb = tab.offsets.shape[0] // 3

env = make_env("reorient", cfg=cfg.env, num_envs=args.n, seed=args.seed)
env.curriculum.pin("final")
q, v = draw_pool(env, 40 * args.n)
b = attitude_bin(q[:, 3:7].float(), tab.bin_deg, tab.max_deg, nb)
sel = torch.isin(b, torch.tensor(args.bins)).nonzero().squeeze(-1)[: args.n]
print(f"{len(sel)} starts of bins {args.bins}", flush=True)
if len(sel) < args.n:
    sys.exit("not enough starts")
q, v = q[sel], v[sel]
off_a = tab.offsets[b[sel]]


def run(off_b: torch.Tensor | None, switch_deg: float):
    """(won, reason counts) of each held start's first episode; off_b (N, 26) latched once error < switch_deg."""
    env.hold_starts(q, v)
    env.reset()
    s = env.state
    n = env.num_envs
    latched = torch.zeros(n, dtype=torch.bool)
    ended = torch.zeros(n, dtype=torch.bool)
    reason = torch.full((n,), -1)
    for _ in range(env.max_episode_length):
        if off_b is not None:
            latched |= s.attitude_error < math.radians(switch_deg)
            base = torch.where(latched[:, None], off_b, off_a)
        else:
            base = off_a
        act = feedback_action(base, relative_orientation(s), K, s.base_ang_vel, damp)
        _, _, dones, _ = env.step(act)
        new = dones & ~ended
        reason[new] = env.reason[new]
        ended |= dones
        if bool(ended.all()):
            break
    won = reason == 0
    counts = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
    return won, counts, latched


t0 = time.time()
won, c, _ = run(None, 0)
print(f"table+feedback: {int(won.sum())}/{args.n} {c}  ({time.time()-t0:.0f}s)", flush=True)
centre = tab.offsets[nb + nb // 2]  # pitch bin just above 0
for name, ob in (("brace", torch.zeros(26)), ("centre pitch bin", centre)):
    for d in args.switch_deg:
        won, c, lat = run(ob.expand(args.n, -1).clone(), d)
        print(f"B={name} switch<{d}deg: {int(won.sum())}/{args.n} latched {int(lat.sum())} {c}", flush=True)


def ends_of(off_b=None, switch_deg=0.0):
    """Step each episode ends at and its reason (the table and feedback)."""
    env.hold_starts(q, v)
    env.reset()
    s = env.state
    n = env.num_envs
    ended = torch.zeros(n, dtype=torch.bool)
    reason, step = torch.full((n,), -1), torch.zeros(n, dtype=torch.long)
    peak = torch.zeros(n)
    for t in range(env.max_episode_length):
        act = feedback_action(off_a, relative_orientation(s), K, s.base_ang_vel, damp)
        _, _, dones, _ = env.step(act)
        peak = torch.where(ended, peak, torch.maximum(peak, s.attitude_error))
        new = dones & ~ended
        reason[new], step[new] = env.reason[new], t + 1
        ended |= dones
        if bool(ended.all()):
            break
    return reason, step


if "--ends" in sys.argv or True:
    reason, step = ends_of()
    w0 = v[:, 3:6]  # free joint angular velocity (local frame in MuJoCo)
    tilt = 2 * torch.rad2deg(torch.atan2(q[:, 5], q[:, 3]))
    od = reason == REASONS.index("orientation_deviation")
    print("deviation end steps (quartiles):", np.percentile(step[od].numpy(), [0, 25, 50, 75, 100]))
    print("tilt deg of deviations / wins:", tilt[od].mean().item(), tilt[reason == 0].mean().item())
    print("pitch rate (wy) of deviations / wins / timeouts:", w0[od, 1].mean().item(), w0[reason == 0, 1].mean().item(),
          w0[reason == REASONS.index("time_out"), 1].mean().item())
    print("end-step histogram of deviations:", np.histogram(step[od].numpy(), bins=[0, 25, 50, 100, 200, 400, 600])[0])
    # trace by outcome: attitude error, limbs on walls, speed, every 40 steps
    env.hold_starts(q, v)
    env.reset()
    s = env.state
    ended = torch.zeros(args.n, dtype=torch.bool)
    groups = {"win": reason == 0, "deviation": od, "time_out": reason == REASONS.index("time_out")}
    for t in range(env.max_episode_length):
        act = feedback_action(off_a, relative_orientation(s), K, s.base_ang_vel, damp)
        _, _, dones, _ = env.step(act)
        ended |= dones
        if (t + 1) % 40 == 0:
            row = []
            for g, m in groups.items():
                m = m & ~ended
                if int(m.sum()) == 0:
                    row.append(f"{g}: -")
                    continue
                row.append(f"{g}({int(m.sum())}): {math.degrees(s.attitude_error[m].mean()):4.1f}deg "
                           f"walls {s.limb_wall[m].sum(1).mean():.1f} v {s.lin_speed[m].mean():.3f} "
                           f"w {s.ang_speed[m].mean():.2f}")
            print(f"t={t+1:3d} " + " | ".join(row), flush=True)
