"""CL1 probe: does a closed-loop search (the feedback in every rollout) improve `stabilize`'s weak bins?

D7's teacher is D4's table (searched open loop) plus the feedback. For the weakest bins, compare on D4's own
held-out starts (the same pool and splits as D4's search: seed 604): (a) D4's offset + feedback, (b) a CEM started
from that offset with the feedback in the loop (the refinement's budget), + feedback; with --open, that CEM
runs open loop (the control: the same extra search without the feedback). Run from the repo root.
"""

import sys
import time

import numpy as np
import torch

from astrostab.env.env import StabilizeEnv
from astrostab.train import teacher as T
from astrostab.train.checkpoint import POLICY_KEYS, load_checkpoint
from astrostab.train.config import cpu

bins = [int(b) for b in sys.argv[1].split(",")]
search_loop = None if "--open" in sys.argv else "fb"  # --open: the control, the same CEM open loop
cfg = cpu("stabilize")
cfg.env.sim.backend = "rollout"
tc = cfg.teacher
seed = 604  # D4: runner seed 603, search_table(seed + 1)
saved = np.load("benchmarks/results/teacher_table_d4.npz")
offsets = torch.from_numpy(saved["offsets"]).float()
fb = load_checkpoint("src/astrostab/assets/policies/stabilize.pt", POLICY_KEYS)["teacher_feedback"].float()
loop = (fb, tc.feedback_damping_s)
max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
nb = T.bins_per_axis(tc, max_deg)
env = StabilizeEnv(cfg.env, num_envs=tc.population * tc.starts_per_candidate, seed=seed, task="stabilize")
env.curriculum.pin("final")
pool = pool_q, pool_v = T._draw_pool(env, tc.pool)
pool_bin = T.attitude_bin(pool_q[:, 3:7].float(), tc.bin_deg, max_deg, nb)
cap = min(tc.validation_starts, env.num_envs // 2)
for b in bins:
    t0 = time.time()
    _, held, idx = T._split(pool_bin, b, seed, cap)
    m = len(held)
    gen = torch.Generator().manual_seed(seed * 1009 + b + 2_000_003)
    base = int(T._wins(env, pool_q[held], pool_v[held], offsets[b].expand(m, -1), loop).sum())
    brace = int(T._wins(env, pool_q[held], pool_v[held], torch.zeros(m, 26), loop).sum())
    mean = T._cem(env, pool, idx, offsets[b].clone(), tc, tc.refine_rounds, tc.refine_starts, gen,
                  loop if search_loop else None)
    cl = int(T._wins(env, pool_q[held], pool_v[held], mean.expand(m, -1), loop).sum())
    print(f"bin {b}: held-out {m}: D4 offset+fb {base}, brace+fb {brace}, {'closed' if search_loop else 'open'}-loop CEM+fb {cl}; "
          f"{time.time() - t0:.0f} s", flush=True)
