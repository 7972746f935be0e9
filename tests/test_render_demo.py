"""What a new user sees first: the video's camera frames floor and ceiling, every contact is marked, the overlay
reads at 640 x 480, and `astrostab demo`'s figure and video are the same, labelled forward run."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from astrostab import render
from astrostab.cli import main
from astrostab.robot import CAPSULE_INTERIOR_M, load_model, nominal_qpos, resolve_index
from astrostab.tasks import cpu

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return load_model()


def _gl_camera(model: mujoco.MjModel, cam: mujoco.MjvCamera) -> mujoco.MjvGLCamera:
    """The OpenGL camera mjr_render would use for `cam` (mjv_updateScene needs no GL context)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene = mujoco.MjvScene(model, maxgeom=1000)
    mujoco.mjv_updateScene(model, data, render.scene_option(), None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
    return mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])


def _qpos_rows(npz: Path) -> np.ndarray:
    with np.load(npz) as ep:
        return np.concatenate([ep["base_pos"], ep["base_quat"], ep["joint_pos"]], axis=-1)


@pytest.mark.parametrize("size", [(640, 480), (320, 240), (480, 640)])
def test_follow_camera_keeps_floor_and_ceiling_in_frame(model, size):
    width, height = size
    length, wide, high = CAPSULE_INTERIOR_M
    for robot_x in np.linspace(-length / 2, length / 2, 9):
        cam = render.follow_camera(model, float(robot_x), width / height)
        assert cam.lookat[1] == 0.0 and cam.lookat[2] == 0.0  # level, at the capsule's centre height
        # floor and ceiling edges, near and far wall, where the robot is along the long axis
        corners = np.array([(robot_x, y, z) for y in (-wide / 2, wide / 2) for z in (-high / 2, high / 2)])
        px = render.project(_gl_camera(model, cam), corners, width, height)
        assert np.all(px[:, 2] > 0.0)
        assert np.all((px[:, 0] >= 0) & (px[:, 0] <= width)), px
        assert np.all((px[:, 1] >= 0) & (px[:, 1] <= height)), px
        near = px[:2, 1]  # the near wall's floor and ceiling edges: the capsule fills the frame's height
        assert abs(near[0] - near[1]) == pytest.approx(render.CAPSULE_FILL * height, rel=1e-3)


def test_follow_distance_comes_from_the_model_fovy(model):
    fovy = float(model.vis.global_.fovy)
    d = render.follow_distance(fovy)
    half_h = CAPSULE_INTERIOR_M[2] / 2
    angle = 2 * math.degrees(math.atan(half_h / (d - CAPSULE_INTERIOR_M[1] / 2)))
    assert angle == pytest.approx(render.CAPSULE_FILL * fovy, rel=0.02)  # tan is nearly linear at 45 degrees
    assert render.follow_camera(model).distance == pytest.approx(d)


def test_rendered_frame_ends_at_the_projected_ceiling_and_floor(model):
    """The projection the tests and the contact markers use agrees with MuJoCo's own rendering."""
    from astrostab.tasks import make_env

    env = make_env(cfg=cpu().env, num_envs=1, seed=0)
    maker = render.FrameMaker(env, 320, 240, "follow", fast=True)
    try:
        maker.contacts = False
        frame = maker.render(env.sim.qpos[0].numpy(), []).astype(float).mean(axis=-1)
        cam = maker.gl_camera()
        robot_x = float(maker.camera.lookat[0])
        wide, high = CAPSULE_INTERIOR_M[1:]
        top, bottom = render.project(cam, np.array([(robot_x, -wide / 2, high / 2), (robot_x, -wide / 2, -high / 2)]),
                                     320, 240)[:, 1]
    finally:
        maker.close()
        env.close()
    col = slice(300, 318)  # right of the robot, through the ceiling and floor near the end wall
    top, bottom = round(top), round(bottom)
    assert frame[: top - 2, col].mean() < 5  # the void above the capsule
    assert frame[top + 2: top + 8, col].mean() > 30  # the ceiling
    assert frame[bottom + 2:, col].mean() < 5  # the void below
    assert frame[bottom - 8: bottom - 2, col].mean() > 30  # the floor


def _standing_on_the_floor(model: mujoco.MjModel) -> np.ndarray:
    """The nominal pose lowered until the feet press the floor."""
    data = mujoco.MjData(model)
    qpos = nominal_qpos(model, resolve_index(model)).astype(float)
    for _ in range(1000):
        data.qpos[:] = qpos
        data.ctrl[:] = qpos[7:]
        mujoco.mj_forward(model, data)
        pairs = render.contact_pairs(model, data)
        if pairs:
            return qpos
        qpos[2] -= 0.001
    raise AssertionError("the feet never reached the floor")


def test_contacts_are_marked_with_the_force_on_the_robot(model):
    from astrostab.tasks import make_env

    env = make_env(cfg=cpu().env, num_envs=1, seed=0)
    maker = render.FrameMaker(env, 640, 480, "follow", fast=True)
    try:
        qpos = _standing_on_the_floor(maker.model)
        marked = maker.render(qpos, [])
        pairs = render.contact_pairs(maker.model, maker.data)
        cam = maker.gl_camera()
        maker.contacts = False
        bare = maker.render(qpos, [])
    finally:
        maker.close()
        env.close()
    assert pairs, "no contact to mark"
    for point, force in pairs:
        assert point[2] == pytest.approx(-CAPSULE_INTERIOR_M[2] / 2, abs=0.01)  # on the floor
        assert force[2] > render.MIN_MARKED_FORCE_N  # the floor pushes the robot up, into the capsule
        col, row, _ = render.project(cam, point, 640, 480)[0]
        c, r = round(col), round(row)
        assert tuple(marked[r, c]) == render.MARKER_RGB
        assert tuple(bare[r, c]) != render.MARKER_RGB
    assert (np.abs(marked.astype(int) - bare).sum(axis=-1) > 0).sum() > 50  # discs and arrows drawn


def _ink_rows(frame: np.ndarray) -> int:
    rows = np.flatnonzero((frame.max(axis=-1) > 128).any(axis=-1))
    return int(rows[-1] - rows[0] + 1)


def test_overlay_font_scales_with_the_frame_height():
    assert render.overlay_font_px(480) >= 18  # legible on a 640 x 480 video
    assert render.overlay_font_px(960) == 2 * render.overlay_font_px(480)
    assert render.overlay_font_px(60) == render.MIN_FONT_PX
    ink = {h: _ink_rows(render.overlay(np.zeros((h, h * 4 // 3, 3), np.uint8), ["t = 1.00 s", "|v| = 0.1"]))
           for h in (240, 480, 960)}
    assert ink[480] / ink[240] == pytest.approx(2.0, rel=0.15)
    assert ink[960] / ink[480] == pytest.approx(2.0, rel=0.15)
    assert ink[480] >= 40  # two lines of text, each well over the 11 px of Pillow's old bitmap font


def test_gym_render_frames_the_follow_camera():
    from astrostab.tasks import make_vec

    vec = make_vec(num_envs=1, seed=0, render_mode="rgb_array")
    try:
        vec.reset(seed=0)
        (frame,) = vec.render()
    finally:
        vec.close()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8 and frame.mean() > 10


def _spy_frames(monkeypatch) -> list[tuple[np.ndarray, list[str]]]:
    calls: list[tuple[np.ndarray, list[str]]] = []
    original = render.FrameMaker.render

    def spy(self, qpos, lines, *args, **kwargs):
        calls.append((np.array(qpos, dtype=float), list(lines)))
        return original(self, qpos, lines, *args, **kwargs)

    monkeypatch.setattr(render.FrameMaker, "render", spy)
    return calls


def _assert_video_is_recording(calls, rows: np.ndarray, stride: int) -> None:
    """The rendered states are the recorded ones: every `stride`-th step, then the terminal state."""
    assert len(calls) == (len(rows) - 2) // stride + 2  # steps 0, stride, ... of the live ones, then the end
    for k, (qpos, _) in enumerate(calls[:-1]):
        np.testing.assert_allclose(qpos, rows[k * stride], atol=1e-5)
    np.testing.assert_allclose(calls[-1][0], rows[-1], atol=1e-5)


def test_render_episode_without_seed_shows_the_episodes_evaluate_records(tmp_path, monkeypatch):
    from astrostab.eval.protocol import evaluate, make_eval_env
    from astrostab.eval.video import render_episode

    cfg = cpu()
    cfg.env.terminations.episode_length_steps = 12
    evaluate(cfg, None, seeds=(7,), episodes=2, level=1, record_dir=tmp_path / "rec")
    calls = _spy_frames(monkeypatch)
    env = make_eval_env(cfg, 7, 1, 1)
    try:
        render_episode(env, None, tmp_path / "v.mp4", episodes=2, width=160, height=120, seed=None, fast=True,
                       label="stabilize, seed 7")
    finally:
        env.close()
    stride = max(1, round(1.0 / (50 * env.dt)))
    first = [c for c in calls if c[1][0].endswith("episode 0")]
    second = [c for c in calls if c[1][0].endswith("episode 1")]
    assert len(first) + len(second) == len(calls) and first[0][1][0] == "stabilize, seed 7, episode 0"
    _assert_video_is_recording(first, _qpos_rows(tmp_path / "rec" / "seed_7" / "episode_000.npz"), stride)
    _assert_video_is_recording(second, _qpos_rows(tmp_path / "rec" / "seed_7" / "episode_001.npz"), stride)


def test_demo_figure_and_video_are_the_same_labelled_episode(tmp_path, monkeypatch, capsys):
    from astrostab.eval import figures

    labels: list[str | None] = []
    original_figure3 = figures.figure3

    def figure3(*args, label=None, **kwargs):
        labels.append(label)
        return original_figure3(*args, label=label, **kwargs)

    monkeypatch.setattr(figures, "figure3", figure3)
    calls = _spy_frames(monkeypatch)
    out = tmp_path / "demo"
    assert main(["demo", "--episodes", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    recorded = out / "episodes" / "seed_42"
    for path in (out / "eval_trained.json", out / "eval_zero.json", recorded, out / "figure3.png",
                 out / "episode.mp4"):
        assert path.exists() and f"wrote {path}" in printed, printed
    assert "1 recorded episode" in printed
    assert labels == ["stabilize, seed 42, episode 0"]
    assert {c[1][0] for c in calls} == {"stabilize, seed 42, episode 0"}
    rows = _qpos_rows(recorded / "episode_000.npz")
    np.testing.assert_allclose(calls[0][0], rows[0], atol=1e-5)  # the video starts where the figure does
    _assert_video_is_recording(calls, rows, stride=2)


def test_demo_rejects_zero_episodes_in_one_line(tmp_path, capsys):
    assert main(["demo", "--episodes", "0", "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "astrostab demo: error: --episodes must be >= 1, got 0"
    assert not (tmp_path / "d").exists()
