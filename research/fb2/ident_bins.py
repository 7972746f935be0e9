"""J of the brace identified only on stabilize starts in the given bins (paired probes as identify_feedback)."""
import sys, torch, numpy as np
from astrostab.config import apply_overrides
from astrostab.train.config import cpu
from astrostab.env import StabilizeEnv
from astrostab.train.teacher import TiltTable, _draw_pool, _braced_error, attitude_bin, PROBES
torch.set_num_threads(1)
bins = torch.tensor([int(b) for b in sys.argv[1].split(",")]); n, std, seed, out = int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
cfg = apply_overrides(cpu("stabilize"), ["env.terminations.success_dwell_s=20"])
env = StabilizeEnv(cfg.env, num_envs=n * (PROBES + 1), seed=seed, task="stabilize"); env.curriculum.pin("final")
q, v = _draw_pool(env, 12 * n)
keep = torch.isin(attitude_bin(q[:, 3:7].float(), 5.0, 25.0, 10), bins).nonzero().squeeze(-1)[:n]
q, v = q[keep], v[keep]; n = len(q); print("starts", n, flush=True)
env.close(); env = StabilizeEnv(cfg.env, num_envs=n * (PROBES + 1), seed=seed, task="stabilize"); env.curriculum.pin("final")
gen = torch.Generator().manual_seed(seed)
delta = std * torch.randn(n, PROBES + 1, 26, generator=gen); delta[:, 0] = 0
env.hold_starts(q.repeat_interleave(PROBES + 1, 0), v.repeat_interleave(PROBES + 1, 0))
err, alive = _braced_error(env, TiltTable(torch.zeros(30, 26), 5.0, 25.0), delta.view(-1, 26))
err, ok = err.view(n, PROBES + 1, 3), alive.view(n, PROBES + 1).all(1)
de = (err[:, 1:] - err[:, :1])[ok].reshape(-1, 3); dd = delta[:, 1:][ok].reshape(-1, 26)
jac = torch.linalg.lstsq(dd, de).solution.T.contiguous()
r2 = 1 - (de - dd @ jac.T).pow(2).sum(0) / (de - de.mean(0)).pow(2).sum(0)
print("ok", int(ok.sum()), "r2", r2.numpy().round(2), "sv", torch.linalg.svdvals(jac).numpy().round(3), flush=True)
np.savez(out, jacobian=jac.numpy())
