"""The perturbation suite (ours): a policy and the do-nothing policy under named model errors, at the final level.

Each condition is a set of `env.*` overrides (envs/config.py `DomainCfg`, `RandomizationCfg.tilt_axis`) applied on
the checkpoint's own env config. Per condition and seed, `episodes` worlds of one batched env each run their first
episode from the seed's starts (the same starts for the policy and the do-nothing policy), deterministic actions;
success rates come with Wilson 95 % intervals, and `--record` writes each episode as `astrostab eval --record` does.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from astrostab.config import apply_overrides
from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.train.config import TrainCfg
from astrostab.train.policy import deterministic_actions

NOISE = ("domain.noise_joint_pos_rad=0.01", "domain.noise_joint_vel_radps=0.1", "domain.noise_ang_vel_radps=0.02",
         "domain.noise_euler_rad=0.01", "domain.noise_q_diff=0.005")
"""The suite's observation noise (ours): encoder, differentiated-encoder, gyro and attitude-estimate sized."""


@dataclass(frozen=True)
class Condition:
    """A named perturbation: `env.*` overrides (without the `env.` prefix), or `delay_ms` turned into steps."""

    name: str
    overrides: tuple[str, ...] = ()
    delay_ms: float = 0.0

    def env_overrides(self, dt: float) -> list[str]:
        out = list(self.overrides)
        if self.delay_ms:
            steps = self.delay_ms / 1000.0 / dt
            if abs(steps - round(steps)) > 1e-6:
                raise ValueError(f"condition {self.name!r}: {self.delay_ms} ms is not a whole number of "
                                 f"{dt * 1000:g} ms policy steps")
            out.append(f"domain.action_delay_steps={round(steps)},{round(steps)}")
        return out


SUITE = (
    Condition("nominal"),
    Condition("tilt about a random axis", ("randomization.tilt_axis=random",)),
    Condition("mass x0.85", ("domain.mass_scale=0.85,0.85",)),
    Condition("mass x1.15", ("domain.mass_scale=1.15,1.15",)),
    Condition("friction x0.5", ("domain.friction_scale=0.5,0.5",)),
    Condition("friction x1.5", ("domain.friction_scale=1.5,1.5",)),
    Condition("kp x0.8", ("domain.kp_scale=0.8,0.8",)),
    Condition("kp x1.2", ("domain.kp_scale=1.2,1.2",)),
    Condition("delay 10 ms", delay_ms=10.0),
    Condition("delay 20 ms", delay_ms=20.0),
    Condition("observation noise", NOISE),
    Condition("push 0.2 m/s in the first 2 s", ("domain.push_mps=0.2,0.2", "domain.push_window_s=0,2")),
)
"""The named conditions of `astrostab robustness` (issue "robust beyond the training model")."""

FRICTION_SWEEP = (0.3, 0.5, 0.7, 1.0, 1.5)
PUSH_SWEEP = (0.0, 0.1, 0.2, 0.3, 0.4)


def sweep_conditions() -> list[Condition]:
    """The sweep plot's conditions: success against the friction scale and against the push size."""
    out = [Condition(f"friction x{f:g}", (f"domain.friction_scale={f},{f}",)) for f in FRICTION_SWEEP]
    out += [Condition(f"push {p:g} m/s", (f"domain.push_mps={p},{p}", "domain.push_window_s=0,2"))
            for p in PUSH_SWEEP]
    return out


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for z = 1.96)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def condition_cfg(cfg: TrainCfg, cond: Condition, dt: float) -> TrainCfg:
    """The checkpoint's config on the nominal model (its training randomization dropped) with the condition's env
    overrides (scaled from its own values)."""
    base = copy.deepcopy(cfg)
    base.env = eval_env_cfg(cfg.env)
    return apply_overrides(base, [f"env.{o}" for o in cond.env_overrides(dt)])


_KEYS = ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "joint_pos")


@torch.no_grad()
def first_episodes(cfg: TrainCfg, actor, seed: int, episodes: int, record_dir: Path | None = None) -> dict:
    """`episodes` worlds of one env (seed `seed`, final level) each run their first episode under `actor`
    (None: do nothing) on `cfg`'s model as given (`condition_cfg` makes it); returns eval's per-seed counts, and
    with `record_dir` one .npz per episode."""
    env = make_env(cfg.task, cfg=eval_env_cfg(cfg.env, nominal=False), num_envs=episodes, seed=seed)
    try:
        env.curriculum.pin("final")
        env.keep_final_obs = record_dir is not None
        obs, _ = env.reset()
        n, s = env.num_envs, env.state
        ended = torch.zeros(n, dtype=torch.bool)
        reason = torch.full((n,), -1, dtype=torch.long)
        end_step = torch.zeros(n, dtype=torch.long)
        target = s.target_quat.clone()
        rows: list[list[np.ndarray]] = []

        def snap(state: dict | None = None) -> None:
            src = state if state is not None else {k: getattr(s, k) for k in _KEYS}
            rows.append([src[k].numpy().copy() for k in _KEYS])

        if record_dir is not None:
            snap()
        zero = torch.zeros(n, env.num_actions)
        for t in range(env.max_episode_length):
            obs, _, dones, extras = env.step(zero if actor is None else deterministic_actions(actor, obs))
            new = dones & ~ended
            reason[new] = env.reason[new]
            end_step[new] = t + 1
            if record_dir is not None:  # a world that ended now: its terminal state, not its next episode's start
                snap()
                if bool(dones.any()):
                    ids = dones.nonzero().squeeze(-1).numpy()
                    for i, k in enumerate(_KEYS):
                        rows[-1][i][ids] = extras["final_state"][k].numpy()
            ended |= dones
            if bool(ended.all()):
                break
        counts = dict.fromkeys(REASONS, 0)
        for r in reason.tolist():
            counts[REASONS[r] if r >= 0 else "time_out"] += 1
        if record_dir is not None:
            record_dir.mkdir(parents=True, exist_ok=True)
            stacked = [np.stack([row[i] for row in rows]) for i in range(len(_KEYS))]
            for w in range(n):
                k = int(end_step[w]) + 1
                name = REASONS[int(reason[w])] if reason[w] >= 0 else "time_out"
                np.savez(record_dir / f"episode_{w:03d}.npz", t=np.arange(k) * env.dt,
                         **{key: arr[:k, w] for key, arr in zip(_KEYS, stacked, strict=True)},
                         target_quat=target[w].numpy(), success=np.bool_(name == "success"), reason=np.str_(name))
        return {"episodes": n, "successes": counts["success"], "success_rate": counts["success"] / n,
                "reasons": counts}
    finally:
        env.close()


def estimate_s(cfg: TrainCfg, episodes: int, steps: int = 10, settle: int = 40) -> float:
    """Upper bound of one batched run: a full episode's steps at the step time of an env of `episodes` worlds,
    timed once the final level's starts are braced (the first free-floating steps cost half as much)."""
    env = make_env(cfg.task, cfg=eval_env_cfg(cfg.env), num_envs=episodes, seed=0)
    try:
        env.curriculum.pin("final")
        env.reset()
        zero = torch.zeros(episodes, env.num_actions)
        for _ in range(settle):
            env.step(zero)
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(zero)
        return (time.perf_counter() - t0) / steps * env.max_episode_length * 1.3  # the actor's forward pass
    finally:
        env.close()


def _summary(per_seed: dict[str, dict]) -> dict:
    wins = sum(r["successes"] for r in per_seed.values())
    total = sum(r["episodes"] for r in per_seed.values())
    lo, hi = wilson(wins, total)
    return {"successes": wins, "episodes": total, "success_rate": wins / total, "ci95": [lo, hi], "seeds": per_seed}


def run_suite(cfg: TrainCfg, actor, conditions: list[Condition], seeds: tuple[int, ...], episodes: int,
              record_dir: Path | None = None, log: Callable[[str], None] = print) -> dict:
    """Every condition for the policy and the do-nothing policy: the --json document."""
    torch.set_num_threads(1)
    dt = cfg.env.sim.timestep_s * cfg.env.sim.substeps
    out: dict = {"task": cfg.task, "level": "final", "episodes_per_seed": episodes, "seeds": list(seeds),
                 "conditions": {}}
    t0 = time.time()
    for i, cond in enumerate(conditions):
        ccfg = condition_cfg(cfg, cond, dt)
        entry: dict = {"overrides": [f"env.{o}" for o in cond.env_overrides(dt)]}
        for policy, a in (("trained", actor), ("zero", None)):
            per_seed = {}
            for seed in seeds:
                sub = None if record_dir is None else record_dir / _slug(cond.name) / policy / f"seed_{seed}"
                per_seed[str(seed)] = first_episodes(ccfg, a, seed, episodes, sub)
            entry[policy] = _summary(per_seed)
        out["conditions"][cond.name] = entry
        tr, zr = entry["trained"], entry["zero"]
        log(f"[{i + 1}/{len(conditions)}] {cond.name:<32} policy {100 * tr['success_rate']:5.1f} % "
            f"[{100 * tr['ci95'][0]:.0f}-{100 * tr['ci95'][1]:.0f}], do-nothing {100 * zr['success_rate']:5.1f} %  "
            f"({time.time() - t0:.0f} s)")
    return out


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).strip("_")


def table(result: dict) -> str:
    """Markdown table of a suite result: condition, policy with its interval, do-nothing, the margin."""
    lines = ["| condition | policy | do-nothing | margin |", "| --- | --- | --- | --- |"]
    for name, e in result["conditions"].items():
        tr, zr = e["trained"], e["zero"]
        lines.append(f"| {name} | {100 * tr['success_rate']:.0f} % [{100 * tr['ci95'][0]:.0f}-"
                     f"{100 * tr['ci95'][1]:.0f}] | {100 * zr['success_rate']:.0f} % | "
                     f"{100 * (tr['success_rate'] - zr['success_rate']):+.0f} pts |")
    return "\n".join(lines)


def sweep_plot(result: dict, path: Path) -> Path:
    """Success against the friction scale and against the push size, the policy beside the do-nothing policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for ax, values, label, fmt in ((axes[0], FRICTION_SWEEP, "sliding friction scale", "friction x{:g}"),
                                   (axes[1], PUSH_SWEEP, "push size (m/s), random time in the first 2 s",
                                    "push {:g} m/s")):
        for policy, style in (("trained", "o-"), ("zero", "s--")):
            rows = [result["conditions"][fmt.format(v)][policy] for v in values]
            y = [100 * r["success_rate"] for r in rows]
            err = [[100 * (r["success_rate"] - r["ci95"][0]) for r in rows],
                   [100 * (r["ci95"][1] - r["success_rate"]) for r in rows]]
            ax.errorbar(values, y, yerr=err, fmt=style, capsize=3,
                        label="policy" if policy == "trained" else "do-nothing (brace)")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success (%), Wilson 95 %")
    axes[0].set_ylim(0, 100)
    axes[0].legend(loc="lower right")
    fig.suptitle(f"{result['task']}: final level, {result['episodes_per_seed']} episodes x seeds {result['seeds']}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)
    return path
