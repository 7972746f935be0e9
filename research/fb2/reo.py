"""Reorient teacher (brace + feedback) on 256 held final-level starts (seed 81): J file, then k:tau list."""
import sys, time, torch, numpy as np
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.teacher import _draw_pool, attitude_error_vector
from astrostab.env.observations import relative_orientation
torch.set_num_threads(1); torch.set_grad_enabled(False)
_, cfg, _ = load_policy("src/astrostab/assets/policies/reorient.pt")
J = torch.from_numpy(np.load(sys.argv[1])["jacobian"]).float(); Jp = torch.linalg.pinv(J)
m = int(sys.argv[2]); seed = int(sys.argv[3])
env = StabilizeEnv(cfg.env, num_envs=m, seed=seed, task=cfg.task); env.curriculum.pin("final")
q, v = _draw_pool(env, m)
t0 = time.time()
for arg in sys.argv[4:]:
    k, tau = (float(x) for x in arg.split(':'))
    env.hold_starts(q, v)
    obs, _ = env.reset(); s = env.state
    ended = torch.zeros(m, dtype=torch.bool); reason = torch.full((m,), -1)
    for t in range(env.max_episode_length):
        e = attitude_error_vector(relative_orientation(s))
        obs, _, dones, _ = env.step((-k * (e + tau * s.base_ang_vel) @ Jp.T).clamp(-1, 1))
        new = dones & ~ended; reason[new] = env.reason[new]; ended |= dones
        if bool(ended.all()): break
    print(f"{sys.argv[1].split('/')[-1]} k={k} tau={tau}: won {(reason == 0).float().mean():.3f}; reasons {[int((reason==i).sum()) for i in range(7)]} {time.time()-t0:.0f}s", flush=True)
