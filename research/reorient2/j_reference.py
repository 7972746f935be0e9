"""How far each run's identified J is from a reference J identified on many more starts (research): the stage's
identification (`identify_feedback`, the brace, `stabilize` starts) with `--starts` starts and its own seed, then
each run's J against it (relative error per axis, cosine, and J_ref pinv(J_run): the loop gain each run's feedback
applies to the reference plant, I where exact).

    PYTHONPATH=src python research/reorient2/j_reference.py OUT.npz RUN_DIR... [--starts 4096] [--seed 7]
        [--no-success] [--ref REF.npz]

--no-success identifies with eq. (1)'s attitude threshold at 0 deg, so that no probe ends on a success and no
start is dropped for one; --ref compares the runs (and OUT) against another reference J.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from astrostab.robot import NUM_JOINTS
from astrostab.teacher.identify import identify_feedback
from astrostab.teacher.table import TiltTable

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import search_inputs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--starts", type=int, default=4096)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--no-success", action="store_true")
    ap.add_argument("--ref", type=Path)
    args = ap.parse_args()
    cfg = search_inputs(str(args.runs[0] / "model_student.pt"))[0]
    cfg.teacher.feedback_starts = args.starts
    if args.no_success:
        c = cfg.env.curriculum
        c.attitude_threshold_init_deg = (0.0, c.attitude_threshold_init_deg[1])
        c.attitude_threshold_min_deg = (0.0, c.attitude_threshold_min_deg[1])
    brace = TiltTable(torch.zeros(3, NUM_JOINTS), cfg.teacher.bin_deg, cfg.teacher.bin_deg / 2)
    if not args.out.is_file():
        identify_feedback(cfg, brace, args.out, args.seed, lambda m: print(m, flush=True))
    ref = np.load(args.ref or args.out)["jacobian"]
    for run in ([args.out] if args.ref else []) + args.runs:
        j = np.load(run if run.suffix == ".npz" else run / "teacher_feedback.npz")["jacobian"]
        rel = np.linalg.norm(j - ref, axis=1) / np.linalg.norm(ref, axis=1)
        cos = [float(j[i] @ ref[i] / np.linalg.norm(j[i]) / np.linalg.norm(ref[i])) for i in range(3)]
        print(f"{run}: relative error per axis {np.round(rel, 3)}, cosine {np.round(cos, 3)}")
        print(f"  J_ref pinv(J): {np.round(ref @ np.linalg.pinv(j), 2).tolist()}", flush=True)


if __name__ == "__main__":
    main()
