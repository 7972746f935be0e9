"""Where the env step spends its time: pyinstrument over `AstroEnv.step` under random actions.

    python benchmarks/profile_env.py                      # 256 envs, one rollout thread per core
    python benchmarks/profile_env.py --envs 256 --steps 200 --threads 2 --html profile.html
    python benchmarks/profile_env.py --physics paper --compile-mdp   # as `astrostab bench` steps it, compiled

Prints the top of the call tree (frames under --min-percent of the total hidden) and, with
--flat, the functions with the most self time. The MuJoCo rollout runs in C++ threads; its wall
time shows up on the main thread as `RolloutSim.step` -> `Rollout.rollout`. Everything else under
`AstroEnv.step` is the MDP (torch on (N, <100) tensors), resets and observations.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import torch
from pyinstrument import Profiler

from astrostab.bench import apply_physics
from astrostab.tasks import cpu, make_env


def profile(num_envs: int = 256, steps: int = 200, threads: int = 0, seed: int = 0, interval: float = 0.0005,
            physics: str = "cpu", compile_mdp: bool = False) -> tuple[Profiler, float]:
    """Profile `steps` env steps after a warm-up; returns the profiler and the steps/s while profiled."""
    cfg = cpu().env
    cfg.sim.num_threads = threads
    cfg.compile_mdp = compile_mdp
    apply_physics(cfg, physics)
    env = make_env(cfg=cfg, num_envs=num_envs, seed=seed)
    gen = torch.Generator().manual_seed(seed)
    actions = torch.randn(8, num_envs, env.num_actions, generator=gen).mul_(0.3).clamp_(-1.0, 1.0)
    profiler = Profiler(interval=interval)
    try:
        with torch.inference_mode():
            for i in range(10):
                env.step(actions[i % 8])
            profiler.start()
            t0 = time.perf_counter()
            for i in range(steps):
                env.step(actions[i % 8])
            elapsed = time.perf_counter() - t0
            profiler.stop()
    finally:
        env.close()
    return profiler, num_envs * steps / elapsed


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: print the call tree (and optionally flat self times, an HTML report)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--threads", type=int, default=0, help="rollout threads (0: one per core)")
    p.add_argument("--min-percent", type=float, default=1.0, help="hide frames below this share of the total")
    p.add_argument("--flat", action="store_true", help="also print functions by self time")
    p.add_argument("--html", metavar="OUT", default=None, help="write pyinstrument's HTML report")
    p.add_argument("--physics", choices=["paper", "cpu"], default="cpu",
                   help="cpu: the cpu preset's 2 ms x 5 (default); paper: 1 ms x 10, as astrostab bench measures")
    p.add_argument("--compile-mdp", action="store_true", help="env.compile_mdp=true (compiled before profiling)")
    args = p.parse_args(argv)
    profiler, sps = profile(args.envs, args.steps, args.threads, physics=args.physics, compile_mdp=args.compile_mdp)
    opts = {"filter_threshold": args.min_percent / 100.0}
    print(f"{args.envs} envs, {args.steps} steps: {sps:,.0f} env steps/s while profiled")
    print(profiler.output_text(unicode=True, color=False, processor_options=opts))
    if args.flat:
        print(profiler.output_text(unicode=True, color=False, flat=True, processor_options=opts))
    if args.html:
        with open(args.html, "w") as f:
            f.write(profiler.output_html())
        print(f"wrote {args.html}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
