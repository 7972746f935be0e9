"""Figures (2, 3, robustness map), the robustness grid and episode videos, on tiny synthetic inputs."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from astrostab.eval import figures
from astrostab.tasks import cpu, make_env

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


pytestmark = pytest.mark.usefixtures("one_thread")


def _assert_png(path: Path) -> None:
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert path.stat().st_size > 1024
    assert not path.with_name(path.name + ".tmp").exists()


def _fake_metrics(path: Path) -> Path:
    rows = []
    for it in range(30):
        rows.append(
            {
                "iteration": it,
                "env_steps": 60 * 256 * (it + 1),
                "wall_s": 3.0 * it,
                "mean_reward": None if it == 0 else -5.0 + 0.3 * it,
                "success_rate_50": None if it < 3 else min(1.0, 0.03 * it),
                "level": 1 + it // 10,
            }
        )
    text = "".join(json.dumps(r) + "\n" for r in rows)
    path.write_text(text + '{"iteration": 30, "env_steps": 4')  # a crash mid-write
    return path


def _fake_episode(path: Path) -> Path:
    t = np.arange(200) * 0.01
    decay = np.exp(-t / 0.5)[:, None]
    angle = np.radians(30.0) * decay[:, 0]  # tilt about x decaying to 0
    quat = np.stack([np.cos(angle / 2), np.sin(angle / 2), 0 * angle, 0 * angle], axis=-1)
    np.savez(
        path,
        t=t,
        base_pos=np.zeros((200, 3)),
        base_quat=quat,
        base_lin_vel=0.4 * decay * np.array([1.0, 0.5, 0.0]),
        base_ang_vel=0.8 * decay * np.array([0.0, 1.0, 0.2]),
        joint_pos=np.zeros((200, 26)),
        target_quat=np.array([1.0, 0.0, 0.0, 0.0]),
        success=np.bool_(True),
        reason=np.str_("success"),
    )
    return path


def test_figure2_skips_truncated_line_and_none(tmp_path):
    metrics = _fake_metrics(tmp_path / "metrics.jsonl")
    assert len(figures.read_metrics(metrics)) == 30
    _assert_png(figures.figure2(metrics, tmp_path / "fig2.png"))


def test_figure3_with_thresholds(tmp_path):
    ep = _fake_episode(tmp_path / "episode_000.npz")
    with np.load(ep) as d:
        att = figures.attitude_deviation_deg(d["base_quat"], d["target_quat"])
    assert att[0] == pytest.approx(30.0, abs=1e-6) and att[-1] < 1.0
    thresholds = {"lin_vel_min_mps": 0.05, "ang_vel_min_radps": 0.1, "attitude_min_deg": 5.0}
    _assert_png(figures.figure3(ep, tmp_path / "fig3.png", thresholds))
    _assert_png(figures.figure3(ep, tmp_path / "fig3_plain.png"))


def test_figure3_title_names_the_run(tmp_path, monkeypatch):
    titles = []
    save = figures._save

    def spy(fig, out_png):
        titles.append(fig._suptitle.get_text())
        return save(fig, out_png)

    monkeypatch.setattr(figures, "_save", spy)
    ep = _fake_episode(tmp_path / "episode_000.npz")
    _assert_png(figures.figure3(ep, tmp_path / "fig3.png", label="stabilize, seed 42, episode 0"))
    figures.figure3(ep, tmp_path / "fig3_plain.png")
    assert titles == ["Forward run (Figure 3), stabilize, seed 42, episode 0: success",
                      "Forward run (Figure 3): success"]


def test_robustness_grid_and_map(tmp_path):
    cfg = cpu()
    cfg.env.terminations.episode_length_steps = 30
    grid = figures.robustness_grid(cfg, None, [0.0, 0.3], [0.0, 20.0], episodes_per_cell=2, seed=5)
    rate = np.array(grid["success"])
    assert rate.shape == (2, 2) and np.all((rate >= 0) & (rate <= 1))
    assert all(sum(cell.values()) == 2 for row in grid["reasons"] for cell in row)  # first episode of each env
    assert grid["level"] >= 1 and grid["title"]
    _assert_png(figures.robustness_map(grid, tmp_path / "robustness.png"))


def test_render_episode_writes_mp4(tmp_path):
    import imageio.v2 as imageio

    from astrostab.eval.video import render_episode
    from astrostab.tasks import make_env

    cfg = cpu()
    cfg.env.terminations.episode_length_steps = 20
    out = render_episode(
        lambda: make_env(cfg=cfg.env, num_envs=1, seed=1),
        None,
        tmp_path / "ep.mp4",
        width=320,
        height=240,
        seed=1,
        fast=True,
    )
    assert out.is_file() and out.stat().st_size > 1024
    reader = imageio.get_reader(out)
    try:
        n = sum(1 for _ in reader)
    finally:
        reader.close()
    assert n >= 5


def test_grid_override_sets_speed_and_tilt_and_refreshes_observations():

    cfg = cpu()
    for task, error_deg in (("reorient", 20.0), ("stabilize", 0.0)):  # stabilize: the tilted start is the target
        env = make_env(task, cfg=cfg.env, num_envs=4, seed=2)
        try:
            before = env.get_observations()["actor"].clone()
            gen = torch.Generator().manual_seed(0)
            figures._override_starts(env, 0.3, 20.0, gen)
            assert torch.allclose(env.state.lin_speed, torch.full((4,), 0.3), atol=1e-5)
            assert torch.allclose(torch.rad2deg(env.state.attitude_error), torch.full((4,), error_deg), atol=1e-3)
            assert not torch.equal(env.get_observations()["actor"], before)
        finally:
            env.close()
