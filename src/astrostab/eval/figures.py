"""The paper's figures from recorded artefacts, and a robustness map over initial speed and tilt.

Figure 2 (training curves) reads a run's metrics.jsonl, Figure 3 (one forward run) reads an episode
recorded by `astrostab.eval.protocol`, so both can be redrawn from disk without re-running anything.
`robustness_grid` goes beyond the paper: success over a grid of initial linear speed and tilt.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures are files, never windows

import matplotlib.pyplot as plt
import numpy as np
import torch

from astrostab.envs import AstroEnv
from astrostab.envs.math import quat_from_axis_angle, quat_mul
from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.train.config import TrainCfg
from astrostab.train.policy import deterministic_actions


def _save(fig, out_png: Path) -> Path:
    """Write atomically (temp file, then rename) so a reader never sees a half-written PNG."""
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    try:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    os.replace(tmp, out)
    return out


def _num(value) -> float:
    """A metric value as float; None (not yet defined, e.g. no finished episode) becomes NaN."""
    if value is None:
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def read_metrics(metrics_jsonl: Path) -> list[dict]:
    """Parsable rows of a metrics.jsonl; a line cut short by a crash mid-write is skipped."""
    rows = []
    with open(metrics_jsonl) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and "iteration" in row:
                rows.append(row)
    return rows


def figure2(metrics_jsonl: Path, out_png: Path) -> Path:
    """Figure 2: mean reward, success rate (last 50 episodes, %) and curriculum level vs iteration."""
    rows = read_metrics(Path(metrics_jsonl))
    if not rows:
        raise ValueError(f"{metrics_jsonl}: no parsable metrics rows")
    it = np.array([_num(r.get("iteration")) for r in rows])
    reward = np.array([_num(r.get("mean_reward")) for r in rows])
    success = 100.0 * np.array([_num(r.get("success_rate_50")) for r in rows])
    level = np.array([_num(r.get("level")) for r in rows])
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axes[0].plot(it, reward, color="tab:blue", lw=1.2)
    axes[0].set_ylabel("mean reward")
    axes[1].plot(it, success, color="tab:green", lw=1.2)
    axes[1].set_ylabel("success rate\n(last 50) [%]")
    axes[1].set_ylim(-2, 102)
    axes[2].step(it, level, where="post", color="tab:red", lw=1.2)
    axes[2].set_ylabel("curriculum level")
    axes[2].set_xlabel("iteration")
    finite = level[np.isfinite(level)]
    if finite.size:
        axes[2].set_yticks(np.arange(int(finite.min()), int(finite.max()) + 1))
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Training (Figure 2)")
    fig.tight_layout()
    return _save(fig, Path(out_png))


def attitude_deviation_deg(base_quat: np.ndarray, target_quat: np.ndarray) -> np.ndarray:
    """Eq. (1) dtheta = 2 arccos(|q . q_t|) in degrees, (T,) from (T, 4) and (4,) wxyz quaternions."""
    q = base_quat / np.linalg.norm(base_quat, axis=-1, keepdims=True)
    qt = target_quat / np.linalg.norm(target_quat)
    dot = np.clip(np.abs(q @ qt), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dot))


def figure3(episode_npz: Path, out_png: Path, thresholds: dict | None = None, label: str | None = None) -> Path:
    """Figure 3: |v|, |w| and attitude deviation vs time for one forward run, with the eq. (1) thresholds;
    `label` names the run in the title ("stabilize, seed 42, episode 0"), so it can be matched to its video."""
    with np.load(episode_npz) as ep:
        t = ep["t"]
        lin = np.linalg.norm(ep["base_lin_vel"], axis=-1)
        ang = np.linalg.norm(ep["base_ang_vel"], axis=-1)
        att = attitude_deviation_deg(ep["base_quat"], ep["target_quat"])
        reason = str(ep["reason"]) if "reason" in ep.files else ""
    panels = [
        (lin, "|v| [m/s]", "lin_vel_min_mps", "tab:blue"),
        (ang, "|ω| [rad/s]", "ang_vel_min_radps", "tab:orange"),
        (att, "attitude dev. [deg]", "attitude_min_deg", "tab:green"),
    ]
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, (y, ylabel, key, color) in zip(axes, panels, strict=True):
        ax.plot(t, y, color=color, lw=1.3)
        if thresholds and thresholds.get(key) is not None:
            ax.axhline(float(thresholds[key]), color="k", ls="--", lw=1.0, label=f"threshold {thresholds[key]:g}")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel(ylabel)
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    title = "Forward run (Figure 3)" + (f", {label}" if label else "")
    fig.suptitle(title + (f": {reason}" if reason else ""))
    fig.tight_layout()
    return _save(fig, Path(out_png))


def robustness_map(grid: dict, out_png: Path) -> Path:
    """Heatmap of success rate over (initial speed, tilt), each cell annotated with its percentage."""
    speeds = list(grid["lin_speeds_mps"])
    tilts = list(grid["tilts_deg"])
    rate = np.array(grid["success"], dtype=float).reshape(len(speeds), len(tilts))
    fig, ax = plt.subplots(figsize=(1.2 * len(tilts) + 2.5, 0.8 * len(speeds) + 2.0))
    im = ax.imshow(rate, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    ax.set_xticks(range(len(tilts)), [f"{v:g}" for v in tilts])
    ax.set_yticks(range(len(speeds)), [f"{v:g}" for v in speeds])
    ax.set_xlabel("initial tilt [deg]")
    ax.set_ylabel("initial linear speed [m/s]")
    for i in range(len(speeds)):
        for j in range(len(tilts)):
            v = rate[i, j]
            text = "–" if not np.isfinite(v) else f"{100 * v:.0f}%"
            dark = np.isfinite(v) and 0.25 < v < 0.75
            ax.text(j, i, text, ha="center", va="center", fontsize=9, color="black" if dark else "white")
    fig.colorbar(im, ax=ax, label="success rate")
    ax.set_title(grid.get("title", "Robustness"))
    fig.tight_layout()
    return _save(fig, Path(out_png))


def _override_starts(
    env: AstroEnv, speed: float, tilt_deg: float, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Give every env the cell's speed (random direction) and tilt (random x/y/z axis, random sign).

    Everything else (position, joints, angular velocity) stays the sampled start. Returns the
    tilt axes (n,) and whether a start touches the capsule (n,).
    """
    n, idx = env.num_envs, env.index
    direction = torch.randn(n, 3, generator=gen, dtype=torch.float64)
    direction /= torch.linalg.vector_norm(direction, dim=-1, keepdim=True).clamp_min(1e-12)
    axis = torch.randint(0, 3, (n,), generator=gen)
    sign = torch.where(torch.rand(n, generator=gen) < 0.5, -1.0, 1.0).to(torch.float64)
    unit = torch.nn.functional.one_hot(axis, 3).to(torch.float64)
    tilt = quat_from_axis_angle(unit, sign * math.radians(tilt_deg))
    target = torch.tensor(env.mdp.target.quat_wxyz, dtype=torch.float64).expand(n, 4)
    quat = quat_mul(target, tilt)  # tilted by exactly the cell's tilt from the fixed target
    if env.mdp.target.mode == "start":  # the episode holds the attitude it starts in
        env.state.target_quat.copy_(quat)
    state = env.sim.state  # (n, nstate) numpy; basic slices below are views into it
    state[:, idx.qpos][:, 3:7] = quat.numpy()
    state[:, idx.qvel][:, 0:3] = speed * direction.numpy()  # free joint: world-frame linear velocity
    # contact and torque sensors must describe the new start, not the sampled one
    env.sim.sensor[:] = env.sim.probe_sensors(state)
    touching = torch.from_numpy(env.sim.sensor[:, idx.robot_wall] > 0)
    env._refresh_observations(torch.arange(n, device=env.device))
    return axis, touching


ROBUSTNESS_CELL_S = (0.5, 0.15)
"""Seconds per robustness cell, fixed + per episode (the shipped policy at the final level on a busy 2-core host)."""


def robustness_estimate_s(cells: int, episodes_per_cell: int) -> float:
    """Rough wall time of `robustness_grid` (said before it starts, so a user knows what the wait is)."""
    fixed, per_episode = ROBUSTNESS_CELL_S
    return 1.0 + cells * (fixed + per_episode * episodes_per_cell)


def robustness_grid(
    cfg: TrainCfg,
    actor,
    lin_speeds: list[float] | tuple[float, ...],
    tilts: list[float] | tuple[float, ...],
    episodes_per_cell: int,
    seed: int = 0,
    progress: Callable[[int, int, float, float, float], None] | None = None,
) -> dict:
    """Success rate per (initial speed, tilt) cell at the final curriculum level; `actor=None` is the zero policy.

    One batched env of `episodes_per_cell` worlds runs every cell. Each cell starts from the same
    seeded starts and random directions/axes (common random numbers), so cells differ only in
    speed and tilt. Each world's first episode counts; later auto-reset episodes are ignored.
    `progress(cells_done, cells, speed, tilt, success_rate)` is called after every cell.
    """
    if episodes_per_cell < 1:
        raise ValueError(f"episodes_per_cell must be >= 1, got {episodes_per_cell}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # see protocol.evaluate: idle OpenMP workers starve the simulator
    env = make_env(cfg.task, cfg=eval_env_cfg(cfg.env), num_envs=episodes_per_cell, seed=seed)
    try:
        env.curriculum.pin("final")
        n = env.num_envs
        zero = torch.zeros(n, env.num_actions)
        success_idx = REASONS.index("success")
        success, contact, reasons = [], [], []
        for speed in lin_speeds:
            row_s, row_c, row_r = [], [], []
            for tilt in tilts:
                env.generator.manual_seed(seed)
                env.reset()
                gen = torch.Generator().manual_seed(seed + 1)
                _, touching = _override_starts(env, float(speed), float(tilt), gen)
                obs = env.get_observations()
                done = torch.zeros(n, dtype=torch.bool)
                first = torch.full((n,), -1, dtype=torch.long)
                for _ in range(env.max_episode_length + 1):  # time_out ends every episode by then
                    actions = zero if actor is None else deterministic_actions(actor, obs)
                    obs, _, dones, _ = env.step(actions)
                    new = dones & ~done
                    first = torch.where(new, env.reason, first)
                    done |= dones
                    if bool(done.all()):
                        break
                row_s.append(float((first == success_idx).float().mean()))
                row_c.append(float(touching.float().mean()))
                row_r.append({r: int((first == i).sum()) for i, r in enumerate(REASONS)})
                if progress is not None:
                    cells_done = len(success) * len(tilts) + len(row_s)
                    progress(cells_done, len(lin_speeds) * len(tilts), float(speed), float(tilt), row_s[-1])
            success.append(row_s)
            contact.append(row_c)
            reasons.append(row_r)
        level = env.curriculum.level
    finally:
        env.close()
        torch.set_num_threads(threads)
    policy = "zero policy" if actor is None else "trained policy"
    return {
        "lin_speeds_mps": [float(v) for v in lin_speeds],
        "tilts_deg": [float(v) for v in tilts],
        "success": success,
        "start_contact": contact,
        "reasons": reasons,
        "episodes_per_cell": episodes_per_cell,
        "seed": seed,
        "level": level,
        "policy": "zero" if actor is None else "trained",
        "title": f"Success rate, {policy}, level {level} ({episodes_per_cell} episodes/cell)",
    }
