"""When and how a policy file's student (or teacher) loses its first episodes on a slipperier capsule (research,
session 37, FT37): per friction scale, each world's end step and reason, its attitude error and limbs on the walls
over time, so that an impact (an early deviation) and a slow slide (a late one) can be told apart.

    PYTHONPATH=src python research/robust/fail_time.py POLICY.pt [--mode student|teacher] [--frictions 1 0.5]
        [--episodes 200]
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import file_teacher, policy_act

from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env

MARKS_S = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0)


@torch.no_grad()
def trace(cfg, act, friction: float, episodes: int, seed: int = 1):
    """Each world's first end (step, reason), and its attitude error (deg) and limbs in contact at MARKS_S."""
    env_cfg = eval_env_cfg(cfg.env)
    env_cfg.domain.friction_scale = (friction, friction)
    env = make_env(cfg.task, cfg=env_cfg, num_envs=episodes, seed=seed)
    try:
        env.curriculum.pin("final")
        obs, _ = env.reset()
        dt = env.dt
        marks = {round(m / dt): i for i, m in enumerate(MARKS_S)}
        err = torch.full((episodes, len(MARKS_S)), float("nan"))
        limbs = torch.full((episodes, len(MARKS_S)), float("nan"))
        peak = torch.zeros(episodes)
        ended = torch.zeros(episodes, dtype=torch.bool)
        reason = torch.full((episodes,), -1)
        step = torch.full((episodes,), -1)
        for t in range(1, env.max_episode_length + 1):
            obs, _, dones, _ = env.step(act(env, obs))
            live = ~ended & ~dones
            e = torch.rad2deg(env.state.attitude_error)
            peak = torch.where(live, torch.maximum(peak, e), peak)
            if t in marks:
                i = marks[t]
                err[live, i] = e[live]
                limbs[live, i] = env.state.limb_contact[live].sum(1)
            first = dones & ~ended
            reason[first], step[first] = env.reason[first], t
            ended |= dones
            if bool(ended.all()):
                break
        return reason, step * dt, err, limbs, peak
    finally:
        env.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--mode", choices=("teacher", "student"), default="student")
    ap.add_argument("--frictions", type=float, nargs="+", default=[1.0, 0.5])
    ap.add_argument("--episodes", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, teacher, _, _ = file_teacher(args.policy)
    act = policy_act(args.mode, actor, teacher)
    dev = REASONS.index("orientation_deviation")
    win = REASONS.index("success")
    for f in args.frictions:
        reason, t_end, err, limbs, peak = trace(cfg, act, f, args.episodes)
        ends = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
        print(f"friction x{f:g}, {args.mode}: {ends}", flush=True)
        for name, sel in (("success", reason == win), ("orientation deviation", reason == dev)):
            if not bool(sel.any()):
                continue
            q = torch.quantile(t_end[sel], torch.tensor([0.1, 0.5, 0.9]))
            print(f"  {name} ({int(sel.sum())}): end at {q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} s (10/50/90 %), "
                  f"peak attitude error {peak[sel].mean():.1f} deg", flush=True)
            for i, m in enumerate(MARKS_S):
                ok = sel & ~torch.isnan(err[:, i])
                if bool(ok.any()):
                    print(f"    at {m:4.2f} s: {int(ok.sum()):3d} live, attitude error {err[ok, i].mean():5.1f} deg,"
                          f" limbs on the walls {limbs[ok, i].mean():.2f}", flush=True)


if __name__ == "__main__":
    main()
