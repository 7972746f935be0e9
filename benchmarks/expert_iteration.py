"""Can the student improve on itself by search? Expert iteration around the distilled student (issue 20).

The student (DAgger of the teacher table) loses starts that a per-start posture would win (C1: 91.7 % of starts
have a winning constant offset, the table 86.5 %). Each iteration draws `--starts` final-level starts, holds the
student plus `--cands` constant offsets of its action on each (offset 0 is the student itself; std `--std`),
and labels, for every start it loses that some offset wins, the states of that winning rollout with the old
student's action plus the offset (the smallest winning offset, so that near starts get near labels); starts the
student wins are labelled with its own action. The actor is regressed (MSE) on all labels so far and judged on
`--eval-starts` other starts each iteration, deterministic, beside its first version.

    python benchmarks/expert_iteration.py --student src/astrostab/assets/policies/stabilize.pt \
        --iters 4 --out /work/abl/ei/student.pt
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.checkpoint import save_checkpoint
from astrostab.train.teacher import _draw_pool, first_episodes


def batches(env: StabilizeEnv, q: torch.Tensor, v: torch.Tensor, delta: torch.Tensor):
    """For each env-sized slice of (start, offset) pairs: its length and its offsets, the env holding its starts
    (the last slice padded with copies of its first pair)."""
    k = env.num_envs
    for s in range(0, len(q), k):
        qq, vv, dd = q[s : s + k], v[s : s + k], delta[s : s + k]
        pad = k - len(qq)
        env.hold_starts(torch.cat([qq, qq[:1].expand(pad, -1)]), torch.cat([vv, vv[:1].expand(pad, -1)]))
        yield len(qq), torch.cat([dd, dd[:1].expand(pad, -1)])


@torch.no_grad()
def run(env: StabilizeEnv, actor, q: torch.Tensor, v: torch.Tensor, delta: torch.Tensor):
    """(won, fitness) of the student plus a constant offset per (start, offset) pair."""
    won, fit = [], []
    for n, d in batches(env, q, v, delta):
        w, f = first_episodes(env, lambda obs, d=d: (actor(obs) + d).clamp(-1.0, 1.0))
        won.append(w[:n])
        fit.append(f[:n])
    return torch.cat(won), torch.cat(fit)


@torch.no_grad()
def labels(env: StabilizeEnv, actor, q, v, delta, every: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(actor obs, old action + offset) every `every`-th step of each start's first episode under that offset."""
    xs, ys = [], []
    for n, d in batches(env, q, v, delta):
        obs, _ = env.reset()
        live = torch.arange(env.num_envs) < n
        for t in range(env.max_episode_length):
            act = (actor(obs) + d).clamp(-1.0, 1.0)
            if t % every == 0:
                xs.append(obs["actor"][live].clone())
                ys.append(act[live].clone())
            obs, _, dones, _ = env.step(act)
            live &= ~dones
            if not bool(live.any()):
                break
    return torch.cat(xs), torch.cat(ys)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--student", required=True)
    ap.add_argument("--out", required=True, help="the improved student (a policy file, as the input)")
    ap.add_argument("--iters", type=int, default=4)
    ap.add_argument("--starts", type=int, default=256)
    ap.add_argument("--cands", type=int, default=16)
    ap.add_argument("--std", type=float, default=0.15)
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--eval-starts", type=int, default=256)
    ap.add_argument("--seed", type=int, default=51)
    args = ap.parse_args()
    actor, cfg, payload = load_policy(args.student)
    env = StabilizeEnv(cfg.env, num_envs=args.envs, seed=args.seed, task=cfg.task)
    env.curriculum.pin("final")
    gen = torch.Generator().manual_seed(args.seed)
    eq, ev = _draw_pool(env, args.eval_starts)  # fixed judge starts, drawn first
    zero = torch.zeros(args.eval_starts, env.num_actions)
    first = float(run(env, actor, eq, ev, zero)[0].float().mean())
    print(f"iter 0: student wins {first:.3f} of {args.eval_starts} judge starts", flush=True)
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=args.lr)
    xs, ys, t0 = [], [], time.time()
    for it in range(1, args.iters + 1):
        q, v = _draw_pool(env, args.starts)
        k = args.cands
        delta = args.std * torch.randn(args.starts, k, env.num_actions, generator=gen)
        delta[:, 0] = 0.0
        won, _ = run(env, actor, q.repeat_interleave(k, 0), v.repeat_interleave(k, 0), delta.view(-1, env.num_actions))
        won = won.view(args.starts, k)
        norm = torch.where(won, delta.norm(dim=-1), torch.inf)
        pick = norm.argmin(1)  # the student itself where it wins, else the smallest winning offset
        ok = won.any(1)
        best = delta[torch.arange(args.starts), pick][ok]
        x, y = labels(env, actor, q[ok], v[ok], best, args.every)
        xs.append(x)
        ys.append(y)
        X, Y = torch.cat(xs), torch.cat(ys)
        actor.train()
        for _ in range(args.epochs):
            for idx in torch.randperm(len(X), generator=gen).split(512):
                loss = torch.nn.functional.mse_loss(actor.mlp(actor.obs_normalizer(X[idx])), Y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
        last = loss.item()
        actor.eval()
        judged = float(run(env, actor, eq, ev, zero)[0].float().mean())
        print(f"iter {it}: search starts: student {float(won[:, 0].float().mean()):.3f}, some offset "
              f"{float(ok.float().mean()):.3f}; {len(X)} labels, loss {last:.5f}; judge starts: "
              f"{judged:.3f} (first {first:.3f}); {time.time() - t0:.0f} s", flush=True)
        out = {**payload, "actor_state_dict": actor.state_dict()}
        save_checkpoint(out, Path(args.out).with_name(f"{Path(args.out).stem}_it{it}.pt"))
    save_checkpoint({**payload, "actor_state_dict": actor.state_dict()}, args.out)
    env.close()


if __name__ == "__main__":
    main()
