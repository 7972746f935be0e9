"""First episodes of the scripted baseline (ScriptedTraverse with a searched stroke) at several goal distances.

    PYTHONPATH=src:research/traverse python research/traverse/eval_scripted.py \
        research/traverse/push_oneshot.npz --levels 3 7 11 21
"""

from __future__ import annotations

import argparse

import torch
from scripted import from_file

import astrostab
from astrostab.envs.terminations import REASONS
from astrostab.train.checkpoint import POLICY_KEYS, load_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("params", help="a search's .npz, or 'zero' for the do-nothing policy")
    ap.add_argument("--levels", type=int, nargs="+", default=[3, 7, 11, 15, 21])
    ap.add_argument("--brake", type=float, nargs="+", default=[0.3])
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--set", nargs="*", default=[])
    ap.add_argument("--feedback", action="store_true", help="stabilize.pt's attitude feedback on top")
    a = ap.parse_args()
    torch.set_num_threads(1)
    fb = None
    if a.feedback:
        fb = load_checkpoint("src/astrostab/assets/policies/stabilize.pt", POLICY_KEYS)["teacher_feedback"].float()
    for level in a.levels:
        for brake in a.brake:
            env = astrostab.make_env("traverse", num_envs=a.envs, seed=7, overrides=[
                f"curriculum.start_level={level}", "curriculum.enabled=false", *a.set])
            if a.params == "zero":
                pol = lambda obs: torch.zeros(a.envs, 26)  # noqa: E731
            else:
                pol = from_file(a.params, env.dt, env.cfg.observations.actor_frames, brake_m=brake, feedback=fb)
            obs = env.get_observations()
            ended = torch.zeros(a.envs, dtype=torch.bool)
            reason = torch.full((a.envs,), -1)
            steps = torch.zeros(a.envs)
            d0 = env.state.goal_dist.clone()
            closest = d0.clone()
            for t in range(env.max_episode_length):
                obs, _, dones, _ = env.step(pol(obs))
                closest = torch.where(ended, closest, torch.minimum(closest, env.state.goal_dist))
                first = dones & ~ended
                reason[first] = env.reason[first]
                steps[first] = t + 1
                ended |= dones
                if bool(ended.all()):
                    break
            counts = {r: int((reason == i).sum()) for i, r in enumerate(REASONS) if int((reason == i).sum())}
            win = reason == REASONS.index("success")
            med = float(steps[win].median()) * env.dt if bool(win.any()) else float("nan")
            print(f"level {level:2d} goal {env.curriculum.params.goal_distance_m:.3f} m brake {brake}: "
                  f"success {int(win.sum())}/{a.envs}, median {med:.1f} s, closest mean {float(closest.mean()):.2f} m "
                  f"| {counts}", flush=True)
            env.close()


if __name__ == "__main__":
    main()
