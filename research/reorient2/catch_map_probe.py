"""Whether the second posture that saves a lost start can be read from what the actor has seen by the switch
(research, session 39, CM1): the teacher's lost first episodes of seed 1 at the final level (friction x1); each
searched for a second offset from `--switch` s on (OR2R's CEM, the bin's offset before it, the feedback on
throughout); the newest actor frame at the switch under the bin's offset; then, by k-fold cross-fitting over the
rescued starts, a second offset predicted for each start from its frame (ridge regression, nearest neighbour,
the training folds' mean) and run on its start. A map that generalises wins held-out lost starts; the trigger is
taken as given (ONS1).

    PYTHONPATH=src python research/reorient2/catch_map_probe.py POLICY.pt [--episodes 1200] [--switch 1.0]
        [--cache FILE] [--lam 1 10 100] [--catch-lam 100]

--cache keeps the search's results (a rerun with other --lam reads them). Then CM2: the whole catch on seed 2's
first episodes, fitted on seed 1's alone: the teacher until the switch; there a ridge-logistic fit on seed 1's
frames (every start, won or lost) decides whether the episode is being lost, and where it is, the ridge map
(`--catch-lam`, fitted on every rescued start of seed 1) gives the second offset.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import file_teacher  # noqa: E402
from onset_probe import ridge_logistic  # noqa: E402
from oracle_probe import held_env, per_start_cem, teacher_losses  # noqa: E402
from switch_probe import switched_loop  # noqa: E402

import astrostab.teacher.rollouts as rollouts  # noqa: E402
from astrostab.envs.observations import relative_orientation  # noqa: E402
from astrostab.teacher.rollouts import draw_pool, first_episodes, run_held  # noqa: E402
from astrostab.teacher.table import attitude_bin, feedback_action  # noqa: E402

FRAME = 88


@torch.no_grad()
def frames_at_switch(env, q, v, base, loop, steps: int) -> torch.Tensor:
    """The newest actor frame after `steps` policy steps under each start's bin offset plus the feedback."""
    feedback, damping = loop
    out = torch.zeros(len(q), FRAME)
    k = env.num_envs
    for i in range(0, len(q), k):
        n = min(k, len(q) - i)
        rows = torch.arange(k) % n
        env.hold_starts(q[i:i + n][rows], v[i:i + n][rows])
        obs, _ = env.reset()
        s, b = env.state, base[i:i + n][rows]
        for _ in range(steps):
            obs, _, _, _ = env.step(feedback_action(b, relative_orientation(s), feedback, s.base_ang_vel, damping))
        out[i:i + n] = obs["actor"][:n, -FRAME:]
    return out


def ridge(x: torch.Tensor, y: torch.Tensor, lam: float, x_new: torch.Tensor) -> torch.Tensor:
    """Ridge regression of y on standardised x (y centred, so the intercept is y's mean), evaluated at x_new."""
    ym = y.mean(0)
    w = torch.linalg.solve(x.T @ x + lam * torch.eye(x.shape[1]), x.T @ (y - ym))
    return ym + x_new @ w


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--episodes", type=int, default=1200)
    ap.add_argument("--switch", type=float, default=1.0)
    ap.add_argument("--folds", type=int, default=4)
    ap.add_argument("--lam", type=float, nargs="+", default=[1.0, 10.0, 100.0])
    ap.add_argument("--catch-lam", type=float, default=100.0)
    ap.add_argument("--cache", type=Path)
    a = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.time()
    _, cfg, teacher, _, _ = file_teacher(a.policy)
    loop = (teacher.feedback, teacher.damping)
    env, q, v, _, base, won, lost = teacher_losses(cfg, teacher, 1.0, a.episodes)
    steps = round(a.switch / env.dt)
    print(f"teacher: {int(won.sum())} / {len(q)}; {len(lost)} lost; {time.time() - t0:.0f} s", flush=True)
    ql, vl, bl = q[lost], v[lost], base[lost]
    all_frames = frames_at_switch(env, q, v, base, loop, steps)
    frames = all_frames[lost]
    closed_loop = rollouts.closed_loop
    rollouts.closed_loop = switched_loop(steps)
    if a.cache is not None and a.cache.is_file():
        best, fit = torch.load(a.cache, weights_only=True).values()
    else:
        best, fit = per_start_cem(env, ql, vl, bl, loop, 4, 32, 4, 0.3, torch.Generator().manual_seed(39), first=bl)
        if a.cache is not None:
            torch.save({"best": best, "fit": fit}, a.cache)
    ok = fit >= 10
    print(f"second offsets from {a.switch:g} s: {int(ok.sum())} of {len(lost)} lost starts held by one; "
          f"{time.time() - t0:.0f} s", flush=True)
    idx = ok.nonzero().squeeze(-1)
    if len(idx) < 2 * a.folds:
        raise SystemExit(f"only {len(idx)} rescued starts: too few for {a.folds} folds")
    x, y = frames[idx], (best - bl)[idx]
    fold = torch.arange(len(idx)) % a.folds
    preds = {f"ridge {lam:g}": torch.zeros_like(y) for lam in a.lam}
    preds["nearest neighbour"], preds["training mean"] = torch.zeros_like(y), torch.zeros_like(y)
    for f in range(a.folds):
        tr, te = fold != f, fold == f
        mu, sd = x[tr].mean(0), x[tr].std(0, correction=0).clamp_min(1e-6)
        ztr, zte = (x[tr] - mu) / sd, (x[te] - mu) / sd
        for lam in a.lam:
            preds[f"ridge {lam:g}"][te] = ridge(ztr, y[tr], lam, zte)
        nn = torch.cdist(zte, ztr).argmin(1)
        preds["nearest neighbour"][te] = y[tr][nn]
        preds["training mean"][te] = y[tr].mean(0)
    for name, d in preds.items():
        acts = torch.cat([bl[idx], (bl[idx] + d).clamp(-1, 1)], -1)
        w, _ = run_held(env, ql[idx], vl[idx], acts, loop)
        err = (d - y).norm(dim=1).median()
        print(f"  {name}: {int(w.sum())} of {len(idx)} held-out rescued starts won (median error to their own "
              f"offset {err:.2f}, L2 in action units; own offsets {y.norm(dim=1).median():.2f} from the bin's)",
              flush=True)
    rollouts.closed_loop = closed_loop
    catch(env, cfg, teacher, loop, steps, all_frames, won, x, y, a, t0)
    env.close()
    print(f"{time.time() - t0:.0f} s")


def catch(env, cfg, teacher, loop, steps, frames, won, x, y, a, t0) -> None:
    """CM2: the teacher plus the catch (trigger and map fitted on seed 1) on seed 2's first episodes."""
    mu, sd = frames.mean(0), frames.std(0, correction=0).clamp_min(1e-6)
    clf = ridge_logistic((frames - mu) / sd, ~won)
    mx, sx = x.mean(0), x.std(0, correction=0).clamp_min(1e-6)
    feedback, damping = loop
    env.hold_starts(None)
    pool_env = held_env(cfg, 1.0, env.num_envs, seed=2)
    q, v = draw_pool(pool_env, a.episodes)
    pool_env.close()
    bins = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb)
    base = teacher.offsets[bins]
    s = env.state
    for name, threshold in (("teacher", None), ("catch p > 0.5", 0.5), ("catch p > 0.8", 0.8)):
        second = base.clone()
        fired, seen = torch.zeros(len(q), dtype=torch.bool), torch.zeros(len(q), dtype=torch.bool)

        def policy(obs, threshold=threshold, second=second, fired=fired, seen=seen):
            if threshold is not None:
                now = (env.episode_length_buf == steps) & ~seen  # the first episode's switch (most of them)
                seen |= now
                if bool(now.any()):
                    f = obs["actor"][now, -FRAME:]
                    z = (f - mu) / sd
                    p = torch.sigmoid(torch.cat([z, torch.ones(len(z), 1)], 1) @ clf)
                    d = ridge((x - mx) / sx, y, a.catch_lam, (f - mx) / sx)
                    ids = now.nonzero().squeeze(-1)
                    go = p > threshold
                    second[ids[go]] = (base[ids[go]] + d[go]).clamp(-1, 1)
                    fired[ids[go]] = True
            late = (env.episode_length_buf >= steps)[:, None]
            b = torch.where(late, second, base)
            return feedback_action(b, relative_orientation(s), feedback, s.base_ang_vel, damping)

        env.hold_starts(q, v)
        w, _ = first_episodes(env, policy)
        print(f"CM2 seed 2, {name}: {int(w.sum())} of {len(q)} won; the catch fired in {int(fired.sum())} "
              f"episodes; {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
