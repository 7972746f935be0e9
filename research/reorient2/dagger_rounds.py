"""How much the student moves between DAgger's rounds (research): a run's stage re-run from its table and J (only
DAgger runs, the same seeds, so the final student is the run's), every round's student written as a policy file,
and one more rollout of the final student, as the rounds measure theirs. Evaluate the files with `astrostab eval`.

    PYTHONPATH=src python research/reorient2/dagger_rounds.py RUN_DIR OUT_DIR
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import torch

import astrostab.teacher.dagger as dagger
from astrostab.config import apply_overrides
from astrostab.teacher import FEEDBACK_FILE, STUDENT_FILE, TABLE_FILE, run_stage
from astrostab.teacher.rollouts import METER
from astrostab.train.checkpoint import save_checkpoint
from astrostab.train.policy import load_policy


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--set", nargs="*", default=[])
    args = ap.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for f in (TABLE_FILE, FEEDBACK_FILE):
        shutil.copyfile(args.run_dir / f, args.out_dir / f)
    _, cfg, payload = load_policy(args.run_dir / "model_0.pt")
    cfg = apply_overrides(cfg, ["teacher.enabled=true", *args.set])
    states, collect = [], dagger._collect

    def recording(env, actor, teacher, tc, use_teacher, xs, ys):
        states.append({k: v.clone() for k, v in actor.state_dict().items()})  # the student this round rolls out
        return collect(env, actor, teacher, tc, use_teacher, xs, ys)

    dagger._collect = recording
    run_stage(cfg, args.out_dir, payload, log=lambda m: print(m, flush=True))
    student = torch.load(args.out_dir / STUDENT_FILE, weights_only=True)
    for r, sd in enumerate(states[1:], start=1):
        save_checkpoint({**student, "actor_state_dict": sd}, args.out_dir / f"model_round{r}.pt")
    # the final student's rollout on a fresh env of DAgger's size and seed + 5 (the rounds' env is closed)
    from astrostab.train.policy import build_actor

    tc = cfg.teacher
    actor = build_actor(cfg)
    actor.load_state_dict(student["actor_state_dict"])
    actor.eval()
    env = METER.make_env(cfg.task, cfg.env, num_envs=tc.dagger_envs, seed=cfg.runner.seed + 5)
    env.curriculum.pin("final")
    env.reset()
    n = tc.dagger_envs * -(-tc.dagger_steps // tc.sample_every)
    xs, ys = torch.empty(n, env.get_observations()["actor"].shape[1]), torch.empty(n, env.num_actions)

    class NoLabel:  # the labels are not used: only the student's wins are counted
        def act(self, s, q):
            return torch.zeros(env.num_envs, env.num_actions)

    wins, ends = collect(env, actor, NoLabel(), tc, False, xs, ys)
    print(f"final student: won {wins}/{ends} episodes (one more rollout, seed + 5)", flush=True)


if __name__ == "__main__":
    main()
