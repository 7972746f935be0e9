"""Videos of forward runs (offscreen, headless with MUJOCO_GL=egl) and a live viewer for desktops.

The env steps its worlds inside `mujoco.rollout`, so nothing it holds is renderable; each frame
copies world 0's qpos into a private MjData and runs mj_forward. The policy runs at 100 Hz and the
video at 50 fps, so every other step is rendered.

Camera: the scene's "track" camera sits inside the capsule and, with the near wall hidden, half of
its frame is the void behind that wall; when the robot drifts aft it ends up behind the aft wall.
The default "follow" is a free camera outside the hidden right wall (wall_right, geom group 3)
that keeps the robot's centre of mass centred: distance 3 m, azimuth 100 deg, elevation -15 deg.
Any named model camera ("track", "side") or an mujoco.MjvCamera can be passed instead.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont

from astrostab.env import StabilizeEnv
from astrostab.env.terminations import REASONS
from astrostab.eval.policy import deterministic_actions

FOLLOW = {"distance": 3.0, "azimuth": 100.0, "elevation": -15.0}
"""The default free camera, relative to the robot's centre of mass."""

HIDDEN_GROUP = 3
"""Geom group of wall_right, the wall between the follow camera and the robot."""


def follow_camera(lookat: np.ndarray | None = None) -> mujoco.MjvCamera:
    """A free camera looking into the capsule through the hidden right wall."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = FOLLOW["distance"], FOLLOW["azimuth"], FOLLOW["elevation"]
    if lookat is not None:
        cam.lookat[:] = lookat
    return cam


def _scene_option() -> mujoco.MjvOption:
    opt = mujoco.MjvOption()
    opt.geomgroup[HIDDEN_GROUP] = 0  # the near wall would hide the robot from an outside camera
    return opt


def _attitude_deg(quat: torch.Tensor, target: torch.Tensor) -> float:
    dot = float(torch.abs(torch.sum(quat * target)).clamp(0.0, 1.0))
    return float(np.degrees(2.0 * np.arccos(dot)))


def _overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """Draw the text lines top-left on a dark box so they read on any background."""
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    boxes = [draw.textbbox((0, 0), line, font=font) for line in lines]
    line_h = max(b[3] - b[1] for b in boxes) + 4
    width = max(b[2] - b[0] for b in boxes) + 12
    draw.rectangle((4, 4, 4 + width, 8 + line_h * len(lines)), fill=(0, 0, 0))
    for k, line in enumerate(lines):
        draw.text((10, 7 + k * line_h), line, fill=(255, 255, 255), font=font)
    return np.asarray(img)


class FrameMaker:
    """Renders world states of one env's model with the chosen camera and the text overlay."""

    def __init__(self, env: StabilizeEnv, width: int, height: int, camera: str | mujoco.MjvCamera, fast: bool):
        self.model = env.model
        self.data = mujoco.MjData(env.model)
        self.renderer = mujoco.Renderer(env.model, height=height, width=width)
        if fast:  # shadow maps dominate on software OpenGL (llvmpipe): ~0.8 s -> ~0.03 s a frame
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.option = _scene_option()
        self.follow = camera == "follow"
        self.camera = follow_camera() if self.follow else camera
        self.torso = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "torso")

    def render(self, qpos: np.ndarray, lines: list[str]) -> np.ndarray:
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        if self.follow:
            self.camera.lookat[:] = self.data.subtree_com[self.torso]
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=self.option)
        frame = self.renderer.render()
        return _overlay(frame, lines) if lines else frame

    def close(self) -> None:
        self.renderer.close()


def _text(t: float, lin: float, ang: float, att: float, end: str | None = None) -> list[str]:
    lines = [f"t = {t:5.2f} s", f"|v| = {lin:.3f} m/s", f"|w| = {ang:.3f} rad/s", f"attitude err = {att:.1f} deg"]
    if end is not None:
        lines.append(f"end: {end}")
    return lines


def render_episode(
    env_factory_or_env: StabilizeEnv | Callable[[], StabilizeEnv],
    actor,
    out_mp4: Path,
    episodes: int = 1,
    fps: int = 50,
    width: int = 640,
    height: int = 480,
    camera: str | mujoco.MjvCamera = "follow",
    seed: int | None = 0,
    fast: bool = False,
) -> Path:
    """Write an MP4 of `episodes` forward runs of world 0 (deterministic actions; zero policy if actor is None).

    `seed` reseeds the env's start sampler so a video is reproducible; None keeps its state.
    `fast` drops shadows and reflections, for software OpenGL (headless machines without a GPU).
    The terminal state is rendered from extras["final_state"] (before the auto-reset) with the
    end reason, held for half a second.
    """
    import imageio.v2 as imageio

    owned = not isinstance(env_factory_or_env, StabilizeEnv)
    env = env_factory_or_env() if owned else env_factory_or_env
    out = Path(out_mp4)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)  # keep .mp4 so ffmpeg picks the container
    stride = max(1, round(1.0 / (fps * env.dt)))
    keep_final = env.keep_final_obs
    env.keep_final_obs = True
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    frames = writer = None
    try:
        frames = FrameMaker(env, width, height, camera, fast)
        writer = imageio.get_writer(
            tmp, format="FFMPEG", fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=16
        )
        if seed is not None:
            env.generator.manual_seed(seed)
        obs, _ = env.reset()
        zero = torch.zeros(env.num_envs, env.num_actions)
        s = env.state
        for _ in range(episodes):
            target = s.target_quat[0].clone()  # per episode in task stabilize
            steps = 0
            while True:
                if steps % stride == 0:
                    lines = _text(
                        steps * env.dt,
                        float(s.lin_speed[0]),
                        float(s.ang_speed[0]),
                        float(np.degrees(float(s.attitude_error[0]))),
                    )
                    writer.append_data(frames.render(env.sim.qpos[0].numpy(), lines))
                actions = zero if actor is None else deterministic_actions(actor, obs)
                obs, _, dones, extras = env.step(actions)
                steps += 1
                if bool(dones[0]):
                    break
            # final_state rows follow the ascending ids of the finished worlds: world 0 is row 0
            fin = {name: v[0] for name, v in extras["final_state"].items()}
            qpos = torch.cat([fin["base_pos"], fin["base_quat"], fin["joint_pos"]]).double().numpy()
            end = REASONS[int(env.reason[0])]
            lines = _text(
                steps * env.dt,
                float(fin["base_lin_vel"].norm()),
                float(fin["base_ang_vel"].norm()),
                _attitude_deg(fin["base_quat"], target),
                end,
            )
            last = frames.render(qpos, lines)
            for _ in range(max(1, fps // 2)):
                writer.append_data(last)
        writer.close()
        os.replace(tmp, out)
    finally:
        if writer is not None:
            writer.close()  # a no-op when already closed
        if frames is not None:
            frames.close()
        tmp.unlink(missing_ok=True)
        env.keep_final_obs = keep_final
        torch.set_num_threads(threads)
        if owned:
            env.close()
    return out


def open_viewer(env: StabilizeEnv, actor, realtime: bool = True) -> None:
    """Watch world 0 live in MuJoCo's viewer (desktops only); runs until the window is closed."""
    import mujoco.viewer

    data = mujoco.MjData(env.model)
    obs = env.get_observations()
    zero = torch.zeros(env.num_envs, env.num_actions)
    with mujoco.viewer.launch_passive(env.model, data) as viewer:
        viewer.opt.geomgroup[HIDDEN_GROUP] = 0
        while viewer.is_running():
            start = time.perf_counter()
            actions = zero if actor is None else deterministic_actions(actor, obs)
            obs, _, _, _ = env.step(actions)
            with viewer.lock():
                data.qpos[:] = env.sim.qpos[0].numpy()
                mujoco.mj_forward(env.model, data)
            viewer.sync()
            if realtime:
                time.sleep(max(0.0, env.dt - (time.perf_counter() - start)))
