"""Throughput benchmark: every stage of training beside the raw physics limit of the same model.

For each number of envs N and each thread count T, measured in one process and alternating:

  raw     the exported MJCF stepped by one persistent `mujoco.rollout.Rollout` alone: N worlds,
          10 physics steps per policy step, preallocated arrays, `skip_checks=True`, no MDP.
          Worlds start from the env's own start states and get the same kind of random targets,
          so the physics work (contacts) is comparable to the env's.
  replay  Rollout alone on the exact start states and targets of the timed env pass (recorded in
          an untimed second pass from a bitwise snapshot): identical physics, so env / replay is the
          cost of everything that is not physics.
  env     `AstroEnv.step` under random actions: physics + MDP + resets + observations.
  env_compiled  the same env with `env.compile_mdp=true` (the MDP maths fused by TorchInductor),
          its own replay beside it; same seed, actions and start states as `env`.
  policy  the actor MLP (the cpu recipe) on an (N, 1320) batch, deterministic, inference mode.
  rollout the storage fill of a PPO iteration: stochastic actor + critic + env step + storage.
  ppo     `alg.compute_returns` + `alg.update()` on a full storage (N x num_steps_per_env samples).
  train   one full `Runner.learn(1)` iteration after a warm-up iteration.

Every rate is in policy steps (samples) per second and is compared with raw at the same N and T.
Peak RSS per env comes from fresh subprocesses (one per N), so nothing of this process leaks in.
`--peer` adds gymnasium Sync/AsyncVectorEnv baselines (astrostab/bench/peer_gym.py).
"""

from __future__ import annotations

import contextlib
import copy
import gc
import importlib
import io
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from mujoco import rollout

from astrostab.config import validate
from astrostab.robot import export_xml, load_model

COMPONENTS = ("raw", "env", "env_compiled", "policy", "ppo", "train")
"""Components selectable with --components (all by default); `rollout` is measured with `ppo` (it fills the
storage). `env_compiled` compiles for ~20 s per N first; where TorchInductor cannot compile (no C++
compiler), its row is left out with a warning and everything else is measured."""

ACTION_STD = 0.3
"""Random actions: N(0, 0.3) clamped to [-1, 1], the same as `astrostab demo`."""

BANK = 8
"""Distinct preallocated action / control sets cycled through, so no RNG runs inside a timed loop."""

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------- helpers
@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with torch's intra-op thread count set to `n`."""
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _rate(samples: int, fn: Callable[[], None]) -> float:
    """`samples` divided by the wall time of one call of `fn`."""
    t0 = time.perf_counter()
    fn()
    return samples / (time.perf_counter() - t0)


def auto_steps(num_envs: int, steps: int = 0) -> int:
    """Policy steps per timed measurement: `steps`, or about 20k samples (at least 10 steps)."""
    return steps or max(10, 20_000 // num_envs)


def random_actions(num_envs: int, num_actions: int, seed: int, bank: int = BANK) -> torch.Tensor:
    """(bank, N, 26) float32 actions drawn from N(0, 0.3), clamped to [-1, 1]."""
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(bank, num_envs, num_actions, generator=gen).mul_(ACTION_STD).clamp_(-1.0, 1.0)


def machine_info() -> dict[str, Any]:
    """CPU, core counts, load and library versions (so a JSON file says where it came from)."""
    import psutil

    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": model,
        "logical_cpus": os.cpu_count(),
        "physical_cores": psutil.cpu_count(logical=False),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "torch": torch.__version__,
        "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        # how torch's idle OpenMP workers wait (astrostab sets GOMP_SPINCOUNT unless you did)
        "openmp": {k: os.environ.get(k) for k in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY", "OMP_NUM_THREADS")},
    }


# ---------------------------------------------------------------------- (a) raw physics
class RawPhysics:
    """N worlds of the exported model stepped by one persistent Rollout, every array preallocated."""

    def __init__(self, model: mujoco.MjModel, start: np.ndarray, controls: np.ndarray, nthread: int, substeps: int):
        n, ns = start.shape
        self.num_envs, self.substeps = n, substeps
        self.start = np.ascontiguousarray(start, dtype=np.float64)
        self.state = self.start.copy()
        self.controls = np.ascontiguousarray(controls, dtype=np.float64)  # (bank, N, substeps, nu)
        self.traj = np.zeros((n, substeps, ns))
        self.sens = np.zeros((n, substeps, model.nsensordata))
        self.models = [model] * n  # skip_checks needs one model per world
        self.datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
        self._rollout = rollout.Rollout(nthread=nthread)
        self._k = 0

    def step(self) -> None:
        """One policy step: `substeps` physics steps of every world holding this step's targets."""
        ctrl = self.controls[self._k % len(self.controls)]
        self._k += 1
        self._rollout.rollout(
            self.models, self.datas, self.state, ctrl, nstep=self.substeps, skip_checks=True,
            state=self.traj, sensordata=self.sens,
        )
        self.state[:] = self.traj[:, -1]

    def rate(self, steps: int, warmup: int = 3) -> float:
        """Policy steps/s over `steps` steps, starting again from the start states."""
        self.state[:] = self.start
        for _ in range(warmup):
            self.step()

        def run() -> None:
            for _ in range(steps):
                self.step()

        return _rate(self.num_envs * steps, run)

    def close(self) -> None:
        """Stop the thread pool."""
        self._rollout.close()


class ReplayPhysics:
    """The env's own physics work, replayed by Rollout alone: the exact (state, targets) of a timed env pass.

    A free-running `RawPhysics` world is never reset, so it drifts into other contact states than the
    env's worlds and the ratio env / raw wanders (0.79-1.15 in benchmarks/README.md). Replaying the
    recorded start state and control of every world and step makes the physics identical, so
    env / replay is the cost of everything that is not physics: MDP, resets, observations.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, nthread: int, substeps: int):
        ns = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.num_envs, self.substeps = num_envs, substeps
        self.traj = np.zeros((num_envs, substeps, ns))
        self.sens = np.zeros((num_envs, substeps, model.nsensordata))
        self.models = [model] * num_envs
        self.datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
        self._rollout = rollout.Rollout(nthread=nthread)
        self.starts = self.controls = np.zeros(0)

    def record(self, env, actions: torch.Tensor, steps: int) -> None:
        """Step `env` as `env_rate` does (untimed), keeping each step's start states and held targets."""
        sim = env.sim
        self.starts = np.empty((steps, *sim.state.shape))
        self.controls = np.empty((steps, *sim._control.shape))
        with torch.inference_mode():
            for i in range(steps):
                self.starts[i] = sim.state
                env.step(actions[i % len(actions)])
                self.controls[i] = sim._control

    def rate(self) -> float:
        """Policy steps/s of Rollout over the recorded steps."""

        def run() -> None:
            for start, ctrl in zip(self.starts, self.controls, strict=True):
                self._rollout.rollout(
                    self.models, self.datas, start, ctrl, nstep=self.substeps, skip_checks=True,
                    state=self.traj, sensordata=self.sens,
                )

        return _rate(self.num_envs * len(self.starts), run)

    def close(self) -> None:
        """Stop the thread pool."""
        self._rollout.close()


def export_model(tmpdir: str | Path, timestep_s: float) -> mujoco.MjModel:
    """The robot-plus-capsule MJCF written by `robot.export_xml` and compiled back from that file."""
    path = export_xml(Path(tmpdir) / "astrostab_scene.xml")
    model = mujoco.MjModel.from_xml_path(str(path))
    model.opt.timestep = timestep_s
    return model


def env_targets(env, actions: torch.Tensor) -> np.ndarray:
    """(bank, N, substeps, nu) joint targets of eq. (4) for a bank of actions, held over the substeps."""
    lo, hi = env.joint_lower.double(), env.joint_upper.double()
    targets = 0.5 * (hi - lo) * actions.double() + 0.5 * (hi + lo)
    return targets.unsqueeze(2).expand(-1, -1, env.sim.substeps, -1).contiguous().numpy()


# ---------------------------------------------------------------------- (b)-(e) env, policy, PPO, training
def env_rate(env, actions: torch.Tensor, steps: int, warmup: int = 3) -> float:
    """Policy steps/s of `env.step` over a bank of random actions (inference mode, as rsl_rl steps it)."""
    bank = len(actions)
    with torch.inference_mode():
        for i in range(warmup):
            env.step(actions[i % bank])

        def run() -> None:
            for i in range(steps):
                env.step(actions[i % bank])

        return _rate(env.num_envs * steps, run)


def env_and_replay_rates(env, replay: ReplayPhysics, actions: torch.Tensor, steps: int) -> tuple[float, float]:
    """(env, replay) steps/s over the same trajectory: a timed env pass, then its physics replayed alone."""
    env_rate(env, actions, 0)  # warm-up steps
    snapshot = env.state_dict()
    sps = env_rate(env, actions, steps, warmup=0)
    env.load_state_dict(snapshot)  # bitwise: the recording pass repeats the timed pass exactly
    replay.record(env, actions, steps)
    return sps, replay.rate()


def policy_rate(actor: torch.nn.Module, obs, steps: int, nthread: int, warmup: int = 3) -> float:
    """Samples/s of deterministic actor inference on one (N, 1320) batch."""
    with torch_threads(nthread), torch.inference_mode():
        for _ in range(warmup):
            actor(obs)

        def run() -> None:
            for _ in range(steps):
                actor(obs)

        return _rate(obs.batch_size[0] * steps, run)


def ppo_rates(runner, nthread: int) -> tuple[float, float]:
    """(rollout, update) samples/s: fill the storage by one rollout, then compute_returns + update()."""
    alg, env = runner.alg, runner.env
    k = runner.cfg["num_steps_per_env"]
    samples = env.num_envs * k
    alg.train_mode()
    with torch_threads(nthread):
        obs = env.get_observations()
        t0 = time.perf_counter()
        with torch.inference_mode():
            for _ in range(k):
                actions = alg.act(obs)
                obs, rewards, dones, extras = env.step(actions)
                alg.process_env_step(obs, rewards, dones, extras)
        t1 = time.perf_counter()
        with torch.inference_mode():
            alg.compute_returns(obs)
        alg.update()
        t2 = time.perf_counter()
    return samples / (t1 - t0), samples / (t2 - t1)


def train_rate(runner, nthread: int) -> tuple[float, float, float]:
    """Samples/s of one `runner.learn(1)` and its (collect_s, learn_s) split as rsl_rl reports it."""
    split: dict[str, float] = {}
    original = runner.logger.log

    def log(*args, **kwargs):
        split["collect"], split["learn"] = kwargs["collect_time"], kwargs["learn_time"]
        return original(*args, **kwargs)

    runner.logger.log = log
    try:
        with torch_threads(nthread):
            rate = _rate(runner.env.num_envs * runner.cfg["num_steps_per_env"], lambda: runner.learn(1))
    finally:
        runner.logger.log = original
    return rate, split.get("collect", float("nan")), split.get("learn", float("nan"))


def train_bound(raw_sps: float, update_sps: float) -> float:
    """Highest train / raw a learner with this update can reach: the rollout costs only its raw physics.

    An iteration of S samples takes at least S / raw (physics) + S / update (the PPO update, measured), so
    train / raw <= 1 / (1 + raw / update). Policy inference, the MDP and rsl_rl's bookkeeping only lower it.
    """
    return 1.0 / (1.0 + raw_sps / update_sps)


PHYSICS = {"paper": {"timestep_s": 0.001, "substeps": 10}, "cpu": {}}
"""Physics of a measurement: the paper's 1 ms x 10 substeps (the issue's targets), or the cpu preset's own."""


def apply_physics(env_cfg, physics: str):
    """Set the sim timestep and substeps of `physics` (a PHYSICS key) on an env config, in place."""
    if physics not in PHYSICS:
        raise ValueError(f"physics must be one of {sorted(PHYSICS)}, got {physics!r}")
    for key, value in PHYSICS[physics].items():
        setattr(env_cfg.sim, key, value)
    return env_cfg


def train_cfg(num_envs: int, nthread: int, steps_per_env: int = 0, physics: str = "paper"):
    """The cpu recipe sized for this measurement (envs, rollout threads, rollout length) with `physics`."""
    from astrostab.tasks import cpu

    cfg = cpu()
    cfg.runner.num_envs = num_envs
    cfg.env.sim.num_threads = nthread
    apply_physics(cfg.env, physics)
    if steps_per_env:
        cfg.runner.num_steps_per_env = steps_per_env
    return cfg


def measure_case(
    num_envs: int,
    nthread: int,
    model: mujoco.MjModel,
    steps: int,
    repeats: int,
    steps_per_env: int = 0,
    components: Sequence[str] = COMPONENTS,
    seed: int = 0,
    physics: str = "paper",
    compile_mdp: bool = False,
) -> dict[str, Any]:
    """All selected components at one (N, T); best of `repeats` rounds, each round raw first, then the rest.

    `compile_mdp`: the `ppo` and `train` rows step the compiled env (env.compile_mdp=true); `env` stays eager.
    """
    from astrostab.tasks import make_env
    from astrostab.train.policy import build_actor, dummy_obs
    from astrostab.train.runner import Runner

    cfg = train_cfg(num_envs, nthread, steps_per_env, physics)
    torch.manual_seed(seed)
    env = make_env(cfg.task, cfg=cfg.env, num_envs=num_envs, seed=seed)
    env_c = None
    learner_steps = ("ppo" in components or "train" in components)
    if "env_compiled" in components or (compile_mdp and learner_steps):
        cfg_c = copy.deepcopy(cfg.env)
        cfg_c.compile_mdp = True
        try:
            env_c = make_env(cfg.task, cfg=cfg_c, num_envs=num_envs, seed=seed)
        except RuntimeError as err:  # the compile failed: say so, measure the rest
            if compile_mdp and learner_steps:  # the learner rows were asked for on a compiled env
                env.close()
                raise
            print(f"warning: no env_compiled row at {num_envs} envs: {str(err).splitlines()[0]}", file=sys.stderr)
    actions = random_actions(num_envs, env.num_actions, seed)
    raw = RawPhysics(model, env.sim.state.copy(), env_targets(env, actions), nthread, cfg.env.sim.substeps)
    replay = ReplayPhysics(model, num_envs, nthread, cfg.env.sim.substeps)
    actor = obs = runner = None
    if "policy" in components:
        actor = build_actor(cfg).eval()
        obs = dummy_obs(cfg, num_envs)
        obs["actor"].normal_(generator=torch.Generator().manual_seed(seed))
    if learner_steps:
        with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints both networks
            runner = Runner(env_c if compile_mdp else env, cfg, log_dir=None)
    best: dict[str, float] = {}
    pairs: list[float] = []  # env / replay of each round (same trajectory)
    pairs_c: list[float] = []  # the same for env_compiled
    split = {"collect_s": float("nan"), "learn_s": float("nan")}

    def keep(name: str, value: float) -> None:
        best[name] = max(best.get(name, 0.0), value)

    try:
        if "train" in components:
            train_rate(runner, nthread)  # warm-up iteration (allocations, optimizer state, first-call costs)
        elif "ppo" in components:
            ppo_rates(runner, nthread)
        for _ in range(repeats):
            keep("raw", raw.rate(steps))
            if "env" in components:
                env_sps, replay_sps = env_and_replay_rates(env, replay, actions, steps)
                keep("env", env_sps)
                keep("replay", replay_sps)
                pairs.append(env_sps / replay_sps)
            if env_c is not None and "env_compiled" in components:
                env_sps, replay_sps = env_and_replay_rates(env_c, replay, actions, steps)
                keep("env_compiled", env_sps)
                keep("replay_compiled", replay_sps)
                pairs_c.append(env_sps / replay_sps)
            if "policy" in components:
                keep("policy", policy_rate(actor, obs, steps, nthread))
            if "ppo" in components:
                roll, upd = ppo_rates(runner, nthread)
                keep("rollout", roll)
                keep("ppo", upd)
            if "train" in components:
                rate, collect_s, learn_s = train_rate(runner, nthread)
                if rate >= best.get("train", 0.0):
                    split = {"collect_s": collect_s, "learn_s": learn_s}
                keep("train", rate)
    finally:
        raw.close()
        replay.close()
        env.close()
        if env_c is not None:
            env_c.close()
    substeps = cfg.env.sim.substeps
    row: dict[str, Any] = {
        "num_envs": num_envs,
        "threads": nthread,
        "steps": steps,
        "num_steps_per_env": cfg.runner.num_steps_per_env,
        "learner_env_compiled": bool(compile_mdp and learner_steps),
        "sps": best,
        "ratio_to_raw": {k: v / best["raw"] for k, v in best.items() if k != "raw"},
        "raw_physics_steps_per_s": best["raw"] * substeps,
        "raw_physics_steps_per_s_per_thread": best["raw"] * substeps / nthread,
    }
    if "train" in best:
        row["train_split_s"] = split
    if "ppo" in best:
        row["train_bound"] = train_bound(best["raw"], best["ppo"])
    # flat keys of the first version of this file
    row["raw_sps"] = best["raw"]
    if "env" in best:
        row["env_sps"], row["ratio"] = best["env"], best["env"] / best["raw"]
        row["replay_sps"] = best["replay"]
        row["env_over_replay_rounds"] = [round(x, 4) for x in pairs]
        row["env_over_replay"] = float(np.median(pairs))
    if "env_compiled" in best:
        row["env_compiled_over_replay_rounds"] = [round(x, 4) for x in pairs_c]
        row["env_compiled_over_replay"] = float(np.median(pairs_c))
    del runner, actor, env, env_c, raw, replay
    gc.collect()
    return row


# ---------------------------------------------------------------------- peak RSS in fresh subprocesses
def _peak_rss_bytes() -> int:
    """High-water RSS of this process: VmHWM on Linux (ru_maxrss would include the parent's, across exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    import psutil

    info = psutil.Process().memory_info()
    return int(getattr(info, "peak_wset", info.rss))


def rss_child(argv: Sequence[str]) -> None:
    """Subprocess body: `mode num_envs threads steps steps_per_env`; prints one JSON line of RSS figures.

    mode `baseline` imports and compiles everything the other modes use and builds no env;
    `env` builds the env and steps it; `train` also builds the Runner and runs one learn(1).
    """
    import psutil

    from astrostab.tasks import make_env
    from astrostab.train.runner import Runner

    mode, n, t, steps, steps_per_env = argv[0], int(argv[1]), int(argv[2]), int(argv[3]), int(argv[4])
    cfg = train_cfg(n, t, steps_per_env, argv[5] if len(argv) > 5 else "paper")
    load_model(timestep_s=cfg.env.sim.timestep_s)
    torch.zeros(8).add_(1.0)
    if mode in ("env", "train"):
        env = make_env(cfg.task, cfg=cfg.env, num_envs=n, seed=0)
        actions = random_actions(n, env.num_actions, 0)
        env_rate(env, actions, steps)
        if mode == "train":
            with contextlib.redirect_stdout(io.StringIO()):
                runner = Runner(env, cfg, log_dir=None)
            runner.learn(1)
    rss = psutil.Process().memory_info().rss
    print(json.dumps({"mode": mode, "num_envs": n, "rss_bytes": rss, "peak_rss_bytes": _peak_rss_bytes()}))


def _run_child(mode: str, n: int, t: int, steps: int, steps_per_env: int, physics: str = "paper") -> dict[str, Any]:
    code = "import sys; from astrostab.bench import rss_child; rss_child(sys.argv[1:])"
    args = [sys.executable, "-c", code, mode, str(n), str(t), str(steps), str(steps_per_env), physics]
    paths = [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}
    out = subprocess.run(args, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"RSS subprocess ({mode}, {n} envs) failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure_rss(envs: Sequence[int], nthread: int, steps: int = 50, train: bool = False,
                steps_per_env: int = 0, physics: str = "paper") -> dict[str, Any]:
    """Peak RSS of a fresh process per N (env, and env + one training iteration) minus a baseline process."""
    base = _run_child("baseline", 1, nthread, steps, steps_per_env, physics)
    rows = []
    for n in envs:
        for mode in ("env", "train") if train else ("env",):
            r = _run_child(mode, n, nthread, steps, steps_per_env, physics)
            r["peak_rss_per_env_bytes"] = (r["peak_rss_bytes"] - base["peak_rss_bytes"]) / n
            rows.append(r)
            print(
                f"rss   envs {n:5d}  {mode:5s}  peak {r['peak_rss_bytes'] / 2**20:8.1f} MiB  "
                f"per env {r['peak_rss_per_env_bytes'] / 2**10:8.1f} KiB  "
                f"(baseline {base['peak_rss_bytes'] / 2**20:.1f} MiB)",
                flush=True,
            )
    return {"threads": nthread, "steps": steps, "baseline": base, "rows": rows}


# ---------------------------------------------------------------------- peer baseline
def load_peer():
    """The Gymnasium peer baselines (`astrostab.bench.peer_gym`), part of the installed package."""
    return importlib.import_module("astrostab.bench.peer_gym")


# ---------------------------------------------------------------------- plot
LINESTYLES = ("-", "--", ":", "-.")
COLORS = {"raw": "black", "env": "tab:blue", "env_compiled": "tab:pink", "rollout": "tab:cyan", "policy": "tab:green",
          "ppo": "tab:orange", "train": "tab:red"}


def plot(results: dict[str, Any], png_path: str | Path) -> Path:
    """Scaling curves: samples/s and ratio to raw vs num_envs, one color per component, one style per threads."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    rows = results["rows"]
    threads = sorted({r["threads"] for r in rows})
    names = [c for c in COLORS if any(c in r["sps"] for r in rows)]
    ncols = 3 if results.get("rss") else 2
    fig, axes = plt.subplots(1, ncols, figsize=(5.5 * ncols, 4.5))
    ax_sps, ax_ratio = axes[0], axes[1]
    for t_i, t in enumerate(threads):
        style = LINESTYLES[t_i % len(LINESTYLES)]
        sub = sorted((r for r in rows if r["threads"] == t), key=lambda r: r["num_envs"])
        for name in names:
            pts = [(r["num_envs"], r["sps"][name]) for r in sub if name in r["sps"]]
            if not pts:
                continue
            x, y = zip(*pts, strict=True)
            ax_sps.plot(x, y, style, marker="o", ms=3, color=COLORS[name], label=f"{name} ({t} thr)")
            if name != "raw":
                yr = [r["ratio_to_raw"][name] for r in sub if name in r["sps"]]
                ax_ratio.plot(x, yr, style, marker="o", ms=3, color=COLORS[name], label=f"{name} ({t} thr)")
        bound = [(r["num_envs"], r["train_bound"]) for r in sub if "train_bound" in r]
        if bound:  # the most the measured update allows train / raw to be
            x, y = zip(*bound, strict=True)
            ax_ratio.plot(x, y, style, marker="_", ms=14, mew=2, color=COLORS["train"], alpha=0.6,
                          label=f"train bound ({t} thr)")
    peer = results.get("peer")
    if peer:
        for r in peer["rows"]:
            for key, marker, color in (("sync_sps", "v", "gray"), ("async_sps", "^", "dimgray"),
                                       ("astrostab_sps", "*", "tab:purple")):
                ax_sps.plot([r["num_envs"]], [r[key]], marker, color=color, ms=9, ls="none")
        ax_sps.plot([], [], "v", color="gray", ls="none", label="peer SyncVectorEnv")
        ax_sps.plot([], [], "^", color="dimgray", ls="none", label="peer AsyncVectorEnv")
        ax_sps.plot([], [], "*", color="tab:purple", ls="none", label="astrostab (gym API, peer run)")
    ax_ratio.axhline(0.9, color="tab:blue", lw=0.8, ls=":", label="target env 0.9x")
    ax_ratio.axhline(0.5, color="tab:red", lw=0.8, ls=":", label="target train 0.5x")
    envs = sorted({r["num_envs"] for r in rows})
    ax_sps.set(yscale="log", ylabel="policy steps (samples) / s", title="throughput per component")
    ax_ratio.set(yscale="log", ylabel="x raw physics (same num_envs, threads)", title="ratio to raw physics")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.set_xticks(envs, [str(n) for n in envs])
        ax.minorticks_off()
        ax.set_xlabel("num_envs")
        ax.grid(alpha=0.3)
    for ax in (ax_sps, ax_ratio):  # labelled ticks at 1, 2, 5 x 10^k: a range within one decade still gets some
        ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax_sps.legend(fontsize=6, ncol=2)
    ax_ratio.legend(fontsize=6, ncol=2)
    if ncols == 3:
        ax = axes[2]
        for mode, style in (("env", "-"), ("train", "--")):
            pts = [(r["num_envs"], r["peak_rss_bytes"] / 1e9) for r in results["rss"]["rows"] if r["mode"] == mode]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, style, marker="o", ms=3, color="tab:brown", label=f"{mode} process")
        ax.axhline(2.0, color="gray", lw=0.8, ls=":", label="target 2 GB at 1024 envs")
        ax.set(ylabel="peak RSS (GB)", title=f"peak RSS of a fresh process ({results['rss']['threads']} thr)")
        ax.legend(fontsize=7)
    m = results.get("machine", {})
    fig.suptitle(f"astrostab bench: {m.get('cpu', '?')} ({m.get('physical_cores', '?')} cores), "
                 f"{results['substeps']} substeps", fontsize=9)
    fig.tight_layout()
    out = Path(png_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------- plan and estimate
RATES = {"raw_per_thread": 5_000.0, "env": 0.5, "rollout": 0.4, "update": 5_000.0, "policy": 200_000.0,
         "peer": 1_000.0, "setup_s": 3.0, "compile_s": 20.0, "rss_child_s": 8.0}
"""Rough rates behind `estimate_case_s` (a busy 2-core host, paper physics; a quiet one is faster): raw policy
steps/s per thread, env and rollout as fractions of raw, PPO update, actor and gymnasium-peer samples/s, fixed s."""


def estimate_case_s(num_envs: int, nthread: int, steps: int, repeats: int, num_steps_per_env: int,
                    components: Sequence[str], physics: str = "paper", compile_mdp: bool = False) -> float:
    """Rough seconds of one `measure_case`, said before it starts (a guess from RATES, not a measurement)."""
    r = RATES
    raw = r["raw_per_thread"] * min(nthread, os.cpu_count() or 1) * (2.0 if physics == "cpu" else 1.0)
    samples, storage = num_envs * (steps + 3), num_envs * num_steps_per_env
    env_pass = 2 * samples / (r["env"] * raw) + samples / raw  # the timed pass, its recording and the replay
    one_round = samples / raw
    one_round += env_pass * (("env" in components) + ("env_compiled" in components))
    one_round += samples / r["policy"] if "policy" in components else 0.0
    learner = storage / (r["rollout"] * raw) + storage / r["update"]
    one_round += learner * (("ppo" in components) + ("train" in components))
    compiled = "env_compiled" in components or (compile_mdp and ({"ppo", "train"} & set(components)))
    warmup = learner if {"ppo", "train"} & set(components) else 0.0
    return r["setup_s"] + r["compile_s"] * bool(compiled) + warmup + repeats * one_round


def plan(envs: Sequence[int], thread_list: Sequence[int], steps: int, repeats: int, num_steps_per_env: int,
         components: Sequence[str], physics: str = "paper", compile_mdp: bool = False, rss: bool = True,
         peer_envs: Sequence[int] = ()) -> tuple[list[tuple[int, int, int, float]], float]:
    """(num_envs, threads, steps, estimated s) of every configuration, and the estimated seconds of the rest."""
    cases = [(n, t, auto_steps(n, steps), estimate_case_s(n, t, auto_steps(n, steps), repeats, num_steps_per_env,
                                                          components, physics, compile_mdp))
             for n in envs for t in thread_list]
    rest = RATES["rss_child_s"] * (1 + len(envs) * (2 if "train" in components else 1)) if rss else 0.0
    for n in peer_envs:
        k = steps or max(20, 20_000 // n)
        rest += 10.0 + repeats * 3 * n * k / RATES["peer"]
    return cases, rest


def duration(seconds: float) -> str:
    """A wait as a person reads it: 40 s, 3.5 min, 1.2 h."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def write_json_atomic(results: dict[str, Any], path: str | Path) -> Path:
    """Write `results` to a temp file beside `path`, then rename: a reader (or a killed run) never sees half a file."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(results, indent=2))
    os.replace(tmp, out)
    return out


# ---------------------------------------------------------------------- driver
def _print_row(row: dict[str, Any]) -> None:
    n, t, sps, ratio = row["num_envs"], row["threads"], row["sps"], row["ratio_to_raw"]
    print(f"envs {n:5d}  threads {t}  raw {sps['raw']:10.0f} steps/s  "
          f"({row['raw_physics_steps_per_s_per_thread']:,.0f} physics steps/s per thread)", flush=True)
    for name in ("env", "env_compiled", "rollout", "policy", "ppo", "train"):
        if name in sps:
            tag = "  (compiled env)" if row.get("learner_env_compiled") and name in ("rollout", "ppo", "train") else ""
            print(f"    {name:12s} {sps[name]:10.0f} samples/s  x{ratio[name]:.3f} raw{tag}", flush=True)
    if "train_bound" in row:
        print(f"    {'train bound':12s} x{row['train_bound']:.3f} raw  (physics + the measured update, nothing else)",
              flush=True)
    for env_name in ("env", "env_compiled"):
        replay = env_name.replace("env", "replay")
        if replay in sps:
            print(f"    {replay:15s} {sps[replay]:10.0f} steps/s  {env_name} / {replay} (same trajectory, median of "
                  f"rounds) x{row[env_name + '_over_replay']:.3f}", flush=True)


def run(
    envs: Sequence[int],
    steps: int = 0,
    repeats: int = 3,
    threads: int | Sequence[int] = (1, 2),
    json_path: str | None = None,
    png_path: str | None = None,
    steps_per_env: int = 0,
    components: Sequence[str] = COMPONENTS,
    rss: bool = True,
    peer: bool = False,
    peer_envs: Sequence[int] = (256,),
    peer_workers: int = 2,
    seed: int = 0,
    physics: str = "paper",
    compile_mdp: bool = False,
) -> dict[str, Any]:
    """Measure every component at every (num_envs, threads); write JSON and PNG if asked; return the results."""
    if repeats < 1:
        raise ValueError(f"--repeats must be >= 1, got {repeats}")
    if any(n < 1 for n in envs):
        raise ValueError(f"--envs must all be >= 1, got {list(envs)}")
    unknown = set(components) - set(COMPONENTS)
    if unknown:
        raise ValueError(f"unknown components {sorted(unknown)}; known: {list(COMPONENTS)}")
    thread_list = [threads] if isinstance(threads, int) else list(threads)
    thread_list = [t if t > 0 else (os.cpu_count() or 1) for t in thread_list]
    cfg = train_cfg(1, 1, steps_per_env, physics)
    results: dict[str, Any] = {
        "machine": machine_info(),
        "physics": physics,
        "compile_mdp": compile_mdp,
        "substeps": cfg.env.sim.substeps,
        "timestep_s": cfg.env.sim.timestep_s,
        "num_steps_per_env": cfg.runner.num_steps_per_env,
        "repeats": repeats,
        "envs": list(envs),
        "thread_counts": thread_list,
        "threads": max(thread_list),
        "components": list(components),
        "action_std": ACTION_STD,
        "rows": [],
    }
    cases, rest = plan(envs, thread_list, steps, repeats, cfg.runner.num_steps_per_env, components, physics,
                       compile_mdp, rss, peer_envs if peer else ())
    total = sum(c[-1] for c in cases) + rest
    extras = (" + peak-RSS subprocesses" if rss else "") + (f" + gymnasium peers at {list(peer_envs)} envs" if peer
                                                           else "")
    print(f"bench: {len(envs)} env counts x {len(thread_list)} thread counts = {len(cases)} configurations, each the "
          f"best of {repeats} rounds of {sorted({c[2] for c in cases}, reverse=True)} policy steps "
          f"({', '.join(components)}){extras}: about {duration(total)}", flush=True)
    t0 = time.perf_counter()
    guessed = spent = 0.0  # the estimate of the configurations done, and what they took
    with tempfile.TemporaryDirectory() as tmp:
        model = export_model(tmp, cfg.env.sim.timestep_s)
        for i, (n, t, case_steps, guess) in enumerate(cases, 1):
            print(f"[{i}/{len(cases)}] envs {n}, threads {t}, {case_steps} steps x {repeats} rounds "
                  f"(about {duration(guess)})", flush=True)
            t1 = time.perf_counter()
            row = measure_case(n, t, model, case_steps, repeats, steps_per_env, components, seed, physics,
                               compile_mdp)
            results["rows"].append(row)
            _print_row(row)
            guessed, spent = guessed + guess, spent + time.perf_counter() - t1
            left = (sum(c[-1] for c in cases[i:]) + rest) * spent / max(guessed, 1e-9)  # as far off as so far
            print(f"[{i}/{len(cases)}] done in {duration(time.perf_counter() - t1)}; "
                  f"{duration(time.perf_counter() - t0)} elapsed, about {duration(left)} left", flush=True)
            if json_path:  # a killed run keeps every configuration it measured
                write_json_atomic({**results, "complete": False}, json_path)
        if rss:
            results["rss"] = measure_rss(envs, max(thread_list), train="train" in components,
                                         steps_per_env=steps_per_env, physics=physics)
        if peer:
            results["peer"] = load_peer().run(peer_envs, threads=max(thread_list), repeats=repeats, steps=steps,
                                              workers=peer_workers, seed=seed, physics=physics)
    results["machine"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    results["complete"] = True
    if json_path:
        out = write_json_atomic(results, json_path)
        print(f"wrote {out}")
        png_path = png_path or str(out.with_suffix(".png"))
    if png_path:
        print(f"wrote {plot(results, png_path)}")
    return results


# ---------------------------------------------------------------------- the warp backend
def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


def measure_backend(
    num_envs: int, backend: str, device: str, steps: int, physics: str = "paper", steps_per_env: int = 0,
    train: bool = True, seed: int = 0,
) -> dict[str, Any]:
    """Physics, env and training throughput of one backend on one device at N worlds (the Warp rows).

    `physics` samples/s: `sim.step` alone on a bank of random targets; `env`: `env.step` (MDP, resets,
    observations included); `train`: one rsl_rl iteration of the cpu recipe (rollout + PPO update), after a
    warm-up iteration. On CUDA the peak memory torch allocated is reported as well.
    """
    from astrostab.tasks import make_env
    from astrostab.train.runner import Runner

    cfg = train_cfg(num_envs, 0, steps_per_env, physics)
    cfg.env.sim.backend, cfg.runner.device = backend, device
    validate(cfg)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats(device)
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    env = make_env(cfg.task, cfg=cfg.env, num_envs=num_envs, seed=seed, device=device)
    build_s = time.perf_counter() - t0
    actions = random_actions(num_envs, env.num_actions, seed, bank=8).to(device)
    targets = torch.stack([env._targets(a).clone() for a in actions])  # _targets reuses one buffer
    row: dict[str, Any] = {"num_envs": num_envs, "backend": backend, "device": device, "physics": physics,
                           "steps": steps, "build_s": round(build_s, 2), "sps": {}}
    try:
        with torch.inference_mode():
            for i in range(3):
                env.sim.step(targets[i % 8])
            _sync(device)

            def phys() -> None:
                for i in range(steps):
                    env.sim.step(targets[i % 8])
                _sync(device)

            row["sps"]["physics"] = _rate(num_envs * steps, phys)
            env.reset()

            def envs() -> None:
                for i in range(steps):
                    env.step(actions[i % 8])
                _sync(device)

            env.step(actions[0])
            row["sps"]["env"] = _rate(num_envs * steps, envs)
        if train:
            with contextlib.redirect_stdout(io.StringIO()):
                runner = Runner(env, cfg, log_dir=None, device=device)
            train_rate(runner, torch.get_num_threads())  # warm-up: allocations, optimizer state
            rate, collect_s, learn_s = train_rate(runner, torch.get_num_threads())
            row["sps"]["train"] = rate
            row["train_split_s"] = {"collect_s": collect_s, "learn_s": learn_s}
            row["num_steps_per_env"] = cfg.runner.num_steps_per_env
    finally:
        env.close()
    row["physics_steps_per_s"] = row["sps"]["physics"] * cfg.env.sim.substeps
    if device.startswith("cuda"):
        row["peak_cuda_bytes"] = torch.cuda.max_memory_allocated(device)
    return row


def run_backend(envs: Sequence[int], backend: str, device: str, steps: int = 0, physics: str = "paper",
                steps_per_env: int = 0, train: bool = True, json_path: str | None = None) -> dict[str, Any]:
    """`measure_backend` at every N, printed as a table and written to JSON."""
    if any(n < 1 for n in envs):
        raise ValueError(f"--envs must all be >= 1, got {list(envs)}")
    rows: list[dict[str, Any]] = []
    results = {"machine": machine_info(), "backend": backend, "device": device, "rows": rows}
    if device.startswith("cuda"):
        results["machine"]["gpu"] = torch.cuda.get_device_name(torch.device(device))
    print(f"bench: {backend} on {device} at {list(envs)} envs, physics, env{' and training' if train else ''} "
          "samples/s, one line per env count", flush=True)
    for i, n in enumerate(envs, 1):
        row = measure_backend(n, backend, device, auto_steps(n, steps), physics,
                              steps_per_env, train)
        rows.append(row)
        if json_path:  # a killed run keeps every configuration it measured
            write_json_atomic({**results, "complete": i == len(envs)}, json_path)
        s = row["sps"]
        mem = f", peak CUDA {row['peak_cuda_bytes'] / 2**30:.2f} GiB" if "peak_cuda_bytes" in row else ""
        train_txt = f", train {s['train']:,.0f}" if "train" in s else ""
        print(f"{backend} on {device}, {n} envs: physics {s['physics']:,.0f}, env {s['env']:,.0f}{train_txt} "
              f"samples/s ({row['physics_steps_per_s']:,.0f} physics steps/s; built in {row['build_s']} s{mem})",
              flush=True)
    results["complete"] = True
    if json_path:
        print(f"wrote {json_path}")
    return results
