"""astrostab's departures from PPO as an rsl_rl algorithm subclass, named in the config (`algorithm.class_name`).

Each departure is a config key (docs/paper-map.md): a critic at its own fixed rate, an actor whose output layer
starts scaled (0: at the action map's centre), and an action std annealed and capped by the level's v_min.
"""

from __future__ import annotations

import torch
from rsl_rl.algorithms import PPO

from astrostab.train.config import PolicyCfg, scheduled_learning_rate, scheduled_std


class AstroPPO(PPO):
    """rsl_rl PPO plus `critic_learning_rate`, `actor_output_gain` and `std_schedule` (see TrainCfg)."""

    def __init__(
        self,
        *args,
        critic_learning_rate: float = 0.0,
        actor_output_gain: float = 1.0,
        std_schedule: dict | None = None,
        **kwargs,
    ) -> None:
        super().__init__(*args, **kwargs)
        self.critic_learning_rate = critic_learning_rate
        self.std_policy = PolicyCfg(**std_schedule) if std_schedule else None  # None: rsl_rl learns the std
        self.base_learning_rate = self.learning_rate  # the fixed rate the std cap scales
        if actor_output_gain != 1.0:  # a resumed run loads its weights over this
            with torch.no_grad():
                out = self.actor.mlp[-1]
                out.weight.mul_(actor_output_gain)
                out.bias.mul_(actor_output_gain)
        if critic_learning_rate > 0.0:  # two groups: actor (scheduled rate), critic (its own)
            self.optimizer = type(self.optimizer)(
                [{"params": list(self.actor.parameters())},
                 {"params": list(self.critic.parameters()), "lr": critic_learning_rate}],
                lr=self.learning_rate,
            )

    def set_learning_rate(self, lr: float) -> None:
        """The actor's rate (and the critic's, unless it has its own group), as rsl_rl logs it."""
        self.learning_rate = lr
        critic = self.critic_learning_rate or lr
        for group, rate in zip(self.optimizer.param_groups, (lr, critic), strict=False):  # 1 or 2 groups
            group["lr"] = rate

    def apply_schedule(self, iteration: int, lin_vel_min_mps: float) -> None:
        """Set the std of `iteration`'s rollout (policy.final_std's anneal, capped by the level's v_min) and the
        actor's rate that follows the cap (policy.std_cap_scales_lr); no-op for a learned std."""
        policy = self.std_policy
        std = None if policy is None else scheduled_std(policy, iteration, lin_vel_min_mps)
        if std is None:
            return
        with torch.no_grad():
            self.actor.distribution.std_param.fill_(std)
        if policy.std_cap_scales_lr:
            self.set_learning_rate(scheduled_learning_rate(policy, self.base_learning_rate, iteration, lin_vel_min_mps))
