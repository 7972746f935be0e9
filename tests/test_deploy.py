"""examples/deploy_mujoco.py, built from an export alone, must drive the robot exactly as AstroEnv does."""

from __future__ import annotations

import copy
import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import onnx
import pytest
import torch

from astrostab import tasks as presets
from astrostab.envs.terminations import REASONS
from astrostab.eval.export import MJCF_NAME, ONNX_CONTRACT_KEY, export_policy
from astrostab.eval.protocol import make_eval_env
from astrostab.robot import ASSETS, CONES, HOME_KEY, load_model, nominal_qpos, posture_targets, resolve_index
from astrostab.tasks import get_task, make_env
from astrostab.train.policy import deterministic_actions, load_policy
from astrostab.train.runner import Runner

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "examples" / "deploy_mujoco.py"
SHIPPED = {"start": "stabilize.pt", "cpu": "reorient.pt"}
WINDOW = 300
"""Policy steps compared (or up to the env's first episode end, which must come after MIN_STEPS)."""
MIN_STEPS = 100
# (seed, level) per policy: the start lasts; `start` ends in success at step 223, `absolute` in a collision at 145
STARTS = {"start": (42, "final"), "cpu": (42, "final"), "absolute": (2, "final")}


def _load_script():
    spec = importlib.util.spec_from_file_location("deploy_mujoco", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["deploy_mujoco"] = module
    spec.loader.exec_module(module)
    return module


dm = _load_script()


@pytest.fixture(scope="module")
def exports(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Exports of both shipped policies and of a fresh eq. (4) (absolute-mode, unfiltered, fixed-target) actor."""
    tmp = tmp_path_factory.mktemp("deploy")
    out = {}
    for name, file in SHIPPED.items():
        ckpt = ASSETS / "policies" / file
        out[name] = (ckpt, export_policy(ckpt, tmp / name)["contract"].parent)
    cfg = presets.cpu("reorient")
    cfg.runner.num_envs = 2
    cfg.env.sim.num_threads = 1
    cfg.env.actions.mode = "absolute"
    cfg.env.actions.target_filter = 0.0
    cfg.policy.actor_output_gain = 1.0  # rsl_rl's init: a policy whose actions vary
    torch.manual_seed(0)  # the same actor every run
    env = make_env(cfg.task, cfg=cfg.env, num_envs=2, seed=0)
    runner = Runner(env, cfg, log_dir=None)
    ckpt = tmp / "absolute.pt"
    runner.save(str(ckpt))
    env.close()
    out["absolute"] = (ckpt, export_policy(ckpt, tmp / "absolute")["contract"].parent)
    return out


@pytest.fixture(scope="module")
def env_runs(exports) -> dict[str, tuple]:
    """Per policy: the start (qpos, qvel) AstroEnv drew, the targets it sent to MuJoCo, its end reason, level."""
    runs = {}
    for name, (ckpt, _) in exports.items():
        seed, level = STARTS[name]
        actor, cfg, _ = load_policy(ckpt)
        env = make_eval_env(cfg, seed, level, max_level_reached=1)
        qpos, qvel = env.sim.qpos[0].numpy().copy(), env.sim.qvel[0].numpy().copy()
        obs, targets, reason = env.get_observations(), [], None
        for _ in range(WINDOW):
            obs, _, dones, _ = env.step(deterministic_actions(actor, obs))
            targets.append(env.sim._control[0, 0].copy())  # what the rollout held over the substeps
            if bool(dones[0]):
                reason = REASONS[int(env.reason[0])]
                break
        env.close()
        runs[name] = (qpos, qvel, np.array(targets), reason, env.curriculum.level)
    return runs


def _reference(exports, env_runs, name: str, contract: dict | None = None):
    """The reference controller's episode from the env's start, judged at the env's level."""
    qpos, qvel, _, _, level = env_runs[name]
    ctrl = dm.Controller(exports[name][1], contract)
    judge = dm.Judge(ctrl.contract, ctrl.model, dm.level_of(ctrl.contract, level))
    return dm.run_episode(ctrl, qpos, qvel, WINDOW, judge)


def _max_error(env_targets: np.ndarray, ref_targets: np.ndarray) -> float:
    n = min(len(env_targets), len(ref_targets))
    return float(np.abs(env_targets[:n] - ref_targets[:n]).max())


@pytest.mark.parametrize("name", ["start", "cpu", "absolute"])
def test_reference_controller_matches_env(exports, env_runs, name):
    _, _, env_targets, env_reason, _ = env_runs[name]
    assert len(env_targets) >= MIN_STEPS, "pick a start that lasts"
    ep = _reference(exports, env_runs, name)
    assert len(ep.targets) == len(env_targets)  # same episode length within the window
    assert ep.reason == env_reason  # and the same end reason (None: both still running at WINDOW)
    np.testing.assert_allclose(ep.targets, env_targets, atol=1e-4, rtol=0)


def _corrupt_filter(c):
    c["action_map"]["filter"] = 0.9


def _corrupt_center(c):
    c["action_map"]["center_rad"][0] += 0.05


def _corrupt_target(c):
    c["target_attitude"] = {"mode": "fixed", "quat_wxyz": [1.0, 0.0, 0.0, 0.0]}


def _corrupt_offset(c):
    c["joints"]["obs_offset_rad"][3] += 0.05


@pytest.mark.parametrize(
    "name, corrupt",
    [("start", _corrupt_filter), ("cpu", _corrupt_center), ("start", _corrupt_target), ("absolute", _corrupt_offset)],
)
def test_a_wrong_contract_field_breaks_the_match(exports, env_runs, name, corrupt):
    contract = copy.deepcopy(dm.load_contract(exports[name][1]))
    corrupt(contract)
    ep = _reference(exports, env_runs, name, contract)
    assert _max_error(env_runs[name][2], ep.targets) > 1e-3  # the equality check (atol 1e-4) fails clearly


def test_contract_follows_the_checkpoint_config(exports):
    for ckpt, out in exports.values():
        _, cfg, _ = load_policy(ckpt)
        c = json.loads((out / "policy_contract.json").read_text())
        idx = resolve_index(load_model(timestep_s=cfg.env.sim.timestep_s))
        a = c["action_map"]
        ac = cfg.env.actions
        if ac.mode == "absolute":
            np.testing.assert_allclose(a["center_rad"], 0.5 * (idx.joint_lower + idx.joint_upper))
            np.testing.assert_allclose(a["scale_rad"], 0.5 * (idx.joint_upper - idx.joint_lower))
        else:
            np.testing.assert_allclose(a["center_rad"], posture_targets(idx, ac.residual_center))
            np.testing.assert_allclose(a["scale_rad"], np.full(26, ac.residual_scale_rad))
        assert a["filter"] == ac.target_filter
        np.testing.assert_allclose(a["filter_init_rad"], idx.joint_mid)
        mode = get_task(cfg.task).target.mode
        assert c["target_attitude"]["mode"] == mode
        assert (c["target_attitude"]["quat_wxyz"] is None) == (mode == "start")
        sc = cfg.env.sim
        assert c["physics"] == {**c["physics"], "timestep_s": sc.timestep_s, "substeps": sc.substeps, "cone": sc.cone}
    start, cpu = (json.loads((exports[n][1] / "policy_contract.json").read_text()) for n in ("start", "cpu"))
    assert start["action_map"]["filter"] == cpu["action_map"]["filter"] == 0.95  # both shipped: brace, low-pass
    assert start["action_map"]["center_rad"][0] == -2.7 and start["target_attitude"]["mode"] == "start"
    assert cpu["target_attitude"]["quat_wxyz"] == [1.0, 0.0, 0.0, 0.0]


def test_onnx_carries_the_contract(exports):
    out = exports["start"][1]
    meta = {p.key: p.value for p in onnx.load(str(out / "policy.onnx")).metadata_props}
    assert json.loads(meta[ONNX_CONTRACT_KEY]) == json.loads((out / "policy_contract.json").read_text())


def test_mjcf_beside_the_onnx_is_the_trained_model(exports):
    for ckpt, out in exports.values():
        _, cfg, _ = load_policy(ckpt)
        c = json.loads((out / "policy_contract.json").read_text())
        assert c["model"] == MJCF_NAME
        m = mujoco.MjModel.from_xml_path(str(out / c["model"]))
        ref = load_model(timestep_s=cfg.env.sim.timestep_s)
        assert m.opt.timestep == cfg.env.sim.timestep_s
        assert m.opt.cone == CONES[cfg.env.sim.cone] == CONES[c["physics"]["cone"]]
        for field in ("actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "jnt_range", "body_mass"):
            np.testing.assert_allclose(getattr(m, field), getattr(ref, field), rtol=1e-12, atol=0)
        j = c["joints"]
        np.testing.assert_array_equal(j["kp"], m.actuator_gainprm[:, 0])
        np.testing.assert_array_equal(j["kd"], -m.actuator_biasprm[:, 2])
        np.testing.assert_array_equal(m.actuator_biasprm[:, 1], -m.actuator_gainprm[:, 0])  # a position servo
        np.testing.assert_array_equal(j["torque_limit"], m.actuator_forcerange[:, 1])


def test_each_policy_exports_the_cone_it_trained_on(exports):
    """Both shipped policies and a new run trained on the default elliptic cone (a config saved before
    `SimCfg.cone` loads as pyramidal: tests/test_config.py)."""
    cones = {name: json.loads((out / "policy_contract.json").read_text())["physics"]["cone"]
             for name, (_, out) in exports.items()}
    assert cones == {"start": "elliptic", "cpu": "elliptic", "absolute": "elliptic"}


def test_a_model_of_another_cone_is_refused(exports):
    contract = copy.deepcopy(dm.load_contract(exports["absolute"][1]))
    contract["physics"]["cone"] = "pyramidal"
    with pytest.raises(dm.ContractError, match="elliptic friction cone, contract pyramidal"):
        dm.Controller(exports["absolute"][1], contract)


def test_home_keyframe_touches_nothing(exports):
    out = exports["start"][1]
    m = mujoco.MjModel.from_xml_path(str(out / MJCF_NAME))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(HOME_KEY).id)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0  # no contact at all: neither the capsule nor itself
    np.testing.assert_allclose(d.qpos, nominal_qpos(m, resolve_index(m)), rtol=0, atol=1e-12)  # written as text
    np.testing.assert_allclose(d.ctrl, resolve_index(m).joint_mid, rtol=0, atol=1e-12)
    mujoco.mj_resetData(m, d)  # the reference pose qpos0 (all hinges 0): feet in the floor
    mujoco.mj_forward(m, d)
    assert d.ncon > 0


def _old_export(exports, tmp_path) -> Path:
    old = tmp_path / "old"
    shutil.copytree(exports["cpu"][1], old)
    c = json.loads((old / "policy_contract.json").read_text())
    c["contract_version"] = 1
    (old / "policy_contract.json").write_text(json.dumps(c))
    return old


def test_old_contract_is_refused_in_one_line(exports, tmp_path, capsys):
    old = _old_export(exports, tmp_path)
    assert dm.main([str(old), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "contract_version 1" in err and "needs 2" in err


def test_command_line_runs_and_refuses(exports, tmp_path):
    out = exports["start"][1]
    run = subprocess.run(
        [sys.executable, str(SCRIPT), str(out), "--level", "final", "--episodes", "2", "--seed", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "success rate" in run.stdout and "collision" in run.stdout
    old = _old_export(exports, tmp_path)
    run = subprocess.run([sys.executable, str(SCRIPT), str(old)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and run.stdout == "" and len(run.stderr.strip().splitlines()) == 1


def test_start_sampler_follows_table_4_and_5(exports):
    ctrl = dm.Controller(exports["start"][1])
    level = dm.level_of(ctrl.contract, "final")
    rng = np.random.default_rng(0)
    home = np.array(ctrl.model.key(HOME_KEY).qpos)
    for _ in range(20):
        qpos, qvel, goal = dm.sample_start(ctrl, level, rng)
        assert goal is None  # stabilize has no goal
        offset = qpos[0:3] - home[0:3]
        assert -1.0 <= offset[0] <= 1.0 and np.all((offset[1:] >= -0.1) & (offset[1:] <= 0.05))
        assert np.all(np.abs(qvel[0:3]) <= np.array(level.lin_vel_range_mps)) and np.all(np.abs(qvel[3:6]) <= 0.05)
        assert dm.attitude_error(qpos[3:7], np.array([1.0, 0, 0, 0])) <= np.radians(25.0) + 1e-12
        assert np.all(np.abs(qpos[7:] - home[7:]) <= 0.1 + 1e-12)
        d = ctrl.data
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(ctrl.model, d)
        assert not dm._robot_touches_world(ctrl.model, d)


@pytest.fixture(scope="module")
def traverse_export(tmp_path_factory) -> tuple[Path, Path]:
    """A fresh `traverse` actor (varying actions) and its export: the frames end with the goal."""
    tmp = tmp_path_factory.mktemp("deploy_traverse")
    cfg = presets.cpu("traverse")
    cfg.runner.num_envs = 2
    cfg.env.sim.num_threads = 1
    cfg.policy.actor_output_gain = 1.0
    torch.manual_seed(0)  # one actor every run: a random one can flail into a contact that splits the two sims
    env = make_env(cfg.task, cfg=cfg.env, num_envs=2, seed=0)
    runner = Runner(env, cfg, log_dir=None)
    ckpt = tmp / "traverse.pt"
    runner.save(str(ckpt))
    env.close()
    return ckpt, export_policy(ckpt, tmp / "traverse")["contract"].parent


def test_traverse_reference_controller_feeds_the_goal_and_matches_env(traverse_export):
    ckpt, export_dir = traverse_export
    actor, cfg, _ = load_policy(ckpt)
    env = make_eval_env(cfg, 42, "final", max_level_reached=1)
    qpos, qvel = env.sim.qpos[0].numpy().copy(), env.sim.qvel[0].numpy().copy()
    goal = env.state.goal_pos[0].double().numpy().copy()
    obs, targets, reason = env.get_observations(), [], None
    for _ in range(150):
        obs, _, dones, _ = env.step(deterministic_actions(actor, obs))
        targets.append(env.sim._control[0, 0].copy())
        if bool(dones[0]):
            reason = REASONS[int(env.reason[0])]
            break
    env.close()
    ctrl = dm.Controller(export_dir)
    assert ctrl.has_goal and ctrl.frame_dim == 91 and "goal" in ctrl.contract["task"]
    with pytest.raises(dm.ContractError, match="goal"):
        ctrl.reset(qpos, qvel)  # a goal policy without its goal is refused, not run blind
    judge = dm.Judge(ctrl.contract, ctrl.model, dm.level_of(ctrl.contract, "final"))
    ep = dm.run_episode(ctrl, qpos, qvel, len(targets), judge, goal)
    assert ep.reason == reason
    np.testing.assert_allclose(ep.targets, np.array(targets), atol=1e-4, rtol=0)
    wrong = dm.run_episode(ctrl, qpos, qvel, len(targets), None, goal + np.array([0.5, 0.0, 0.0]))
    assert np.abs(wrong.targets - np.array(targets)).max() > 1e-3  # the goal rows reach the policy


def test_traverse_start_sampler_places_the_goal_as_the_contract_says(traverse_export):
    ctrl = dm.Controller(traverse_export[1])
    level = dm.level_of(ctrl.contract, "final")
    assert level.goal_distance_m == 2.5
    rng = np.random.default_rng(0)
    home = np.array(ctrl.model.key(HOME_KEY).qpos)
    signs = set()
    for _ in range(20):
        qpos, _, goal = dm.sample_start(ctrl, level, rng)
        assert abs(abs(goal[0] - qpos[0]) - 2.5) < 1e-9 and abs(goal[0]) <= 1.5 + 1e-9 and abs(qpos[0]) <= 1.5 + 1e-9
        np.testing.assert_allclose(goal[1:], home[1:3])
        signs.add(np.sign(goal[0] - qpos[0]))
    assert signs == {-1.0, 1.0}
