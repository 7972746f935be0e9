"""Split of one env step into physics and everything else, for A/B runs of two code versions.

    python benchmarks/step_split.py                                     # this checkout, eager
    python benchmarks/step_split.py --compile-mdp                       # env.compile_mdp=true
    PYTHONPATH=/path/to/other/checkout/src python benchmarks/step_split.py   # another version

Same setup as `astrostab bench`'s env row (the cpu recipe at the paper's 1 ms x 10 physics, random actions
N(0, 0.3), seed 0), so two versions whose eager step is bitwise identical do identical physics work.
Per block of steps it prints the wall time of `RolloutSim.step` (the rollout and its copies), the wall time
of the rest, and the main thread's CPU time of the rest (`time.thread_time`, which a host that steals
the vCPU does not inflate). Run versions alternately: on a shared host the speed drifts within minutes.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import torch

import astrostab
from astrostab.bench import apply_physics, random_actions
from astrostab.tasks import cpu, make_env


def split(num_envs: int, blocks: int, steps: int, compile_mdp: bool) -> list[tuple[float, float, float]]:
    """(physics wall, rest wall, rest main-thread CPU) in ms per step, one tuple per block."""
    cfg = cpu().env
    apply_physics(cfg, "paper")
    cfg.compile_mdp = compile_mdp
    env = make_env(cfg=cfg, num_envs=num_envs, seed=0)
    actions = random_actions(num_envs, env.num_actions, 0)
    sim_wall = sim_cpu = 0.0
    step = env.sim.step

    def timed_step(targets: torch.Tensor) -> torch.Tensor:
        nonlocal sim_wall, sim_cpu
        w, c = time.perf_counter(), time.thread_time()
        out = step(targets)
        sim_wall += time.perf_counter() - w
        sim_cpu += time.thread_time() - c
        return out

    env.sim.step = timed_step
    rows = []
    try:
        with torch.inference_mode():
            for i in range(20):
                env.step(actions[i % len(actions)])
            for _ in range(blocks):
                sim_wall = sim_cpu = 0.0
                w, c = time.perf_counter(), time.thread_time()
                for i in range(steps):
                    env.step(actions[i % len(actions)])
                wall, cpu_s = time.perf_counter() - w, time.thread_time() - c
                rows.append((1e3 * sim_wall / steps, 1e3 * (wall - sim_wall) / steps, 1e3 * (cpu_s - sim_cpu) / steps))
    finally:
        env.close()
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--steps", type=int, default=100, help="steps per block")
    p.add_argument("--compile-mdp", action="store_true")
    args = p.parse_args(argv)
    rows = split(args.envs, args.blocks, args.steps, args.compile_mdp)
    physics, rest, rest_cpu = (sum(col) for col in zip(*rows, strict=True))
    where = astrostab.__file__.rsplit("/src/", 1)[0]
    print(f"{where} compile_mdp={args.compile_mdp}: physics / total {physics / (physics + rest):.3f}, "
          f"rest CPU {rest_cpu / len(rows):.2f} ms per step; ms per step by block:")
    print("  physics wall  " + " ".join(f"{r[0]:6.2f}" for r in rows))
    print("  rest wall     " + " ".join(f"{r[1]:6.2f}" for r in rows))
    print("  rest CPU      " + " ".join(f"{r[2]:6.2f}" for r in rows) + f"   (min {min(r[2] for r in rows):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
