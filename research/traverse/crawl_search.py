"""CEM over crawl_probe's four-beat crawl (research): period, hip and shoulder swings (signed), lift, the lifted
limb's hip and shoulder pull, the ankle's share, the feedback's scale, a held crouch (knee and elbow flexion) and
the lifted arm's elbow, for travel toward a 2.5 m goal at the final level's starts, a failed world scoring its
travel at the failure less a penalty. (Session 35's first run searched the first 8, the second the first 10 with
the shoulder pull in -0.6..0.6; this file is the third's.)

    PYTHONPATH=src python research/traverse/crawl_search.py [--generations 10] [--pop 32] [--per 8] [--seconds 8]
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import torch
from crawl_probe import crawl
from glide_probe import stabilize_feedback

import astrostab
from astrostab.envs.observations import relative_orientation
from astrostab.teacher.table import attitude_error_vector

NAMES = ("period", "leg", "arm", "lift", "hip_lift", "shoulder_lift", "ankle", "fb", "crouch_knee", "crouch_elbow",
         "elbow_lift")
LO = torch.tensor([1.0, -0.5, -0.7, 0.0, -0.6, -0.2, 0.0, 0.3, 0.0, 0.0, 0.0])
HI = torch.tensor([4.0, 0.5, 0.7, 1.0, 0.6, 1.0, 1.0, 2.0, 0.8, 0.8, 1.0])


def params(x: torch.Tensor) -> SimpleNamespace:
    """Per-world crawl parameters (N, 8) in their ranges as crawl() reads them (signs folded into the swings)."""
    x = torch.maximum(torch.minimum(x, HI), LO)
    p = SimpleNamespace(**{n: x[:, i] for i, n in enumerate(NAMES)})
    p.sign_leg = p.sign_arm = 1.0
    p.single = None
    return p


@torch.no_grad()
def score(x: torch.Tensor, per: int, seconds: float, seed: int, fb0: torch.Tensor, penalty: float):
    """Mean travel toward the goal of each candidate's `per` worlds, and the share of them still running."""
    n = x.shape[0] * per
    steps = round(seconds * 100)
    env = astrostab.make_env("traverse", num_envs=n, seed=seed, overrides=[
        f"terminations.episode_length_steps={steps + 200}", "actions.residual_scale_rad=1.0"])
    env.curriculum.pin("final")
    env.reset()
    s = env.state
    p = params(x.repeat_interleave(per, 0))
    direction = torch.sign(s.goal_pos[:, 0] - s.base_pos[:, 0])
    x0 = s.base_pos[:, 0].clone()
    travel = torch.zeros(n)
    alive = torch.ones(n, dtype=torch.bool)
    for t in range(steps):
        base = crawl(torch.full((n,), max(t - 100, 0) / 100.0), p, direction) if t >= 100 else torch.zeros(n, 26)
        e = attitude_error_vector(relative_orientation(s)) + 0.3 * s.base_ang_vel
        act = (base + p.fb[:, None] * (e @ fb0.T)).clamp(-1, 1)
        _, _, dones, _ = env.step(act)
        travel = torch.where(alive & ~dones, (s.base_pos[:, 0] - x0) * direction, travel)  # a done world is reset
        travel = torch.where(alive & dones, travel - penalty, travel)
        alive &= ~dones
    env.close()
    return travel.view(-1, per).mean(1), alive.view(-1, per).float().mean(1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--generations", type=int, default=10)
    ap.add_argument("--pop", type=int, default=32)
    ap.add_argument("--per", type=int, default=8)
    ap.add_argument("--elite", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--penalty", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--release", action="store_true", help="start from knee 0.8 / shoulder 0.8 / elbow 0 lifts")
    ap.add_argument("--crouch", type=float, nargs=2, default=None,
                    help="initial mean of the held knee and elbow flexion")
    a = ap.parse_args()
    torch.set_num_threads(2)
    fb0 = stabilize_feedback(1.0)
    gen = torch.Generator().manual_seed(a.seed)
    mean = torch.tensor([2.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.5])
    if a.crouch:
        mean[8:10] = torch.tensor(a.crouch)
    if a.release:  # a leg released by its knee, an arm by its shoulder (the single-limb probe's finding)
        mean[[3, 5, 10]] = torch.tensor([0.8, 0.8, 0.0])
    std = (HI - LO) / 4
    best = (-1e9, None)
    for g in range(a.generations):
        t0 = time.time()
        x = mean + std * torch.randn(a.pop, len(NAMES), generator=gen)
        x[0] = mean
        x = torch.maximum(torch.minimum(x, HI), LO)
        f, alive = score(x, a.per, a.seconds, a.seed * 1000 + g, fb0, a.penalty)
        order = torch.argsort(f, descending=True)
        elite = x[order[: a.elite]]
        mean, std = elite.mean(0), elite.std(0).clamp_min(0.02)
        if float(f[order[0]]) > best[0]:
            best = (float(f[order[0]]), x[order[0]].clone())
        print(f"gen {g}: best {f[order[0]]:+.3f} m (alive {alive[order[0]]:.2f}), mean-candidate {f[0]:+.3f} m, "
              f"elite mean {f[order[:a.elite]].mean():+.3f}; mean "
              + " ".join(f"{n} {v:.2f}" for n, v in zip(NAMES, mean.tolist(), strict=True))
              + f" ({time.time() - t0:.0f} s)", flush=True)
    print("best", f"{best[0]:+.3f}", " ".join(f"{n} {v:.2f}" for n, v in zip(NAMES, best[1].tolist(), strict=True)))


if __name__ == "__main__":
    main()
