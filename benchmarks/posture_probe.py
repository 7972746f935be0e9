"""Is the task solvable by bracing? A scripted open-loop posture at a pinned level (prints figures; not a test).

Every episode the joint targets ramp linearly from the nominal (mid-range) pose to a fixed
posture over `--ramp-s`, then hold it. The `brace` posture wedges the robot between floor and
ceiling: legs straight down (the straight leg reaches 0.92 m below the torso origin, the floor is
0.9 m below the capsule centre) and arms up (0.65 m of arm above a shoulder 0.41 m up, the
ceiling at 0.9 m). No feedback at all: what it reaches is what bracing alone buys.

    python benchmarks/posture_probe.py --level 21 --envs 32 --steps 600
"""

from __future__ import annotations

import argparse

import torch

from astrostab import make_env
from astrostab.robot import POSTURES, posture_targets
from astrostab.tasks.config import paper_env as paper


def posture_actions(env, name: str) -> torch.Tensor:
    """(26,) eq. (4) actions whose targets are `robot.POSTURES[name]` (unnamed joints stay at mid-range)."""
    lo, hi = env.joint_lower, env.joint_upper
    q = torch.tensor(posture_targets(env.index, name), dtype=torch.float32)
    return ((2 * q - (hi + lo)) / (hi - lo)).clamp(-1, 1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--level", type=int, default=21)
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--ramp-s", type=float, default=0.5)
    ap.add_argument("--posture", action="append", default=None, choices=sorted(POSTURES))
    ap.add_argument("--task", default="reorient", help="whose target attitude (reorient: what the logged probes used)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for name in args.posture or ["nominal", "brace"]:
        cfg = paper()
        env = make_env(args.task, num_envs=args.envs, seed=0, cfg=cfg)
        env.curriculum.pin(args.level)
        env.reset()
        goal = posture_actions(env, name)
        ramp_steps = max(1, round(args.ramp_s / env.dt))
        with torch.inference_mode():
            for _ in range(args.steps):
                frac = (env.episode_length_buf.float() / ramp_steps).clamp(max=1.0).unsqueeze(-1)
                env.step(frac * goal)
        c = env.termination_counts
        n = max(1, sum(c.values()))
        ends = "  ".join(f"{k} {v / n:5.1%}" for k, v in c.items() if v)
        print(f"level {args.level} {name:8s} ramp {args.ramp_s:.2f} s: {n:4d} episodes  {ends}", flush=True)
        env.close()


if __name__ == "__main__":
    main()
