"""The MuJoCo Warp backend against the native one, on Warp's CPU device (issue 21).

MuJoCo Warp computes in float32 and native MuJoCo in float64, so the two agree to a tolerance, not bit for bit.
The first WarpSim of a process compiles Warp's kernels (~50 s on 2 cores, cached on disk afterwards), so the
envs are built once per module and every test shares them.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from astrostab.config import ConfigError, apply_overrides
from astrostab.envs.terminations import REASONS
from astrostab.robot import load_model, nominal_qpos, resolve_index
from astrostab.sim import make_sim
from astrostab.sim.rollout import RolloutSim
from astrostab.sim.warp import WarpSim, warp_device
from astrostab.tasks import cpu, make_env

N, SEED, LEVEL = 8, 5, 21


@pytest.fixture(scope="module")
def pair():
    """(native, warp) envs of the cpu recipe at the final level from the same seed, stepped under the brace
    until every env's first episode has ended on both (at most 600 steps)."""
    cfg = cpu("stabilize")
    envs = []
    for backend in ("rollout", "warp"):
        c = apply_overrides(cfg, [f"env.sim.backend={backend}", "env.sim.num_threads=1"])
        env = make_env(cfg=c.env, num_envs=N, seed=SEED)
        env.curriculum.pin(LEVEL)
        env.reset()
        envs.append(env)
    start = [(e.sim.qpos.double().clone(), e.sim.qvel.double().clone(), e.sim.sensordata.double().clone())
             for e in envs]
    zero = torch.zeros(N, 26)
    rec = {k: [[], []] for k in ("qpos", "sens", "wall", "rew", "actor", "critic", "done", "reason")}
    ended = torch.zeros(2, N, dtype=torch.bool)
    while not bool(ended.all()):
        for j, e in enumerate(envs):
            obs, rew, done, _ = e.step(zero)
            rec["qpos"][j].append(e.sim.qpos.double().clone())
            rec["sens"][j].append(e.sim.sensordata.double().clone())
            rec["wall"][j].append(e.state.limb_wall.clone())
            rec["rew"][j].append(rew.clone())
            rec["actor"][j].append(obs["actor"].clone())
            rec["critic"][j].append(obs["critic"].clone())
            rec["done"][j].append(done.clone())
            rec["reason"][j].append(torch.where(done, e.reason, -1))
            ended[j] |= done
    out = {k: [torch.stack(v) for v in pairs] for k, pairs in rec.items()}
    yield envs, start, out
    for e in envs:
        e.close()


def test_same_start_on_both_backends(pair):
    _, start, _ = pair
    (qa, va, sa), (qb, vb, sb) = start
    assert torch.equal(qa.float(), qb.float()) and torch.equal(va.float(), vb.float())  # the same sampler
    assert (sa - sb).abs().max() < 1e-3  # the probe's sensors: float32 against float64


def test_free_float_trajectory_matches_native():
    """Drift and spin touching nothing, 200 physics steps of 2 ms: the same trajectory to float32 precision."""
    m = load_model(timestep_s=0.002)
    idx = resolve_index(m)
    q0 = nominal_qpos(m, idx)
    v0 = np.zeros(m.nv)
    v0[0], v0[1], v0[3], v0[5] = 0.05, -0.03, 0.04, 0.02
    native = RolloutSim(m, idx, 2, substeps=5, nthread=1)
    warp = WarpSim(m, idx, 2, substeps=5)
    state = np.zeros((1, idx.nstate))
    state[:, idx.qpos], state[:, idx.qvel] = q0, v0
    sens = native.probe_sensors(state)
    for sim in (native, warp):
        sim.set_state(np.arange(2), np.repeat(q0[None], 2, 0), np.repeat(v0[None], 2, 0), np.repeat(sens, 2, 0))
    targets = torch.as_tensor(np.repeat(idx.joint_mid[None], 2, 0), dtype=torch.float32)
    worst = 0.0
    for _ in range(40):
        native.step(targets)
        warp.step(targets)
        worst = max(worst, float((native.qpos - warp.qpos.double()).abs().max()))
    assert not bool(warp.diverged.any())
    assert worst < 1e-4, worst
    assert float((native.qvel - warp.qvel.double()).abs().max()) < 1e-4
    assert float((native.sensordata - warp.sensordata.double()).abs().max()) < 1e-2  # torques, gyro, quat
    native.close()


def test_braced_episode_contact_onset_matches(pair):
    """Under the brace every limb reaches the wall at the same step on both backends (within one step)."""
    _, _, out = pair
    wa, wb = out["wall"]
    assert wa.any(), "the brace made no wall contact: the comparison would be empty"
    for env in range(N):
        for limb in range(4):
            ha, hb = wa[:, env, limb].nonzero(), wb[:, env, limb].nonzero()
            assert (len(ha) == 0) == (len(hb) == 0), (env, limb)
            if len(ha):
                assert abs(int(ha[0]) - int(hb[0])) <= 1, (env, limb, int(ha[0]), int(hb[0]))
    assert (wa != wb).float().mean() < 0.02  # contact flags agree on at least 98 % of the steps


def _first_episode(out: dict) -> torch.Tensor:
    """(steps, N) True up to and including the step each env's first episode ended on the native backend."""
    done = out["done"][0].int()
    return (torch.cumsum(done, 0) - done) == 0


def test_braced_episode_state_sensors_and_end_reasons_match(pair):
    """The same end reasons at the same steps; state within 1 cm / 10 mrad (measured 3e-3 at seed 5) and
    torques within 2 N m at impacts (median 1e-3) over whole braced episodes."""
    _, _, out = pair
    live = _first_episode(out)
    reasons = [torch.where(live, r, -1).amax(0) for r in out["reason"]]  # each env's first end reason
    assert torch.equal(reasons[0], reasons[1]), (reasons[0].tolist(), reasons[1].tolist())
    assert len(set(reasons[0].tolist())) > 1  # more than one kind of ending, or the comparison says little
    steps = [(torch.cumsum(d.int(), 0) == 0).sum(0) for d in out["done"]]  # steps before the first end
    assert torch.equal(steps[0], steps[1]), (steps[0].tolist(), steps[1].tolist())
    dq = (out["qpos"][0] - out["qpos"][1]).abs().amax(-1)
    assert float(dq[live].max()) < 1e-2, float(dq[live].max())
    torque_cols = pair[0][0].sensor_index.torque
    da = (out["sens"][0][..., torque_cols] - out["sens"][1][..., torque_cols]).abs().amax(-1)
    assert float(da[live].max()) < 2.0, float(da[live].max())  # measured 1.07 N m, at an impact
    assert float(da[live].median()) < 1e-3, float(da[live].median())


def test_rewards_and_observations_match(pair):
    _, _, out = pair
    live = _first_episode(out)
    dr = (out["rew"][0] - out["rew"][1]).abs()
    assert float(dr[live].max()) < 2e-2, float(dr[live].max())  # measured 5e-3 at seed 5
    for group in ("actor", "critic"):
        d = (out[group][0] - out[group][1]).abs().amax(-1)[live]
        q = torch.quantile(d, torch.tensor([0.5, 0.99])).tolist()
        # measured at seed 5: median 7e-5, 99th percentile 0.08 (actor, 15 frames) / 0.04 (critic), max 1.1 rad/s
        # (a joint velocity at an impact)
        assert q[0] < 1e-3 and q[1] < 0.2 and float(d.max()) < 3.0, (group, q, float(d.max()))


def test_state_dict_continues_exactly(pair):
    (_, warp), _, _ = pair
    snap = warp.state_dict()
    actions = 0.1 * torch.ones(N, 26)
    first = [warp.step(actions)[0]["actor"].clone() for _ in range(5)]
    warp.load_state_dict(snap)
    again = [warp.step(actions)[0]["actor"].clone() for _ in range(5)]
    for a, b in zip(first, again, strict=True):
        assert torch.equal(a, b)


def test_state_of_the_other_backend_is_refused(pair):
    (native, warp), _, _ = pair
    with pytest.raises(ValueError, match="another simulation backend"):
        warp.sim.load_state_dict(native.sim.state_dict())
    with pytest.raises(ValueError, match="another simulation backend"):
        native.sim.load_state_dict(warp.sim.state_dict())


def test_probe_leaves_worlds_unchanged(pair):
    (_, warp), _, _ = pair
    before = warp.sim.qpos.clone(), warp.sim.sensordata.clone()
    states = np.zeros((3, warp.index.nstate))
    states[:, warp.index.qpos] = warp.nominal_qpos.numpy()
    sens = warp.sim.probe_sensors(states)
    assert sens.shape == (3, warp.model.nsensordata)
    assert not (sens[:, warp.index.robot_wall] > 0).any()  # the nominal pose at the centre touches nothing
    assert torch.equal(before[0], warp.sim.qpos) and torch.equal(before[1], warp.sim.sensordata)


def test_nan_state_is_diverged_and_reset(pair):
    (_, warp), _, _ = pair
    warp.sim.qvel[1, 0] = math.nan
    _, _, done, _ = warp.step(torch.zeros(N, 26))
    assert bool(done[1]) and REASONS[int(warp.reason[1])] == "diverged"
    assert not bool(warp.sim.diverged[1])  # set_state cleared it with the new start
    assert bool(torch.isfinite(warp.sim.qpos).all()) and bool(torch.isfinite(warp.sim.qvel).all())


def test_device_names_and_config_errors():
    assert warp_device("cpu") == "cpu" and warp_device("cuda:1") == "cuda:1"
    with pytest.raises(ValueError, match="cpu or cuda"):
        warp_device("mps")
    cfg = cpu("stabilize")
    with pytest.raises(ConfigError, match=r"needs 'env\.sim\.backend' = 'warp'"):
        apply_overrides(cfg, ["runner.device=cuda"])
    with pytest.raises(ConfigError, match=r"runner\.device"):
        apply_overrides(cfg, ["env.sim.backend=warp", "runner.device=gpu"])
    with pytest.raises(ValueError, match="unknown simulation backend"):
        make_sim(type("S", (), {"backend": "jax"})(), mujoco.MjModel, None, 1)


def test_train_one_iteration_on_warp_and_resume(tmp_path):
    """`astrostab train --backend warp --num-envs 2 --iterations 1` on a machine without a GPU, then a resume."""
    from astrostab.cli import main
    from astrostab.train.checkpoint import load_checkpoint

    args = ["train", "--backend", "warp", "--num-envs", "2", "--set", "runner.num_steps_per_env=8",
            "--run-dir", str(tmp_path)]
    assert main([*args, "--iterations", "1"]) == 0
    payload = load_checkpoint(tmp_path / "model_latest.pt")
    assert payload["config"]["env"]["sim"]["backend"] == "warp"
    assert tuple(payload["env_state"]["sim_qpos"].shape) == (2, 33)
    assert main(["train", "--resume", str(tmp_path), "--iterations", "2"]) == 0
    assert load_checkpoint(tmp_path / "model_latest.pt")["iter"] == 2


def test_bench_backend_rows(tmp_path):
    """`astrostab bench --backend warp` measures physics, env and training samples/s and writes them to JSON."""
    import json

    from astrostab.cli import main

    out = tmp_path / "warp.json"
    assert main(["bench", "--backend", "warp", "--envs", "2", "--steps", "3", "--steps-per-env", "4",
                 "--physics", "cpu", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["backend"] == "warp" and row["num_envs"] == 2
    assert all(row["sps"][k] > 0 for k in ("physics", "env", "train"))


def test_torchrun_process_device(monkeypatch):
    """Under torchrun each process trains on cuda:LOCAL_RANK (rsl_rl checks it); a CPU run cannot be spread."""
    from astrostab.train.runner import distributed_rank, process_device

    cfg = apply_overrides(cpu("stabilize"), ["env.sim.backend=warp", "runner.device=cuda"])
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)  # as on a 2-GPU machine
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert distributed_rank() == (0, 0, 1) and process_device(cfg) == "cuda"
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert distributed_rank() == (1, 1, 2) and process_device(cfg) == "cuda:1"
    with pytest.raises(ValueError, match="--device cuda"):
        process_device(cpu("stabilize"))
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    with pytest.raises(ValueError, match="sees 1 CUDA GPUs"):
        process_device(cfg)  # cuda:1 on a machine with one GPU


def test_cuda_without_a_gpu_is_one_line(tmp_path, capsys, monkeypatch):
    from astrostab.cli import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # a machine without a GPU
    rc = main(["train", "--backend", "warp", "--device", "cuda", "--num-envs", "2", "--run-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and len(err) == 1 and "CUDA GPUs" in err[0], err


def test_per_world_friction_and_gains_on_warp_match_native():
    """env.domain's friction and kp draws on the warp backend: each world its own field values (the same draws
    as native), and braced trajectories that follow native's with the same draws far closer than native's without
    them (low friction slides, so float32 against float64 parts sooner than in the nominal test)."""
    dr = ["env.domain.friction_scale=0.4,0.6", "env.domain.kp_scale=0.8,1.2"]
    envs = []
    for backend, extra in (("rollout", dr), ("warp", dr), ("rollout", [])):
        c = apply_overrides(cpu("stabilize"), [*extra, f"env.sim.backend={backend}", "env.sim.num_threads=1"])
        env = make_env(cfg=c.env, num_envs=N, seed=SEED)
        env.curriculum.pin(LEVEL)
        env.reset()
        envs.append(env)
    native, warp, _ = envs
    try:
        fr = warp.sim.world_field("geom_friction")[:, :, 0].double()
        want = torch.tensor(np.stack([m.geom_friction[:, 0] for m in native.sim._models]))
        assert fr.shape == (N, native.model.ngeom) and torch.allclose(fr, want, atol=1e-6)
        assert len(set(fr[:, 0].tolist())) == N, "each world its own draw"
        kp = warp.sim.world_field("actuator_gainprm")[:, :, 0].double()
        assert torch.allclose(kp, torch.tensor(np.stack([m.actuator_gainprm[:, 0] for m in native.sim._models])),
                              rtol=1e-6)
        zero, gap, moved = torch.zeros(N, 26), 0.0, 0.0
        for _ in range(150):  # contacts from step 20-40: the hands and feet slide on the walls
            done = [e.step(zero)[2] for e in envs]
            if bool(torch.stack(done).any()):
                break
            q = [e.sim.qpos.double() for e in envs]
            gap, moved = max(gap, float((q[0] - q[1]).abs().max())), max(moved, float((q[0] - q[2]).abs().max()))
        # measured: 0.024 rad between the backends with the draws, 0.68 between native with and without them
        assert gap < 0.05 and gap < 0.1 * moved, (gap, moved)
    finally:
        for e in envs:
            e.close()
