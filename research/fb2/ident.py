"""Identify the brace's J on stabilize starts: n starts, perturbation std, success disabled or not."""
import sys, torch
from pathlib import Path
from astrostab.config import apply_overrides
from astrostab.train.config import cpu
from astrostab.train.teacher import TiltTable, identify_feedback
torch.set_num_threads(1)
n, std, nosucc, seed, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1", int(sys.argv[4]), sys.argv[5]
ov = ["teacher.feedback_gain=1", f"teacher.feedback_starts={n}", f"teacher.feedback_std={std}"]
if nosucc:
    ov.append("env.terminations.success_dwell_s=20")
cfg = apply_overrides(cpu("stabilize"), ov)
p = Path(out); p.unlink(missing_ok=True)
identify_feedback(cfg, TiltTable(torch.zeros(30, 26), 5.0, 25.0), p, seed=seed)
