"""How close the PPO update runs to this CPU's matrix-multiply limit (prints figures; not a test).

    python benchmarks/learner_flops.py --preset cpu --threads 2

The update is one forward, backward and Adam step of the actor and the critic per minibatch. This times that
on random inputs of the preset's minibatch size and network sizes, counts its multiply-adds (3 x forward:
forward, input gradient, weight gradient), and sets the achieved rate beside a large float32 matmul on the
same threads, the practical peak of the machine. If the update already runs near that peak, it can only
get cheaper by doing less arithmetic (smaller networks, fewer epochs or samples: the paper fixes them) or
lower precision (bfloat16, shown for information: it moves the policy's log-probabilities PPO divides).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time

import torch


def mlp(sizes: list[int]) -> torch.nn.Sequential:
    layers: list[torch.nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [torch.nn.Linear(a, b), torch.nn.ELU()]
    return torch.nn.Sequential(*layers[:-1])


def macs(sizes: list[int]) -> int:
    return sum(a * b for a, b in itertools.pairwise(sizes))


def seconds(fn, repeats: int) -> float:
    for _ in range(3):
        fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv: list[str] | None = None) -> int:
    from astrostab.envs.observations import ACTOR_FRAME_DIM, CRITIC_FRAME_DIM
    from astrostab.robot import NUM_JOINTS
    from astrostab.tasks import DEFAULT_TASK, TASKS, cpu, paper

    presets = {"cpu": cpu, "paper": paper}
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(presets), default="cpu")
    p.add_argument("--task", choices=sorted(TASKS), default=DEFAULT_TASK, help="whose recipe (network sizes, batch)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--json", default=None, metavar="OUT")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = presets[args.preset](args.task)
    r, pc, ppo = cfg.runner, cfg.policy, cfg.ppo
    oc = cfg.env.observations
    actor_sizes = [oc.actor_frames * ACTOR_FRAME_DIM, *pc.actor_hidden_dims, NUM_JOINTS]  # one action per joint
    critic_sizes = [oc.critic_frames * CRITIC_FRAME_DIM, *pc.critic_hidden_dims, 1]
    batch = r.num_envs * r.num_steps_per_env // ppo.num_mini_batches
    actor, critic = mlp(actor_sizes), mlp(critic_sizes)
    opt = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=1e-4)
    xa, xc = torch.randn(batch, actor_sizes[0]), torch.randn(batch, critic_sizes[0])

    def minibatch(bf16: bool) -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = actor(xa).float().square().mean() + critic(xc).float().square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    flops = 2 * 3 * batch * (macs(actor_sizes) + macs(critic_sizes))
    t32 = seconds(lambda: minibatch(False), args.repeats)
    t16 = seconds(lambda: minibatch(True), args.repeats)
    a, b = torch.randn(4096, 4096), torch.randn(4096, 4096)
    t_mm = seconds(lambda: a @ b, max(3, args.repeats // 2))
    peak = 2 * 4096**3 / t_mm
    per_iteration = ppo.num_learning_epochs * ppo.num_mini_batches
    out = {
        "preset": args.preset,
        "task": args.task,
        "threads": args.threads,
        "minibatch": batch,
        "actor_sizes": actor_sizes,
        "critic_sizes": critic_sizes,
        "minibatch_s_fp32": t32,
        "minibatch_s_bf16": t16,
        "gflops_fp32": flops / t32 / 1e9,
        "matmul_peak_gflops_fp32": peak / 1e9,
        "fraction_of_peak": flops / t32 / peak,
        "update_floor_s_per_iteration_fp32": per_iteration * t32,
        "update_floor_s_per_iteration_bf16": per_iteration * t16,
        "samples_per_iteration": r.num_envs * r.num_steps_per_env,
    }
    print(f"minibatch {batch} x (actor {actor_sizes}, critic {critic_sizes}), {args.threads} threads")
    print(f"fwd+bwd+Adam fp32: {t32 * 1e3:.1f} ms = {out['gflops_fp32']:.0f} GFLOP/s; "
          f"4096^2 matmul: {out['matmul_peak_gflops_fp32']:.0f} GFLOP/s ({100 * out['fraction_of_peak']:.0f} % of it)")
    floor32, floor16 = out["update_floor_s_per_iteration_fp32"], out["update_floor_s_per_iteration_bf16"]
    print(f"update floor per iteration ({per_iteration} minibatches): fp32 {floor32:.2f} s, "
          f"bf16 autocast {floor16:.2f} s (information only)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
