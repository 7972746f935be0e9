"""Does PPO improve a distilled student? PPO fine-tuning at the final level from a student's actor (issue 20).

The student (DAgger of the teacher table into the paper's actor) is a closed-loop policy that a posture per
start tilt trained; the table's losses are starts no constant posture wins (C1: schedules solve 4 more points).
This starts a PPO run from the student's actor at the student's curriculum level with a fresh critic:
`--warmup` iterations with the actor's rate at ~0 (the critic learns the student's values at its own rate),
then `--iterations` more at `--lr`. The run directory is an ordinary one: `astrostab eval --checkpoint DIR`.

    python benchmarks/finetune_student.py --student src/astrostab/assets/policies/stabilize.pt \
        --run-dir /work/abl/ft_d3 --warmup 8 --iterations 40
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

from astrostab.config import apply_overrides, to_dict
from astrostab.env import StabilizeEnv
from astrostab.train.checkpoint import POLICY_KEYS, checkpoints_in, load_checkpoint
from astrostab.train.config import load_train_cfg
from astrostab.train.runner import Runner, seed_everything, train


def first_checkpoint(payload: dict, run_dir: Path, overrides: list[str]) -> None:
    """model_<iter>.pt in run_dir: the student's actor and curriculum, a fresh critic and optimizer."""
    cfg = apply_overrides(load_train_cfg(payload["config"]), ["teacher.enabled=false", *overrides])
    it = int(payload["iter"])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
    seed_everything(cfg.runner.seed)
    env = StabilizeEnv(cfg.env, num_envs=cfg.runner.num_envs, seed=cfg.runner.seed, task=cfg.task)
    runner = Runner(env, cfg, log_dir=str(run_dir))
    runner.alg.actor.load_state_dict(payload["actor_state_dict"])
    env.curriculum.load_state_dict(payload["env_state"]["curriculum"])
    env.reset()
    runner.current_learning_iteration = it - 1  # save() records the next iteration to run
    runner.save(str(run_dir / f"model_{it}.pt"))
    env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--student", required=True, help="a student file (model_student.pt or a shipped policy)")
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--warmup", type=int, default=8, help="critic-only iterations (actor rate 1e-9)")
    ap.add_argument("--iterations", type=int, default=40, help="PPO iterations after the warm-up")
    ap.add_argument("--lr", type=float, default=1e-4, help="the actor's rate after the warm-up")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="more config overrides")
    args = ap.parse_args()
    run_dir = Path(args.run_dir)
    payload = load_checkpoint(args.student, POLICY_KEYS)
    it = int(payload["iter"])
    if not checkpoints_in(run_dir):
        first_checkpoint(payload, run_dir, args.set)
    base = load_train_cfg(json.loads((run_dir / "config.json").read_text()))
    t0 = time.time()
    for stop, lr in ((it + args.warmup, 1e-9), (it + args.warmup + args.iterations, args.lr)):
        cfg = apply_overrides(copy.deepcopy(base), [f"runner.max_iterations={stop}", f"ppo.learning_rate={lr}"])
        train(cfg, run_dir, resume=True)
        print(f"finetune: iterations to {stop} at actor rate {lr}: {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
