"""`astrostab train ...` with the actor's observation normaliser frozen (research): a student distilled under
PPO's normaliser of its last iteration sees the same inputs while PPO fine-tunes it (reorient's recipe runs one
PPO iteration at level 9, so a running normaliser would move to the final level's states and away from the
student's). The critic's normaliser still updates.

    PYTHONPATH=src python research/robust/finetune_frozen.py train --task reorient --resume RUN ...
"""

from __future__ import annotations

import sys

import rsl_rl.algorithms.ppo as ppo_mod

from astrostab.cli import main

_process = ppo_mod.PPO.process_env_step


def _frozen_actor_normaliser(self, *args, **kwargs):
    self.actor.update_normalization = lambda obs: None
    return _process(self, *args, **kwargs)


ppo_mod.PPO.process_env_step = _frozen_actor_normaliser

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
