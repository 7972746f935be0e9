"""Videos of forward runs (offscreen, headless with MUJOCO_GL=egl) and a live viewer for desktops.

The env steps its worlds inside `mujoco.rollout`, so nothing it holds is renderable; each frame
copies world 0's state into a private MjData and runs mj_forward. The policy runs at 100 Hz and the
video at 50 fps, so every other step is rendered.

Camera and contact markers: see astrostab.render. The default "follow" camera sits outside the hidden
right wall, level at the capsule's mid-height, and keeps floor and ceiling in frame, so every brace of
hands and feet is in the picture, drawn with its contact points and force arrows.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np
import torch

from astrostab.envs import AstroEnv
from astrostab.envs.terminations import REASONS
from astrostab.render import HIDDEN_GROUP, FrameMaker
from astrostab.train.policy import deterministic_actions


def _attitude_deg(quat: torch.Tensor, target: torch.Tensor) -> float:
    dot = float(torch.abs(torch.sum(quat * target)).clamp(0.0, 1.0))
    return float(np.degrees(2.0 * np.arccos(dot)))


def _text(t: float, lin: float, ang: float, att: float, end: str | None = None) -> list[str]:
    lines = [f"t = {t:5.2f} s", f"|v| = {lin:.3f} m/s", f"|w| = {ang:.3f} rad/s", f"attitude err = {att:.1f} deg"]
    if end is not None:
        lines.append(f"end: {end}")
    return lines


def episode_label(label: str | None, episode: int) -> list[str]:
    """The overlay's first line, which run this is ("stabilize, seed 42, episode 0"); none without a label."""
    return [] if label is None else [f"{label}, episode {episode}"]


def render_episode(
    env_factory_or_env: AstroEnv | Callable[[], AstroEnv],
    actor,
    out_mp4: Path,
    episodes: int = 1,
    fps: int = 50,
    width: int = 640,
    height: int = 480,
    camera: str | mujoco.MjvCamera = "follow",
    seed: int | None = 0,
    fast: bool = False,
    label: str | None = None,
) -> Path:
    """Write an MP4 of `episodes` forward runs of world 0 (deterministic actions; zero policy if actor is None).

    `seed` reseeds the env's start sampler and resets it, so a video is reproducible. None starts from the
    env's current state without a reset: on a fresh `protocol.make_eval_env(cfg, s, ...)` the video then
    shows the episodes that `protocol.evaluate` runs (and records) for seed s, episode 0 first.
    `label` (e.g. "stabilize, seed 42") heads the overlay as "<label>, episode <k>", k counted from 0.
    `fast` drops shadows and reflections, for software OpenGL (headless machines without a GPU).
    The terminal state is rendered from extras["final_state"] (before the auto-reset) with the
    end reason, held for half a second; its contact forces are drawn with the last step's velocities
    and actuator forces (final_state keeps positions only).
    """
    import imageio.v2 as imageio

    owned = not isinstance(env_factory_or_env, AstroEnv)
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
        else:
            obs = env.get_observations()
        zero = torch.zeros(env.num_envs, env.num_actions)
        s = env.state
        for episode in range(episodes):
            target = s.target_quat[0].clone()  # per episode in task stabilize
            goal = s.goal_pos[0].double().numpy().copy() if env.mdp.goal else None  # per episode, drawn
            head = episode_label(label, episode)
            steps = 0
            while True:
                qpos, qvel, force = frames.world_state(0)  # kept each step: the end frame's forces
                if steps % stride == 0:
                    lines = head + _text(
                        steps * env.dt,
                        float(s.lin_speed[0]),
                        float(s.ang_speed[0]),
                        float(np.degrees(float(s.attitude_error[0]))),
                    )
                    if goal is not None:
                        lines = [*lines, f"goal {float(s.goal_dist[0]):.2f} m"]
                    writer.append_data(frames.render(qpos, lines, qvel, force, goal))
                actions = zero if actor is None else deterministic_actions(actor, obs)
                obs, _, dones, extras = env.step(actions)
                steps += 1
                if bool(dones[0]):
                    break
            # final_state rows follow the ascending ids of the finished worlds: world 0 is row 0
            fin = {name: v[0] for name, v in extras["final_state"].items()}
            qpos = torch.cat([fin["base_pos"], fin["base_quat"], fin["joint_pos"]]).double().numpy()
            end = REASONS[int(env.reason[0])]
            lines = head + _text(
                steps * env.dt,
                float(fin["base_lin_vel"].norm()),
                float(fin["base_ang_vel"].norm()),
                _attitude_deg(fin["base_quat"], target),
                end,
            )
            if goal is not None:
                lines = [*lines, f"goal {float(np.linalg.norm(goal - fin['base_pos'].double().numpy())):.2f} m"]
            last = frames.render(qpos, lines, qvel, force, goal)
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


def open_viewer(env: AstroEnv, actor, realtime: bool = True) -> None:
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


def record_training_video(runner, run_dir: Path, iteration: int) -> Path:
    """An MP4 of one deterministic episode of the current policy at the training level, into `run_dir/videos`,
    and 8 of its frames to TensorBoard (`Video/episode`), as Isaac Lab's and mjlab's `--video` do."""
    import imageio.v2 as imageio

    from astrostab.eval.protocol import make_eval_env

    env: AstroEnv = runner.env
    level = env.curriculum.level
    eval_env = make_eval_env(runner.train_cfg, 0, level, env.curriculum.max_level_reached)
    actor = runner.alg.actor
    if runner.device != "cpu":  # the eval env steps on the CPU: render with a CPU copy of the actor
        actor = copy.deepcopy(actor).cpu()
    was_training = actor.training
    actor.eval()
    try:
        out = render_episode(eval_env, actor, run_dir / "videos" / f"it_{iteration:05d}.mp4", seed=0, fast=True,
                             width=320, height=240)
    finally:
        actor.train(was_training)
        eval_env.close()
    writer = runner.logger.writer
    if writer is not None and hasattr(writer, "add_images"):
        frames = imageio.mimread(out, memtest=False)
        pick = np.linspace(0, len(frames) - 1, 8).round().astype(int)
        strip = np.stack([frames[i] for i in pick]).astype(np.float32) / 255.0
        writer.add_images("Video/episode", strip, iteration, dataformats="NHWC")
    return out
