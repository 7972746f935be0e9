"""The training config: networks, PPO, runner and teacher stage (typed, range-checked), with no task logic.

The presets that fill it live with the tasks (`astrostab/tasks/recipes.py` and each task's folder), and a
task's own rules on it are the task's `check`. Saved configs from older versions are read by `load_train_cfg`,
which fills added keys and drops removed ones left at their defaults.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Literal

from astrostab.config import ConfigError, bounded, check_ordered, from_dict, to_dict
from astrostab.envs.config import EnvCfg


@dataclass
class PolicyCfg:
    """Section 3.2 networks: actor 512-256-128, critic 768-256-128, ELU."""

    actor_hidden_dims: tuple[int, ...] = bounded((512, 256, 128), 1, 8192)
    """Section 3.2: actor MLP widths."""
    critic_hidden_dims: tuple[int, ...] = bounded((768, 256, 128), 1, 8192)
    """Section 3.2: critic MLP widths."""
    activation: Literal["elu", "relu", "tanh", "selu", "lrelu"] = "elu"
    """Section 3.2: ELU."""
    init_std: float = bounded(1.0, 0.0, 10.0, open_lo=True)
    """Initial action noise std (rsl_rl default 1.0; the paper gives none)."""
    final_std: float = bounded(0.0, 0.0, 10.0)
    """0: the std is learned (rsl_rl). > 0 (ours): not learned but annealed linearly from `init_std` to this
    over `std_anneal_iterations`."""
    std_anneal_iterations: int = bounded(100, 1)
    """Iterations over which the std goes from `init_std` to `final_std`."""
    std_lin_vel_ratio: float = bounded(0.0, 0.0, 1000.0)
    """Ours. > 0: the annealed std is capped at this times the current level's v_min (s/m x action units),
    because noise jitters the torso in proportion to its size. Needs `final_std` > 0."""
    std_cap_scales_lr: bool = False
    """Ours. Where `std_lin_vel_ratio` caps the std, scale the fixed learning rate by capped / uncapped std, so
    that a step's KL stays what it was before the cap. Needs `std_lin_vel_ratio` > 0 and `ppo.schedule=fixed`."""
    actor_output_gain: float = bounded(1.0, 0.0, 1.0)
    """Ours. Scales the initial weights and bias of the actor's output layer (1: rsl_rl's init); 0 starts the
    policy's mean at action 0, the action map's centre, and PPO learns corrections to it."""
    obs_normalization: bool = True
    """Running mean/std normalization of observations (rsl_rl EmpiricalNormalization; paper silent)."""

    def check(self, prefix: str) -> None:
        if self.std_lin_vel_ratio > 0.0 and self.final_std == 0.0:
            raise ConfigError(
                f"config key '{prefix}.std_lin_vel_ratio' is {self.std_lin_vel_ratio}, which caps an annealed std, "
                f"so '{prefix}.final_std' must be > 0 (got 0: the std is learned)"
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
    """Table 8: passes over each rollout."""
    num_mini_batches: int = bounded(4, 1, 4096)
    """Mini-batches per epoch."""
    clip_param: float = bounded(0.2, 0.0, 1.0, open_lo=True)
    """The paper's c1 = 0.8, c2 = 1.2 are the clip bounds 1 - eps, 1 + eps."""
    gamma: float = bounded(0.994, 0.0, 1.0)
    """Table 8: discount."""
    lam: float = bounded(0.9, 0.0, 1.0)
    """Table 8: GAE lambda."""
    entropy_coef: float = bounded(0.001, 0.0)
    """Table 8: entropy bonus."""
    value_loss_coef: float = bounded(1.0, 0.0)
    """Weight of the value loss."""
    use_clipped_value_loss: bool = True
    """rsl_rl's default (the paper is silent): an update moves a sample's value by at most `clip_param`.
    False: the plain squared error."""
    learning_rate: float = bounded(1e-6, 0.0, 1.0, open_lo=True)
    """Table 8: Adam learning rate (the actor's, where the critic has its own)."""
    critic_learning_rate: float = bounded(0.0, 0.0, 1.0)
    """Ours. > 0: the critic steps in its own optimizer group at this fixed rate, and only the actor's group
    follows `learning_rate` and its scaling; 0: one group for both, as rsl_rl builds it. Needs `schedule=fixed`."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """`adaptive`: rsl_rl's KL-driven rate; `fixed`: the rate as set."""
    desired_kl: float = bounded(0.01, 0.0, open_lo=True)
    """KL target of the adaptive schedule."""
    max_grad_norm: float = bounded(1.0, 0.0, open_lo=True)
    """Gradient-norm clip."""


@dataclass
class RunnerCfg:
    """Rollout size, iterations, seed and I/O cadence."""

    num_envs: int = bounded(4096, 1, 1_000_000)
    """Parallel environments (Table 8: 4096)."""
    num_steps_per_env: int = bounded(60, 1, 10_000)
    """Rollout length per iteration (Table 8: 60)."""
    max_iterations: int = bounded(3000, 1, 10_000_000)
    """Iterations of the run."""
    save_interval: int = bounded(50, 1)
    """Iterations between numbered checkpoints model_<it>.pt (kept)."""
    latest_interval: int = bounded(1, 0)
    """Iterations between rewrites of the rolling model_latest.pt (0: off); bounds what a crash loses."""
    seed: int = bounded(42, 0, 2**31 - 1)
    """Seed of torch, numpy and the start sampler."""
    torch_threads: int = bounded(0, 0, 512)
    """Threads for the PPO update; 0 means torch's default."""
    device: str = "cpu"
    """Torch device of the env's MDP, the policy and PPO: `cpu`, `cuda` or `cuda:N` (a GPU needs
    env.sim.backend=warp); under torchrun each process takes cuda:LOCAL_RANK."""

    def check(self, prefix: str) -> None:
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            raise ConfigError(f"config key '{prefix}.device' = {self.device!r}; allowed: 'cpu', 'cuda', 'cuda:N'")


@dataclass
class TeacherCfg:
    """Ours: after PPO, a privileged teacher (one brace offset per bin of the start attitude, found by CEM on
    batched rollouts, plus an attitude feedback) distilled into the paper's actor with DAgger (docs/paper-map.md)."""

    enabled: bool = False
    """Run the stage after PPO's last iteration; the student becomes the run's policy (model_student.pt)."""
    scale: float = bounded(1.0, 0.0, 1.0, open_lo=True)
    """Fraction of the stage's sizes to run (bins, starts, candidates, rounds, DAgger); 1 is the recipe.
    `astrostab train` sets it to the share of the preset's PPO budget that a smaller run asks for."""
    axes: tuple[int, ...] = bounded((0, 1, 2), 0, 2)
    """Start rotation axes searched (0 roll, 1 pitch, 2 yaw); a bin of an axis not searched keeps the brace."""
    bin_deg: float = bounded(5.0, 0.5, 90.0)
    """Width of an attitude bin; bins span the final level's Euler range."""
    pool: int = bounded(6000, 1, 1_000_000)
    """Final-level starts drawn for the search (each bin samples its rounds' starts from them)."""
    population: int = bounded(16, 2, 4096)
    """CEM candidates per round (candidate 0 is the current mean)."""
    starts_per_candidate: int = bounded(16, 1, 4096)
    """Starts each candidate is held on per round (the same starts for every candidate)."""
    rounds: int = bounded(8, 1, 1000)
    """CEM rounds per bin."""
    elite: int = bounded(4, 1, 4096)
    """Candidates whose mean and std the next round samples around."""
    init_std: float = bounded(0.2, 0.0, 10.0, open_lo=True)
    """Std of the first round's offsets (action space)."""
    min_std: float = bounded(0.02, 0.0, 10.0)
    """Floor of the CEM std."""
    validation_starts: int = bounded(64, 0, 100_000)
    """Starts of a bin held out from its search, on which its offset must beat the brace to be kept (0: no check)."""
    refine_below: float = bounded(0.0, 0.0, 1.0)
    """A bin whose offset wins less than this share of its held-out starts is searched again from it, with
    `refine_rounds` rounds of `refine_starts` starts per candidate, and keeps the result if it wins more (0: off)."""
    refine_rounds: int = bounded(6, 1, 1000)
    """CEM rounds of a refinement."""
    refine_starts: int = bounded(32, 1, 4096)
    """Starts each candidate is held on per refinement round."""
    mirror: bool = False
    """After the search, a roll or yaw bin keeps the mirror image of its partner bin's offset (the angle negated)
    where that wins more of its held-out starts: a second, free candidate from a mirror-symmetric robot."""
    feedback_gain: float = bounded(0.0, 0.0, 100.0)
    """k of the teacher's attitude feedback: it adds -k pinv(J) e to its bin's offset, e the attitude error the
    actor reads in q_diff and J the braced attitude's response to the offset, identified under the brace before
    the postures are searched with the feedback in the loop (0: off, postures searched open loop)."""
    feedback_damping_s: float = bounded(0.0, 0.0, 100.0)
    """tau: the feedback corrects e + tau w, w the body angular velocity the actor observes (0: proportional only)."""
    feedback_starts: int = bounded(512, 1, 100_000)
    """Final-level starts on which J is identified (each under the brace and 3 perturbed copies of it)."""
    feedback_std: float = bounded(0.05, 0.0, 1.0, open_lo=True)
    """Std of the identification's perturbations of the offset (action space)."""
    dagger_delay_steps: tuple[int, int] = bounded((0, 0), 0, 10)
    """Action delay (policy steps) that DAgger's worlds draw, U{lo, ..., hi} per world, where hi > 0 (the search
    stays on the model it was given); 0, 0: DAgger's worlds draw the env's own `env.domain.action_delay_steps`."""
    dagger_friction_scale: tuple[float, float] = bounded((1.0, 1.0), 0.0, 10.0)
    """Sliding-friction scale that DAgger's worlds draw, U(lo, hi) per world at each reset, where it is not (1, 1)
    (the search and its teacher stay on the nominal model): the student sees the states a less grippy capsule
    leads to, labelled by the nominal teacher; 1, 1: DAgger's worlds keep `env.domain.friction_scale`."""
    delay_feedback_scale: tuple[float, ...] = bounded((), 0.0, 10.0)
    """Privileged, as the start attitude: a world whose drawn delay is k >= 1 policy steps is taught with the
    feedback times the k-th entry (the last for longer delays), since a delay undoes a high-gain correction
    (docs/experiments.md, CTX1); (): the feedback ignores the delay."""
    delay_feedback_damping_s: tuple[float, ...] = bounded((), 0.0, 100.0)
    """tau of that feedback, per delay step as `delay_feedback_scale` (same length)."""
    dagger_rounds: int = bounded(8, 0, 1000)
    """Student rollouts after the teacher's (round 0); each is labelled by the teacher and added."""
    dagger_envs: int = bounded(128, 1, 1_000_000)
    """Envs of a DAgger rollout."""
    dagger_steps: int = bounded(600, 1, 100_000)
    """Env steps of a DAgger rollout."""
    sample_every: int = bounded(2, 1, 1000)
    """Keep every n-th step of a rollout as a training sample."""
    epochs: int = bounded(4, 1, 1000)
    """Passes over all samples so far after each round."""
    learning_rate: float = bounded(3e-4, 0.0, 1.0, open_lo=True)
    """Adam rate of the regression (the actor's mean on the teacher's action, MSE)."""
    batch_size: int = bounded(512, 1, 1_000_000)
    """Samples per gradient step."""

    def check(self, prefix: str) -> None:
        if len(self.delay_feedback_scale) != len(self.delay_feedback_damping_s):
            raise ConfigError(
                f"config keys '{prefix}.delay_feedback_scale' and '{prefix}.delay_feedback_damping_s' need one entry "
                f"per delay step each, got {len(self.delay_feedback_scale)} and {len(self.delay_feedback_damping_s)}"
            )
        check_ordered(self, prefix, ("dagger_delay_steps", "dagger_friction_scale"))
        if self.elite > self.population:
            raise ConfigError(
                f"config key '{prefix}.elite' = {self.elite} must not exceed '{prefix}.population' = {self.population}"
            )


@dataclass
class TrainCfg:
    """Everything a training run needs; written resolved into the run directory."""

    task: str = "stabilize"
    """The task (astrostab.tasks.TASKS): `stabilize` holds the start attitude, `reorient` the upright one."""
    env: EnvCfg = field(default_factory=EnvCfg)
    policy: PolicyCfg = field(default_factory=PolicyCfg)
    ppo: PPOCfg = field(default_factory=PPOCfg)
    runner: RunnerCfg = field(default_factory=RunnerCfg)
    teacher: TeacherCfg = field(default_factory=TeacherCfg)

    def check(self, prefix: str) -> None:
        """Rules across sections; a task's own rules are its `Task.check`."""
        if self.runner.device != "cpu" and self.env.sim.backend == "rollout":
            raise ConfigError(
                f"config key 'runner.device' = {self.runner.device!r} needs 'env.sim.backend' = 'warp' "
                "(the rollout backend steps native MuJoCo on CPU threads)"
            )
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


ADDED_KEYS = (
    "env.rewards.limb_wall_contact",
    "env.curriculum.min_success_rate",
    "runner.latest_interval",
    "policy.final_std",
    "policy.std_anneal_iterations",
    "env.actions.residual_center",
    "env.curriculum.reward_gate",
    "policy.std_lin_vel_ratio",
    "policy.std_cap_scales_lr",
    "policy.actor_output_gain",
    "ppo.critic_learning_rate",
    "ppo.use_clipped_value_loss",
    "env.compile_mdp",
    "env.sim.backend",
    "task",
    "runner.device",
    "teacher",
    "teacher.mirror",
    "teacher.refine_below",
    "teacher.refine_rounds",
    "teacher.refine_starts",
    "teacher.feedback_gain",
    "teacher.feedback_damping_s",
    "teacher.feedback_starts",
    "teacher.feedback_std",
    "teacher.scale",
    "env.domain",
    "env.randomization.tilt_axis",
    "env.goal",
    "env.observations.goal",
    "env.curriculum.goal_distance_init_m",
    "env.curriculum.goal_distance_max_m",
    "env.curriculum.goal_distance_step_m",
    "env.rewards.goal_progress",
    "teacher.dagger_delay_steps",
    "teacher.delay_feedback_scale",
    "teacher.delay_feedback_damping_s",
    "teacher.dagger_friction_scale",
)
"""Keys added after runs were first saved; a saved config without them loads with their (off) defaults."""

REMOVED_KEYS: dict[str, Any] = {
    "env.rewards.action_magnitude": 0.0,
    "env.terminations.ang_vel_judge": "window_mean",
    "policy.actor_obs_normalization_until": 0,
    "policy.actor_anchor_decay": 0.0,
    "ppo.autocast": "off",
    "env.target_quat": [1.0, 0.0, 0.0, 0.0],
    "env.rewards.orientation_fine_exp": 0.0,
    "env.rewards.orientation_fine_width_deg": 5.0,
    "policy.noise_hold_steps": 1,
    "teacher.loop_refine": False,
    "teacher.order": {"task", "feedback_first"},
}
"""Keys removed because no preset used them and their experiments did not help (docs/experiments.md), with
the one value (or set of values) a saved config may still hold for them: what today's code does."""

TARGET_ATTITUDE_TASKS = {"start": "stabilize", "fixed": "reorient"}
"""`env.target_attitude` of configs saved before tasks existed: which task that reading now is."""


def _pop(data: dict[str, Any], dotted: str) -> tuple[bool, Any]:
    *path, last = dotted.split(".")
    node = data
    for part in path:
        node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            return False, None
    return (True, node.pop(last)) if last in node else (False, None)


PHYSICS_BEFORE_KEYS = {"env.sim.cone": "pyramidal"}
"""Added keys that change the physics: a config saved before one existed trained on the value it names here
(what the code did then), not on today's default."""


def load_train_cfg(data: dict[str, Any], filled: list[str] | None = None) -> TrainCfg:
    """A TrainCfg from a saved config of any astrostab version: added keys are filled with their defaults (those
    of PHYSICS_BEFORE_KEYS with the value the run had), removed keys at their one supported value are dropped, and
    any other value of a removed key is an error."""
    import copy

    data = copy.deepcopy(data)
    for dotted, before in PHYSICS_BEFORE_KEYS.items():
        *path, last = dotted.split(".")
        node = data
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.setdefault(last, before)
    found, mode = _pop(data, "env.target_attitude")
    if found:
        if mode not in TARGET_ATTITUDE_TASKS:
            allowed = list(TARGET_ATTITUDE_TASKS)
            raise ConfigError(f"config key 'env.target_attitude' = {mode!r}; allowed values {allowed}")
        data.setdefault("task", TARGET_ATTITUDE_TASKS[mode])
    for key, supported in REMOVED_KEYS.items():
        found, value = _pop(data, key)
        if isinstance(supported, set):
            same = value in supported
        else:
            same = list(value) == supported if isinstance(value, list | tuple) else value == supported
        if found and not same:
            raise ConfigError(
                f"config key '{key}' = {value!r} was removed (only {supported!r}, what the code now does, loads); "
                "see docs/experiments.md"
            )
    return from_dict(TrainCfg, data, filled=filled, fillable=ADDED_KEYS)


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


def scheduled_learning_rate(
    cfg: PolicyCfg, learning_rate: float, iteration: int, lin_vel_min_mps: float | None = None
) -> float:
    """The fixed actor rate for `iteration`: `learning_rate`, scaled by capped / uncapped std where
    `std_cap_scales_lr` is on and the level's cap binds."""
    if not cfg.std_cap_scales_lr or lin_vel_min_mps is None:
        return learning_rate
    # the config checks guarantee an annealed std (final_std > 0) with init_std > 0, so both are > 0
    return learning_rate * scheduled_std(cfg, iteration, lin_vel_min_mps) / scheduled_std(cfg, iteration)


STD_SCHEDULE_KEYS = ("init_std", "final_std", "std_anneal_iterations", "std_lin_vel_ratio", "std_cap_scales_lr")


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

    algorithm = {
        "class_name": "astrostab.train.ppo:AstroPPO",  # rsl_rl's PPO with our departures, each a key below
        **to_dict(a),
        "actor_output_gain": p.actor_output_gain,
        "std_schedule": {k: getattr(p, k) for k in STD_SCHEDULE_KEYS} if p.final_std > 0.0 else None,
    }
    return {
        "num_steps_per_env": cfg.runner.num_steps_per_env,
        "save_interval": cfg.runner.save_interval,
        "obs_groups": {"actor": ["actor"], "critic": ["critic"]},
        "algorithm": algorithm,
        "actor": model(p.actor_hidden_dims, stochastic=True),
        "critic": model(p.critic_hidden_dims, stochastic=False),
        # the env already rejects non-finite rewards and observations (AstroEnv._check_outputs)
        "check_for_nan": False,
    }
