"""Does a world's first episode score like its later ones (research)? The suite counts each batched world's first
episode, the paper protocol 50 episodes in a row in one env; this runs K episodes in a row in each of N batched
worlds and tallies success by episode index.

    PYTHONPATH=src python research/eval/episode_index_probe.py POLICY.pt [--worlds 200] [--k 3] [--seed 1] [--zero]
"""

from __future__ import annotations

import argparse

import torch

from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.train.policy import deterministic_actions, load_policy

SUCCESS = REASONS.index("success")


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--worlds", type=int, default=200)
    ap.add_argument("--k", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--zero", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, _ = load_policy(a.policy)
    env = make_env(cfg.task, cfg=eval_env_cfg(cfg.env), num_envs=a.worlds, seed=a.seed)
    env.curriculum.pin("final")
    obs, _ = env.reset()
    n = a.worlds
    done_k = torch.zeros(n, dtype=torch.long)
    ends = torch.zeros(a.k, len(REASONS), dtype=torch.long)
    zero = torch.zeros(n, env.num_actions)
    while bool((done_k < a.k).any()):
        obs, _, dones, _ = env.step(zero if a.zero else deterministic_actions(actor, obs))
        idx = dones & (done_k < a.k)
        ends.index_put_((done_k[idx], env.reason[idx].long()), torch.ones(int(idx.sum()), dtype=torch.long),
                        accumulate=True)
        done_k += dones.long()
    env.close()
    wins = ends[:, SUCCESS]
    for i in range(a.k):
        print(f"episode {i + 1}: {int(wins[i])} / {n} = {100 * int(wins[i]) / n:.1f} %  ends "
              + ", ".join(f"{REASONS[j]} {int(ends[i, j])}" for j in range(len(REASONS)) if ends[i, j]))


if __name__ == "__main__":
    main()
