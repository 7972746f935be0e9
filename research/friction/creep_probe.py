"""Time-outs at friction x1.5: a steady creep of the base, or a sway? (research)

    PYTHONPATH=src python research/friction/creep_probe.py
"""

from __future__ import annotations

import torch

from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.train.policy import deterministic_actions, load_policy


@torch.no_grad()
def main() -> None:
    torch.set_num_threads(1)
    actor, cfg, _ = load_policy("src/astrostab/assets/policies/stabilize.pt")
    ec = eval_env_cfg(cfg.env)
    ec.domain.friction_scale = (1.5, 1.5)
    n = 100
    env = make_env(cfg.task, cfg=ec, num_envs=n, seed=1)
    env.curriculum.pin("final")
    obs, _ = env.reset()
    ended, reason = torch.zeros(n, dtype=torch.bool), torch.full((n,), -1)
    vel, pos = torch.zeros(n, 100, 3), torch.zeros(n, 100, 3)  # the last second of each episode
    for t in range(env.max_episode_length):
        s = env.state
        vel[:, t % 100] = torch.where(ended[:, None], vel[:, t % 100], s.base_lin_vel)
        pos[:, t % 100] = torch.where(ended[:, None], pos[:, t % 100], s.base_pos)
        obs, _, dones, _ = env.step(deterministic_actions(actor, obs))
        first = dones & ~ended
        reason[first] = env.reason[first]
        ended |= dones
        if bool(ended.all()):
            break
    out = reason == REASONS.index("time_out")
    v = vel[out]
    travel = (pos[out].max(1).values - pos[out].min(1).values).norm(dim=-1)
    print(f"time-outs {int(out.sum())}: |mean v| {v.mean(1).norm(dim=-1).median():.4f} m/s, mean |v| "
          f"{v.norm(dim=-1).mean(1).median():.4f} m/s, base travel in the last second {travel.median():.4f} m; "
          f"mean |v| per base axis {[round(x, 4) for x in v.abs().mean((0, 1)).tolist()]}")


if __name__ == "__main__":
    main()
