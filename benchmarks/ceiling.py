"""How high can the success rate go at the final level? A search with privileged state (prints figures; not a test).

Draws `--starts` starts as the env draws them at `--level` (seed `--seed`), runs the open-loop brace
(action 0 under the checkpoint's action map) on all of them, and for each start the brace fails replicates
that exact start into K worlds of one AstroEnv (its own reset, target attitude, dwell and end-reason
logic; `AstroEnv.hold_starts` gives every reset that start instead of a random draw) and evaluates K
open-loop candidates in one batched rollout:

  (a) constant offsets of the brace posture in action space, N(0, `--std`), held from step 0;
  (b) where (a) finds none: a piecewise-constant schedule (offset k held from step `--knots`[k] on),
      refined by CEM (`--cem-iters` rounds of K, the top `--elite` kept), started from the best of (a).

A candidate's first episode is what counts (MuJoCo is deterministic: candidate 0 of (a) is the brace itself
and must fail as the brace did). Fitness of a failed candidate: -log of the smallest max(v / v_min,
dtheta / theta_min, |w| / w_min) it reached, plus its longest calm run as a fraction of the dwell window.
Writes `--out` (.npz, partial every 5 searched starts: start qpos/qvel, brace outcome, every (a) offset and
whether it won, the best schedule of (b), `solution` (segments, 26) with `solution_kind` 0 brace, 1 (a),
2 (b), -1 none) and prints the outcome by start state. `--transfer NPZ` instead holds the winning (a)
offsets of a finished study on its first `--transfer-starts` starts (results: docs/results/ceiling.md).

    python benchmarks/ceiling.py --starts 400 --seed 7 --out benchmarks/results/ceiling_stabilize.npz
    python benchmarks/ceiling.py --starts 400 --seed 7 --task reorient --max-failures 30 \
        --out benchmarks/results/ceiling_reorient.npz
    python benchmarks/ceiling.py --transfer benchmarks/results/ceiling_stabilize.npz --transfer-starts 80 \
        --out benchmarks/results/ceiling_transfer.npz
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from pathlib import Path

import numpy as np
import torch

from astrostab.config import apply_overrides
from astrostab.envs import AstroEnv
from astrostab.envs.math import quat_angle_diff
from astrostab.envs.terminations import REASONS
from astrostab.tasks import get_task, make_env
from astrostab.train.policy import load_policy

CHECKPOINT = "src/astrostab/assets/policies/stabilize.pt"
SUCCESS = REASONS.index("success")


def rollout(env: AstroEnv, schedule: torch.Tensor, knots: list[int]) -> dict:
    """Run each world's first episode under its open-loop schedule (K, segments, 26) from the env's reset."""
    k = env.num_envs
    env.reset()
    p, s = env.curriculum.params, env.state
    v_min, th_min, w_min = p.lin_vel_min_mps, math.radians(p.attitude_min_deg), p.ang_vel_min_radps
    ended = torch.zeros(k, dtype=torch.bool)
    reason = torch.full((k,), -1)
    end_step = torch.zeros(k, dtype=torch.long)
    closest = torch.full((k,), math.inf)
    ratios = torch.zeros(k, 3)  # v / v_min, dtheta / theta_min, |w| / w_min where the candidate came closest
    calm_run = torch.zeros(k, dtype=torch.long)
    seg = 0
    for t in range(env.max_episode_length):
        while seg + 1 < len(knots) and t >= knots[seg + 1]:
            seg += 1
        _, _, dones, _ = env.step(schedule[:, min(seg, schedule.shape[1] - 1)])
        live = ~ended
        now = torch.stack([s.lin_speed / v_min, s.attitude_error / th_min, s.ang_speed / w_min], dim=-1)
        m = now.max(dim=-1).values
        better = live & (m < closest)
        closest = torch.where(better, m, closest)
        ratios[better] = now[better]
        calm_run = torch.where(live, torch.maximum(calm_run, env.stable_steps), calm_run)
        new = dones & live
        reason[new], end_step[new] = env.reason[new], t + 1
        ended |= dones
        if bool(ended.all()):
            break
    win = reason == SUCCESS
    fit = -torch.log(closest) + calm_run.clamp_max(env.dwell_steps) / env.dwell_steps
    fit = torch.where(win, 10.0 + 1.0 - end_step / env.max_episode_length, fit)
    return {"reason": reason, "end_step": end_step, "fit": fit, "win": win, "ratios": ratios}


def search_env(cfg, k: int, level: int) -> AstroEnv:
    """K worlds pinned at `level`; `set_start` (or `hold_starts`) gives the starts every reset uses."""
    env = make_env(cfg.task, cfg=cfg.env, num_envs=k, seed=0)
    env.curriculum.pin(level)
    return env


def set_start(env: AstroEnv, qpos: np.ndarray, qvel: np.ndarray) -> None:
    """Every reset (and auto-reset) of every world starts from this one start under study."""
    q = torch.from_numpy(qpos).to(torch.float64)[None].expand(env.num_envs, -1)
    v = torch.from_numpy(qvel).to(torch.float64)[None].expand(env.num_envs, -1)
    env.hold_starts(q, v)


def draw_and_brace(cfg, n: int, seed: int, level: int) -> dict:
    """The env's own draw of n starts at `level` and the brace's first episode on each."""
    env = make_env(cfg.task, cfg=cfg.env, num_envs=n, seed=seed)
    env.curriculum.pin(level)
    obs, _ = env.reset()
    s = env.state
    upright = torch.tensor(get_task("reorient").target.quat_wxyz).expand(n, 4)
    out = {
        "qpos": env.sim.qpos.numpy().copy(),
        "qvel": env.sim.qvel.numpy().copy(),
        "tilt_deg": torch.rad2deg(quat_angle_diff(s.base_quat, upright)).numpy().copy(),
        "speed": s.lin_speed.numpy().copy(),
        "turn": s.ang_speed.numpy().copy(),
        "pos_x": s.base_pos[:, 0].numpy().copy(),
        "attitude_err0_deg": torch.rad2deg(s.attitude_error).numpy().copy(),
        "actor_frame0": obs["actor"][:, -88:].numpy().copy(),  # what a student sees at the first step
        "critic_frame0": obs["critic"][:, -99:].numpy().copy(),
    }
    ended = torch.zeros(n, dtype=torch.bool)
    reason = torch.full((n,), -1)
    end_step = torch.zeros(n, dtype=torch.long)
    zero = torch.zeros(n, env.num_actions)
    for t in range(env.max_episode_length):
        _, _, dones, _ = env.step(zero)
        new = dones & ~ended
        reason[new], end_step[new] = env.reason[new], t + 1
        ended |= dones
        if bool(ended.all()):
            break
    out["brace_reason"], out["brace_end_step"] = reason.numpy(), end_step.numpy()
    env.close()
    return out


def bins(label: str, x: np.ndarray, groups: dict[str, np.ndarray]) -> str:
    edges = np.quantile(x, [0.0, 1 / 3, 2 / 3, 1.0])
    cells = []
    for lo, hi in itertools.pairwise(edges):
        m = (x >= lo) & (x <= hi)
        counts = " ".join(f"{g} {int((v & m).sum())}" for g, v in groups.items())
        cells.append(f"[{lo:.3g}, {hi:.3g}] n={int(m.sum())}: {counts}")
    return f"  by start {label}: " + "; ".join(cells)


def robustness(cfg, args) -> None:
    """Hold each of the first M winning (a) offsets, and the brace, on K/2 small perturbations of its start."""
    src = np.load(args.robustness)
    solved = np.flatnonzero(src["a_win"])[: args.transfer_starts]
    if args.k % 2:
        raise SystemExit("--robustness needs an even --k: half the worlds hold the offset, half the brace")
    k, half = args.k, args.k // 2
    env = search_env(cfg, k, int(src["level"]))
    gen = torch.Generator().manual_seed(args.seed + 2)
    scales = [float(x) for x in args.perturb.split(",")]
    t0 = time.time()
    out = {f"offset_{x:g}": np.zeros((len(solved), half), bool) for x in scales}
    out |= {f"brace_{x:g}": np.zeros((len(solved), half), bool) for x in scales}
    for j, i in enumerate(solved):
        for x in scales:  # x: base position noise in m; linear and angular velocity noise x m/s and x rad/s
            q = torch.from_numpy(src["qpos"][i]).to(torch.float64).expand(half, -1).clone()
            v = torch.from_numpy(src["qvel"][i]).to(torch.float64).expand(half, -1).clone()
            q[1:, 0:3] += x * torch.randn(half - 1, 3, generator=gen, dtype=torch.float64)
            v[1:, 0:6] += x * torch.randn(half - 1, 6, generator=gen, dtype=torch.float64)
            q, v = q.repeat(2, 1), v.repeat(2, 1)  # the same perturbations, offset first and brace second
            env.hold_starts(q, v)  # one start per world; an auto-reset's later episodes do not count
            sched = torch.zeros(k, 1, 26)
            sched[:half, 0] = torch.from_numpy(src["a_best"][i])
            win = rollout(env, sched, [0])["win"].numpy()
            out[f"offset_{x:g}"][j], out[f"brace_{x:g}"][j] = win[:half], win[half:]
        print(f"  [{j + 1}/{len(solved)}] start {i}: " + "; ".join(
            f"{x:g}: offset {int(out[f'offset_{x:g}'][j].sum())}/{half} (own start {out[f'offset_{x:g}'][j][0]}), "
            f"brace {int(out[f'brace_{x:g}'][j].sum())}/{half}" for x in scales) + f", {time.time() - t0:.0f} s",
            flush=True)
        np.savez_compressed(Path(args.out), starts=solved[: j + 1], **{a: b[: j + 1] for a, b in out.items()})
    env.close()
    print(f"\nrobustness: {len(solved)} starts won by an (a) offset, {half} perturbed copies each "
          f"(copy 0 unperturbed), {time.time() - t0:.0f} s")
    for x in scales:
        o, b = out[f"offset_{x:g}"][:, 1:], out[f"brace_{x:g}"][:, 1:]
        print(f"  noise {x:g} (m, m/s, rad/s): winning offset holds on {o.mean():.3f} of perturbed copies, "
              f"the brace wins {b.mean():.3f}; offset wins on >= half the copies of {int((o.mean(1) >= 0.5).sum())}"
              f"/{len(solved)} starts")


def library(cfg, args) -> None:
    """A fixed library (the first --k winning (a) offsets of NPZ) held on each of --starts new starts: which
    library postures win from which start (labels for a student that picks a posture from its observation)."""
    src = np.load(args.library)
    solved = np.flatnonzero(src["a_win"])[: args.k]
    lib = torch.from_numpy(src["a_best"][solved])
    k, level = len(solved), int(src["level"])
    t0 = time.time()
    d = draw_and_brace(cfg, args.starts, args.seed, level)
    brace = d["brace_reason"] == SUCCESS
    print(f"library: {k} offsets of {args.library}; {args.starts} new starts at level {level}, seed {args.seed}: "
          f"brace {int(brace.sum())}/{args.starts} ({time.time() - t0:.0f} s)", flush=True)
    env = search_env(cfg, k, level)
    wins = np.zeros((args.starts, k), bool)
    out = Path(args.out)
    for i in range(args.starts):
        set_start(env, d["qpos"][i], d["qvel"][i])
        wins[i] = rollout(env, lib[:, None, :], [0])["win"].numpy()
        if i % 20 == 19 or i == args.starts - 1:
            m = i + 1
            covered = brace[:m] | wins[:m].any(1)
            print(f"  [{m}/{args.starts}] brace {int(brace[:m].sum())}, brace or a library posture "
                  f"{int(covered.sum())} ({covered.mean():.3f}); {time.time() - t0:.0f} s", flush=True)
            np.savez_compressed(out, **d, wins=wins, done=m, library=lib.numpy(), library_starts=solved,
                                library_source=args.library, level=level, seed=args.seed, reasons=np.array(REASONS))
    env.close()


def transfer(cfg, args) -> None:
    """Hold each of up to K offsets that won one start under (a) on each of the first M starts of the study."""
    src = np.load(args.transfer)
    solved = np.flatnonzero(src["a_win"])[: args.k]
    lib = torch.from_numpy(src["a_best"][solved])
    k, m = len(solved), min(args.transfer_starts, len(src["qpos"]))
    brace = src["brace_reason"][:m] == SUCCESS
    env = search_env(cfg, k, int(src["level"]))
    t0 = time.time()
    wins = np.zeros((m, k), bool)
    for i in range(m):
        set_start(env, src["qpos"][i], src["qvel"][i])
        wins[i] = rollout(env, lib[:, None, :], [0])["win"].numpy()
        if i % 10 == 9:
            print(f"  [{i + 1}/{m}] {time.time() - t0:.0f} s", flush=True)
    env.close()
    own = np.arange(m)[:, None] == solved[None, :]  # an offset on the start it was found on
    rate = wins.mean(axis=0)
    best = int(np.argmax(rate))
    print(f"\ntransfer: {k} offsets (each won one brace failure under (a)) held on the first {m} starts, "
          f"{time.time() - t0:.0f} s")
    print(f"  brace: {int(brace.sum())}/{m}; each offset: median {np.median(rate) * m:.0f}/{m}, "
          f"best {int(wins[:, best].sum())}/{m} (offset of start {solved[best]}), worst {int(wins.sum(0).min())}/{m}")
    print(f"  best single offset on the brace's wins {int((wins[:, best] & brace).sum())}/{int(brace.sum())}, "
          f"on its failures {int((wins[:, best] & ~brace).sum())}/{int((~brace).sum())}")
    any_lib = wins.any(axis=1)
    print(f"  some offset of the library wins: {int(any_lib.sum())}/{m}; with the brace: {int((any_lib | brace).sum())}"
          f"/{m}; brace failures won by an offset found on another start: {int((wins & ~own).any(1)[~brace].sum())}"
          f"/{int((~brace).sum())}")
    np.savez_compressed(Path(args.out), wins=wins, library_starts=solved, brace_win=brace, level=src["level"])


@torch.inference_mode()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default=CHECKPOINT)
    ap.add_argument("--level", type=int, default=21)
    ap.add_argument("--starts", type=int, default=400)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--k", type=int, default=64, help="candidates per batched rollout")
    ap.add_argument("--std", type=float, default=0.3, help="std of the offsets in action space")
    ap.add_argument("--knots", default="0,40,80,150", help="steps at which the schedule's segments begin")
    ap.add_argument("--cem-iters", type=int, default=4)
    ap.add_argument("--elite", type=int, default=8)
    ap.add_argument("--max-failures", type=int, default=0, help="search only the first N brace failures (0: all)")
    ap.add_argument("--out", default="benchmarks/results/ceiling_stabilize.npz")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--task", choices=["stabilize", "reorient"], default="stabilize", help="whose target attitude")
    ap.add_argument("--transfer", metavar="NPZ", help="instead of searching: the winning offsets of (a) in NPZ, "
                    "each held on the first --transfer-starts starts of NPZ (a fixed posture for every start?)")
    ap.add_argument("--transfer-starts", type=int, default=80)
    ap.add_argument("--library", metavar="NPZ", help="instead of searching: the first --k winning (a) offsets of "
                    "NPZ held on --starts new starts (seed --seed): a win matrix for a posture-picking student")
    ap.add_argument("--robustness", metavar="NPZ", help="instead of searching: each winning (a) offset of NPZ and "
                    "the brace held on --k/2 perturbed copies of its start (is a solution a region or a point?)")
    ap.add_argument("--perturb", default="0.001,0.005", help="--robustness noise scales (m; m/s; rad/s)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, _ = load_policy(args.checkpoint)
    cfg = apply_overrides(cfg, ["env.sim.num_threads=1", "env.compile_mdp=false", f"task={args.task}", *args.set])
    if args.transfer:
        transfer(cfg, args)
        return
    if args.robustness:
        robustness(cfg, args)
        return
    if args.library:
        library(cfg, args)
        return
    knots = [int(x) for x in args.knots.split(",")]
    k, nseg, nact = args.k, len(knots), 26
    t0 = time.time()
    d = draw_and_brace(cfg, args.starts, args.seed, args.level)
    n = args.starts
    brace_win = d["brace_reason"] == SUCCESS
    print(f"task={cfg.task} level {args.level} seed {args.seed}: brace "
          f"{int(brace_win.sum())}/{n} ({time.time() - t0:.0f} s)", flush=True)
    fails = np.flatnonzero(~brace_win)
    if args.max_failures:
        fails = fails[: args.max_failures]
    res = {
        "searched": np.zeros(n, bool),
        "a_win": np.zeros(n, bool), "a_n_win": np.zeros(n, np.int16), "a_best": np.zeros((n, nact), np.float32),
        "a_best_reason": np.full(n, -1, np.int8), "a_best_fit": np.full(n, np.nan, np.float32),
        "a_offsets": np.zeros((n, k, nact), np.float16), "a_wins": np.zeros((n, k), bool),
        "b_tried": np.zeros(n, bool), "b_win": np.zeros(n, bool), "b_iters": np.zeros(n, np.int8),
        "b_best": np.zeros((n, nseg, nact), np.float32), "b_best_reason": np.full(n, -1, np.int8),
        "b_best_fit": np.full(n, np.nan, np.float32),
        "solution": np.zeros((n, nseg, nact), np.float32),
        "solution_kind": np.where(brace_win, 0, -1).astype(np.int8),
        "best_ratios": np.zeros((n, 3), np.float32),
        "best_reason": np.where(brace_win, SUCCESS, d["brace_reason"]).astype(np.int8),
    }
    env = search_env(cfg, k, args.level)
    gen = torch.Generator().manual_seed(args.seed + 1)
    rollouts, t_search = 0, time.time()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def save() -> None:
        np.savez_compressed(out, **d, **res, knots=np.array(knots), seed=args.seed, level=args.level, k=k,
                            std=args.std, task=cfg.task, rollouts=rollouts,
                            search_s=time.time() - t_search, reasons=np.array(REASONS))

    for done, i in enumerate(fails):
        set_start(env, d["qpos"][i], d["qvel"][i])
        offsets = args.std * torch.randn(k, nact, generator=gen)
        offsets[0] = 0.0  # the brace itself: checks that the replicated start fails as the brace did
        r = rollout(env, offsets[:, None, :].expand(k, nseg, nact), knots)
        rollouts += 1
        if int(r["reason"][0]) != int(d["brace_reason"][i]):
            print(f"  warning: start {i} replicated ends {REASONS[int(r['reason'][0])]}, "
                  f"brace ended {REASONS[int(d['brace_reason'][i])]}", flush=True)
        best = int(torch.argmax(r["fit"]))
        res["searched"][i] = True
        res["a_win"][i], res["a_n_win"][i] = bool(r["win"].any()), int(r["win"].sum())
        res["a_best"][i], res["a_best_reason"][i] = offsets[best], r["reason"][best]
        res["a_best_fit"][i], res["best_ratios"][i] = r["fit"][best], r["ratios"][best]
        res["a_offsets"][i], res["a_wins"][i] = offsets.numpy(), r["win"].numpy()
        sol = offsets[best][None].expand(nseg, nact)
        res["best_reason"][i] = int(r["reason"][best])
        if res["a_win"][i]:
            res["solution"][i], res["solution_kind"][i] = sol, 1
        elif args.cem_iters > 0:
            res["b_tried"][i] = True
            mean, std = sol.clone(), torch.full((nseg, nact), args.std)
            best_fit, best_sched, best_reason = float(r["fit"][best]), sol.clone(), int(r["reason"][best])
            for it in range(args.cem_iters):
                cand = mean + std * torch.randn(k, nseg, nact, generator=gen)
                cand[0] = best_sched  # elitism: the best so far is re-evaluated (deterministic) as candidate 0
                r = rollout(env, cand.clamp(-1.0, 1.0), knots)
                rollouts += 1
                order = torch.argsort(r["fit"], descending=True)
                if float(r["fit"][order[0]]) >= best_fit:
                    best_fit, best_sched = float(r["fit"][order[0]]), cand[order[0]].clamp(-1.0, 1.0)
                    best_reason, res["best_ratios"][i] = int(r["reason"][order[0]]), r["ratios"][order[0]]
                res["b_iters"][i] = it + 1
                if bool(r["win"].any()):
                    break
                elite = cand[order[: args.elite]]
                mean = 0.3 * mean + 0.7 * elite.mean(0)
                std = (0.3 * std + 0.7 * elite.std(0)).clamp_min(0.05)
            res["b_best"][i], res["b_best_reason"][i], res["b_best_fit"][i] = best_sched, best_reason, best_fit
            res["b_win"][i] = best_reason == SUCCESS
            res["best_reason"][i] = best_reason
            if res["b_win"][i]:
                res["solution"][i], res["solution_kind"][i] = best_sched, 2
        b = "win" if res["b_win"][i] else "no" if res["b_tried"][i] else "-"
        print(f"  [{done + 1}/{len(fails)}] start {i}: brace {REASONS[int(d['brace_reason'][i])]}, (a) "
              f"{int(res['a_n_win'][i])}/{k} wins, (b) {b}"
              f" ({int(res['b_iters'][i])} it), best {REASONS[int(res['best_reason'][i])]}; "
              f"{rollouts} rollouts, {time.time() - t_search:.0f} s", flush=True)
        if done % 5 == 4:
            save()
    save()
    env.close()
    searched = res["searched"]
    a_win, b_win = res["a_win"], res["b_win"]
    m = int(searched.sum())
    print(f"\ntask={cfg.task}, level {args.level}, seed {args.seed}, {n} starts; "
          f"{m} brace failures searched, {rollouts} rollouts of {k} worlds, {time.time() - t_search:.0f} s search, "
          f"{time.time() - t0:.0f} s total")
    print(f"  brace alone: {int(brace_win.sum())}/{n} = {brace_win.mean():.3f}")
    print(f"  searched failures solved by (a) constant offsets: {int(a_win.sum())}/{m}; by (b) schedules: "
          f"{int(b_win.sum())}/{int(res['b_tried'].sum())} of the rest")
    if m == len(np.flatnonzero(~brace_win)):
        ceil_a, ceil_b = brace_win | a_win, brace_win | a_win | b_win
        print(f"  ceiling lower bound: + (a) {int(ceil_a.sum())}/{n} = {ceil_a.mean():.3f}; + (b) "
              f"{int(ceil_b.sum())}/{n} = {ceil_b.mean():.3f}")
    unsolved = searched & ~a_win & ~b_win
    names = [REASONS[int(r)] for r in res["best_reason"][unsolved]]
    print(f"  unsolved {int(unsolved.sum())}: best candidate's end " +
          ", ".join(f"{r} {names.count(r)}" for r in REASONS if names.count(r)))
    groups = {"brace": brace_win, "+a": brace_win | a_win, "+b": brace_win | a_win | b_win}
    for label, key in [("tilt from upright (deg)", "tilt_deg"), ("speed (m/s)", "speed"),
                       ("turn rate (rad/s)", "turn"), ("x (m)", "pos_x")]:
        print(bins(label, d[key], groups))
    fx = {"tilt_deg": "tilt", "speed": "speed", "turn": "turn", "pos_x": "x"}
    for i in np.flatnonzero(unsolved):
        feats = " ".join(f"{v} {d[key][i]:.3g}" for key, v in fx.items())
        fit = np.nanmax([res["a_best_fit"][i], res["b_best_fit"][i]])
        ratios = " ".join(f"{x:.2f}" for x in res["best_ratios"][i])
        print(f"  unsolved start {i}: {feats}; brace {REASONS[int(d['brace_reason'][i])]}, "
              f"best {REASONS[int(res['best_reason'][i])]} (fit {fit:.2f}, closest v/v_min, dtheta/theta_min, "
              f"w/w_min {ratios})")


if __name__ == "__main__":
    main()
