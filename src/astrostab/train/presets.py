"""Training presets: the paper's Table 8 (`paper`) and the 2-core CPU preset (`cpu`, the default).

Every value of `cpu()` that differs from `paper()` is listed, with its reason, in docs/paper-map.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from astrostab.config import ConfigError, bounded, to_dict
from astrostab.tasks import stabilize
from astrostab.tasks.stabilize import StabilizeEnvCfg


@dataclass
class PolicyCfg:
    """Section 3.2 networks: actor 512-256-128, critic 768-256-128, ELU."""

    actor_hidden_dims: tuple[int, ...] = bounded((512, 256, 128), 1, 8192)
    critic_hidden_dims: tuple[int, ...] = bounded((768, 256, 128), 1, 8192)
    activation: Literal["elu", "relu", "tanh", "selu", "lrelu"] = "elu"
    init_std: float = bounded(1.0, 0.0, 10.0, open_lo=True)
    """Initial action noise std (rsl_rl default 1.0; the paper gives none)."""
    final_std: float = bounded(0.0, 0.0, 10.0)
    """0: the std is learned (rsl_rl). > 0: the std is not learned but annealed linearly from `init_std`
    to this over `std_anneal_iterations` (ours): the KL-adaptive learning rate stays near 1e-5, far too
    small for a learned std to move in a CPU-sized run, and low noise is what lets success be seen."""
    std_anneal_iterations: int = bounded(100, 1)
    std_lin_vel_ratio: float = bounded(0.0, 0.0, 1000.0)
    """0: off. > 0: the annealed std is capped at this times the current level's v_min (s/m x action
    units; ours). Noise jitters the torso in proportion to its size, so the noise a level tolerates
    shrinks with its velocity threshold: the shipped exp17 policy at level 9 (v_min 0.01) succeeds 39 % of
    the time at std 0 and 0 % at std 0.2 (`benchmarks/policy_noise_probe.py`; experiments.md, exp19-exp20).
    Needs `final_std` > 0."""
    std_cap_scales_lr: bool = False
    """Ours. Where `std_lin_vel_ratio` caps the std, scale the fixed learning rate by capped / uncapped std,
    so that a step's KL stays what it was before the cap (a Gaussian policy's KL per step grows as
    (lr / std)^2): at std 0.2 -> 0.05 the rate 1e-4 becomes 2.5e-5. exp20 collapsed at std 0.05 with 1e-4,
    exp23 was stable with 3e-5. Needs `std_lin_vel_ratio` > 0 and `ppo.schedule=fixed`."""
    actor_output_gain: float = bounded(1.0, 0.0, 1.0)
    """Ours. Scales the initial weights and bias of the actor's output layer (1: rsl_rl's init). 0: the
    untrained policy's mean is exactly action 0 for every observation, i.e. the action map's centre (the
    brace posture with `actions.residual_center=brace`, which alone succeeds 60-70 % of the time at the
    final level under `env.target_attitude=start`, P5), and PPO learns corrections to it. The output layer's
    own gradient is not zero, so learning starts at once. Used at the start of a run only."""
    obs_normalization: bool = True
    """Running mean/std normalization of observations (rsl_rl EmpiricalNormalization; paper silent)."""
    actor_obs_normalization_until: int = bounded(0, 0)
    """Ours. > 0: the actor's normalizer stops updating after this many samples (rsl_rl's `until`); 0: it
    never stops. Its running statistics move with the curriculum's state distribution, and every move changes
    the policy's output without a gradient step; a frozen actor normalizer rules that out (exp32)."""
    actor_anchor_decay: float = bounded(0.0, 0.0, 1.0)
    """Ours. > 0: after every optimizer step the actor's weights move this fraction of the way back to their
    initial values, theta <- theta - d (theta - theta_0) (decoupled weight decay toward the start, as AdamW
    decays toward 0). With `actor_output_gain=0` the start is the brace. A push that Adam follows step after
    step still moves the policy (up to ~1 / d steps' worth), but a random walk stays within ~sqrt(1 / d)
    steps of the start: exp24-exp33 drifted off the brace however the reward was changed."""

    def check(self, prefix: str) -> None:
        if self.std_lin_vel_ratio > 0.0 and self.final_std == 0.0:
            raise ConfigError(
                f"config key '{prefix}.std_lin_vel_ratio' is {self.std_lin_vel_ratio}, which caps an annealed std, "
                f"so '{prefix}.final_std' must be > 0 (got 0: the std is learned)"
            )
        if self.actor_obs_normalization_until > 0 and not self.obs_normalization:
            raise ConfigError(
                f"config key '{prefix}.actor_obs_normalization_until' is {self.actor_obs_normalization_until}, "
                f"which freezes the actor's normalizer, so '{prefix}.obs_normalization' must be true (got false)"
            )
        if self.std_cap_scales_lr and self.std_lin_vel_ratio == 0.0:
            raise ConfigError(
                f"config key '{prefix}.std_cap_scales_lr' is true, which follows the std cap, "
                f"so '{prefix}.std_lin_vel_ratio' must be > 0 (got 0: no cap)"
            )


@dataclass
class PPOCfg:
    """Eq. (3) and Table 8."""

    num_learning_epochs: int = bounded(2, 1, 100)
    num_mini_batches: int = bounded(4, 1, 4096)
    clip_param: float = bounded(0.2, 0.0, 1.0, open_lo=True)
    """The paper's c1 = 0.8, c2 = 1.2 are the clip bounds 1 - eps, 1 + eps."""
    gamma: float = bounded(0.994, 0.0, 1.0)
    lam: float = bounded(0.9, 0.0, 1.0)
    entropy_coef: float = bounded(0.001, 0.0)
    value_loss_coef: float = bounded(1.0, 0.0)
    use_clipped_value_loss: bool = True
    """rsl_rl's default; the paper does not say. True: each update may move a sample's value by at most
    `clip_param` (0.2) from the rollout's, which with returns of tens (the +130 success) leaves the critic
    far below them for hundreds of iterations (`benchmarks/critic_probe.py`: mean V 1-10 against a mean
    return of 29 at level 21 in exp35/exp37). False: the plain squared error."""
    learning_rate: float = bounded(1e-6, 0.0, 1.0, open_lo=True)
    critic_learning_rate: float = bounded(0.0, 0.0, 1.0)
    """Ours. > 0: the critic steps in its own optimizer group at this fixed rate, and only the actor's group
    follows `learning_rate` and its scaling (`policy.std_cap_scales_lr`, which exists for the actor's KL per
    step and also slowed the critic to ~1.9e-5 in exp35-exp37). 0: one group for both, as rsl_rl builds it.
    Needs `schedule=fixed` (the adaptive schedule writes one rate into every group)."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: float = bounded(0.01, 0.0, open_lo=True)
    max_grad_norm: float = bounded(1.0, 0.0, open_lo=True)
    autocast: Literal["off", "bf16"] = "off"
    """Ours. "bf16": the actor's and critic's MLPs run under torch.autocast in training, in the rollout and in
    the update alike, and hand fp32 back (sampling, log-probs, losses, storage, weights and Adam stay fp32).
    The update sits at the fp32 matmul limit; bf16 halves it where the CPU has bf16 units (AMX,
    AVX512-BF16). Rollout and update share the rounding, so the PPO ratio starts at 1. rsl_rl's own
    `use_mixed_precision` autocasts the update only, against fp32 rollout log-probs: the rounding alone
    (measured mean 0.0008 per action) would put an estimated sqrt(26) x 0.0008 / 0.05 ~ 0.08 into the
    log-ratio at std 0.05, so it is not used. Not bitwise fp32's numerics."""


@dataclass
class RunnerCfg:
    """Rollout size, iterations, seed and I/O cadence."""

    num_envs: int = bounded(4096, 1, 1_000_000)
    num_steps_per_env: int = bounded(60, 1, 10_000)
    max_iterations: int = bounded(3000, 1, 10_000_000)
    save_interval: int = bounded(50, 1)
    """Iterations between numbered checkpoints model_<it>.pt (kept)."""
    latest_interval: int = bounded(1, 0)
    """Iterations between rewrites of the rolling model_latest.pt (0: off); bounds what a crash loses."""
    seed: int = bounded(42, 0, 2**31 - 1)
    torch_threads: int = bounded(0, 0, 512)
    """Threads for the PPO update; 0 means torch's default."""


@dataclass
class TrainCfg:
    """Everything a training run needs; written resolved into the run directory."""

    env: StabilizeEnvCfg = field(default_factory=StabilizeEnvCfg)
    policy: PolicyCfg = field(default_factory=PolicyCfg)
    ppo: PPOCfg = field(default_factory=PPOCfg)
    runner: RunnerCfg = field(default_factory=RunnerCfg)

    def check(self, prefix: str) -> None:
        if self.policy.std_cap_scales_lr and self.ppo.schedule != "fixed":
            raise ConfigError(
                "config key 'policy.std_cap_scales_lr' is true, which scales a fixed learning rate, "
                f"so 'ppo.schedule' must be 'fixed' (got '{self.ppo.schedule}')"
            )
        if self.ppo.critic_learning_rate > 0.0 and self.ppo.schedule != "fixed":
            raise ConfigError(
                "config key 'ppo.critic_learning_rate' is > 0, a fixed rate for the critic, "
                f"so 'ppo.schedule' must be 'fixed' (got '{self.ppo.schedule}')"
            )


def paper() -> TrainCfg:
    """Table 8 exactly: 4096 envs, 60 steps, 2 epochs, lr 1e-6, gamma 0.994, lambda 0.9, entropy 0.001."""
    return TrainCfg(env=stabilize.paper())


def cpu() -> TrainCfg:
    """Sized for a 2-core laptop: fewer envs, a larger learning rate, small annealed noise, 2 ms physics."""
    cfg = TrainCfg(env=stabilize.cpu())
    cfg.runner.num_envs = 256
    cfg.runner.save_interval = 25
    cfg.ppo.learning_rate = 1e-3
    cfg.policy.init_std = 0.3
    cfg.policy.final_std = 0.05
    cfg.policy.std_anneal_iterations = 200
    return cfg


def cpu_start() -> TrainCfg:
    """exp40 and exp41 (`--seed 603`, the shipped start policy): >= 62 % on every eval seed at the final level.

    The cpu preset under `env.target_attitude=start`, started at the brace and at level 9, gated on a success
    cohort, with GAE's lambda at 1 and a critic that fits (unclipped value loss, its own rate 1e-3).

    Ours throughout (docs/paper-map.md, docs/experiments.md exp13-exp41); under the `start` reading the
    open-loop brace alone is the paper's Table 3 (P5), and this preset ends level with it or a little above it.
    """
    cfg = cpu()
    e, p, a = cfg.env, cfg.policy, cfg.ppo
    a.schedule, a.learning_rate, a.lam = "fixed", 3e-4, 1.0
    a.use_clipped_value_loss, a.critic_learning_rate = False, 1e-3
    cfg.runner.num_steps_per_env = 240
    e.target_attitude = "start"
    e.actions.residual_center, e.actions.target_filter = "brace", 0.95
    e.rewards.limb_wall_contact, e.rewards.orientation_fine_exp = 0.5, 4.0
    e.curriculum.reward_gate, e.curriculum.min_success_rate, e.curriculum.start_level = False, 0.5, 9
    p.final_std, p.std_lin_vel_ratio, p.std_cap_scales_lr = 0.2, 5.0, True
    p.actor_output_gain = 0.0
    return cfg


PRESETS = {"paper": paper, "cpu": cpu, "cpu-start": cpu_start}

ADDED_KEYS = (
    "env.rewards.limb_wall_contact",
    "env.curriculum.min_success_rate",
    "runner.latest_interval",
    "policy.final_std",
    "policy.std_anneal_iterations",
    "env.actions.residual_center",
    "env.curriculum.reward_gate",
    "policy.std_lin_vel_ratio",
    "ppo.autocast",
    "env.target_attitude",
    "policy.std_cap_scales_lr",
    "policy.actor_output_gain",
    "policy.actor_obs_normalization_until",
    "env.rewards.action_magnitude",
    "env.rewards.orientation_fine_exp",
    "env.rewards.orientation_fine_width_deg",
    "policy.actor_anchor_decay",
    "ppo.critic_learning_rate",
    "ppo.use_clipped_value_loss",
    "env.compile_mdp",
)
"""Keys added after runs were first saved; a saved config without them loads with their (off) defaults."""


def scheduled_std(cfg: PolicyCfg, iteration: int, lin_vel_min_mps: float | None = None) -> float | None:
    """The action std for `iteration` under the anneal schedule, or None when the std is learned.

    With `std_lin_vel_ratio` > 0 and the current level's `lin_vel_min_mps` given, the std is capped
    at ratio x v_min.
    """
    if cfg.final_std == 0.0:
        return None
    frac = min(1.0, max(0, iteration) / cfg.std_anneal_iterations)
    std = cfg.init_std + (cfg.final_std - cfg.init_std) * frac
    if cfg.std_lin_vel_ratio > 0.0 and lin_vel_min_mps is not None:
        std = min(std, cfg.std_lin_vel_ratio * lin_vel_min_mps)
    return std


def scheduled_learning_rate(cfg: TrainCfg, iteration: int, lin_vel_min_mps: float | None = None) -> float:
    """The fixed learning rate for `iteration`: `ppo.learning_rate`, scaled by capped / uncapped std where
    `policy.std_cap_scales_lr` is on and the level's cap binds."""
    lr = cfg.ppo.learning_rate
    if not cfg.policy.std_cap_scales_lr or lin_vel_min_mps is None:
        return lr
    # the config checks guarantee an annealed std (final_std > 0) with init_std > 0, so both are > 0
    return lr * scheduled_std(cfg.policy, iteration, lin_vel_min_mps) / scheduled_std(cfg.policy, iteration)


def rsl_rl_dict(cfg: TrainCfg) -> dict[str, Any]:
    """The train_cfg dict rsl-rl-lib 5.x's OnPolicyRunner expects (asymmetric actor-critic via obs_groups)."""
    p, a = cfg.policy, cfg.ppo

    def model(hidden: tuple[int, ...], stochastic: bool) -> dict[str, Any]:
        out: dict[str, Any] = {
            "class_name": "rsl_rl.models.MLPModel",
            "hidden_dims": list(hidden),
            "activation": p.activation,
            "obs_normalization": p.obs_normalization,
        }
        if stochastic:
            out["distribution_cfg"] = {
                "class_name": "rsl_rl.modules.distribution:GaussianDistribution",
                "init_std": p.init_std,
                "learn_std": p.final_std == 0.0,
            }
        return out

    ours = ("autocast", "critic_learning_rate")  # applied by astrostab.train.runner.Runner, unknown to rsl_rl
    algorithm = {"class_name": "rsl_rl.algorithms:PPO", **{k: v for k, v in to_dict(a).items() if k not in ours}}
    return {
        "num_steps_per_env": cfg.runner.num_steps_per_env,
        "save_interval": cfg.runner.save_interval,
        "obs_groups": {"actor": ["actor"], "critic": ["critic"]},
        "algorithm": algorithm,
        "actor": model(p.actor_hidden_dims, stochastic=True),
        "critic": model(p.critic_hidden_dims, stochastic=False),
        # the env already rejects non-finite rewards and observations (StabilizeEnv._check_outputs)
        "check_for_nan": False,
    }
