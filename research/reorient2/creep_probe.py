"""Why `reorient`'s episodes time out (research): for each time-out, what the limbs touch and how the base moves in
its last second, and whether a longer episode would have ended it (the same starts under 2x the episode length).

    PYTHONPATH=src python research/reorient2/creep_probe.py POLICY.pt [--teacher] [--episodes 200] [--long 2.0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import file_teacher  # noqa: E402

from astrostab.envs.terminations import REASONS  # noqa: E402
from astrostab.eval.protocol import eval_env_cfg  # noqa: E402
from astrostab.tasks import make_env  # noqa: E402
from astrostab.train.policy import deterministic_actions  # noqa: E402

TIME_OUT, SUCCESS = REASONS.index("time_out"), REASONS.index("success")


@torch.no_grad()
def first_episodes(path: str, teacher: bool, n: int, length_scale: float) -> dict[str, torch.Tensor]:
    """Each of n first episodes (seed 1, final level): its end reason and step, and its last second's means."""
    actor, cfg, table, _, _ = file_teacher(path)
    env_cfg = eval_env_cfg(cfg.env)
    env_cfg.terminations.episode_length_steps = round(env_cfg.terminations.episode_length_steps * length_scale)
    env = make_env(cfg.task, cfg=env_cfg, num_envs=n, seed=1)
    env.curriculum.pin("final")
    obs, _ = env.reset()
    ended, reason, end_step = torch.zeros(n, dtype=torch.bool), torch.full((n,), -1), torch.zeros(n)
    w = 50  # policy steps in a second
    keys = ("lin_speed", "attitude_error", "ang_speed", "walls", "force")
    last = {k: torch.zeros(n, w) for k in keys}
    for t in range(env.max_episode_length):
        s = env.state
        now = (s.lin_speed, s.attitude_error, s.ang_speed, s.limb_wall.sum(-1), s.limb_force.sum(-1))
        for k, x in zip(keys, now, strict=True):
            last[k][:, t % w] = torch.where(ended, last[k][:, t % w], x)
        act = table.act(s, env.start_quat) if teacher else deterministic_actions(actor, obs)
        obs, _, dones, _ = env.step(act)
        first = dones & ~ended
        reason[first], end_step[first] = env.reason[first], t + 1
        ended |= dones
        if bool(ended.all()):
            break
    env.close()
    return {"reason": reason, "end_step": end_step, **{k: v.mean(1) for k, v in last.items()},
            "length": torch.tensor(env.max_episode_length)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--teacher", action="store_true")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--long", type=float, default=2.0)
    a = ap.parse_args()
    torch.set_num_threads(1)
    base = first_episodes(a.policy, a.teacher, a.episodes, 1.0)
    r = base["reason"]
    out, won = r == TIME_OUT, r == SUCCESS
    who = "teacher" if a.teacher else "student"
    print(f"{who}: {int(won.sum())}/{a.episodes} won, {int(out.sum())} time-outs, ends "
          f"{ {REASONS[i]: int((r == i).sum()) for i in range(len(REASONS)) if int((r == i).sum())} }")
    steps = base["end_step"][won]
    print(f"  wins end at step median {steps.median():.0f}, 90th percentile {steps.quantile(0.9):.0f}, "
          f"after 80 % of the episode: {int((steps > 0.8 * base['length']).sum())} of {int(won.sum())}")
    for name, m in (("time-outs", out), ("wins", won)):
        if bool(m.any()):
            print(f"  {name}, last second: v {base['lin_speed'][m].median():.4f} m/s, "
                  f"att {torch.rad2deg(base['attitude_error'][m]).median():.2f} deg, "
                  f"w {base['ang_speed'][m].median():.4f} rad/s, limbs on walls {base['walls'][m].mean():.2f} of 4 "
                  f"(none: {int((base['walls'][m] < 0.5).sum())}), contact force {base['force'][m].median():.1f} N")
    if a.long > 1.0 and bool(out.any()):
        long = first_episodes(a.policy, a.teacher, a.episodes, a.long)
        lr = long["reason"]
        same = bool((lr[~out] == r[~out]).all())
        print(f"  at {a.long}x the episode: of the {int(out.sum())} time-outs {int((lr[out] == SUCCESS).sum())} win, "
              f"{int((lr[out] == TIME_OUT).sum())} time out again (the other episodes end as before: {same}); "
              f"their wins end at step median {long['end_step'][out & (lr == SUCCESS)].median():.0f}")


if __name__ == "__main__":
    main()
