"""What makes a task: its declared MDP, its presets (the whole recipe), its rules, its shipped policy."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from astrostab.config import ConfigError, apply_overrides
from astrostab.envs.config import EnvCfg
from astrostab.envs.env import AstroEnv
from astrostab.envs.spec import MdpSpec, TargetAttitude
from astrostab.tasks.recipes import paper
from astrostab.train.config import TrainCfg


@dataclass(frozen=True)
class Task:
    """One task on the shared robot and capsule: everything that differs between tasks lives here."""

    name: str
    summary: str
    mdp: MdpSpec
    gym_id: str
    cpu: Callable[[], TrainCfg]
    """The task's best recipe (the default preset)."""
    shipped_policy: str | None = None
    """The best policy of the task, relative to astrostab/assets (beside it, its .md card)."""
    teacher: bool = False
    """The task has the teacher stage (astrostab.teacher); without it `teacher.enabled` is refused."""
    extra_presets: dict[str, Callable[[], TrainCfg]] = field(default_factory=dict)
    default_preset: str = "cpu"

    @property
    def target(self) -> TargetAttitude:
        """q_target of eq. (1), as the task's MDP declares it."""
        return self.mdp.target

    @property
    def presets(self) -> dict[str, Callable[[], TrainCfg]]:
        """Preset name -> a fresh TrainCfg: `paper` (Table 8), `cpu` (the best recipe) and the task's own."""
        return {"paper": lambda: paper(self.name), "cpu": self.cpu, **self.extra_presets}

    def train_cfg(self, preset: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> TrainCfg:
        """A fresh, validated TrainCfg of `preset` (default: the task's best recipe) with `key=value` overrides."""
        name = preset or self.default_preset
        if name not in self.presets:
            raise ValueError(f"unknown preset {name!r} for task {self.name!r}; known presets: {sorted(self.presets)}")
        cfg = apply_overrides(self.presets[name](), list(overrides))
        self.check(cfg)
        return cfg

    def check(self, cfg: TrainCfg) -> None:
        """The task's rules on a config, as ConfigErrors naming the key."""
        if cfg.task != self.name:
            raise ConfigError(f"config key 'task' = {cfg.task!r}, but this is task {self.name!r}")
        tc = cfg.teacher
        if tc.enabled and not self.teacher:
            raise ConfigError(f"config key 'teacher.enabled' is true, but task {self.name!r} has no teacher stage")
        if tc.enabled and self.target.mode == "fixed" and tc.feedback_gain == 0.0:
            raise ConfigError(
                f"config key 'teacher.enabled' is true, but task {self.name!r} has a fixed target: its teacher is "
                "the feedback toward that target (with postures per start bin searched under it where teacher.axes "
                "names axes), so teacher.feedback_gain must be > 0"
            )

    def make_env(self, cfg: EnvCfg, num_envs: int, seed: int = 0, device: str = "cpu") -> AstroEnv:
        """The task's batched env (an rsl_rl VecEnv) of env config `cfg`."""
        return AstroEnv(cfg, num_envs=num_envs, mdp=self.mdp, seed=seed, device=device)
