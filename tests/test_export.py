"""Exported ONNX / TorchScript policies must act exactly like the checkpoint's actor, normalizer included."""

from __future__ import annotations

import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from tensordict import TensorDict

from astrostab import tasks as presets
from astrostab.envs.actions import absolute_targets
from astrostab.eval.export import ONNX_CONTRACT_KEY, action_map, export_policy
from astrostab.robot import JOINT_NAMES, load_model, posture_targets, resolve_index
from astrostab.tasks import make_env
from astrostab.train.policy import deterministic_actions, load_policy
from astrostab.train.runner import Runner

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny untrained checkpoint whose normalizer has non-trivial statistics, and its export."""
    tmp = tmp_path_factory.mktemp("export")
    cfg = presets.cpu()
    cfg.runner.num_envs = 4
    cfg.env.sim.num_threads = 1
    cfg.policy.actor_output_gain = 1.0  # rsl_rl's init: outputs that depend on the input
    env = make_env(cfg=cfg.env, num_envs=4, seed=0)
    runner = Runner(env, cfg, log_dir=None)
    actor = runner.alg.actor
    actor.train()
    g = torch.Generator().manual_seed(0)
    dim = actor.obs_dim
    shift, scale = 3.0 * torch.randn(dim, generator=g), 0.1 + 5.0 * torch.rand(dim, generator=g)
    for _ in range(4):
        x = shift + scale * torch.randn(64, dim, generator=g)
        actor.update_normalization(TensorDict({"actor": x, "critic": torch.zeros(64, 1)}, batch_size=[64]))
    assert float(actor.obs_normalizer.mean.abs().max()) > 1.0  # the statistics really moved
    ckpt = tmp / "model_0.pt"
    runner.save(str(ckpt))
    paths = export_policy(ckpt, tmp / "out")
    obs = (shift + scale * torch.randn(32, dim, generator=g)).float()
    return ckpt, paths, obs


def test_files_written(exported):
    _, paths, _ = exported
    assert {p.name for p in paths.values()} == {"policy.onnx", "policy.pt", "policy_contract.json", "astrostab.xml"}
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths.values())
    assert not list(paths["onnx"].parent.glob("*.tmp"))  # temp files were renamed or removed


def test_onnx_torchscript_and_actor_agree(exported):
    ckpt, paths, obs = exported
    actor, _, _ = load_policy(ckpt)
    ref = deterministic_actions(actor, TensorDict({"actor": obs}, batch_size=[obs.shape[0]]))
    assert ref.shape == (obs.shape[0], len(JOINT_NAMES))

    model = onnx.load(str(paths["onnx"]))
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version == 18
    sess = ort.InferenceSession(str(paths["onnx"]), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["obs"]
    assert [o.name for o in sess.get_outputs()] == ["actions"]
    (onnx_out,) = sess.run(["actions"], {"obs": obs.numpy()})
    np.testing.assert_allclose(onnx_out, ref.numpy(), atol=1e-5, rtol=0)

    jit = torch.jit.load(str(paths["jit"]))
    with torch.inference_mode():
        jit_out = jit(obs)
    torch.testing.assert_close(jit_out, ref, atol=1e-5, rtol=0)

    # the normalizer matters: without it the MLP gives clearly different actions, so the export must contain it
    with torch.inference_mode():
        raw = actor.mlp(obs)
    assert float((raw - ref).abs().max()) > 1e-2
    assert not np.allclose(onnx_out, raw.numpy(), atol=1e-3)


def test_contract(exported):
    ckpt, paths, _ = exported
    c = json.loads(paths["contract"].read_text())
    assert c["contract_version"] == 2 and c["model"] == paths["mjcf"].name
    assert c["obs_dim"] == 1320 and c["frames"] == 15 and c["frame_dim"] == 88
    assert c["stack_order"] == "oldest_to_newest"
    assert c["policy_rate_hz"] == pytest.approx(100.0)
    layout = c["frame_layout"]
    assert [e["slice"] for e in layout] == [[0, 26], [26, 52], [52, 55], [55, 58], [58, 84], [84, 88]]
    assert [e["name"] for e in layout] == [
        "joint_pos",
        "joint_vel",
        "base_ang_vel",
        "base_euler",
        "last_action",
        "q_diff",
    ]
    assert sum(e["size"] for e in layout) == 88
    j = c["joints"]
    assert j["names"] == list(JOINT_NAMES) and len(j["names"]) == 26
    for key in ("lower_rad", "upper_rad", "obs_offset_rad", "kp", "kd", "torque_limit"):
        assert len(j[key]) == 26, key
    assert all(lo < mid < hi for lo, mid, hi in zip(j["lower_rad"], j["obs_offset_rad"], j["upper_rad"], strict=True))
    assert c["normalization"]["in_graph"] is True

    # the action map is the one the checkpoint's config trains with, worked out here from the config itself
    _, cfg, _ = load_policy(ckpt)
    ac, idx = cfg.env.actions, resolve_index(load_model(timestep_s=cfg.env.sim.timestep_s))
    a = c["action_map"]
    assert a["mode"] == ac.mode == "residual" and a["clip"] == [-1.0, 1.0]
    assert a["residual_center"] == ac.residual_center == "brace"
    np.testing.assert_allclose(a["center_rad"], posture_targets(idx, ac.residual_center), rtol=0, atol=0)
    assert a["center_rad"][0] == -2.7, "the brace's shoulder pitch, not mid-range"
    assert a["scale_rad"] == [ac.residual_scale_rad] * 26 == [0.5] * 26
    assert a["filter"] == ac.target_filter == 0.95
    assert a["filter_init_rad"] == j["obs_offset_rad"] == idx.joint_mid.tolist()
    assert c["target_attitude"] == {**c["target_attitude"], "mode": "start", "quat_wxyz": None}
    assert j["kp"] == idx.kp.tolist() and j["kd"] == idx.kd.tolist() and j["torque_limit"] == idx.torque_limit.tolist()
    assert c["physics"]["timestep_s"] == cfg.env.sim.timestep_s and c["physics"]["substeps"] == cfg.env.sim.substeps


def test_contract_action_map_follows_the_config():
    """Each action-map key of the config changes the contract the way the env's _targets uses it."""
    cfg = presets.cpu()
    cfg.env.actions.residual_center, cfg.env.actions.target_filter = "nominal", 0.0
    base = action_map(cfg)
    idx = resolve_index(load_model(timestep_s=cfg.env.sim.timestep_s))
    np.testing.assert_array_equal(base["center_rad"], idx.joint_mid)
    assert base["filter"] == 0.0
    cfg.env.actions.residual_center, cfg.env.actions.target_filter, cfg.env.actions.residual_scale_rad = (
        "brace",
        0.9,
        0.3,
    )
    braced = action_map(cfg)
    np.testing.assert_array_equal(braced["center_rad"], posture_targets(idx, "brace"))
    assert braced["center_rad"] != base["center_rad"] and braced["scale_rad"] == [0.3] * 26 and braced["filter"] == 0.9
    assert braced["filter_init_rad"] == base["filter_init_rad"]  # the env's _reset_envs: mid-range, not the centre
    cfg.env.actions.mode = "absolute"
    eq4 = action_map(cfg)
    np.testing.assert_allclose(eq4["center_rad"], idx.joint_mid, rtol=0, atol=0)
    np.testing.assert_allclose(eq4["scale_rad"], 0.5 * (idx.joint_upper - idx.joint_lower), rtol=0, atol=0)
    # the contract's formula gives eq. (4) exactly where the env computes it
    a = np.random.default_rng(0).uniform(-1, 1, (64, 26))
    mapped = np.clip(np.array(eq4["center_rad"]) + np.array(eq4["scale_rad"]) * a, idx.joint_lower, idx.joint_upper)
    expected = absolute_targets(
        torch.from_numpy(a), torch.from_numpy(idx.joint_lower), torch.from_numpy(idx.joint_upper)
    )
    np.testing.assert_allclose(mapped, expected.numpy(), rtol=0, atol=1e-12)


def test_onnx_metadata_holds_the_contract(exported):
    _, paths, _ = exported
    meta = {p.key: p.value for p in onnx.load(str(paths["onnx"])).metadata_props}
    assert json.loads(meta[ONNX_CONTRACT_KEY]) == json.loads(paths["contract"].read_text())
