"""The paper's evaluation protocol (Section 4, Table 3).

Per seed: 50 forward runs in a single environment, deterministic actions (the policy mean), at the
highest curriculum level reached in training or a level asked for. `policy="zero"` holds the
nominal pose (action 0, targets = mid-range under eq. (4)), the floor every success rate needs.
Recorded episodes hold the base states so that anyone can judge success independently.
"""

from __future__ import annotations

import copy
import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from astrostab.envs import AstroEnv
from astrostab.envs.config import DomainCfg, EnvCfg, RandomizationCfg
from astrostab.envs.terminations import REASONS
from astrostab.tasks import make_env
from astrostab.train.config import TrainCfg
from astrostab.train.policy import deterministic_actions

PAPER_SEEDS = (42, 603, 9049)
"""Table 3 seeds (the text's 663 is a typo of the table's 603)."""

PAPER_TABLE3 = {"42": 0.62, "603": 0.70, "9049": 0.62}
"""The paper's Table 3 success rates per seed, at its highest curriculum level."""


def eval_env_cfg(env_cfg: EnvCfg, nominal: bool = True) -> EnvCfg:
    """The run's env config for evaluation, on the nominal model and always eager: a run's training
    randomization of the model (`env.domain`, the random-axis tilt) is dropped, since model error is what the
    perturbation suite adds by name; `compile_mdp` is off, so that evaluation figures reproduce bitwise whichever
    way the run trained (and a small eval env would not repay a compile)."""
    out = copy.deepcopy(env_cfg)
    out.compile_mdp = False
    if nominal:  # (False: `env_cfg` already is the model to judge on, e.g. a suite condition's)
        out.domain = DomainCfg()
        out.randomization.tilt_axis = RandomizationCfg().tilt_axis
    return out


def make_eval_env(cfg: TrainCfg, seed: int, level: int | str, max_level_reached: int) -> AstroEnv:
    """A single env with the curriculum pinned at `level` ("final", "max-reached" or an int)."""
    env = make_env(cfg.task, cfg=eval_env_cfg(cfg.env), num_envs=1, seed=seed)
    env.curriculum.max_level_reached = max_level_reached
    env.curriculum.pin(level)
    env.reset()
    return env


class _Recorder:
    """Collects one episode's base states; written as .npz when the episode ends."""

    def __init__(self, env: AstroEnv):
        self.env = env
        self.rows: list[tuple] = []
        self.target: np.ndarray | None = None
        self.goal: np.ndarray | None = None

    def add(self, final: dict | None = None, steps: int | None = None) -> None:
        """Append the env's current state, or the terminal state `final` from extras["final_state"]."""
        keys = ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "joint_pos")
        s = final if final is not None else {k: getattr(self.env.state, k) for k in keys}
        steps = int(self.env.episode_length_buf[0]) if steps is None else steps
        if not self.rows:  # an episode's first state: its target (per episode in task stabilize)
            self.target = self.env.state.target_quat[0].numpy().copy()
            if self.env.mdp.goal:  # and its goal point (world frame), so that anyone can re-judge it
                self.goal = self.env.state.goal_pos[0].numpy().copy()
        self.rows.append(
            (steps * self.env.dt, *(s[k][0].numpy().copy() for k in
                                   ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "joint_pos")))
        )

    def write(self, path: Path, success: bool, reason: str) -> None:
        t, pos, quat, lin, ang, joints = (np.array(c) for c in zip(*self.rows, strict=True))
        np.savez(
            path,
            t=t,
            base_pos=pos,
            base_quat=quat,
            base_lin_vel=lin,
            base_ang_vel=ang,
            joint_pos=joints,
            target_quat=self.target,
            success=np.bool_(success),
            reason=np.str_(reason),
            **({"goal_pos": self.goal} if self.goal is not None else {}),
        )
        self.rows.clear()


def run_seed(
    env: AstroEnv, actor, episodes: int, record_dir: Path | None = None, tag: str = ""
) -> dict:
    """Run `episodes` forward runs; returns counts of successes and end reasons."""
    reasons = dict.fromkeys(REASONS, 0)
    recorder = _Recorder(env) if record_dir is not None else None
    env.keep_final_obs = recorder is not None
    obs = env.get_observations()
    zero = torch.zeros(1, env.num_actions)
    done_count = steps = 0
    success_steps: list[int] = []
    if recorder:
        recorder.add()
    while done_count < episodes:
        actions = zero if actor is None else deterministic_actions(actor, obs)
        obs, _, dones, extras = env.step(actions)
        steps += 1
        if not bool(dones[0]):
            if recorder:
                recorder.add()
            continue
        reason = REASONS[int(env.reason[0])]
        reasons[reason] += 1
        if reason == "success":
            success_steps.append(steps)
        if recorder:
            recorder.add(extras["final_state"], steps)  # the terminal state, before the auto-reset
            recorder.write(record_dir / f"{tag}episode_{done_count:03d}.npz", reason == "success", reason)
            recorder.add()  # first state of the next episode
        done_count += 1
        steps = 0
    return {
        "episodes": episodes,
        "successes": reasons["success"],
        "success_rate": reasons["success"] / episodes,
        "reasons": reasons,
        "median_time_to_success_s": float(np.median(success_steps)) * env.dt if success_steps else None,
    }


def evaluate(
    cfg: TrainCfg,
    actor,
    seeds: tuple[int, ...] = PAPER_SEEDS,
    episodes: int = 50,
    level: int | str = "max-reached",
    max_level_reached: int = 1,
    record_dir: str | Path | None = None,
) -> dict:
    """The protocol over all seeds; `actor=None` is the zero policy. Returns the --json document."""
    record = Path(record_dir) if record_dir is not None else None
    # batch-1 inference gains nothing from threads, and idle OpenMP workers spinning against the
    # simulator's threads slow every step down by an order of magnitude on a 2-core machine
    torch.set_num_threads(1)
    result: dict = {"policy": "zero" if actor is None else "trained", "seeds": {}}
    for seed in seeds:
        env = make_eval_env(cfg, seed, level, max_level_reached)
        if record is not None:
            (record / f"seed_{seed}").mkdir(parents=True, exist_ok=True)
        sub = record / f"seed_{seed}" if record is not None else None
        result["seeds"][str(seed)] = run_seed(env, actor, episodes, sub)
        params = env.curriculum.params
        result["level"] = env.curriculum.level
        result["final_level"] = env.curriculum.level == env.curriculum.max_level
        result["thresholds"] = {
            "lin_vel_min_mps": params.lin_vel_min_mps,
            "lin_vel_max_mps": params.lin_vel_max_mps,
            "attitude_min_deg": params.attitude_min_deg,
            "attitude_max_deg": params.attitude_max_deg,
            "ang_vel_min_radps": params.ang_vel_min_radps,
            "ang_vel_max_radps": cfg.env.terminations.ang_vel_max_radps,
            "success_dwell_s": cfg.env.terminations.success_dwell_s,
            **({"goal_distance_m": params.goal_distance_m, "goal_radius_m": cfg.env.goal.radius_m}
               if cfg.env.observations.goal else {}),
        }
        result["init_ranges"] = {
            "lin_vel_mps": list(params.lin_vel_range_mps),
            "euler_deg": list(params.euler_range_deg),
            **{k: v for k, v in asdict(cfg.env.randomization).items() if k != "max_resample"},
        }
        env.close()
    order = ["level", "final_level", "thresholds", "init_ranges", "policy", "seeds"]
    return {k: result[k] for k in order}


def write_json(result: dict, path: str | Path) -> None:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2))
    tmp.replace(out)


def table3(results: list[dict], paper: bool = False) -> str:
    """Table 3: success rate per seed, one column per policy (and the paper's own figure with `paper`)."""
    header = "seed    " + "  ".join(f"{r['policy']:>8s}" for r in results) + ("     paper" if paper else "")
    lines = [header]
    for seed in results[0]["seeds"]:
        cells = "  ".join(f"{100 * r['seeds'][seed]['success_rate']:7.1f}%" for r in results)
        if paper:
            cells += f"  {100 * PAPER_TABLE3[seed]:7.1f}%" if seed in PAPER_TABLE3 else "         -"
        lines.append(f"{seed:<8s}{cells}")
    return "\n".join(lines)
