"""Whether any brace offset holds the starts a policy file's teacher loses on a slipperier capsule (research,
session 38, OR1): the teacher's lost first episodes of seed 1 at the final level, each searched on its own start
(CEM over the 26 action offsets, the teacher's feedback in the loop), so that a limit of the body and the friction
can be told from a limit of one posture per bin. The offsets that win are then run at friction x1 on the same
starts, and offsets near each winner on its own start, to tell a smooth optimum from a lucky draw.

    PYTHONPATH=src python research/robust/oracle_probe.py POLICY.pt [--friction 0.5] [--episodes 200]
        [--rounds 4] [--population 32] [--std 0.3] [--near 0.01 0.03 0.1]
"""

from __future__ import annotations

import argparse
import time

import torch
from delay_probe import file_teacher

from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.teacher.rollouts import draw_pool, run_held
from astrostab.teacher.table import attitude_bin


def held_env(cfg, friction: float, n: int, seed: int = 1):
    env_cfg = eval_env_cfg(cfg.env)
    env_cfg.domain.friction_scale = (friction, friction)
    env = make_env(cfg.task, cfg=env_cfg, num_envs=n, seed=seed)
    env.curriculum.pin("final")
    return env


def teacher_losses(cfg, teacher, friction: float, episodes: int):
    """The held-start env at `friction`, seed 1's first `episodes` starts, their bins' offsets, and which the teacher
    (its offsets plus its feedback) wins and loses."""
    env = held_env(cfg, friction, episodes)
    q, v = draw_pool(env, episodes)
    bins = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb)
    base = teacher.offsets[bins]
    won, _ = run_held(env, q, v, base, (teacher.feedback, teacher.damping))
    return env, q, v, bins, base, won, (~won).nonzero().squeeze(-1)


def per_start_cem(env, q, v, start, loop, rounds: int, pop: int, elite: int, std0: float, gen: torch.Generator,
                  first: torch.Tensor | None = None, log=None):
    """CEM over one offset per start (k starts, from `start`), each candidate held on its own start; where `first`
    is given, the candidates are the second half of 52-wide actions whose first half is `first` (switch_probe).
    The best offset and fitness per start (>= 10: a win); `log(round, best_fit)` after each round."""
    k, dim = start.shape
    mean, std = start.clone(), torch.full_like(start, std0)
    best, best_fit = start.clone(), torch.full((k,), -1e9)
    for r in range(rounds):
        cand = (mean[:, None] + std[:, None] * torch.randn(k, pop, dim, generator=gen)).clamp(-1, 1)
        cand[:, 0] = mean
        acts = cand if first is None else torch.cat([first[:, None].expand(-1, pop, -1), cand], -1)
        _, fit = run_held(env, q.repeat_interleave(pop, 0), v.repeat_interleave(pop, 0), acts.reshape(k * pop, -1),
                          loop)
        fit = fit.view(k, pop)
        top = fit.argmax(1)
        better = fit.max(1).values > best_fit
        best[better] = cand[better, top[better]]
        best_fit = torch.maximum(best_fit, fit.max(1).values)
        order = fit.argsort(1, descending=True)[:, :elite, None].expand(-1, -1, dim)
        kept = cand.gather(1, order)
        mean, std = kept.mean(1), kept.std(1).clamp_min(0.05)
        if log is not None:
            log(r, best_fit)
    return best, best_fit


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--friction", type=float, default=0.5)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--population", type=int, default=32)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--std", type=float, default=0.3)
    ap.add_argument("--near", type=float, nargs="+", default=[0.01, 0.03, 0.1])
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, teacher, _, _ = file_teacher(args.policy)
    loop = (teacher.feedback, teacher.damping)
    env, q, v, bins, base, won, lost = teacher_losses(cfg, teacher, args.friction, args.episodes)
    print(f"teacher at friction x{args.friction:g}: {int(won.sum())} / {len(q)}; {len(lost)} lost, bins "
          f"{sorted(bins[lost].tolist())}", flush=True)
    gen = torch.Generator().manual_seed(38)
    k = len(lost)
    t0 = time.time()
    best, best_fit = per_start_cem(
        env, q[lost], v[lost], base[lost], loop, args.rounds, args.population, args.elite, args.std, gen,
        log=lambda r, bf: print(f"round {r + 1}: {int((bf >= 10).sum())} of {k} lost starts won by some offset so "
                                f"far; {time.time() - t0:.0f} s", flush=True))
    hit = best_fit >= 10
    print(f"oracle at friction x{args.friction:g}: {int(won.sum()) + int(hit.sum())} / {len(q)} "
          f"(the teacher {int(won.sum())}, plus {int(hit.sum())} of {k} lost starts)", flush=True)
    if bool(hit.any()):
        idx, m = lost[hit], 16
        for eps in args.near:
            near = (best[hit][:, None] + eps * torch.randn(len(idx), m, base.shape[1], generator=gen)).clamp(-1, 1)
            wn, _ = run_held(env, q[idx].repeat_interleave(m, 0), v[idx].repeat_interleave(m, 0),
                             near.reshape(len(idx) * m, -1), loop)
            print(f"offsets within {eps:g} (std per action) of the {len(idx)} winners: {wn.float().mean():.0%} win "
                  f"({m} each)", flush=True)
        cand = (base[idx][:, None] + args.std * torch.randn(len(idx), m, base.shape[1], generator=gen)).clamp(-1, 1)
        wr, _ = run_held(env, q[idx].repeat_interleave(m, 0), v[idx].repeat_interleave(m, 0),
                         cand.reshape(len(idx) * m, -1), loop)
        print(f"random offsets at {args.std:g} from the bin's on the same starts: {wr.float().mean():.0%} win",
              flush=True)
        hb = bins[idx]
        pairs = [(i, j) for i in range(len(idx)) for j in range(len(idx)) if i != j and hb[i] == hb[j]]
        wins_b = (bins[:, None] == hb[None]) & won[:, None]  # starts of each winner's bin that the teacher wins
        kept = [(i, j) for i in range(len(idx)) for j in wins_b[:, i].nonzero().squeeze(-1).tolist()]
        if pairs:
            a, b = zip(*pairs, strict=True)
            wt, _ = run_held(env, q[idx[list(b)]], v[idx[list(b)]], best[hit][list(a)], loop)
            print(f"a winner's offset on another lost start of its bin: {wt.float().mean():.0%} of {len(pairs)} "
                  f"pairs win", flush=True)
        if kept:
            a, j = zip(*kept, strict=True)
            wk, _ = run_held(env, q[list(j)], v[list(j)], best[hit][list(a)], loop)
            print(f"a winner's offset on the starts of its bin that the teacher wins: {wk.float().mean():.0%} of "
                  f"{len(kept)} pairs win", flush=True)
    env.close()
    if bool(hit.any()):
        env1 = held_env(cfg, 1.0, args.episodes)
        idx = lost[hit]
        w1, _ = run_held(env1, q[idx], v[idx], best[hit], loop)
        w1b, _ = run_held(env1, q[idx], v[idx], base[idx], loop)
        d = (best[hit] - base[idx]).norm(dim=1)
        print(f"the {len(idx)} winning offsets at friction x1 on their starts: {int(w1.sum())} won (the teacher's own "
              f"offset {int(w1b.sum())}); distance from the bin's offset {d.mean():.2f} (action units, L2)", flush=True)
        env1.close()


if __name__ == "__main__":
    main()
