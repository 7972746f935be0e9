"""rsl_rl OnPolicyRunner wiring: run directory, resolved config, atomic checkpoints, metrics file, resume."""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import random
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from astrostab import teacher
from astrostab.config import to_dict, validate
from astrostab.envs import AstroEnv
from astrostab.tasks import check as check_task
from astrostab.tasks import make_env
from astrostab.train.checkpoint import (
    LATEST,
    CheckpointError,
    checkpoints_in,
    latest_checkpoint,
    load_checkpoint,
    remove_stale_temps,
    save_checkpoint,
)
from astrostab.train.config import TrainCfg, rsl_rl_dict

STAGES = ("all", "ppo", "teacher")
"""What `train` runs: both parts, PPO alone, or the teacher stage alone."""


def git_commit() -> str:
    """The commit of the source tree, with '+dirty' when it has uncommitted changes."""
    root = Path(__file__).resolve().parents[3]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True)
        return sha.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def distributed_rank() -> tuple[int, int, int]:
    """(rank, local rank, world size) of this process under torchrun; (0, 0, 1) without it."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")), world


def process_device(cfg: TrainCfg) -> str:
    """The torch device of this process: `runner.device`, or cuda:LOCAL_RANK under torchrun (rsl_rl's rule)."""
    _, local, world = distributed_rank()
    if world > 1 and cfg.runner.device == "cpu":
        raise ValueError(f"torchrun with WORLD_SIZE={world} trains on GPUs: pass --device cuda --backend warp")
    device = cfg.runner.device if world == 1 else f"cuda:{local}"
    if device != "cpu":
        index = torch.device(device).index or 0
        if not torch.cuda.is_available() or index >= torch.cuda.device_count():
            raise ValueError(f"runner.device={device!r}, but torch {torch.__version__} sees "
                             f"{torch.cuda.device_count() if torch.cuda.is_available() else 0} CUDA GPUs; "
                             "use --device cpu (the warp backend also runs on Warp's CPU device)")
    return device


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Runner(OnPolicyRunner):
    """OnPolicyRunner with astrostab checkpoints (env curriculum + RNG states, atomic, weights-only)."""

    def __init__(self, env: AstroEnv, cfg: TrainCfg, log_dir: str | None, logger: str = "tensorboard",
                 device: str = "cpu"):
        # Subnormal floats in Adam's moments made the PPO update 4x slower late in a run
        # (docs/experiments.md has the measurement); flushing them to zero costs nothing.
        torch.set_flush_denormal(True)
        self.train_cfg = cfg
        train_cfg = rsl_rl_dict(cfg)
        if logger == "wandb":  # rsl_rl's own writer; the project from WANDB_PROJECT, as wandb itself reads it
            train_cfg["logger"] = {"class_name": "WandbLogWriter",
                                   "project_name": os.environ.get("WANDB_PROJECT", "astrostab")}
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)  # builds AstroPPO

    def save(self, path: str, infos: dict | None = None) -> None:
        payload = self.alg.save()
        # the next iteration to run, so a resumed run continues without repeating one
        payload["iter"] = self.current_learning_iteration + 1
        payload["infos"] = infos or {}
        payload["env_state"] = self.env.state_dict()
        payload["config"] = to_dict(self.train_cfg)  # a checkpoint is self-contained (eval, export, ship)
        payload["rng"] = {
            "torch": torch.get_rng_state(),
            "numpy": np.random.get_state()[1].tolist(),
            "python": repr(random.getstate()),
        }
        if str(self.device).startswith("cuda"):  # the policy's sampling noise is drawn on the GPU
            payload["rng"]["cuda"] = torch.cuda.get_rng_state(self.device)
        save_checkpoint(payload, path)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location=None) -> dict:
        payload = load_checkpoint(path)
        payload["optimizer_state_dict"] = _regrouped(payload["optimizer_state_dict"], self.alg.optimizer, path)
        self.alg.load(payload, load_cfg, strict)
        if self.train_cfg.ppo.schedule == "fixed":
            # rsl_rl restores the saved optimizer's lr; a fixed rate is config, so `--resume --set
            # ppo.learning_rate=...` must win (the adaptive rate is schedule state and stays restored)
            self.alg.set_learning_rate(self.train_cfg.ppo.learning_rate)
        else:  # the adaptive schedule steps from alg.learning_rate, which rsl_rl's load leaves at the config's
            self.alg.learning_rate = self.alg.optimizer.param_groups[0]["lr"]
        self.current_learning_iteration = int(payload["iter"])
        self.env.load_state_dict(payload["env_state"])
        torch.set_rng_state(payload["rng"]["torch"])
        if "cuda" in payload["rng"] and str(self.device).startswith("cuda"):
            torch.cuda.set_rng_state(payload["rng"]["cuda"], self.device)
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
    """Apply the std schedule (and the rate that follows its cap) before `iteration` collects; the cap reads
    the level the iteration starts at."""
    env: AstroEnv = runner.env  # type: ignore[assignment]
    runner.alg.apply_schedule(iteration, env.curriculum.params.lin_vel_min_mps)


def _attach_metrics_file(runner: Runner, path: Path, verbose: bool, video_every: int = 0, write: bool = True,
                         video: Callable[[Runner, Path, int], Path] | None = None) -> None:
    """Append one JSON line per iteration (flushed, fsynced) so a crash loses at most one line.

    With `write` false (a torchrun process other than the first) only the std schedule is applied.

    rsl_rl's per-iteration block goes to `rsl_rl.log` beside it unless `verbose`; the console gets
    one progress line per iteration instead.
    """
    original = runner.logger.log
    env: AstroEnv = runner.env  # type: ignore[assignment]
    # a resumed run continues the clock and the step count of the rows it keeps
    last = _last_row(path)
    t_proc = time.time()
    t0 = t_proc - (last["wall_s"] if last else 0.0)
    if last:
        runner.logger.tot_timesteps = int(last["env_steps"])
    block_log = path.with_name("rsl_rl.log")

    def log(*args, **kwargs):
        if not write:
            set_action_std(runner, kwargs["it"] + 1)
            return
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
        if video is not None and video_every and (kwargs["it"] + 1) % video_every == 0:
            print(f"wrote {video(runner, path.parent, kwargs['it'] + 1)}", flush=True)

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


def train(
    cfg: TrainCfg,
    run_dir: str | Path,
    resume: bool = False,
    verbose: bool = False,
    video_every: int = 0,
    logger: str = "tensorboard",
    video: Callable[[Runner, Path, int], Path] | None = None,
    stage: str = "all",
) -> Runner:
    """Train with rsl_rl PPO; checkpoints, TensorBoard events and metrics.jsonl go to `run_dir` (and an MP4
    every `video_every` iterations to `run_dir/videos`, written by `video(runner, run_dir, iteration)`: eval's
    `record_training_video`, passed in by the CLI so that training imports no evaluation code).

    `stage`: `all` runs PPO, then the teacher stage where `teacher.enabled`; `ppo` stops after PPO; `teacher`
    runs the stage alone on the run's last PPO checkpoint (`resume` must name a run that has one)."""
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")
    if stage == "teacher" and not resume:
        raise ValueError("--stage teacher runs the teacher stage on a run's PPO checkpoint: pass --resume RUN_DIR")
    if stage == "teacher" and not cfg.teacher.enabled:
        raise ValueError("--stage teacher: the run's config has teacher.enabled=false (--set teacher.enabled=true)")
    validate(cfg)
    check_task(cfg)  # the task's own rules (a teacher stage it lacks, ...)
    if logger == "wandb":  # rsl_rl builds its writer only when learning starts: fail now, not then
        import importlib.util

        if importlib.util.find_spec("wandb") is None:
            raise ValueError("--logger wandb: the wandb package is not installed (pip install wandb)")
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
    if not resume and (checkpoints_in(run_dir) or (run_dir / LATEST).is_file()):  # never mix two runs' files
        raise ValueError(f"run directory {run_dir} already holds a run (model_*.pt): continue it with --resume "
                         f"{run_dir}, or pass another --run-dir")
    remove_stale_temps(run_dir)  # temp files of saves a killed process never finished
    if cfg.runner.torch_threads:
        torch.set_num_threads(cfg.runner.torch_threads)
    rank, _, world = distributed_rank()
    device = process_device(cfg)
    seed = cfg.runner.seed + rank  # each torchrun process draws its own starts (Isaac Lab's convention)
    seed_everything(seed)
    if rank == 0:  # only the first process writes the run directory
        (run_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
        if resume:
            with open(run_dir / "git_commit.txt", "a") as f:
                f.write(f"{git_commit()} (resumed)\n")
        else:
            (run_dir / "git_commit.txt").write_text(git_commit() + "\n")
    env = make_env(cfg.task, cfg=cfg.env, num_envs=cfg.runner.num_envs, seed=seed, device=device)
    with open(run_dir / ("rsl_rl.log" if rank == 0 else f"rsl_rl.rank{rank}.log"), "a") as f:
        quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(f)
        with quiet:  # its model summary: rsl_rl.log
            runner = Runner(env, cfg, log_dir=str(run_dir) if rank == 0 else None, logger=logger, device=device)
    if resume:
        path, _ = latest_checkpoint(run_dir)
        runner.load(str(path))
        if rank > 0:  # the checkpoint holds the first process's envs: draw this process's own starts again
            env.generator.manual_seed(seed + runner.current_learning_iteration)
            env.reset()
        if rank == 0:
            _truncate_metrics(run_dir / "metrics.jsonl", runner.current_learning_iteration)
        print(f"resumed from {path} at iteration {runner.current_learning_iteration}", flush=True)
    _attach_metrics_file(runner, run_dir / "metrics.jsonl", verbose, video_every, write=rank == 0, video=video)
    if world > 1 and rank == 0:
        print(f"torchrun: {world} processes x {cfg.runner.num_envs} envs on cuda:0..{world - 1}", flush=True)
    set_action_std(runner, runner.current_learning_iteration)
    remaining = cfg.runner.max_iterations - runner.current_learning_iteration
    if rank == 0:
        r = cfg.runner
        ppo = f"PPO: {max(remaining, 0)} iterations of {r.num_envs} envs x {r.num_steps_per_env} steps" \
            if stage != "teacher" else "no PPO (--stage teacher)"
        after = ", then the teacher stage (it prints its plan and time when it starts)" \
            if cfg.teacher.enabled and stage != "ppo" else ""
        start = cfg.env.curriculum.start_level
        level = f"; the curriculum starts at level {start} (env.curriculum.start_level)" if start > 1 and \
            runner.current_learning_iteration == 0 and stage != "teacher" else ""
        print(f"{run_dir}: {ppo}{after}{level}", flush=True)
    if remaining > 0 and stage != "teacher":
        runner.learn(remaining)
    if cfg.teacher.enabled and rank == 0 and stage != "ppo":
        _, payload = latest_checkpoint(run_dir)  # PPO's last iteration: distil it unless that is done
        if teacher.current_student(run_dir, payload["iter"]) is None:
            teacher.run_stage(cfg, run_dir, payload, log=lambda m: print(m, flush=True))
    return runner
