"""Reliability: determinism, kill and resume, saves under SIGKILL, physics and policy faults, bad checkpoints,
unwritable run directories, and eval equal to training. Config fuzzing lives in test_config_fuzz.py."""

from __future__ import annotations

import errno
import json
import os
import pickletools
import random
import shlex
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import astrostab
import astrostab.envs.env as env_module
from astrostab.cli import main
from astrostab.envs.terminations import REASONS
from astrostab.tasks import cpu
from astrostab.train.checkpoint import (
    checkpoints_in,
    latest_checkpoint,
    load_checkpoint,
    remove_stale_temps,
    save_checkpoint,
)
from astrostab.train.policy import build_actor, deterministic_actions, load_policy
from astrostab.train.runner import train

ASTROSTAB = Path(sys.executable).with_name("astrostab")
SMALL_NETS = ["--set", "policy.actor_hidden_dims=64,64", "--set", "policy.critic_hidden_dims=64,64"]


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    """train() and evaluate() set torch's thread count process-wide; give other tests theirs back."""
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def tiny_cfg(seed: int = 0, iterations: int = 3, envs: int = 8, sim_threads: int = 0):
    """The cpu preset shrunk to seconds: 8 steps per env, small nets, one torch thread for the update."""
    cfg = cpu()
    cfg.runner.num_envs = envs
    cfg.runner.num_steps_per_env = 8
    cfg.runner.max_iterations = iterations
    cfg.runner.save_interval = 1
    cfg.runner.seed = seed
    cfg.runner.torch_threads = 1
    cfg.env.sim.num_threads = sim_threads
    cfg.policy.actor_hidden_dims = (64, 64)
    cfg.policy.critic_hidden_dims = (64, 64)
    cfg.env.curriculum.start_level = 1  # level 1's loose thresholds: episodes end within a few steps' rollout
    return cfg


def _rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _complete_rows(run_dir: Path) -> int:
    path = run_dir / "metrics.jsonl"
    return path.read_text().count("\n") if path.is_file() else 0


def _assert_state_dicts_equal(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys(), what
    for name, tensor in a.items():
        if isinstance(tensor, torch.Tensor):
            assert torch.equal(tensor, b[name]), f"{what}.{name} differs"
        elif isinstance(tensor, dict):
            _assert_state_dicts_equal(tensor, b[name], f"{what}.{name}")
        else:
            assert tensor == b[name], f"{what}.{name} differs"


# ---------------------------------------------------------------------------------------------- 1. determinism
_SNAPSHOTS: dict[tuple[int, int], dict[str, torch.Tensor]] = {}


def _training_snapshot(tmp_path: Path, seed: int, sim_threads: int) -> dict[str, torch.Tensor]:
    """Parameters and the rollout buffer after a 3-iteration, 8-env training."""
    run_dir = tmp_path / f"seed{seed}_threads{sim_threads}_{len(list(tmp_path.iterdir()))}"
    runner = train(tiny_cfg(seed=seed, iterations=3, envs=8, sim_threads=sim_threads), run_dir)
    alg, st = runner.alg, runner.alg.storage
    snap = {f"actor/{k}": v.clone() for k, v in alg.actor.state_dict().items()}
    snap |= {f"critic/{k}": v.clone() for k, v in alg.critic.state_dict().items()}
    for name in ("actions", "rewards", "dones", "values", "actions_log_prob", "returns", "advantages"):
        snap[f"storage/{name}"] = getattr(st, name).clone()
    snap |= {f"storage/observations/{k}": v.clone() for k, v in st.observations.items()}
    snap |= {f"storage/distribution_params/{i}": p.clone() for i, p in enumerate(st.distribution_params)}
    runner.env.close()
    return snap


@pytest.mark.parametrize("sim_threads", [1, 2])
def test_same_seed_is_bitwise_identical_and_another_seed_diverges(tmp_path, sim_threads):
    a = _training_snapshot(tmp_path, 0, sim_threads)
    b = _training_snapshot(tmp_path, 0, sim_threads)
    c = _training_snapshot(tmp_path, 1, sim_threads)
    _SNAPSHOTS[(0, sim_threads)] = a
    assert a.keys() == b.keys() == c.keys()
    assert int(a["storage/dones"].sum()) > 0, "the rollout should contain episode ends (resets are part of it)"
    for key in a:
        assert torch.equal(a[key], b[key]), f"{key} differs between two runs with the same seed"
    differ = [k for k in a if not torch.equal(a[k], c[k])]
    assert any(k.startswith("actor/mlp") for k in differ), "actor weights do not depend on the seed"
    for key in ("storage/observations/actor", "storage/actions", "storage/rewards", "storage/values"):
        assert key in differ, f"{key} does not depend on the seed"


def test_one_and_two_simulation_threads_train_identically(tmp_path):
    one = _SNAPSHOTS.get((0, 1)) or _training_snapshot(tmp_path, 0, 1)
    two = _SNAPSHOTS.get((0, 2)) or _training_snapshot(tmp_path, 0, 2)
    for key in one:
        assert torch.equal(one[key], two[key]), f"{key} differs between 1 and 2 simulation threads"


# ---------------------------------------------------------------------------------------------- 2. kill, resume
KILL_RUN = ["--preset", "cpu", "--seed", "5", "--iterations", "6", "--num-envs", "4",
            "--set", "runner.num_steps_per_env=8", "--set", "runner.save_interval=2",
            "--set", "runner.latest_interval=0",  # else the rolling save right after row 3 races the kill
            "--set", "runner.torch_threads=1", "--set", "teacher.enabled=false", *SMALL_NETS]


def test_sigkill_then_resume_logs_each_iteration_once_and_matches_an_uninterrupted_run(tmp_path):
    assert ASTROSTAB.is_file(), f"console script {ASTROSTAB} is missing"
    run, straight = tmp_path / "killed", tmp_path / "straight"
    log = tmp_path / "killed.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([str(ASTROSTAB), "train", *KILL_RUN, "--run-dir", str(run)],
                                stdout=out, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 300
            while _complete_rows(run) < 4:  # iterations 0-3 logged; the last checkpoint is model_2 (resumes at 3)
                assert proc.poll() is None, f"training ended before the kill:\n{log.read_text()[-2000:]}"
                assert time.monotonic() < deadline, "training too slow to reach iteration 3"
                time.sleep(0.01)
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    logged = [r["iteration"] for r in _rows(run)]
    _, payload = latest_checkpoint(run)
    resume_at = int(payload["iter"])
    # with only numbered saves, the kill lands a whole iteration before model_4 can exist
    assert resume_at == 3 and logged[-1] >= resume_at, (
        f"the kill should leave logged iterations that the resumed run repeats (logged {logged}, resume at "
        f"{resume_at})"
    )
    # as if the kill had also torn the next row in half, and hit a checkpoint save
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"iteration": 4, "env_st')
    stale = run / ".model_4.pt.k1ll3d.tmp"
    stale.write_bytes(b"PK\x03\x04 half a checkpoint")

    assert main(["train", "--resume", str(run)]) == 0
    assert [r["iteration"] for r in _rows(run)] == list(range(6)), "iterations must be contiguous, none repeated"
    assert not stale.exists(), "resume must remove temp files a killed save left behind"
    assert main(["train", *KILL_RUN, "--run-dir", str(straight)]) == 0
    a, b = load_checkpoint(straight / "model_5.pt"), load_checkpoint(run / "model_5.pt")
    for key in ("actor_state_dict", "critic_state_dict", "optimizer_state_dict"):
        _assert_state_dicts_equal(a[key], b[key], key)
    assert torch.equal(a["env_state"]["sim_state"], b["env_state"]["sim_state"])


# ---------------------------------------------------------------------------------------------- 3. saves under kill
_SAVER = textwrap.dedent(
    """
    import os, sys
    import torch
    from astrostab.train.checkpoint import checkpoints_in, save_checkpoint

    run, n = sys.argv[1], int(sys.argv[2])

    def save_forever():
        done = checkpoints_in(run)
        i = int(done[-1].stem.split("_")[1]) + 1 if done else 0
        while True:
            w = torch.arange(n, dtype=torch.float32) + i
            payload = {"actor_state_dict": {"w": w}, "critic_state_dict": {}, "optimizer_state_dict": {},
                       "iter": i, "env_state": {}, "config": {}}
            save_checkpoint(payload, os.path.join(run, f"model_{i}.pt"))
            old = os.path.join(run, f"model_{i - 3}.pt")
            if os.path.exists(old):
                os.unlink(old)
            i += 1

    print("ready", flush=True)
    for _ in sys.stdin:  # one saver per line, forked so that no kill waits for torch to import
        pid = os.fork()
        if pid == 0:
            try:
                save_forever()
            finally:
                os._exit(1)  # a saver that fails must not carry on as a second fork server
        print(pid, flush=True)
        os.waitpid(pid, 0)
        print("reaped", flush=True)
    """
)


def test_checkpoint_saves_survive_sigkill_at_random_moments(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    n = 1_000_000  # 4 MB per checkpoint
    rng = random.Random(20240601)
    script = tmp_path / "saver.py"
    script.write_text(_SAVER)
    zygote = subprocess.Popen([sys.executable, str(script), str(run), str(n)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    stale_seen, kills, child = 0, 15, None
    try:
        assert zygote.stdout.readline().strip() == "ready"
        for _ in range(kills):
            zygote.stdin.write("go\n")
            zygote.stdin.flush()
            child = int(zygote.stdout.readline())
            time.sleep(rng.uniform(0.02, 0.4))
            os.kill(child, signal.SIGKILL)
            assert zygote.stdout.readline().strip() == "reaped"
            child = None
            finals = checkpoints_in(run)
            if not finals:  # killed before its first save completed: nothing may carry a final name yet
                continue
            for path in finals:  # every file under a final name is complete
                payload = load_checkpoint(path)
                i = int(path.stem.split("_")[1])
                assert payload["iter"] == i
                assert torch.equal(payload["actor_state_dict"]["w"], torch.arange(n, dtype=torch.float32) + i)
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # the latest one loads: nothing skipped
                path, _ = latest_checkpoint(run)
            assert path == finals[-1]
            stale_seen += len(list(run.glob(".model_*.pt.*.tmp")))
    finally:
        if child is not None:
            os.kill(child, signal.SIGKILL)
        zygote.stdin.close()
        zygote.kill()
        zygote.wait()
    assert int(checkpoints_in(run)[-1].stem.split("_")[1]) >= 5, "the savers made too little progress"
    assert stale_seen > 0, "no kill landed inside a save: the test did not exercise torn saves"
    finals = set(checkpoints_in(run))
    removed = remove_stale_temps(run)
    assert not list(run.glob(".*.tmp")) and set(checkpoints_in(run)) == finals
    assert all(p.name.startswith(".model_") and p.name.endswith(".tmp") for p in removed)


# ---------------------------------------------------------------------------------------------- 4. physics faults
WORLD, FAULT_STEP = 3, 5


def _fault_rollout(inject: str | None, steps_after: int = 100) -> list[dict]:
    e = astrostab.make_env(num_envs=6, seed=5)
    gen = torch.Generator().manual_seed(9)
    records = []
    for t in range(FAULT_STEP + 1 + steps_after):
        actions = (torch.randn(6, 26, generator=gen) * 0.1).clamp(-1, 1)
        if t == FAULT_STEP and inject == "nan":
            e.sim.state[WORLD, e.index.qvel.start + 8] = float("nan")
        elif t == FAULT_STEP and inject == "huge":
            e.sim.state[WORLD, e.index.qvel.start + 6 : e.index.qvel.stop] = 1e12
        obs, rew, dones, extras = e.step(actions)
        done_ids = dones.nonzero().squeeze(-1).tolist()
        diverged_log = extras["log"].get("Episode_Termination/diverged")
        records.append({
            "state": e.sim.state.copy(),
            "actor": obs["actor"].clone(),
            "critic": obs["critic"].clone(),
            "rew": rew.clone(),
            "dones": dones.clone(),
            "reason": e.reason.clone(),
            "length": e.episode_length_buf.clone(),
            "diverged": {i: float(diverged_log[j]) for j, i in enumerate(done_ids)} if done_ids else {},
            "diverged_count": e.termination_counts["diverged"],
        })
    e.close()
    return records


@pytest.mark.parametrize("inject", ["nan", "huge"])
def test_physics_fault_resets_only_that_world_and_leaves_the_others_bitwise_alone(inject):
    faulty, control = _fault_rollout(inject), _fault_rollout(None)
    hit = faulty[FAULT_STEP]
    assert bool(hit["dones"][WORLD]) and REASONS[int(hit["reason"][WORLD])] == "diverged"
    assert hit["diverged"][WORLD] == 1.0, "Episode_Termination/diverged must log the world"
    assert sum(hit["diverged"].values()) == 1.0 and hit["diverged_count"] == 1
    assert control[FAULT_STEP]["diverged_count"] == 0
    assert int(hit["length"][WORLD]) == 0 and hit["state"][WORLD, 0] == 0.0, "the diverged world was reset"
    for t in range(FAULT_STEP):
        assert np.array_equal(faulty[t]["state"], control[t]["state"])
    # other worlds: bitwise equal to the control run until their own next reset (which draws new random starts
    # from the shared generator, shifted by the diverged world's reset)
    alive = torch.ones(6, dtype=torch.bool)
    alive[WORLD] = False
    compared = 0
    for f, c in zip(faulty[FAULT_STEP:], control[FAULT_STEP:], strict=True):
        assert torch.equal(f["rew"][alive], c["rew"][alive]) and torch.equal(f["dones"][alive], c["dones"][alive])
        alive &= ~(f["dones"] | c["dones"])
        if not bool(alive.any()):
            break
        ids = alive.nonzero().squeeze(-1)
        assert np.array_equal(f["state"][ids.numpy()], c["state"][ids.numpy()])
        assert torch.equal(f["actor"][ids], c["actor"][ids]) and torch.equal(f["critic"][ids], c["critic"][ids])
        compared += len(ids)
    assert compared >= 10, f"too few world-steps compared against the control run ({compared})"
    for f in faulty:
        assert torch.isfinite(f["rew"]).all() and torch.isfinite(f["critic"]).all()
    after = faulty[FAULT_STEP + 1 :]
    assert len(after) == 100
    assert all(np.isfinite(f["state"][WORLD]).all() and torch.isfinite(f["actor"][WORLD]).all() for f in after)
    assert faulty[-1]["diverged_count"] == 1, "the reset world diverged again"


# ---------------------------------------------------------------------------------------------- 5. policy faults
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_nonfinite_actions_never_reach_mujoco(monkeypatch, bad):
    e = astrostab.make_env(num_envs=4, seed=0)
    calls = []
    real_step = e.sim.step
    monkeypatch.setattr(e.sim, "step", lambda targets: calls.append(targets.clone()) or real_step(targets))
    e.step(torch.zeros(4, 26))
    assert len(calls) == 1, "the recorder must see a good step"
    calls.clear()
    before = (e.sim.state.copy(), e.sim._control.copy(), e.state.actions.clone(), e.common_step_counter)
    a = torch.zeros(4, 26)
    a[2, 7] = bad
    with pytest.raises(ValueError, match="from the policy"):
        e.step(a)
    assert calls == [], "non-finite actions reached the simulator"
    assert np.array_equal(before[0], e.sim.state) and np.array_equal(before[1], e.sim._control)
    assert torch.equal(before[2], e.state.actions) and before[3] == e.common_step_counter
    e.close()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_nonfinite_reward_term_is_caught(bad):
    e = astrostab.make_env(num_envs=4, seed=0)
    i, name, fn, scale = e._terms[0]
    e._terms[0] = (i, name, lambda s: torch.where(torch.arange(4) == 1, bad, fn(s)), scale)
    with pytest.raises(FloatingPointError, match="reward"):
        e.step(torch.zeros(4, 26))
    e.close()


@pytest.mark.parametrize("frame", ["actor_frame", "critic_frame"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nonfinite_observation_is_caught(monkeypatch, frame, bad):
    e = astrostab.make_env(num_envs=4, seed=0)
    e.step(torch.zeros(4, 26))
    real = getattr(env_module, frame)

    def broken(*args):
        out = real(*args)
        out[1, 3] = bad
        return out

    monkeypatch.setattr(env_module, frame, broken)
    with pytest.raises(FloatingPointError, match="observation"):
        e.step(torch.zeros(4, 26))
    e.close()


# ---------------------------------------------------------------------------------------------- 6. bad checkpoints
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 2-iteration, 4-env run (checkpoints model_0, model_1) and its in-memory runner."""
    n = torch.get_num_threads()
    run = tmp_path_factory.mktemp("trained")
    runner = train(tiny_cfg(seed=2, iterations=2, envs=4), run)
    torch.set_num_threads(n)
    yield run, runner
    runner.env.close()


class _RunsCode:
    """Unpickling this runs a shell command (touches a marker file)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {shlex.quote(str(self.marker))}",)


def _raw(src: Path) -> dict:
    return torch.load(src, map_location="cpu", weights_only=True)


def _truncated(src, dst, tmp):
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])


def _config_says_other_net(src, dst, tmp):
    payload = _raw(src)
    payload["config"]["policy"]["actor_hidden_dims"] = [32, 16]
    save_checkpoint(payload, dst)


def _weights_of_other_net(src, dst, tmp):
    payload = _raw(src)
    other = tiny_cfg()
    other.policy.actor_hidden_dims = (48,)
    payload["actor_state_dict"] = build_actor(other).state_dict()
    save_checkpoint(payload, dst)


def _without_env_state(src, dst, tmp):
    payload = _raw(src)
    del payload["env_state"]
    torch.save(payload, dst)


def _runs_code(src, dst, tmp):
    payload = _raw(src)
    payload["infos"] = {"x": _RunsCode(tmp / "MARKER")}
    torch.save(payload, dst)


@pytest.mark.parametrize(
    ("make", "needles"),
    [
        (_truncated, ["truncated or corrupt"]),
        (_config_says_other_net, ["do not fit the architecture"]),
        (_weights_of_other_net, ["do not fit the architecture"]),
        (_without_env_state, ["missing key", "env_state"]),
        (_runs_code, ["refused", "system"]),
    ],
    ids=["truncated", "config-other-arch", "weights-other-net", "missing-env_state", "pickle-runs-code"],
)
def test_bad_checkpoint_is_one_line_naming_path_and_problem(tmp_path, capsys, trained, make, needles):
    bad = tmp_path / "model_0.pt"
    make(trained[0] / "model_1.pt", bad, tmp_path)
    assert bad.stat().st_size > 0
    assert main(["eval", "--checkpoint", str(bad), "--episodes", "1", "--seeds", "42"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(bad) in err and all(n in err for n in needles), err
    assert not (tmp_path / "MARKER").exists()


def test_code_running_pickle_is_refused_by_resume_too(tmp_path, capsys, trained):
    armed = tmp_path / "armed"
    armed.mkdir()
    _runs_code(trained[0] / "model_1.pt", armed / "model_0.pt", armed)
    # proof that the payload is live, read statically (nothing is unpickled): its pickle calls os.system
    with zipfile.ZipFile(armed / "model_0.pt") as z:
        pkl = z.read(next(n for n in z.namelist() if n.endswith("data.pkl")))
    names = {w for _, arg, _ in pickletools.genops(pkl) if isinstance(arg, str) for w in arg.split()}
    assert "system" in names and names & {"os", "posix"}, names
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(trained[0] / "config.json", run / "config.json")
    _runs_code(trained[0] / "model_1.pt", run / "model_0.pt", tmp_path)
    with pytest.warns(UserWarning, match="skipping invalid checkpoint"):
        code = main(["train", "--resume", str(run)])
    assert code != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(run) in err and "no valid" in err, err
    assert not (tmp_path / "MARKER").exists(), "loading the checkpoint ran code"


def test_latest_skips_a_corrupt_newest_checkpoint_with_a_warning(tmp_path, trained):
    for name in ("model_0.pt", "model_1.pt"):
        shutil.copy(trained[0] / name, tmp_path / name)
    _truncated(trained[0] / "model_1.pt", tmp_path / "model_1.pt", tmp_path)
    (tmp_path / "model_9.pt").write_bytes(os.urandom(4096))
    with pytest.warns(UserWarning, match="skipping invalid checkpoint") as record:
        path, payload = latest_checkpoint(tmp_path)
    assert path == tmp_path / "model_0.pt" and payload["iter"] == 1
    texts = [str(w.message) for w in record]
    assert any("model_9.pt" in t for t in texts) and any("model_1.pt" in t for t in texts)


# ---------------------------------------------------------------------------------------------- 8. file system
@pytest.fixture
def no_simulator(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the simulator was built before the run directory was checked")

    monkeypatch.setattr(env_module, "make_sim", refuse)


def _train_cli(run_dir) -> int:
    return main(["train", "--preset", "cpu", "--iterations", "1", "--num-envs", "4", "--run-dir", str(run_dir)])


@pytest.mark.parametrize("where", ["under-a-file", "proc"])
def test_unwritable_run_dir_is_one_line_at_startup(tmp_path, capsys, no_simulator, where):
    if where == "under-a-file":
        (tmp_path / "file.txt").write_text("not a directory")
        run = tmp_path / "file.txt" / "run"
    else:
        assert Path("/proc/self").exists(), "this test needs Linux's /proc"
        run = Path("/proc/astrostab-reliability-run")
    assert _train_cli(run) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(run) in err, err


def test_full_run_dir_is_one_line_at_startup(tmp_path, capsys, monkeypatch, no_simulator):
    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as write() reports it: no file name

    monkeypatch.setattr(Path, "write_text", full)
    run = tmp_path / "run"
    assert _train_cli(run) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(run) in err and "No space left on device" in err, err


# ---------------------------------------------------------------------------------------------- 9. eval == training
def test_eval_path_gives_bitwise_the_training_policys_deterministic_actions(trained):
    run, runner = trained
    policy = runner.alg.get_policy()
    assert int(policy.obs_normalizer.count) > 0 and bool(policy.obs_normalizer.mean.abs().sum() > 0)
    actor, _, _ = load_policy(run / "model_1.pt")
    st = runner.alg.storage
    obs = st.observations.flatten(0, 1).clone()
    obs["actor"][:4] = runner.env.get_observations()["actor"]
    obs["critic"][:4] = runner.env.get_observations()["critic"]
    runner.alg.eval_mode()
    try:
        with torch.inference_mode():
            expected = policy(obs)
        got = deterministic_actions(actor, obs)
    finally:
        runner.alg.train_mode()
    assert got.shape == (obs.batch_size[0], 26)
    assert torch.equal(got, expected)
    with torch.no_grad():  # and the normalizer matters: without it the actions differ
        actor.obs_normalizer._mean.zero_()
        actor.obs_normalizer._std.fill_(1.0)
    assert not torch.equal(deterministic_actions(actor, obs), expected)
