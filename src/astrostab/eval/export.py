"""Export a checkpoint's actor for deployment: ONNX, TorchScript and a JSON contract of what goes in and out.

The graphs are rsl_rl's own export wrappers (`MLPModel.as_onnx` / `as_jit`), so they contain the observation
normalizer and return the deterministic policy mean, exactly what `load_policy` + `deterministic_actions` give.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from astrostab.env.observations import ACTOR_FRAME_DIM
from astrostab.eval.policy import load_policy
from astrostab.robot import JOINT_NAMES, NUM_JOINTS, load_model, resolve_index
from astrostab.tasks import get_task
from astrostab.train.config import TrainCfg

ONNX_OPSET = 18
CONTRACT_VERSION = 1

# (name, start, stop, unit, meaning): the Table 1 actor frame as astrostab.env.observations.actor_frame writes it
FRAME_LAYOUT: tuple[tuple[str, int, int, str, str], ...] = (
    ("joint_pos", 0, 26, "rad", "joint position minus nominal (joint_nominal), JOINT_NAMES order"),
    ("joint_vel", 26, 52, "rad/s", "joint velocity, JOINT_NAMES order"),
    ("base_ang_vel", 52, 55, "rad/s", "base angular velocity in the base (IMU) frame, x y z"),
    ("base_euler", 55, 58, "rad", "base roll, pitch, yaw (Z-Y-X convention) of the base quaternion"),
    ("last_action", 58, 84, "1", "last action applied, i.e. the previous policy output clipped to [-1, 1]"),
    (
        "q_diff",
        84,
        88,
        "1",
        "relative orientation q_target^-1 * q_base as w x y z, sign fixed so that w >= 0 (identity on target)",
    ),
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


def contract(cfg: TrainCfg, obs_dim: int, normalizer: torch.nn.Module | None = None) -> dict[str, Any]:
    """The deployment contract of a policy trained with `cfg`: everything a controller must reproduce outside Python."""
    oc, ac, sc = cfg.env.observations, cfg.env.actions, cfg.env.sim
    frames = oc.actor_frames
    if obs_dim != frames * ACTOR_FRAME_DIM:
        raise ValueError(f"actor input has {obs_dim} floats, config says {frames} x {ACTOR_FRAME_DIM}")
    idx = resolve_index(load_model(timestep_s=sc.timestep_s))
    policy_dt = sc.timestep_s * sc.substeps
    if ac.mode == "absolute":
        equation = "q_target = 0.5 * (joint_upper - joint_lower) * a + 0.5 * (joint_upper + joint_lower)  (eq. 4)"
    else:
        equation = f"q_target = clip(joint_nominal + {ac.residual_scale_rad} * a, joint_lower, joint_upper)  (residual)"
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
    return {
        "contract_version": CONTRACT_VERSION,
        "obs_dim": obs_dim,
        "action_dim": NUM_JOINTS,
        "frames": frames,
        "frame_dim": ACTOR_FRAME_DIM,
        "stack_order": "oldest_to_newest",
        "stack_layout": f"obs[k * {ACTOR_FRAME_DIM}:(k + 1) * {ACTOR_FRAME_DIM}] is frame k; k = {frames - 1} newest",
        "reset_history": "after a reset the history is zeros except the newest frame, which is the reset state",
        "frame_layout": [
            {"name": n, "slice": [a, b], "size": b - a, "unit": u, "meaning": m} for n, a, b, u, m in FRAME_LAYOUT
        ],
        "quaternion_order": "w x y z",
        "target_quat": [float(v) for v in get_task(cfg.task).target.quat_wxyz],
        "policy_rate_hz": round(1.0 / policy_dt, 6),
        "policy_dt_s": policy_dt,
        "physics": {"timestep_s": sc.timestep_s, "substeps": sc.substeps},
        "inputs": {"name": "obs", "shape": ["batch", obs_dim], "dtype": "float32"},
        "outputs": {
            "name": "actions",
            "shape": ["batch", NUM_JOINTS],
            "dtype": "float32",
            "meaning": "deterministic policy mean a; unclipped, clip to [-1, 1] before the action map",
        },
        "action_map": {
            "mode": ac.mode,
            "equation": equation,
            "clip_actions": [-1.0, 1.0],
            "residual_scale_rad": ac.residual_scale_rad if ac.mode == "residual" else None,
        },
        "joints": {
            "names": list(JOINT_NAMES),
            "lower_rad": idx.joint_lower.tolist(),
            "upper_rad": idx.joint_upper.tolist(),
            "nominal_rad": idx.joint_mid.tolist(),
        },
        "normalization": norm,
    }


def export_policy(checkpoint: str | Path, out_dir: str | Path, *, dynamo: bool = False) -> dict[str, Path]:
    """Write policy.onnx, policy.pt and policy_contract.json for `checkpoint`, so a robot runs it without astrostab.

    `dynamo=False` (default) uses the TorchScript-based ONNX exporter: same graph, but about 10x faster and silent;
    `dynamo=True` uses torch.export (the torch >= 2.9 default, what rsl_rl's own export calls get).
    """
    out = Path(out_dir)
    actor, cfg, payload = load_policy(checkpoint)
    actor = actor.to("cpu").eval()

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
            return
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

    jit_model = torch.jit.script(actor.as_jit().to("cpu").eval())

    def write_json(tmp: Path) -> None:
        doc = contract(cfg, actor.obs_dim, actor.obs_normalizer if actor.obs_normalization else None)
        doc["source"] = {"checkpoint": str(Path(checkpoint).resolve()), "iter": int(payload.get("iter", -1))}
        tmp.write_text(json.dumps(doc, indent=2) + "\n")

    return {
        "onnx": _write_atomic(out / "policy.onnx", write_onnx),
        "jit": _write_atomic(out / "policy.pt", lambda tmp: jit_model.save(str(tmp))),
        "contract": _write_atomic(out / "policy_contract.json", write_json),
    }
