"""A copy of a finished run whose PPO checkpoint carries the run's student as its actor, so that `astrostab train
--resume COPY --set teacher.enabled=false ...` fine-tunes the student with PPO (e.g. under domain randomization).

    PYTHONPATH=src python research/robust/finetune_prep.py /work/runs_bg/fc1_s603 /work/runs_bg/ft1_s603

The critic, the optimiser's moments, the curriculum and the RNG states are PPO's last iteration's; only the
actor's weights (the MLP; the normaliser is PPO's in both) are the student's.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from astrostab.teacher.stage import STUDENT_FILE
from astrostab.train.checkpoint import LATEST, latest_checkpoint, load_checkpoint, save_checkpoint


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    p.add_argument("--level", type=int, default=0,
                   help="move the curriculum to this level (a run whose PPO stopped early, e.g. reorient's: 21)")
    a = p.parse_args()
    if a.dst.exists():
        raise SystemExit(f"{a.dst} exists")
    student = load_checkpoint(a.src / STUDENT_FILE, ("actor_state_dict", "iter"))
    path, payload = latest_checkpoint(a.src)
    if int(payload["iter"]) != int(student["iter"]):
        raise SystemExit(f"{path} is at iteration {payload['iter']}, the student was distilled at {student['iter']}")
    a.dst.mkdir(parents=True)
    for name in ("config.json", "metrics.jsonl", "git_commit.txt", "teacher_table.npz", "teacher_feedback.npz"):
        if (a.src / name).is_file():
            shutil.copy2(a.src / name, a.dst / name)
    payload["actor_state_dict"] = student["actor_state_dict"]
    if a.level:
        cur = payload["env_state"]["curriculum"]
        cur["level"] = cur["max_level_reached"] = a.level
    save_checkpoint(payload, a.dst / path.name)
    save_checkpoint(payload, a.dst / LATEST)
    print(f"wrote {a.dst / path.name} and {LATEST}: PPO iteration {payload['iter']}, the student's actor")


if __name__ == "__main__":
    main()
