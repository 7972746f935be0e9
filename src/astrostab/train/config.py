"""The training config (networks, PPO, runner) and the two recipes every task offers as presets.

`paper` is Table 8 as written; `cpu` is the best recipe found for a 2-core CPU (the default). Every value of
`cpu()` that differs from `paper()` is listed, with its reason, in docs/paper-map.md. Saved configs from older
versions are read by `load_train_cfg`, which fills added keys and drops removed ones left at their defaults.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Literal

from astrostab.config import ConfigError, bounded, from_dict, to_dict
from astrostab.tasks.config import EnvCfg, cpu_env, paper_env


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
    """Ours (issue 20): after PPO, a privileged teacher (one brace offset per bin of the start attitude, found by
    CEM on batched rollouts) distilled into the paper's actor with DAgger. docs/paper-map.md, experiments.md D1."""

    enabled: bool = False
    """Run the stage after PPO's last iteration; the student becomes the run's policy (model_student.pt)."""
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
    actor reads in q_diff and J the braced attitude's response to the offset, identified after the search (0: off)."""
    feedback_damping_s: float = bounded(0.0, 0.0, 100.0)
    """tau: the feedback corrects e + tau w, w the body angular velocity the actor observes (0: proportional only)."""
    loop_refine: bool = False
    """With the feedback on a table searched open loop (task stabilize): after J, each bin whose offset plus the
    feedback wins less than `refine_below` of its held-out starts is searched again with the feedback in the loop."""
    feedback_starts: int = bounded(512, 1, 100_000)
    """Final-level starts on which J is identified (each under its offset and 3 perturbed copies of it)."""
    feedback_std: float = bounded(0.05, 0.0, 1.0, open_lo=True)
    """Std of the identification's perturbations of the offset (action space)."""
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
        from astrostab.tasks import TASKS

        if self.task not in TASKS:
            raise ConfigError(f"config key 'task' = {self.task!r}; allowed values {sorted(TASKS)}")
        fixed = TASKS[self.task].target.mode != "start"
        if self.teacher.enabled and fixed and self.teacher.feedback_gain == 0.0:
            raise ConfigError(
                f"config key 'teacher.enabled' is true, but task {self.task!r} has a fixed target: its teacher is "
                "the feedback toward that target (with postures per start bin searched under it where teacher.axes "
                "names axes), so teacher.feedback_gain must be > 0"
            )
        if self.teacher.loop_refine and (fixed or self.teacher.feedback_gain == 0.0):
            why = "a fixed target's table is searched in the loop already" if fixed else "teacher.feedback_gain is 0"
            raise ConfigError(f"config key 'teacher.loop_refine' is true, but {why}: there is no open-loop table "
                              "to refine with the feedback (set teacher.loop_refine=false)")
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


def paper(task: str = "stabilize") -> TrainCfg:
    """Table 8 exactly: 4096 envs, 60 steps, 2 epochs, lr 1e-6, gamma 0.994, lambda 0.9, entropy 0.001."""
    return TrainCfg(task=task, env=paper_env())


def cpu(task: str = "stabilize") -> TrainCfg:
    """The 2-core recipe: 256 envs started at the brace, small annealed noise capped by the level's v_min,
    GAE's lambda at 1 and a critic that fits (unclipped value loss at its own rate); 75 iterations."""
    cfg = TrainCfg(task=task, env=cpu_env())
    r, p, a = cfg.runner, cfg.policy, cfg.ppo
    r.num_envs, r.num_steps_per_env, r.max_iterations, r.save_interval = 256, 240, 75, 25
    a.schedule, a.learning_rate, a.lam = "fixed", 3e-4, 1.0
    a.use_clipped_value_loss, a.critic_learning_rate = False, 1e-3
    p.init_std, p.final_std, p.std_anneal_iterations = 0.3, 0.2, 200
    p.std_lin_vel_ratio, p.std_cap_scales_lr = 5.0, True
    p.actor_output_gain = 0.0
    t = cfg.teacher
    t.enabled, t.feedback_damping_s = True, 0.3  # FB1
    # D2R: refinement +8 of 150; yaw bins lost to the brace (C4 did not search them)
    t.mirror, t.refine_below, t.axes = True, 0.85, (0, 1)
    if task == "stabilize":
        t.feedback_gain = 1.5  # D6: 134 of 150, D3 126
        t.loop_refine = True  # D9: 141 of 150, D7 138
    else:  # a fixed target: the feedback first, then postures per start bin searched with it (R4)
        t.feedback_gain, t.feedback_starts = 6.0, 1024  # R2
    return cfg


RECIPES = {"paper": paper, "cpu": cpu}
"""The presets every task offers: `recipe(task)` -> TrainCfg."""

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
    "teacher.loop_refine",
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
}
"""Keys removed because no preset used them and their experiments did not help (docs/experiments.md), with
the one value a saved config may still hold for them: that value is what today's code does."""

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


def load_train_cfg(data: dict[str, Any], filled: list[str] | None = None) -> TrainCfg:
    """A TrainCfg from a saved config of any astrostab version: added keys are filled with their defaults,
    removed keys at their one supported value are dropped, and any other value of a removed key is an error."""
    import copy

    data = copy.deepcopy(data)
    found, mode = _pop(data, "env.target_attitude")
    if found:
        if mode not in TARGET_ATTITUDE_TASKS:
            allowed = list(TARGET_ATTITUDE_TASKS)
            raise ConfigError(f"config key 'env.target_attitude' = {mode!r}; allowed values {allowed}")
        data.setdefault("task", TARGET_ATTITUDE_TASKS[mode])
    for key, supported in REMOVED_KEYS.items():
        found, value = _pop(data, key)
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
        # the env already rejects non-finite rewards and observations (StabilizeEnv._check_outputs)
        "check_for_nan": False,
    }
