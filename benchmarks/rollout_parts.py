"""Where a training rollout's time goes: rsl_rl's loop with `act`, `env.step` and the storage timed apart.

    python benchmarks/rollout_parts.py                        # 256 envs, paper physics, 6 x 60 steps
    GOMP_SPINCOUNT=300000 python benchmarks/rollout_parts.py  # libgomp's own default, for an A/B
    python benchmarks/rollout_parts.py --sleep-ms 4           # odd blocks sleep between act and env.step

Prints ms per policy step of each part. The loop is `OnPolicyRunner.learn`'s rollout (act, env.step,
process_env_step, the logger's step; rsl_rl's `check_nan` is off in training) after one warm-up `learn(1)`, in
inference mode, on the cpu recipe with the bench's paper physics. With
`--sleep-ms`, every second block of 60 steps sleeps that long between `act` and `env.step`, and the env step of
those blocks is printed apart: if it is faster, something the policy's forward pass left running (torch's
OpenMP workers) was slowing the physics. GOMP_SPINCOUNT is read when torch loads libgomp: set it on the command
line, not in the script.
"""

from __future__ import annotations

import astrostab  # noqa: F401 - first, so that it sets GOMP_SPINCOUNT before torch loads libgomp

# isort: split
import argparse
import contextlib
import io
import os
import time
from collections.abc import Sequence

import torch

from astrostab.bench import train_cfg
from astrostab.tasks import make_env
from astrostab.train.runner import Runner


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--threads", type=int, default=2, help="rollout threads and torch threads")
    p.add_argument("--blocks", type=int, default=6, help="blocks of num_steps_per_env (60) steps")
    p.add_argument("--sleep-ms", type=float, default=0.0, help="sleep in odd blocks between act and env.step")
    p.add_argument("--compile-mdp", action="store_true", help="env.compile_mdp=true")
    args = p.parse_args(argv)
    cfg = train_cfg(args.envs, args.threads)
    cfg.env.compile_mdp = args.compile_mdp
    torch.set_num_threads(args.threads)
    env = make_env(cfg.task, cfg=cfg.env, num_envs=args.envs, seed=0)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints both networks
            runner = Runner(env, cfg, log_dir=None)
        runner.learn(1)
        alg, k = runner.alg, cfg.runner.num_steps_per_env
        parts = {"act": 0.0, "env.step": 0.0, "process_env_step": 0.0, "logger": 0.0}
        step_by_parity, steps_by_parity = [0.0, 0.0], [0, 0]
        obs = env.get_observations()
        with torch.inference_mode():
            for block in range(args.blocks):
                for _ in range(k):
                    t0 = time.perf_counter()
                    actions = alg.act(obs)
                    t1 = time.perf_counter()
                    if args.sleep_ms and block % 2:
                        time.sleep(args.sleep_ms / 1e3)
                        t1 = time.perf_counter()
                    obs, rewards, dones, extras = env.step(actions)
                    t2 = time.perf_counter()
                    alg.process_env_step(obs, rewards, dones, extras)
                    t3 = time.perf_counter()
                    runner.logger.process_env_step(rewards, dones, extras, None)
                    t4 = time.perf_counter()
                    parts["act"] += t1 - t0
                    parts["env.step"] += t2 - t1
                    parts["process_env_step"] += t3 - t2
                    parts["logger"] += t4 - t3
                    step_by_parity[block % 2] += t2 - t1
                    steps_by_parity[block % 2] += 1
                alg.storage.clear()
    finally:
        env.close()
    n = args.blocks * k
    spin = os.environ.get("GOMP_SPINCOUNT")
    print(f"{args.envs} envs, {args.threads} threads, GOMP_SPINCOUNT={spin}, {n} steps")
    print(f"  total            {1e3 * sum(parts.values()) / n:7.2f} ms/step")
    for name, seconds in parts.items():
        print(f"  {name:16s} {1e3 * seconds / n:7.2f} ms/step")
    if args.sleep_ms and args.blocks > 1:
        even, odd = (1e3 * s / c for s, c in zip(step_by_parity, steps_by_parity, strict=True))
        print(f"  env.step without / with a {args.sleep_ms:g} ms sleep before it: {even:.2f} / {odd:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
