"""Push, glide, catch (research): whether `traverse`'s robot can cross the capsule by one push and a free
flight. Each world braces first (the brace plus `stabilize.pt`'s attitude feedback), then holds a push posture
(offsets of the five sagittal joint pairs), then a tuck posture (limbs pulled in, off the walls) until the goal is
within the catch distance, then braces again. Final level (2.5 m), first episodes.

    PYTHONPATH=src python research/traverse/glide_probe.py [--settle 1.5] [--push 0.3,0.3,0,-0.5,0 --push-s 0.6]
        [--tuck 0,1,0,1,-1] [--catch 0.3] [--envs 64] [--level final] [--seconds 15]
"""

from __future__ import annotations

import argparse

import torch

import astrostab
from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.robot import JOINT_NAMES
from astrostab.teacher.table import feedback_action
from astrostab.train.checkpoint import POLICY_KEYS, load_checkpoint

_J = {n: i for i, n in enumerate(JOINT_NAMES)}
GROUPS = [[_J[f"{s}_{j}"] for s in ("left", "right")] for j in
          ("leg_hip_pitch", "leg_knee", "leg_ankle_pitch", "arm_shoulder_pitch", "arm_elbow_pitch")]


def postures(vals: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """(N, 26) actions: per world the five sagittal pairs set to vals (N, 5); hip, ankle and shoulder pitch flip
    with the direction of travel (a push toward -x mirrors the one toward +x front to back)."""
    a = torch.zeros(len(direction), 26)
    for k, g in enumerate(GROUPS):
        sign = direction if k in (0, 2, 3) else torch.ones_like(direction)
        a[:, g] = (vals[:, k] * sign)[:, None]
    return a.clamp(-1, 1)


def stabilize_feedback(scale_rad: float = 0.5) -> torch.Tensor:
    """`stabilize.pt`'s attitude feedback (26, 3), rescaled from its 0.5 rad action units to a map of `scale_rad`."""
    fb = load_checkpoint("src/astrostab/assets/policies/stabilize.pt", POLICY_KEYS)["teacher_feedback"].float()
    return fb * (0.5 / scale_rad)


def ends_line(reason: torch.Tensor, end_t: torch.Tensor, closest: torch.Tensor) -> str:
    """Success, its median time, the end reasons and the closest approach to the goal of each world's first episode."""
    won = reason == REASONS.index("success")
    ends = {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}
    median = float(end_t[won].median()) if bool(won.any()) else float("nan")
    return (f"success {int(won.sum())}/{len(reason)} (median {median:.1f} s); ends {ends}; closest to goal: mean "
            f"{closest.mean():.2f} m, within 0.15 m {int((closest < 0.15).sum())}")


def floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",")]


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--settle", type=float, default=1.5)
    ap.add_argument("--push", type=floats, default=[0.0, 0.0, 0.0, 0.0, 0.0])
    ap.add_argument("--push-s", type=float, default=0.6)
    ap.add_argument("--tuck", type=floats, default=[0.0, 1.0, 0.0, 1.0, -1.0])
    ap.add_argument("--catch", type=float, default=0.3)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--level", default="final")
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="an env override (KEY=VALUE)")
    ap.add_argument("--fb", type=float, default=1.0, help="scale of the attitude feedback")
    a = ap.parse_args()
    steps = round(a.seconds * 100)
    env = astrostab.make_env("traverse", num_envs=a.envs, seed=a.seed,
                             overrides=[f"terminations.episode_length_steps={steps}", *a.overrides])
    fb = a.fb * stabilize_feedback()
    env.curriculum.pin(a.level if a.level == "final" else int(a.level))
    env.reset()
    s = env.state
    direction = torch.sign(s.goal_pos[:, 0] - s.base_pos[:, 0])
    x0 = s.base_pos[:, 0].clone()
    push, tuck = (postures(torch.tensor(v).expand(a.envs, -1), direction) for v in (a.push, a.tuck))
    ended = torch.zeros(a.envs, dtype=torch.bool)
    reason = torch.full((a.envs,), -1)
    end_t = torch.zeros(a.envs)
    caught = torch.zeros(a.envs, dtype=torch.bool)
    closest = s.goal_dist.clone()
    t_settle, t_push = round(a.settle * 100), round((a.settle + a.push_s) * 100)
    for t in range(steps):
        caught |= (t >= t_push) & (s.goal_dist < a.catch)
        base = torch.zeros(a.envs, 26) if t < t_settle else push if t < t_push else tuck
        base = torch.where(caught[:, None], 0.0, base)
        act = feedback_action(base, relative_orientation(s), fb, s.base_ang_vel, 0.3)
        _, _, dones, _ = env.step(act)
        live = ~ended
        closest = torch.where(live, torch.minimum(closest, s.goal_dist), closest)
        first = dones & live
        reason[first] = env.reason[first]
        end_t[first] = (t + 1) / 100
        if t in (t_settle, t_push, t_push + 30, t_push + 100, t_push + 300, t_push + 600):
            travel = (s.base_pos[:, 0] - x0) * direction
            m = live
            print(f"t {(t + 1) / 100:5.2f} s: live {int(m.sum())}, travel {travel[m].mean():+.3f} m, "
                  f"speed {s.lin_speed[m].mean():.3f} m/s, spin {s.ang_speed[m].mean():.2f} rad/s, "
                  f"limbs on walls {s.limb_wall[m].sum(1).mean():.2f}, "
                  f"att err {torch.rad2deg(s.attitude_error[m]).mean():.1f} deg, goal dist {s.goal_dist[m].mean():.2f}",
                  flush=True)
        ended |= dones
        if bool(ended.all()):
            break
    print(f"{ends_line(reason, end_t, closest)}; caught {int(caught.sum())}", flush=True)
    env.close()


if __name__ == "__main__":
    main()
