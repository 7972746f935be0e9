"""Is one posture per start tilt enough? CEM over a brace offset for each bin of the start attitude (issue 20).

C3 found that the start quaternion alone predicts the winning library posture as well as the whole privileged
state, and that the brace loses nearly every start rolled by more than 5 degrees or pitched forward (a start is
rotated about one axis, roll, pitch or yaw, by a uniform angle, Section 3.5). So the missing correction may be a
function of (axis, angle), which the actor observes (its Euler angles and q_diff give the start attitude at every
step). This searches, for each 5-degree bin of each axis, one constant offset of the brace posture (action space)
that wins the most starts of that bin: CEM with `--pop` candidates, each held on the same `--per` fresh starts of
the bin per round (`--iters` rounds), started from the brace and the bin's best library postures of C3.
Then it holds the resulting table (bin -> offset) on `--eval` new starts of another seed, beside the brace.

    python benchmarks/tilt_posture.py --axes 0 --out benchmarks/results/tilt_roll.npz
    python benchmarks/tilt_posture.py --evaluate benchmarks/results/tilt_roll.npz benchmarks/results/tilt_pitch.npz
    python benchmarks/tilt_posture.py --mirror-check benchmarks/results/teacher_table_c4.npz --seed 33 --per 64
    python benchmarks/tilt_posture.py --choose A.npz B.npz --seed 35 --per 64 --out chosen.npz
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from ceiling import CHECKPOINT, rollout, search_env

from astrostab.config import apply_overrides
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.robot import MIRROR_PERM, MIRROR_SIGN
from astrostab.train.teacher import TiltTable, mirror_partner

EDGES = np.arange(-25.0, 25.1, 5.0)  # 10 bins per axis
LIBRARIES = ("benchmarks/results/ceiling_library.npz", "benchmarks/results/ceiling_library_s12.npz")


def axis_angle(qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The start's rotation axis (0 roll, 1 pitch, 2 yaw) and signed angle in degrees (one axis per reset)."""
    q = qpos[:, 3:7]
    ax = np.abs(q[:, 1:]).argmax(1)
    return ax, 2 * np.degrees(np.arctan2(q[np.arange(len(q)), 1 + ax], q[:, 0]))


def tilt_bin(qpos: np.ndarray) -> np.ndarray:
    """Bin index axis * 10 + angle bin of each start."""
    ax, ang = axis_angle(qpos)
    return ax * (len(EDGES) - 1) + np.clip(np.digitize(ang, EDGES) - 1, 0, len(EDGES) - 2)


def offsets_for(quat_wxyz: torch.Tensor, table: torch.Tensor, interp: bool = False) -> torch.Tensor:
    """The table's offset for each start attitude: its bin's (the package's teacher), or interpolated between the
    bin centres of its axis."""
    nb, width = len(EDGES) - 1, float(EDGES[1] - EDGES[0])
    if not interp:
        return TiltTable(table, width, -float(EDGES[0]))(quat_wxyz)
    xyz = quat_wxyz[:, 1:]
    ax = xyz.abs().argmax(1)
    ang = 2 * torch.rad2deg(torch.atan2(xyz.gather(1, ax[:, None])[:, 0], quat_wxyz[:, 0]))
    u = (ang - float(EDGES[0])) / width  # bin coordinate: bin i spans [i, i + 1)
    c = (u - 0.5).clamp(0, nb - 1)  # between centres i and i + 1
    lo = c.floor().long().clamp(0, nb - 2)
    w = (c - lo)[:, None].to(table.dtype)
    return (1 - w) * table[ax * nb + lo] + w * table[ax * nb + lo + 1]


def mirror(offsets: torch.Tensor) -> torch.Tensor:
    """The left-right mirror image of brace offsets (action space)."""
    return offsets[..., list(MIRROR_PERM)] * torch.tensor(MIRROR_SIGN)


def draw(cfg, n: int, seed: int, level: int) -> tuple[np.ndarray, np.ndarray]:
    env = StabilizeEnv(cfg.env, num_envs=n, seed=seed, task=cfg.task)
    env.curriculum.pin(level)
    env.reset()
    out = env.sim.qpos.numpy().copy(), env.sim.qvel.numpy().copy()
    env.close()
    return out


def hold(env, qpos: np.ndarray, qvel: np.ndarray, offsets: torch.Tensor) -> dict:
    """Each world's first episode from its own start under its own constant offset."""
    q = torch.from_numpy(qpos).to(torch.float64)
    v = torch.from_numpy(qvel).to(torch.float64)
    env._start = (q, v, env._probe(q, v))
    return rollout(env, offsets[:, None, :], [0])


def library_seeds(b: int, k: int) -> torch.Tensor:
    """The k library postures of C3 that won most starts of bin b."""
    qs, ys, lib = [], [], None
    for p in LIBRARIES:
        d = np.load(p)
        m = int(d["done"])
        qs.append(d["qpos"][:m])
        ys.append(d["wins"][:m])
        lib = d["library"]
    q, y = np.concatenate(qs), np.concatenate(ys)
    rate = y[tilt_bin(q) == b].mean(0) if (tilt_bin(q) == b).any() else np.zeros(y.shape[1])
    return torch.from_numpy(lib[np.argsort(-rate)[:k]])


def search(cfg, args) -> None:
    pool_q, pool_v = draw(cfg, args.pool, args.seed, args.level)
    bins = tilt_bin(pool_q)
    pop, per = args.pop, args.per
    env = search_env(cfg, pop * per, args.level)
    gen = torch.Generator().manual_seed(args.seed + 1)
    rng = np.random.default_rng(args.seed + 2)
    nb = len(EDGES) - 1
    todo = args.bins or [a * nb + i for a in args.axes for i in range(nb)]
    table = np.zeros((3 * nb, 26), np.float32)
    init = _table(args.init)[0] if args.init else None
    history = np.zeros((3 * nb, args.iters, 2), np.float32)  # per round: the mean's wins, the best candidate's
    out = Path(args.out)
    t0 = time.time()
    for b in todo:
        idx = np.flatnonzero(bins == b)
        mean, std = torch.zeros(26), torch.full((26,), args.std)
        seeds = torch.cat([torch.zeros(1, 26), library_seeds(b, args.elite)])
        if args.init:  # refine an earlier table: start from its offset for this bin
            mean = torch.from_numpy(init[b])
            seeds = mean[None]
        for it in range(args.iters):
            cand = mean + std * torch.randn(pop, 26, generator=gen)
            cand[0] = mean
            if it == 0:
                cand[: len(seeds)] = seeds
            starts = rng.choice(idx, per, replace=len(idx) < per)
            q, v = np.repeat(pool_q[starts][None], pop, 0), np.repeat(pool_v[starts][None], pop, 0)
            r = hold(env, q.reshape(pop * per, -1), v.reshape(pop * per, -1), cand.repeat_interleave(per, 0))
            fit = r["fit"].view(pop, per).mean(1)
            wins = r["win"].view(pop, per).float().mean(1)
            elite = cand[fit.argsort(descending=True)[: args.elite]]
            mean, std = elite.mean(0), elite.std(0).clamp_min(args.min_std)
            history[b, it] = wins[0], wins.max()
            print(f"  bin {b} ({len(idx)} starts) round {it}: mean wins {wins[0]:.2f}, best {wins.max():.2f}, "
                  f"std {std.mean():.3f}; {time.time() - t0:.0f} s", flush=True)
        table[b] = mean.numpy()
        np.savez_compressed(out, table=table, done=np.array(sorted(set(todo[: todo.index(b) + 1]))),
                            history=history, edges=EDGES, level=args.level, seed=args.seed)
    env.close()


def mirror_check(cfg, args) -> None:
    """Hold each roll and yaw bin's own offset and its partner bin's mirrored offset on new starts of the bin; write
    the table that keeps, per bin, whichever won more of them."""
    saved, done = _table(args.mirror_check)
    table = torch.from_numpy(saved)
    pool_q, pool_v = draw(cfg, args.pool, args.seed, args.level)
    bins = tilt_bin(pool_q)
    per = args.per
    env = search_env(cfg, 2 * per, args.level)
    out, t0 = table.clone(), time.time()
    for b in sorted(done):
        p = mirror_partner(b, len(EDGES) - 1)
        if p is None or p not in done:
            continue
        idx = np.flatnonzero(bins == b)
        idx = idx[np.arange(per) % len(idx)]  # a bin with fewer starts repeats them (the env holds 2 x per)
        q, v = np.tile(pool_q[idx], (2, 1)), np.tile(pool_v[idx], (2, 1))
        cand = torch.stack([table[b], mirror(table[p])]).repeat_interleave(len(idx), 0)
        w = hold(env, q, v, cand)["win"].view(2, len(idx)).float().mean(1)
        if w[1] > w[0]:
            out[b] = cand[-1]
        print(f"  bin {b} ({len(idx)} starts): own {w[0]:.3f}, mirror of bin {p} {w[1]:.3f}; "
              f"{time.time() - t0:.0f} s", flush=True)
    env.close()
    np.savez_compressed(Path(args.out), table=out.numpy(), done=np.array(sorted(done)), edges=EDGES)


def _table(path: str) -> tuple[np.ndarray, set[int]]:
    d = np.load(path)
    return (d["table"] if "table" in d else d["offsets"]).astype(np.float32), {int(b) for b in d["done"]}


def choose(cfg, args) -> None:
    """Per bin, hold the offset of each table that has the bin on the same `--per` new starts of the bin (`--seed`)
    and keep the one that wins most (ties: the earlier table); write the chosen table in the package's format."""
    tables = [_table(p) for p in args.choose]
    pool_q, pool_v = draw(cfg, args.pool, args.seed, args.level)
    bins, per = tilt_bin(pool_q), args.per
    env = search_env(cfg, len(tables) * per, args.level)
    out, done, t0 = np.zeros((30, 26), np.float32), set().union(*(d for _, d in tables)), time.time()
    for b in sorted(done):
        cands = [t[b] for t, d in tables if b in d]
        out[b] = cands[0]
        if len(cands) == 1:
            continue
        idx = np.flatnonzero(bins == b)
        idx = idx[np.arange(per) % len(idx)]
        n = len(tables) * per  # the env's size: unused candidate slots repeat the first
        cand = torch.from_numpy(np.stack(cands + [cands[0]] * (len(tables) - len(cands)))).repeat_interleave(per, 0)
        w = hold(env, np.tile(pool_q[idx], (len(tables), 1)), np.tile(pool_v[idx], (len(tables), 1)), cand[:n])
        rate = w["win"].view(len(tables), per).float().mean(1)[: len(cands)]
        out[b] = cands[int(rate.argmax())]
        names = [Path(p).name for p, (_, d) in zip(args.choose, tables, strict=True) if b in d]
        shown = ", ".join(f"{n} {r:.3f}" for n, r in zip(names, rate.tolist(), strict=True))
        print(f"  bin {b} ({per} starts of seed {args.seed}): {shown}; {time.time() - t0:.0f} s", flush=True)
    env.close()
    np.savez_compressed(Path(args.out), offsets=out, searched=out, done=np.array(sorted(done)),
                        bin_deg=float(EDGES[1] - EDGES[0]), max_deg=-float(EDGES[0]), mirrored=False)


def evaluate(cfg, args) -> None:
    table, done = np.zeros((30, 26), np.float32), set()
    for p in args.evaluate:
        saved, bins_done = _table(p)
        for b in bins_done:
            table[b] = saved[b]
            done.add(b)
    q, v = draw(cfg, args.eval, args.eval_seed, args.level)
    b = tilt_bin(q)
    n = len(q)
    chunk = 128
    env = search_env(cfg, chunk, args.level)
    tab = torch.from_numpy(table)
    qt = torch.from_numpy(q[:, 3:7]).float()
    variants = {"table": offsets_for(qt, tab), "interp": offsets_for(qt, tab, interp=True)}
    res = {"brace": np.zeros(n, bool)} | {k: np.zeros(n, bool) for k in variants}
    t0 = time.time()
    for s in range(0, n, chunk):
        sl = slice(s, min(n, s + chunk))
        m = sl.stop - sl.start
        qq, vv = (np.concatenate([x[sl], np.repeat(x[sl][-1:], chunk - m, 0)]) for x in (q, v))
        res["brace"][sl] = hold(env, qq, vv, torch.zeros(chunk, 26))["win"].numpy()[:m]
        for k, off in variants.items():
            o = torch.cat([off[sl], off[sl][-1:].expand(chunk - m, -1)])
            res[k][sl] = hold(env, qq, vv, o)["win"].numpy()[:m]
        print(f"  [{sl.stop}/{n}] " + ", ".join(f"{k} {r[: sl.stop].mean():.3f}" for k, r in res.items())
              + f"; {time.time() - t0:.0f} s", flush=True)
    env.close()
    ax, _ = axis_angle(q)
    print(f"\n{n} starts of seed {args.eval_seed} at level {args.level}; bins searched: {sorted(done)}")
    print("  all: " + ", ".join(f"{k} {r.mean():.3f}" for k, r in res.items()))
    for a, name in enumerate(("roll", "pitch", "yaw")):
        m = ax == a
        print(f"  {name} ({m.sum()} starts): " + ", ".join(f"{k} {r[m].mean():.3f}" for k, r in res.items()))
    np.savez_compressed(Path(args.out), q=q, v=v, bins=b, **{f"win_{k}": r for k, r in res.items()}, table=table)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default=CHECKPOINT)
    ap.add_argument("--level", type=int, default=21)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--axes", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--bins", type=int, nargs="+", help="instead of --axes: these bins (axis * 10 + angle bin)")
    ap.add_argument("--init", metavar="NPZ", help="start each bin's search from this table's offset")
    ap.add_argument("--pool", type=int, default=6000, help="starts drawn for the search")
    ap.add_argument("--pop", type=int, default=16)
    ap.add_argument("--per", type=int, default=16, help="starts per candidate per round")
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--std", type=float, default=0.2)
    ap.add_argument("--min-std", type=float, default=0.02)
    ap.add_argument("--out", default="benchmarks/results/tilt_posture.npz")
    ap.add_argument("--evaluate", nargs="+", metavar="NPZ")
    ap.add_argument("--choose", nargs="+", metavar="NPZ", help="per bin, the best of these tables' offsets")
    ap.add_argument("--mirror-check", metavar="NPZ", help="own offset against the mirrored partner bin's, per bin")
    ap.add_argument("--eval", type=int, default=512)
    ap.add_argument("--eval-seed", type=int, default=31)
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, _ = load_policy(args.checkpoint)
    cfg = apply_overrides(cfg, ["env.sim.num_threads=1", "env.compile_mdp=false", "task=stabilize"])
    mode = evaluate if args.evaluate else mirror_check if args.mirror_check else choose if args.choose else search
    mode(cfg, args)


if __name__ == "__main__":
    main()
