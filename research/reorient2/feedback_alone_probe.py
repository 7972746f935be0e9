"""Does a run's attitude feedback alone (the brace plus -k pinv(J), no table) predict how good its teacher is
(research)? Each run's J on the same first episodes, beside its whole teacher (table plus feedback).

    PYTHONPATH=src python research/reorient2/feedback_alone_probe.py POLICY.pt RUN_DIR... [--episodes 800]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import file_teacher, teacher_wins  # noqa: E402

from astrostab.teacher.table import load_table  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy", help="a policy file of the task (its config)")
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--episodes", type=int, default=800)
    a = ap.parse_args()
    torch.set_num_threads(1)
    _, cfg, _, _, _ = file_teacher(a.policy)
    gain = cfg.teacher.feedback_gain
    for run in a.runs:
        jac = torch.from_numpy(np.load(Path(run) / "teacher_feedback.npz")["jacobian"]).float()
        fb = -gain * torch.linalg.pinv(jac)
        table = load_table(Path(run) / "teacher_table.npz").offsets.float()
        alone = teacher_wins(cfg, torch.zeros_like(table), fb, a.episodes)
        whole = teacher_wins(cfg, table, fb, a.episodes)
        print(f"{run}: feedback alone {alone} / {a.episodes}, table + feedback {whole} / {a.episodes}", flush=True)


if __name__ == "__main__":
    main()
