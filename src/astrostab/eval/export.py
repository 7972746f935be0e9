"""Export a checkpoint for deployment: ONNX, TorchScript, the MJCF it was trained on and a JSON contract (v2).

The graphs are rsl_rl's own export wrappers (`MLPModel.as_onnx` / `as_jit`), so they contain the observation
normalizer and return the deterministic policy mean, exactly what `load_policy` + `deterministic_actions` give.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch

from astrostab.envs.curriculum import final_level, level_params
from astrostab.envs.observations import ACTOR_FRAME_DIM, frame_dims
from astrostab.robot import (
    CAPSULE_INTERIOR_M,
    HOME_KEY,
    JOINT_NAMES,
    NUM_JOINTS,
    export_xml,
    load_model,
    posture_targets,
    resolve_index,
)
from astrostab.tasks import get_task
from astrostab.train.config import TrainCfg
from astrostab.train.policy import load_policy

ONNX_OPSET = 18
CONTRACT_VERSION = 2
"""2: the action map as trained (per-joint centre and scale, low-pass), the target-attitude mode, PD gains and
torque limits, the MJCF beside the ONNX file, and the task numbers a controller needs to judge episodes."""
MJCF_NAME = "astrostab.xml"
"""File name of the robot-plus-capsule MJCF that `export_policy` writes beside policy.onnx."""
ONNX_CONTRACT_KEY = "astrostab_contract"
"""metadata_props key of policy.onnx holding the same JSON as policy_contract.json."""
COLLISION_GEOMS = ("head", "chest", "pelvis")
"""Termination 1 (collision): these robot geoms touching a geom of the world body (the capsule)."""

# (name, start, stop, unit, meaning): the Table 1 actor frame as astrostab.envs.observations.actor_frame writes it
FRAME_LAYOUT: tuple[tuple[str, int, int, str, str], ...] = (
    ("joint_pos", 0, 26, "rad", "qpos[7:] - joints.obs_offset_rad (joint mid-range), joints.names order"),
    ("joint_vel", 26, 52, "rad/s", "qvel[6:], joints.names order"),
    (
        "base_ang_vel",
        52,
        55,
        "rad/s",
        "qvel[3:6] of the free joint: base angular velocity in the base (torso, IMU) frame, x y z",
    ),
    ("base_euler", 55, 58, "rad", "roll, pitch, yaw of the normalized base quaternion qpos[3:7] (euler_convention)"),
    ("last_action", 58, 84, "1", "the action applied at this step: the policy output clipped to [-1, 1]; 0 at reset"),
    (
        "q_diff",
        84,
        88,
        "1",
        "q_target^-1 * q_base (Hamilton product, w x y z), negated where w < 0 so that w >= 0 (identity on target)",
    ),
)
GOAL_ROW = ("goal", ACTOR_FRAME_DIM, ACTOR_FRAME_DIM + 3, "m",
            "goal point minus base position qpos[0:3], rotated into the base frame by the inverse of qpos[3:7] "
            "(tasks with a goal; the goal is given per episode, see task.goal)")
"""The row a task with a goal adds after Table 1's 88."""

EULER_CONVENTION = (
    "intrinsic Z-Y-X (q = q_z(yaw) q_y(pitch) q_x(roll)); with q = (w, x, y, z): "
    "roll = atan2(2 (w x + y z), 1 - 2 (x^2 + y^2)), pitch = asin(clip(2 (w y - z x), -1, 1)), "
    "yaw = atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))"
)
QUATERNION_CONVENTION = (
    "w x y z (MuJoCo order), Hamilton product, unit norm; the base quaternion is qpos[3:7] of the free joint "
    "(torso orientation in the world frame), normalized before use"
)


def _write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Call `write(tmp)` then rename over `path`, so no reader ever sees a partial artifact under the final name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def action_map(cfg: TrainCfg) -> dict[str, Any]:
    """Per-joint centre and scale of the trained action map, so one formula covers eq. (4) and the residual map."""
    ac = cfg.env.actions
    idx = resolve_index(load_model(timestep_s=cfg.env.sim.timestep_s))
    if ac.mode == "absolute":  # eq. (4): centre mid-range, scale half range (the clip never binds)
        center, scale = idx.joint_mid, 0.5 * (idx.joint_upper - idx.joint_lower)
    else:
        center, scale = posture_targets(idx, ac.residual_center), np.full(NUM_JOINTS, ac.residual_scale_rad)
    return {
        "mode": ac.mode,
        "residual_center": ac.residual_center if ac.mode == "residual" else None,
        "clip": [-1.0, 1.0],
        "center_rad": [float(v) for v in center],
        "scale_rad": [float(v) for v in scale],
        "filter": float(ac.target_filter),
        "filter_init_rad": idx.joint_mid.tolist(),
        "equation": (
            "a = clip(policy output, -1, 1); mapped = clip(center_rad + scale_rad * a, lower_rad, upper_rad); "
            "q_tar = filter * q_tar + (1 - filter) * mapped (q_tar = mapped where filter = 0); "
            "q_tar starts each episode at filter_init_rad; ctrl = q_tar"
        ),
    }


def task(cfg: TrainCfg) -> dict[str, Any]:
    """The episode a policy was trained and is evaluated on: Table 4 starts, Tables 5-6 levels, Section 3.1 ends."""
    env, tc = cfg.env, cfg.env.terminations
    dt = env.sim.timestep_s * env.sim.substeps
    c = final_level(env.curriculum, tc.ang_vel_min_radps)
    levels = []
    for level in range(1, c + 1):
        lp = level_params(env.curriculum, level, tc.ang_vel_min_radps)
        levels.append({f.name: getattr(lp, f.name) for f in fields(lp)})
    rc = env.randomization
    return {
        "statement": (
            "what `astrostab eval` judges: a start drawn at a curriculum level, then the first end reason of "
            "end_priority that holds after a policy step"
        ),
        "final_level": c,
        "levels": levels,
        "start": {
            "base_qpos": "the MJCF keyframe `home` (nominal_qpos): joints mid-range, base upright",
            "joint_pos_rad": rc.joint_pos_rad,
            "base_pos_x_m": list(rc.base_pos_x_m),
            "base_pos_yz_m": list(rc.base_pos_yz_m),
            "ang_vel_radps": rc.ang_vel_radps,
            "max_resample": rc.max_resample,
            "statement": (
                "Table 4 added to the home pose: joints + U[-joint_pos_rad, +], clipped to the range; base x + "
                "U[base_pos_x_m], y and z + U[base_pos_yz_m]; orientation: one axis of x, y, z drawn uniformly, a "
                "rotation by U[-r, r] (r = the level's euler_range_deg of that axis) about it; linear velocity "
                "qvel[0:3] (world frame) U[-v, v] per axis (the level's lin_vel_range_mps); angular velocity "
                "qvel[3:6] (base frame) U[-ang_vel_radps, +]. A start whose robot touches the capsule is redrawn up "
                "to max_resample times, then put upright with joints at mid-range"
            ),
        },
        "capsule_interior_m": list(CAPSULE_INTERIOR_M),
        "bounds_margin_m": tc.bounds_margin_m,
        "episode_length_steps": tc.episode_length_steps,
        "success_dwell_steps": max(1, round(tc.success_dwell_s / dt)),
        "ang_vel_judge": "window_mean",  # ||w|| of eq. (1): its mean over the dwell window
        "ang_vel_max_radps": tc.ang_vel_max_radps,
        "collision_geoms": list(COLLISION_GEOMS),
        "end_priority": list(get_task(cfg.task).mdp.end_priority),  # the first that holds wins
        **({"goal": goal_contract(cfg)} if env.observations.goal else {}),
    }


def goal_contract(cfg: TrainCfg) -> dict[str, Any]:
    """How a task with a goal places its goal and judges it (envs/randomization.place_goals)."""
    g = cfg.env.goal
    return {
        "distance": "the level's goal_distance_m along the capsule's x axis, direction +x or -x with equal odds",
        "placement": (
            "the start's base x is moved to nominal x - direction * distance / 2 plus Table 4's x offset shrunk "
            f"so that start and goal stay within +-{g.x_limit_m} m of the capsule's centre; the goal is "
            "start x + direction * distance, at the nominal base y and z (the capsule's long axis)"
        ),
        "x_limit_m": g.x_limit_m,
        "success_radius_m": g.radius_m,
        "statement": "success also needs ||goal - base position|| <= success_radius_m for the whole dwell",
    }


def contract(cfg: TrainCfg, obs_dim: int, normalizer: torch.nn.Module | None = None) -> dict[str, Any]:
    """The deployment contract of a policy trained with `cfg`: everything a controller must reproduce outside Python."""
    oc, sc = cfg.env.observations, cfg.env.sim
    frames, frame_dim = oc.actor_frames, frame_dims(oc.goal)[0]
    if obs_dim != frames * frame_dim:
        raise ValueError(f"actor input has {obs_dim} floats, config says {frames} x {frame_dim}")
    layout = (*FRAME_LAYOUT, GOAL_ROW) if oc.goal else FRAME_LAYOUT
    model = load_model(timestep_s=sc.timestep_s, cone=sc.cone)
    idx = resolve_index(model)
    policy_dt = sc.timestep_s * sc.substeps
    norm: dict[str, Any] = {"in_graph": False, "statement": "no observation normalization; raw observations go in"}
    if normalizer is not None and cfg.policy.obs_normalization:
        norm = {
            "in_graph": True,
            "statement": (
                "observation normalization (obs - mean) / (std + eps) is part of policy.onnx and policy.pt; "
                "feed raw observations, do not normalize them again"
            ),
            "eps": float(getattr(normalizer, "eps", float("nan"))),
            "samples_seen": int(getattr(normalizer, "count", torch.tensor(-1))),
        }
    target = get_task(cfg.task).target
    fixed = target.mode == "fixed"
    return {
        "contract_version": CONTRACT_VERSION,
        "model": MJCF_NAME,
        "model_keyframe": HOME_KEY,
        "obs_dim": obs_dim,
        "action_dim": NUM_JOINTS,
        "frames": frames,
        "frame_dim": frame_dim,
        "stack_order": "oldest_to_newest",
        "stack_layout": f"obs[k * {frame_dim}:(k + 1) * {frame_dim}] is frame k; k = {frames - 1} newest",
        "reset_history": (
            "at an episode's start the history is zeros except the newest frame, the start state's (with "
            "last_action 0); after every policy step the frame of the state it reached is pushed"
        ),
        "frame_layout": [
            {"name": n, "slice": [a, b], "size": b - a, "unit": u, "meaning": m} for n, a, b, u, m in layout
        ],
        "euler_convention": EULER_CONVENTION,
        "quaternion_convention": QUATERNION_CONVENTION,
        "quaternion_order": "w x y z",
        "target_attitude": {
            "mode": target.mode,
            "quat_wxyz": [float(v) for v in target.quat_wxyz] if fixed else None,
            "statement": (
                "q_target is quat_wxyz in every episode"
                if fixed
                else "q_target is the normalized base quaternion qpos[3:7] at the episode's first step"
            ),
        },
        "policy_rate_hz": round(1.0 / policy_dt, 6),
        "policy_dt_s": policy_dt,
        "physics": {
            "timestep_s": sc.timestep_s,
            "substeps": sc.substeps,
            "cone": sc.cone,
            "statement": (
                "per policy step: set ctrl = q_tar once, then mj_step `substeps` times; the observation reads "
                "qpos and qvel after the last substep. Training stepped through mujoco.rollout, which starts "
                "every policy step from a zero qacc_warmstart"
            ),
        },
        "inputs": {"name": "obs", "shape": ["batch", obs_dim], "dtype": "float32"},
        "outputs": {
            "name": "actions",
            "shape": ["batch", NUM_JOINTS],
            "dtype": "float32",
            "meaning": "deterministic policy mean a; unclipped, clip to [-1, 1] before the action map",
        },
        "action_map": action_map(cfg),
        "joints": {
            "names": list(JOINT_NAMES),
            "lower_rad": idx.joint_lower.tolist(),
            "upper_rad": idx.joint_upper.tolist(),
            "obs_offset_rad": idx.joint_mid.tolist(),
            "kp": model.actuator_gainprm[:, 0].tolist(),
            "kd": (-model.actuator_biasprm[:, 2]).tolist(),
            "torque_limit": model.actuator_forcerange[:, 1].tolist(),
            "actuator": "eq. (5) position servo: torque = clip(kp (ctrl - q) - kd qdot, -torque_limit, torque_limit)",
        },
        "normalization": norm,
        "task": task(cfg),
    }


def embed_contract(onnx_path: Path, doc: dict[str, Any]) -> None:
    """Store the contract JSON in the ONNX file's metadata_props, so the graph never travels without it."""
    model = onnx.load(str(onnx_path))
    del model.metadata_props[:]
    entry = model.metadata_props.add()
    entry.key, entry.value = ONNX_CONTRACT_KEY, json.dumps(doc)
    onnx.save(model, str(onnx_path))


def export_policy(checkpoint: str | Path, out_dir: str | Path, *, dynamo: bool = False) -> dict[str, Path]:
    """Write policy.onnx, policy.pt, policy_contract.json and the MJCF: all a robot needs to run it without astrostab.

    `dynamo=False` (default) uses the TorchScript-based ONNX exporter: same graph, but about 10x faster and silent;
    `dynamo=True` uses torch.export (the torch >= 2.9 default, what rsl_rl's own export calls get).
    """
    out = Path(out_dir)
    actor, cfg, payload = load_policy(checkpoint)
    actor = actor.to("cpu").eval()
    doc = contract(cfg, actor.obs_dim, actor.obs_normalizer if actor.obs_normalization else None)
    doc["source"] = {"checkpoint": str(Path(checkpoint).resolve()), "iter": int(payload.get("iter", -1))}

    onnx_model = actor.as_onnx(verbose=False).to("cpu").eval()

    def write_onnx(tmp: Path) -> None:
        if dynamo:
            torch.onnx.export(
                onnx_model,
                onnx_model.get_dummy_inputs(),
                str(tmp),
                opset_version=ONNX_OPSET,
                input_names=onnx_model.input_names,
                output_names=onnx_model.output_names,
                dynamic_shapes=({0: torch.export.Dim("batch")},),
                external_data=False,
                verbose=False,
                dynamo=True,
            )
        else:
            torch.onnx.export(
                onnx_model,
                onnx_model.get_dummy_inputs(),
                str(tmp),
                export_params=True,
                opset_version=ONNX_OPSET,
                input_names=onnx_model.input_names,
                output_names=onnx_model.output_names,
                dynamic_axes={"obs": {0: "batch"}, "actions": {0: "batch"}},
                dynamo=False,
            )
        embed_contract(tmp, doc)

    jit_model = torch.jit.script(actor.as_jit().to("cpu").eval())

    return {
        "onnx": _write_atomic(out / "policy.onnx", write_onnx),
        "jit": _write_atomic(out / "policy.pt", lambda tmp: jit_model.save(str(tmp))),
        "mjcf": _write_atomic(out / MJCF_NAME, lambda tmp: export_xml(tmp, timestep_s=cfg.env.sim.timestep_s,
                                                                           cone=cfg.env.sim.cone)),
        "contract": _write_atomic(
            out / "policy_contract.json", lambda tmp: tmp.write_text(json.dumps(doc, indent=2) + "\n")
        ),
    }
