"""Can an untrained, noisy policy ever collect the success reward? (prints figures; not a test)

A policy at the start of training outputs roughly its mean (about 0) plus Gaussian noise of its
initial std. This probe runs exactly that, for several action maps and noise levels, and reports
the success fraction and the median torso |w| at a given curriculum level. If the fraction is 0,
the +130 success reward is never seen and PPO has nothing to learn from.

    python benchmarks/noise_probe.py --level 1 --envs 64 --steps 600
"""

from __future__ import annotations

import argparse

import torch

from astrostab import make_env
from astrostab.tasks.config import paper_env as paper


def ar1_step(eps: torch.Tensor, phi: float, xi: torch.Tensor) -> torch.Tensor:
    """AR(1) noise with unit marginal variance (phi 0: white noise, as rsl_rl samples)."""
    return eps * phi + xi * (1.0 - phi * phi) ** 0.5


VARIANTS_STD = [("absolute", 0.0, std, 0.0) for std in (0.0, 0.02, 0.05, 0.1)]
VARIANTS = [
    ("absolute", 0.0, 0.0, 0.0),
    ("absolute", 0.0, 0.05, 0.0),
    ("absolute", 0.0, 0.1, 0.0),
    ("absolute", 0.0, 0.2, 0.0),
    ("absolute", 0.0, 0.2, 0.8),
    ("residual", 0.5, 0.2, 0.0),
    ("residual", 1.0, 0.2, 0.0),
    ("residual", 1.0, 0.5, 0.8),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--level", default="1")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--w-min", type=float, default=None, help="override terminations.ang_vel_min_radps")
    ap.add_argument("--std-sweep", action="store_true", help="only the eq. (4) map at std 0, 0.02, 0.05, 0.1")
    ap.add_argument("--task", default="reorient", help="whose target attitude (reorient: what the logged probes used)")
    ap.add_argument("--phi", type=float, default=0.0, help="AR(1) noise correlation (0: white, as rsl_rl)")
    ap.add_argument(
        "--variant", action="append", default=None, metavar="MODE:SCALE:STD:FILTER",
        help="run these variants instead, e.g. residual:0.5:0.3:0 (repeatable)",
    )
    args = ap.parse_args()
    variants = VARIANTS_STD if args.std_sweep else VARIANTS
    if args.variant:
        variants = [(m, float(a), float(b), float(c)) for m, a, b, c in (v.split(":") for v in args.variant)]
    torch.set_num_threads(1)
    level = args.level if args.level in ("final",) else int(args.level)
    print(f"task {args.task}, level {level}, {args.envs} envs x {args.steps} steps, noise phi {args.phi}")
    for mode, scale, std, filt in variants:
        cfg = paper()
        cfg.actions.mode = mode
        if mode == "residual":
            cfg.actions.residual_scale_rad = scale
        cfg.actions.target_filter = filt
        if args.w_min is not None:
            cfg.terminations.ang_vel_min_radps = args.w_min
        env = make_env(args.task, num_envs=args.envs, seed=0, cfg=cfg)
        env.curriculum.pin(level)
        env.reset()
        gen = torch.Generator().manual_seed(0)
        med = 0.0
        eps = torch.randn(args.envs, 26, generator=gen)
        for _ in range(args.steps):
            eps = ar1_step(eps, args.phi, torch.randn(args.envs, 26, generator=gen))
            env.step((eps * std).clamp(-1, 1))
            med += float(env.state.ang_speed.median())
        c = env.termination_counts
        n = max(1, sum(c.values()))
        print(
            f"{mode:8s} scale {scale:3.1f} std {std:4.2f} filter {filt:3.1f}: episodes {n:4d}  "
            f"success {c['success'] / n:6.1%}  overspeed {c['overspeed'] / n:6.1%}  "
            f"time_out {c['time_out'] / n:6.1%}  median |w| {med / args.steps:.2f} rad/s",
            flush=True,
        )
        env.close()


if __name__ == "__main__":
    main()
