"""rsl_rl OnPolicyRunner wiring: run directory, resolved config, atomic checkpoints, metrics file, resume."""

from __future__ import annotations

import contextlib
import datetime
import functools
import json
import os
import random
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from astrostab.config import to_dict, validate
from astrostab.env import StabilizeEnv
from astrostab.train.checkpoint import (
    LATEST,
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    remove_stale_temps,
    save_checkpoint,
)
from astrostab.train.presets import TrainCfg, rsl_rl_dict, scheduled_learning_rate, scheduled_std


def git_commit() -> str:
    """The commit of the source tree, with '+dirty' when it has uncommitted changes."""
    root = Path(__file__).resolve().parents[3]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True)
        return sha.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def cpu_has_bf16_units() -> bool:
    """Whether this CPU multiplies bf16 in hardware (AVX512-BF16 or AMX); without, autocast only slows it down.

    torch exposes the check only as private `torch.cpu._is_*_supported` helpers (present in the pinned 2.13.0)."""
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def _bf16_matmuls(mlp: torch.nn.Module, device: str) -> None:
    """Run `mlp`'s forward under bf16 autocast and hand fp32 back, so that sampling, log-probs, losses,
    storage and the optimizer stay fp32 and only the matmuls (the learner's cost) drop to bf16."""
    forward = mlp.forward

    @functools.wraps(forward)
    def wrapped(*args, **kwargs):
        with torch.autocast(torch.device(device).type, dtype=torch.bfloat16):
            out = forward(*args, **kwargs)
        return out.float()

    mlp.forward = wrapped


class Runner(OnPolicyRunner):
    """OnPolicyRunner with astrostab checkpoints (env curriculum + RNG states, atomic, weights-only)."""

    def __init__(self, env: StabilizeEnv, cfg: TrainCfg, log_dir: str | None):
        # Subnormal floats in Adam's moments made the PPO update 4x slower late in a run
        # (11.3 s vs 2.7 s for the same batch, exp04); flushing them to zero costs nothing.
        torch.set_flush_denormal(True)
        self.train_cfg = cfg
        super().__init__(env, rsl_rl_dict(cfg), log_dir=log_dir, device="cpu")
        until = cfg.policy.actor_obs_normalization_until
        if until > 0:  # PolicyCfg.check: only with obs_normalization on
            self.alg.actor.obs_normalizer.until = until
        gain = cfg.policy.actor_output_gain
        if gain != 1.0:  # a resumed run loads its weights over this
            with torch.no_grad():
                out = self.alg.actor.mlp[-1]
                out.weight.mul_(gain)
                out.bias.mul_(gain)
        if cfg.ppo.critic_learning_rate > 0.0:  # two groups: actor (scheduled rate), critic (its own)
            opt = self.alg.optimizer
            self.alg.optimizer = type(opt)(
                [{"params": list(self.alg.actor.parameters())},
                 {"params": list(self.alg.critic.parameters()), "lr": cfg.ppo.critic_learning_rate}],
                lr=opt.param_groups[0]["lr"],
            )
        self._anchor: list[torch.Tensor] = []
        if cfg.policy.actor_anchor_decay > 0.0:
            self._anchor = [p.detach().clone() for p in self.alg.actor.mlp.parameters()]
            self.alg.optimizer.register_step_post_hook(self._decay_to_anchor)
        if cfg.ppo.autocast == "bf16":
            if torch.device(self.device).type == "cpu" and not cpu_has_bf16_units():
                warnings.warn(
                    "ppo.autocast=bf16 on a CPU without AVX512-BF16 or AMX units: bf16 matmuls are emulated there "
                    "and ran 14-19x slower than fp32 (benchmarks/README.md); use ppo.autocast=off on this machine",
                    stacklevel=2,
                )
            for model in (self.alg.actor, self.alg.critic):
                _bf16_matmuls(model.mlp, self.device)

    @torch.no_grad()
    def _decay_to_anchor(self, *_) -> None:
        """policy.actor_anchor_decay: theta <- theta - d (theta - theta_0), after each optimizer step."""
        for p, start in zip(self.alg.actor.mlp.parameters(), self._anchor, strict=True):
            p.lerp_(start, self.train_cfg.policy.actor_anchor_decay)

    def save(self, path: str, infos: dict | None = None) -> None:
        payload = self.alg.save()
        # the next iteration to run, so a resumed run continues without repeating one
        payload["iter"] = self.current_learning_iteration + 1
        payload["infos"] = infos or {}
        payload["env_state"] = self.env.state_dict()
        payload["config"] = to_dict(self.train_cfg)  # a checkpoint is self-contained (eval, export, ship)
        if self._anchor:  # the start the actor decays toward; a resumed run must keep it, not its own init
            payload["actor_anchor"] = self._anchor
        payload["rng"] = {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state()[1].tolist(),
            "python": repr(random.getstate()),
        }
        save_checkpoint(payload, path)

    def set_learning_rate(self, lr: float) -> None:
        """Set the rate rsl_rl logs and the one its optimizer steps the actor (and the critic, unless
        `ppo.critic_learning_rate` gives it its own group) with."""
        self.alg.learning_rate = lr
        critic = self.train_cfg.ppo.critic_learning_rate or lr
        for group, rate in zip(self.alg.optimizer.param_groups, (lr, critic), strict=False):  # 1 or 2 groups
            group["lr"] = rate

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        payload = load_checkpoint(path)
        payload["optimizer_state_dict"] = _regrouped(payload["optimizer_state_dict"], self.alg.optimizer, path)
        self.alg.load(payload, load_cfg, strict)
        if self.train_cfg.ppo.schedule == "fixed":
            # rsl_rl restores the saved optimizer's lr; a fixed rate is config, so `--resume --set
            # ppo.learning_rate=...` must win (the adaptive rate is schedule state and stays restored)
            self.set_learning_rate(self.train_cfg.ppo.learning_rate)
        self.current_learning_iteration = int(payload["iter"])
        if self._anchor and "actor_anchor" in payload:  # absent: the run had no anchor, so its start is ours
            for a, saved in zip(self._anchor, payload["actor_anchor"], strict=True):
                a.copy_(saved)
        self.env.load_state_dict(payload["env_state"])
        torch.set_rng_state(payload["rng"]["torch"])
        return payload.get("infos", {})


def _regrouped(saved: dict, optimizer: torch.optim.Optimizer, path: str) -> dict:
    """`saved` optimizer state laid out in `optimizer`'s parameter groups, so that a run resumes with
    `ppo.critic_learning_rate` switched on or off. Both layouts list the actor's parameters, then the
    critic's, so the per-parameter moments carry over; the rates are reset by `set_learning_rate`."""
    sizes = [len(g["params"]) for g in optimizer.param_groups]
    if [len(g["params"]) for g in saved["param_groups"]] == sizes:
        return saved
    ids = [i for g in saved["param_groups"] for i in g["params"]]
    if len(ids) != sum(sizes):
        raise CheckpointError(f"checkpoint {path}: its optimizer holds {len(ids)} parameters, the model {sum(sizes)}")
    groups, start = [], 0
    for n, current in zip(sizes, optimizer.state_dict()["param_groups"], strict=True):
        groups.append({**current, "params": ids[start : start + n]})
        start += n
    return {"state": saved["state"], "param_groups": groups}


def _last_row(path: Path) -> dict | None:
    if not path.is_file():
        return None
    lines = path.read_text().splitlines()
    return json.loads(lines[-1]) if lines else None


def set_action_std(runner: Runner, iteration: int) -> None:
    """Apply `policy.final_std`'s anneal schedule (no-op for a learned std) before `iteration` collects.

    The level-scaled cap (`policy.std_lin_vel_ratio`) reads the level the iteration starts at, and so
    does the learning rate that follows it (`policy.std_cap_scales_lr`).
    """
    env: StabilizeEnv = runner.env  # type: ignore[assignment]
    cfg, v_min = runner.train_cfg, env.curriculum.params.lin_vel_min_mps
    std = scheduled_std(cfg.policy, iteration, v_min)
    if std is not None:
        with torch.no_grad():
            runner.alg.actor.distribution.std_param.fill_(std)
    if cfg.policy.std_cap_scales_lr:
        runner.set_learning_rate(scheduled_learning_rate(cfg, iteration, v_min))


def _attach_metrics_file(runner: Runner, path: Path, verbose: bool) -> None:
    """Append one JSON line per iteration (flushed, fsynced) so a crash loses at most one line.

    rsl_rl's per-iteration block goes to `rsl_rl.log` beside it unless `verbose`; the console gets
    one progress line per iteration instead.
    """
    original = runner.logger.log
    env: StabilizeEnv = runner.env  # type: ignore[assignment]
    # a resumed run continues the clock and the step count of the rows it keeps
    last = _last_row(path)
    t_proc = time.time()
    t0 = t_proc - (last["wall_s"] if last else 0.0)
    if last:
        runner.logger.tot_timesteps = int(last["env_steps"])
    block_log = path.with_name("rsl_rl.log")

    def log(*args, **kwargs):
        if verbose:
            original(*args, **kwargs)
        else:
            with open(block_log, "a") as f, contextlib.redirect_stdout(f):
                original(*args, **kwargs)
        lg = runner.logger
        row = {
            "iteration": kwargs["it"],
            "env_steps": lg.tot_timesteps,
            "wall_s": round(time.time() - t0, 2),
            "collect_s": round(kwargs["collect_time"], 3),
            "learn_s": round(kwargs["learn_time"], 3),
            "mean_reward": float(np.mean(lg.rewbuffer)) if lg.rewbuffer else None,
            "mean_episode_length": float(np.mean(lg.lenbuffer)) if lg.lenbuffer else None,
            "success_rate_50": None if np.isnan(env.success_rate) else env.success_rate,
            "level": env.curriculum.level,
            "cohort_success_rate": None if np.isnan(env.cohort.rate) else env.cohort.rate,
            "action_std": float(kwargs["action_std"].detach().mean()),
            "learning_rate": runner.alg.learning_rate,
            "losses": {k: float(v) for k, v in kwargs["loss_dict"].items()},
            "terminations": dict(env.termination_counts),
        }
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
        _progress(row, kwargs["total_it"], kwargs["start_it"], env.curriculum.max_level, time.time() - t_proc)
        set_action_std(runner, kwargs["it"] + 1)
        every = runner.train_cfg.runner.latest_interval
        if every and (kwargs["it"] + 1) % every == 0:
            runner.save(str(path.with_name(LATEST)))

    runner.logger.log = log


def _progress(row: dict, total_it: int, start_it: int, max_level: int, elapsed_s: float) -> None:
    done = row["iteration"] + 1 - start_it
    eta = elapsed_s / max(done, 1) * (total_it - row["iteration"] - 1)
    sps = row["env_steps"] / max(row["wall_s"], 1e-9)
    succ = "  -" if row["success_rate_50"] is None else f"{100 * row['success_rate_50']:3.0f}%"
    rew = float("nan") if row["mean_reward"] is None else row["mean_reward"]
    print(
        f"it {row['iteration'] + 1:>5d}/{total_it} | {sps:7,.0f} steps/s | reward {rew:8.2f} | success {succ} "
        f"| level {row['level']:>2d}/{max_level} | ETA {datetime.timedelta(seconds=int(eta))}",
        flush=True,
    )


def _truncate_metrics(path: Path, next_iteration: int) -> None:
    """Keep the rows of iterations before `next_iteration`: later ones (logged after the checkpoint a run
    resumes from) are run again, and a last line torn by a kill is dropped. Replaced atomically."""
    if not path.is_file():
        return
    kept = []
    for line in path.read_text().splitlines(keepends=True):
        try:
            row = json.loads(line) if line.endswith("\n") else None
        except json.JSONDecodeError:
            row = None
        if isinstance(row, dict) and isinstance(row.get("iteration"), int) and row["iteration"] < next_iteration:
            kept.append(line)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        f.writelines(kept)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def train(cfg: TrainCfg, run_dir: str | Path, resume: bool = False, verbose: bool = False) -> Runner:
    """Train with rsl_rl PPO; checkpoints, TensorBoard events and metrics.jsonl go to `run_dir`."""
    validate(cfg)
    run_dir = Path(run_dir)
    try:  # fail now, not after an hour, if the directory is not writable (or full)
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as e:
        err = OSError(f"run directory {run_dir} is not writable ({e.strerror or e})")
        err.errno = e.errno
        raise err from None
    remove_stale_temps(run_dir)  # temp files of saves a killed process never finished
    if cfg.runner.torch_threads:
        torch.set_num_threads(cfg.runner.torch_threads)
    seed_everything(cfg.runner.seed)
    (run_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
    if resume:
        with open(run_dir / "git_commit.txt", "a") as f:
            f.write(f"{git_commit()} (resumed)\n")
    else:
        (run_dir / "git_commit.txt").write_text(git_commit() + "\n")
    env = StabilizeEnv(cfg.env, num_envs=cfg.runner.num_envs, seed=cfg.runner.seed)
    with open(run_dir / "rsl_rl.log", "a") as f:
        quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(f)
        with quiet:
            runner = Runner(env, cfg, log_dir=str(run_dir))  # its model summary goes to rsl_rl.log
    if resume:
        path, _ = latest_checkpoint(run_dir)
        runner.load(str(path))
        _truncate_metrics(run_dir / "metrics.jsonl", runner.current_learning_iteration)
        print(f"resumed from {path} at iteration {runner.current_learning_iteration}", flush=True)
    _attach_metrics_file(runner, run_dir / "metrics.jsonl", verbose)
    set_action_std(runner, runner.current_learning_iteration)
    remaining = cfg.runner.max_iterations - runner.current_learning_iteration
    if remaining > 0:
        runner.learn(remaining)
    return runner
