"""Reorient teacher probe: stabilize table offset (indexed by current attitude 'cur', start attitude 'start', or none) + feedback.
argv: J.npz table.npz m seed spec... ; spec = k:tau:mode (mode cur|start|none)."""
import sys, time, torch, numpy as np
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.teacher import _draw_pool, attitude_error_vector, load_table, TiltTable
from astrostab.env.observations import relative_orientation
torch.set_num_threads(1); torch.set_grad_enabled(False)
_, cfg, _ = load_policy("src/astrostab/assets/policies/reorient.pt")
J = torch.from_numpy(np.load(sys.argv[1])["jacobian"]).float(); Jp = torch.linalg.pinv(J)
with np.load(sys.argv[2]) as d:
    tab = TiltTable(torch.from_numpy(d["offsets"]).float(), float(d["bin_deg"]), float(d["max_deg"]))
m = int(sys.argv[3]); seed = int(sys.argv[4])
env = StabilizeEnv(cfg.env, num_envs=m, seed=seed, task=cfg.task); env.curriculum.pin("final")
q, v = _draw_pool(env, m)
t0 = time.time()
for arg in sys.argv[5:]:
    k, tau, mode = arg.split(':'); k, tau = float(k), float(tau)
    env.hold_starts(q, v)
    obs, _ = env.reset(); s = env.state
    q0 = s.base_quat.clone()
    ended = torch.zeros(m, dtype=torch.bool); reason = torch.full((m,), -1)
    for t in range(env.max_episode_length):
        e = attitude_error_vector(relative_orientation(s))
        base = tab(s.base_quat) if mode == "cur" else tab(q0) if mode == "start" else 0.0
        a = base - k * (e + tau * s.base_ang_vel) @ Jp.T
        obs, _, dones, _ = env.step(a.clamp(-1, 1))
        new = dones & ~ended; reason[new] = env.reason[new]; ended |= dones
        if bool(ended.all()): break
    print(f"{sys.argv[1].split('/')[-1]} {arg}: won {(reason == 0).float().mean():.3f}; reasons {[int((reason==i).sum()) for i in range(7)]} {time.time()-t0:.0f}s", flush=True)
