"""CEM over the push-glide-catch controller of glide_probe.py (research): per candidate a push posture and its
duration, a tuck posture, and the catch distance; scored on final-level starts of `traverse` (2.5 m) by
success, else by how close the base came to the goal and whether the episode ended early.

    PYTHONPATH=src python research/traverse/glide_search.py OUT.npz [--gens 12] [--pop 64] [--starts 2]
        [--set actions.residual_scale_rad=1.0] [--seconds 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

import astrostab
from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.teacher.table import feedback_action
from astrostab.train.checkpoint import POLICY_KEYS, load_checkpoint

sys.path.insert(0, str(Path(__file__).parent))
from glide_probe import postures  # noqa: E402

NUM = 12
"""push posture (5), push duration, tuck posture (5), catch distance; all in [-1, 1]."""


@torch.no_grad()
def rollout(env, fb, params: torch.Tensor, settle_s: float):
    """Each world's first episode under its params (N, 12): (won, closest goal distance, end time, reason)."""
    n = env.num_envs
    env.reset()
    s = env.state
    direction = torch.sign(s.goal_pos[:, 0] - s.base_pos[:, 0])
    push, tuck = postures(params[:, 0:5], direction), postures(params[:, 6:11], direction)
    push_s = 0.2 + 0.4 * (params[:, 5] + 1.0)  # 0.2-1.0 s
    catch_m = 0.1 + 0.25 * (params[:, 11] + 1.0)  # 0.1-0.6 m
    t_settle = round(settle_s * 100)
    t_push = t_settle + (push_s * 100).round().long()
    ended = torch.zeros(n, dtype=torch.bool)
    reason = torch.full((n,), -1)
    end_t = torch.full((n,), float(env.max_episode_length))
    caught = torch.zeros(n, dtype=torch.bool)
    closest = s.goal_dist.clone()
    for t in range(env.max_episode_length):
        caught |= (t >= t_push) & (s.goal_dist < catch_m)
        base = torch.where((t < t_push)[:, None], push, tuck)
        base = torch.where(torch.tensor(t < t_settle) | caught[:, None], torch.zeros_like(base), base)
        _, _, dones, _ = env.step(feedback_action(base, relative_orientation(s), fb, s.base_ang_vel, 0.3))
        live = ~ended
        closest = torch.where(live, torch.minimum(closest, s.goal_dist), closest)
        first = dones & live
        reason[first] = env.reason[first]
        end_t[first] = float(t + 1)
        ended |= dones
        if bool(ended.all()):
            break
    return reason == REASONS.index("success"), closest, end_t / env.max_episode_length, reason


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--gens", type=int, default=12)
    ap.add_argument("--pop", type=int, default=64)
    ap.add_argument("--starts", type=int, default=2)
    ap.add_argument("--elite", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--settle", type=float, default=1.5)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--eval-envs", type=int, default=128)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    over = [f"terminations.episode_length_steps={round(a.seconds * 100)}", *a.overrides]
    env = astrostab.make_env("traverse", num_envs=a.pop * a.starts, seed=a.seed, overrides=over)
    env.curriculum.pin("final")
    fb = load_checkpoint("src/astrostab/assets/policies/stabilize.pt", POLICY_KEYS)["teacher_feedback"].float()
    mean, std = torch.zeros(NUM), torch.full((NUM,), 0.5)
    mean[1], mean[6], mean[8], mean[10] = 0.0, -0.3, 1.0, -1.0  # a first guess: the tuck that released the wedge
    t0 = time.time()
    for g in range(a.gens):
        cand = (mean + std * torch.randn(a.pop, NUM)).clamp(-1, 1)
        cand[0] = mean
        won, closest, end, reason = rollout(env, fb, cand.repeat_interleave(a.starts, 0), a.settle)
        fit = torch.where(won, 10.0 - end, -closest - 0.5 * (end < 1.0).float() * (~won).float())
        f = fit.view(a.pop, a.starts).mean(1)
        elite = cand[f.argsort(descending=True)[: a.elite]]
        mean, std = elite.mean(0), elite.std(0).clamp_min(0.05)
        ends = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
        print(f"gen {g + 1}/{a.gens}: best {f.max():.2f}, mean {f.mean():.2f}, wins {int(won.sum())}/{len(won)}, "
              f"closest {closest.mean():.2f} m; ends {ends}; {time.time() - t0:.0f} s", flush=True)
    env.close()
    np.savez(a.out, mean=mean.numpy(), std=std.numpy())
    ev = astrostab.make_env("traverse", num_envs=a.eval_envs, seed=a.seed + 100, overrides=over)
    ev.curriculum.pin("final")
    won, closest, end, reason = rollout(ev, fb, mean.expand(a.eval_envs, -1).clone(), a.settle)
    ends = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
    print(f"mean on {a.eval_envs} new starts: {int(won.sum())} won, closest {closest.mean():.2f} m, within 0.15 m "
          f"{int((closest < 0.15).sum())}; ends {ends}; params {[round(x, 3) for x in mean.tolist()]}", flush=True)
    ev.close()


if __name__ == "__main__":
    main()
