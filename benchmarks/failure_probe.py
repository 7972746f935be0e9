"""Why do episodes fail at a level? (prints figures; not a test)

Runs a checkpoint's policy mean (or, with `--zero`, action 0 under the checkpoint's action map: the
open-loop brace for `actions.residual_center=brace`) on `--envs` envs pinned at `--level`, and counts how
the first episode of each env ends (a cohort: quick successes do not bias it). For the time-outs it
reports which success condition of eq. (1) fails over their last 20 steps, and for the successes when
they came. `--noise` adds white Gaussian noise of that std to the actions, as training samples them.
`--by-start` splits the outcome by the start state: the tilt from upright, the speed and the turn rate.

    python benchmarks/failure_probe.py --checkpoint src/astrostab/assets/policies/reorient.pt --level 9
    python benchmarks/failure_probe.py --checkpoint CKPT --level 21 --zero
    python benchmarks/failure_probe.py --checkpoint CKPT --level 21 --zero --set env.actions.target_filter=0.9
"""

from __future__ import annotations

import argparse
import itertools
import math

import torch

from astrostab.config import apply_overrides
from astrostab.envs.math import quat_angle_diff
from astrostab.envs.terminations import REASONS
from astrostab.tasks import get_task, make_env
from astrostab.train.policy import deterministic_actions, load_policy

TAIL = 20
"""Steps at the end of a time-out over which the failing condition is read."""


@torch.inference_mode()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--level", type=int, required=True)
    ap.add_argument("--zero", action="store_true", help="action 0 instead of the policy")
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--by-start", action="store_true", help="outcome by start tilt, speed and turn rate")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a field of the checkpoint's config, e.g. env.actions.target_filter=0.9")
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, _ = load_policy(args.checkpoint)
    cfg = apply_overrides(cfg, args.set)
    n = args.envs
    env = make_env(cfg.task, cfg=cfg.env, num_envs=n, seed=args.seed)
    env.curriculum.pin(args.level)
    obs, _ = env.reset()
    p, s = env.curriculum.params, env.state
    upright = torch.tensor(get_task("reorient").target.quat_wxyz).expand(n, 4)  # capsule-aligned
    start = {"tilt from upright (deg)": torch.rad2deg(quat_angle_diff(s.base_quat, upright)),
             "speed (m/s)": s.lin_speed.clone(), "turn rate (rad/s)": s.ang_speed.clone()}
    gen = torch.Generator().manual_seed(args.seed)
    ended = torch.zeros(n, dtype=torch.bool)
    reason = torch.full((n,), -1)
    end_s = torch.zeros(n)
    speed, turn, att = (torch.zeros(TAIL, n) for _ in range(3))
    ret, disc = torch.zeros(n), torch.zeros(n)  # the first episode's training reward, summed and discounted
    gamma = cfg.ppo.gamma
    for t in range(env.max_episode_length):
        a = torch.zeros(n, env.num_actions) if args.zero else deterministic_actions(actor, obs)
        if args.noise > 0:
            a = a + args.noise * torch.randn(a.shape, generator=gen)
        obs, rew, dones, _ = env.step(a)
        ret += rew * ~ended
        disc += gamma**t * rew * ~ended
        row = t % TAIL
        speed[row], turn[row], att[row] = s.lin_speed, s.ang_speed, s.attitude_error
        new = dones & ~ended
        reason[new], end_s[new] = env.reason[new], (t + 1) * env.dt
        ended |= dones
        if bool(ended.all()):
            break
    names = [REASONS[i] for i in reason.tolist()]
    who = "zero policy" if args.zero else "policy"
    print(f"{who}, task={cfg.task}, level {args.level}: v_min {p.lin_vel_min_mps} m/s, "
          f"attitude_min {p.attitude_min_deg} deg, w_min {p.ang_vel_min_radps} rad/s, noise std {args.noise}")
    for r in REASONS:
        if names.count(r):
            print(f"  {r}: {names.count(r)}/{n}")
    print(f"  return of the episode: {ret.mean():.1f} +- {ret.std() / n**0.5:.1f} (discounted by gamma {gamma}: "
          f"{disc.mean():.1f} +- {disc.std() / n**0.5:.1f})")
    outs = torch.tensor([r == "time_out" for r in names])
    if bool(outs.any()):
        v, w, th = speed[:, outs], turn[:, outs], att[:, outs]
        print(f"  time-outs, last {TAIL} steps failing: speed {(v > p.lin_vel_min_mps).float().mean():.2f}, "
              f"turn rate {(w > p.ang_vel_min_radps).float().mean():.2f}, "
              f"attitude {(th > math.radians(p.attitude_min_deg)).float().mean():.2f}; medians "
              f"{v.median():.3f} m/s, {w.median():.3f} rad/s, {math.degrees(th.median()):.1f} deg")
    wins = torch.tensor([r == "success" for r in names])
    if bool(wins.any()):
        e = end_s[wins]
        print(f"  success after {e.median():.2f} s (median; quartiles {e.quantile(0.25):.2f}-{e.quantile(0.75):.2f} s)")
    if args.by_start:
        for name, x in start.items():
            edges = x.quantile(torch.tensor([0.0, 1 / 3, 2 / 3, 1.0])).tolist()
            cells = []
            for lo, hi in itertools.pairwise(edges):
                m = (x >= lo) & (x <= hi)
                cells.append(f"[{lo:.3g}, {hi:.3g}]: {int((wins & m).sum())}/{int(m.sum())}")
            print(f"  success by start {name}, terciles: " + ", ".join(cells))
    env.close()


if __name__ == "__main__":
    main()
