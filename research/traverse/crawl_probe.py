"""A four-beat crawl for `traverse` (research): whether the braced robot can walk along the capsule keeping three
limbs on the walls. Each limb has a fore-aft place s in [-1, 1] (hip or shoulder pitch) and a lift u in [0, 1]
(knee or elbow flexed, hip or shoulder pulled in): planted limbs move back at a constant rate (which carries the
torso forward), the one lifted limb swings forward, in turn (left foot, right hand, right foot, left hand, a
quarter cycle apart). `stabilize.pt`'s attitude feedback is added throughout; within `--brake` of the goal the
robot braces. Final level (2.5 m) starts, first episodes, at the residual map's half-width `--scale`.

    PYTHONPATH=src python research/traverse/crawl_probe.py [--period 2.0] [--leg 0.25] [--arm 0.35]
        [--lift 1.0] [--scale 1.0] [--sign-leg 1] [--sign-arm 1] [--envs 64] [--seconds 20]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import torch

import astrostab
from astrostab.envs.observations import relative_orientation
from astrostab.robot import JOINT_NAMES, LIMBS
from astrostab.teacher.table import feedback_action

sys.path.insert(0, str(Path(__file__).parent))
from glide_probe import ends_line, stabilize_feedback  # noqa: E402

_J = {n: i for i, n in enumerate(JOINT_NAMES)}
LIMB_ORDER = ("left_leg", "right_arm", "right_leg", "left_arm")
"""The crawl's beat: each limb lifts a quarter cycle after the one before."""
WALL_COLUMN = [LIMBS.index(m.replace("leg", "foot").replace("arm", "hand")) for m in LIMB_ORDER]
"""LIMB_ORDER's columns of the state's limb_wall (robot.LIMBS order)."""


def limb_offsets(out: torch.Tensor, limb: str, s: torch.Tensor, u: torch.Tensor, a, direction: torch.Tensor) -> None:
    """Write limb `limb`'s joint offsets (rad) into `out` (N, 26) for its place s and lift u (N,) toward
    `direction`: a leg by hip, knee and ankle (the foot kept flat by `ankle`), an arm by shoulder and elbow."""
    side = limb.split("_")[0]
    if limb.endswith("leg"):
        hip = a.sign_leg * a.leg * s * direction + a.hip_lift * u
        knee = a.crouch_knee + a.lift * u
        out[:, _J[f"{side}_leg_hip_pitch"]] = hip - 0.5 * a.crouch_knee
        out[:, _J[f"{side}_leg_knee"]] = knee
        out[:, _J[f"{side}_leg_ankle_pitch"]] = -a.ankle * (hip + 0.5 * knee)
    else:
        out[:, _J[f"{side}_arm_shoulder_pitch"]] = a.sign_arm * a.arm * s * direction + a.shoulder_lift * u
        out[:, _J[f"{side}_arm_elbow_pitch"]] = -(a.crouch_elbow + a.elbow_lift * u)


def crawl(t: torch.Tensor, a, direction: torch.Tensor) -> torch.Tensor:
    """(N, 26) joint offsets in rad of the crawl at time t (N,) s, toward `direction` (N,) = +-1."""
    out = torch.zeros(len(t), 26)
    for k, limb in enumerate(LIMB_ORDER):
        p = torch.remainder(t / a.period + k / 4.0, 1.0)
        stance = p < 0.75
        s = torch.where(stance, 1.0 - 2.0 * p / 0.75, -1.0 + 2.0 * (p - 0.75) / 0.25)
        u = torch.where(stance, 0.0, torch.sin(math.pi * (p - 0.75) / 0.25))
        if a.single:  # one limb lifted and held, the others planted, nothing swings
            s, u = torch.zeros_like(t), torch.full_like(t, float(limb == a.single))
        limb_offsets(out, limb, s, u, a, direction)
    return out


class EventCrawl:
    """The crawl driven by contact events: limb k lifts only when all four touch the walls, swings its place from
    -1 to +1 in `swing_s` while the planted three move back by 2/3, then lands; the next limb lifts once it is
    back on its wall (or after `land_s`)."""

    def __init__(self, n: int, a):
        self.a, self.k = a, torch.zeros(n, dtype=torch.long)
        self.phase = torch.zeros(n, dtype=torch.long)  # 0 wait for four contacts, 1 swing, 2 land
        self.timer = torch.zeros(n)
        self.s = torch.tensor([-1.0, -1.0 / 3.0, 1.0 / 3.0, 1.0]).expand(n, 4).clone()  # limb 0 lifts first
        self.swings = torch.zeros(n, dtype=torch.long)
        self.ramp = 0.0  # the places' amplitude, ramped in from the brace by the caller

    def __call__(self, walls: torch.Tensor, direction: torch.Tensor, dt: float = 0.01) -> torch.Tensor:
        a, n = self.a, len(self.k)
        on = walls[:, WALL_COLUMN] > 0  # (N, 4) in LIMB_ORDER
        rows = torch.arange(n)
        self.timer += dt
        start = (self.phase == 0) & on.all(1)
        self.phase[start], self.timer[start] = 1, 0.0
        swing = (self.phase == 1) & (self.ramp >= 1.0)
        rate = 2.0 * dt / a.swing_s
        mine = torch.nn.functional.one_hot(self.k, 4).bool()
        self.s = torch.where(swing[:, None] & mine, (self.s + rate).clamp(max=1.0), self.s)
        self.s = torch.where(swing[:, None] & ~mine, (self.s - rate / 3.0).clamp(min=-1.0), self.s)
        done = swing & (self.s[rows, self.k] >= 1.0)
        self.phase[done], self.timer[done] = 2, 0.0
        landed = (self.phase == 2) & ((on[rows, self.k] & (self.timer > 0.1)) | (self.timer > a.land_s))
        self.phase[landed] = 0
        self.swings += landed.long()
        self.k = torch.where(landed, (self.k + 1) % 4, self.k)
        u = (swing[:, None] & mine).float()
        out = torch.zeros(n, 26)
        for j, limb in enumerate(LIMB_ORDER):
            limb_offsets(out, limb, self.ramp * self.s[:, j], u[:, j], a, direction)
        return out


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--period", type=float, default=2.0)
    ap.add_argument("--leg", type=float, default=0.25, help="hip pitch swing, rad")
    ap.add_argument("--arm", type=float, default=0.35, help="shoulder pitch swing, rad")
    ap.add_argument("--lift", type=float, default=1.0, help="knee / elbow flexion of a lifted limb, rad")
    ap.add_argument("--elbow-lift", type=float, default=None, help="elbow flexion of a lifted arm (default --lift)")
    ap.add_argument("--hip-lift", type=float, default=0.0)
    ap.add_argument("--shoulder-lift", type=float, default=0.0)
    ap.add_argument("--crouch-knee", type=float, default=0.0, help="knee flexion held throughout (softer wedge)")
    ap.add_argument("--crouch-elbow", type=float, default=0.0, help="elbow flexion held throughout")
    ap.add_argument("--events", action="store_true", help="the contact-driven crawl (EventCrawl)")
    ap.add_argument("--swing-s", type=float, default=0.6)
    ap.add_argument("--land-s", type=float, default=0.6)
    ap.add_argument("--single", default=None, choices=LIMB_ORDER, help="only lift this limb and hold it lifted")
    ap.add_argument("--ankle", type=float, default=1.0, help="ankle share of the hip and knee (foot flat)")
    ap.add_argument("--sign-leg", type=float, default=1.0)
    ap.add_argument("--sign-arm", type=float, default=1.0)
    ap.add_argument("--scale", type=float, default=1.0, help="the residual map's half-width, rad")
    ap.add_argument("--settle", type=float, default=1.0)
    ap.add_argument("--brake", type=float, default=0.15)
    ap.add_argument("--fb", type=float, default=1.0, help="scale of stabilize.pt's attitude feedback")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--level", default="final")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--every", type=int, default=200, help="print every this many steps")
    ap.add_argument("--frames", default=None, help="a PNG of world 0 every 0.5 s (side camera)")
    a = ap.parse_args()
    a.elbow_lift = a.lift if a.elbow_lift is None else a.elbow_lift
    torch.set_num_threads(1)
    steps = round(a.seconds * 100)
    env = astrostab.make_env("traverse", num_envs=a.envs, seed=a.seed, overrides=[
        f"terminations.episode_length_steps={steps}", f"actions.residual_scale_rad={a.scale}"])
    fb = a.fb * stabilize_feedback(a.scale)
    env.curriculum.pin(a.level if a.level == "final" else int(a.level))
    env.reset()
    s = env.state
    direction = torch.sign(s.goal_pos[:, 0] - s.base_pos[:, 0])
    x0 = s.base_pos[:, 0].clone()
    ended = torch.zeros(a.envs, dtype=torch.bool)
    reason = torch.full((a.envs,), -1)
    end_t = torch.zeros(a.envs)
    braking = torch.zeros(a.envs, dtype=torch.bool)
    closest = s.goal_dist.clone()
    settle = round(a.settle * 100)
    walls = torch.zeros(4)
    events = EventCrawl(a.envs, a) if a.events else None
    shots = []
    if a.frames:
        from astrostab.render import FrameMaker
        maker = FrameMaker(env, 320, 240, "follow", fast=True)
    for t in range(steps):
        braking |= s.goal_dist < a.brake
        tt = torch.full((a.envs,), max(t - settle, 0) / 100.0)
        if events is not None:
            events.ramp = min(1.0, max(t - settle, 0) / 100.0)
            base = (events(s.limb_wall, direction) if t >= settle else torch.zeros(a.envs, 26)) / a.scale
        else:
            base = crawl(tt, a, direction) / a.scale if t >= settle else torch.zeros(a.envs, 26)
        base = torch.where(braking[:, None], 0.0, base)
        act = feedback_action(base, relative_orientation(s), fb, s.base_ang_vel, 0.3)
        _, _, dones, _ = env.step(act)
        live = ~ended
        walls += s.limb_wall[live].mean(0) if bool(live.any()) else 0
        closest = torch.where(live, torch.minimum(closest, s.goal_dist), closest)
        first = dones & live
        reason[first] = env.reason[first]
        end_t[first] = (t + 1) / 100
        if (t + 1) % a.every == 0 and t + 1 < steps and bool(live.any()):  # the last step shows resets
            m = live
            travel = (s.base_pos[:, 0] - x0) * direction
            print(f"t {(t + 1) / 100:5.1f} s: live {int(m.sum())}, travel {travel[m].mean():+.3f} m "
                  f"(max {travel[m].max():+.2f}), speed {s.lin_speed[m].mean():.3f} m/s, "
                  f"limbs on walls {s.limb_wall[m].sum(1).mean():.2f}, "
                  f"att err {torch.rad2deg(s.attitude_error[m]).mean():.1f} deg, goal {s.goal_dist[m].mean():.2f} m"
                  + (f", limb swings {events.swings[m].float().mean():.1f}" if events is not None else ""),
                  flush=True)
        if a.frames and (t + 1) % 50 == 0 and not bool(ended[0] | dones[0]):
            shots.append(maker.render_world([f"{(t + 1) / 100:.1f} s"], 0))
        ended |= dones
        if bool(ended.all()):
            break
    share = " ".join(f"{x:.2f}" for x in (walls / (t + 1)).tolist())
    print(f"{ends_line(reason, end_t, closest)}; contact share per limb (LH RH LF RF) {share}", flush=True)
    if a.frames and shots:
        import numpy as np
        from PIL import Image
        cols = 6
        rows = [np.concatenate(shots[i:i + cols] + [np.zeros_like(shots[0])] * (cols - len(shots[i:i + cols])), 1)
                for i in range(0, len(shots), cols)]
        Image.fromarray(np.concatenate(rows, 0)).save(a.frames)
        maker.close()
    env.close()


if __name__ == "__main__":
    main()
