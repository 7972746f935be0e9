"""Exported ONNX / TorchScript policies must act exactly like the checkpoint's actor, normalizer included."""

from __future__ import annotations

import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from tensordict import TensorDict

from astrostab.env import StabilizeEnv
from astrostab.eval.export import export_policy
from astrostab.eval.policy import deterministic_actions, load_policy
from astrostab.robot import JOINT_NAMES
from astrostab.train import config as presets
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
    env = StabilizeEnv(cfg.env, num_envs=4, seed=0)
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
    assert {p.name for p in paths.values()} == {"policy.onnx", "policy.pt", "policy_contract.json"}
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
    _, paths, _ = exported
    c = json.loads(paths["contract"].read_text())
    assert c["obs_dim"] == 1320 and c["frames"] == 15 and c["frame_dim"] == 88
    assert c["stack_order"] == "oldest_to_newest"
    assert c["policy_rate_hz"] == pytest.approx(100.0)
    layout = c["frame_layout"]
    assert [e["slice"] for e in layout] == [[0, 26], [26, 52], [52, 55], [55, 58], [58, 84], [84, 88]]
    assert sum(e["size"] for e in layout) == 88
    j = c["joints"]
    assert j["names"] == list(JOINT_NAMES) and len(j["names"]) == 26
    assert len(j["lower_rad"]) == len(j["upper_rad"]) == len(j["nominal_rad"]) == 26
    assert all(lo < mid < hi for lo, mid, hi in zip(j["lower_rad"], j["nominal_rad"], j["upper_rad"], strict=True))
    assert c["action_map"]["mode"] in ("absolute", "residual")
    assert c["normalization"]["in_graph"] is True
