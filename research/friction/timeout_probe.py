"""Why episodes time out under a friction scale: the success criteria's margins in the last second, and whether
the base's speed there is a steady creep or a sway (research).

    PYTHONPATH=src python research/friction/timeout_probe.py 1.5 [0.5 1.0] [--kd 2.0]
"""

from __future__ import annotations

import sys

import torch

from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.train.policy import deterministic_actions, load_policy


@torch.no_grad()
def main() -> None:
    torch.set_num_threads(1)
    actor, cfg, _ = load_policy("src/astrostab/assets/policies/stabilize.pt")
    args = sys.argv[1:]
    kd = float(args[args.index("--kd") + 1]) if "--kd" in args else 1.0
    scales = [float(x) for x in (args[: args.index("--kd")] if "--kd" in args else args)]
    for scale in scales:
        env_cfg = eval_env_cfg(cfg.env)
        env_cfg.domain.friction_scale, env_cfg.domain.kd_scale = (scale, scale), (kd, kd)
        env = make_env(cfg.task, cfg=env_cfg, num_envs=100, seed=1)
        env.curriculum.pin("final")
        obs, _ = env.reset()
        p, n = env.curriculum.params, env.num_envs
        ended = torch.zeros(n, dtype=torch.bool)
        reason = torch.full((n,), -1)
        last = {k: torch.zeros(n, 100) for k in ("v", "att", "w")}  # each episode's last second
        vel, pos = torch.zeros(n, 100, 3), torch.zeros(n, 100, 3)
        for t in range(env.max_episode_length):
            s = env.state
            for k, x in (("v", s.lin_speed), ("att", s.attitude_error), ("w", s.ang_speed)):
                last[k][:, t % 100] = torch.where(ended, last[k][:, t % 100], x)
            for buf, x in ((vel, s.base_lin_vel), (pos, s.base_pos)):
                buf[:, t % 100] = torch.where(ended[:, None], buf[:, t % 100], x)
            obs, _, dones, _ = env.step(deterministic_actions(actor, obs))
            first = dones & ~ended
            reason[first] = env.reason[first]
            ended |= dones
            if bool(ended.all()):
                break
        out = reason == REASONS.index("time_out")
        print(f"friction x{scale}, kd x{kd}: {int((reason == REASONS.index('success')).sum())}/{n} success, "
              f"{int(out.sum())} time-outs; thresholds v {p.lin_vel_min_mps} m/s, att {p.attitude_min_deg} deg, "
              f"w {p.ang_vel_min_radps} rad/s", flush=True)
        if bool(out.any()):
            v, att, w = (last[k][out].mean(dim=1) for k in ("v", "att", "w"))
            print(f"  time-outs, last second's mean: v {v.median():.4f} m/s "
                  f"(over: {int((v > p.lin_vel_min_mps).sum())}),"
                  f" att {torch.rad2deg(att).median():.2f} deg (over: {int((att > p.attitude_min_rad).sum())}),"
                  f" w {w.median():.4f} rad/s (over: {int((w > p.ang_vel_min_radps).sum())})", flush=True)
            v_out = vel[out]
            travel = (pos[out].max(1).values - pos[out].min(1).values).norm(dim=-1)
            print(f"  creep or sway: |mean v| {v_out.mean(1).norm(dim=-1).median():.4f} m/s against mean |v| "
                  f"{v_out.norm(dim=-1).mean(1).median():.4f} m/s, travel {travel.median():.4f} m; mean |v| per base "
                  f"axis {[round(x, 4) for x in v_out.abs().mean((0, 1)).tolist()]}", flush=True)
        env.close()


if __name__ == "__main__":
    main()
