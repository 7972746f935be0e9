"""Is MuJoCo's Rollout slower when other work runs between its calls? (prints figures; not a test)

    python benchmarks/rollout_gap.py --envs 256 --threads 2 --steps 120 --rounds 3

Inside the env the physics runs ~5-10 % slower than the same (state, control) pairs replayed back to back
(benchmarks/README.md, env against replay). This replays one recorded env pass three ways and times only
the `rollout()` calls: back to back; with the env's MDP maths (derive, terminations, rewards, frames) run
between the calls; and with a plain sleep of the same length between them. If the sleep costs as much as
the MDP, the loss comes from the idle gap itself (thread-pool wake-up, the core handed to someone else),
not from the MDP's memory traffic evicting MuJoCo's data from the caches.
"""

from __future__ import annotations

import argparse
import time

import torch

from astrostab.bench import ReplayPhysics, apply_physics, random_actions
from astrostab.env import StabilizeEnv
from astrostab.env.state import derive
from astrostab.tasks.config import paper_env


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=120)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--physics", choices=["paper", "cpu"], default="paper")
    args = p.parse_args(argv)
    cfg = apply_physics(paper_env(), args.physics)
    cfg.sim.num_threads = args.threads
    n = args.envs
    env = StabilizeEnv(cfg, num_envs=n, seed=0)
    actions = random_actions(n, env.num_actions, 0)
    with torch.inference_mode():
        for i in range(20):
            env.step(actions[i % len(actions)])
    replay = ReplayPhysics(env.sim.model, n, args.threads, cfg.sim.substeps)
    replay.record(env, actions, args.steps)
    calm = torch.zeros(n, dtype=torch.bool)

    def mdp() -> None:
        derive(env.state, env.sim.qpos, env.sim.qvel, env.sim.sensordata, env.sensor_index)
        env._terminations(calm)
        env._rewards(calm)
        env._frames()
        env.actor_stack.push(env._actor_frame)
        env.critic_stack.push(env._critic_frame)

    t0 = time.perf_counter()
    for _ in range(20):
        mdp()
    gap_s = (time.perf_counter() - t0) / 20

    def sleep() -> None:
        time.sleep(gap_s)

    def rate(between) -> float:
        spent = 0.0
        for start, ctrl in zip(replay.starts, replay.controls, strict=True):
            t = time.perf_counter()
            replay._rollout.rollout(replay.models, replay.datas, start, ctrl, nstep=replay.substeps,
                                    skip_checks=True, state=replay.traj, sensordata=replay.sens)
            spent += time.perf_counter() - t
            if between is not None:
                between()
        return n * len(replay.starts) / spent

    print(f"{n} envs, {args.threads} threads, {args.physics} physics; MDP maths between calls: {gap_s * 1e3:.2f} ms")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as env.step runs its maths
    try:
        with torch.inference_mode():
            for r in range(args.rounds):
                a, b, c = rate(None), rate(mdp), rate(sleep)
                print(f"round {r}: rollout steps/s back to back {a:,.0f} | MDP between {b:,.0f} ({b / a:.3f}) | "
                      f"sleep between {c:,.0f} ({c / a:.3f})", flush=True)
    finally:
        torch.set_num_threads(threads)
        replay.close()
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
