"""Reorient teacher probe with a scheduled gain: spec khi:tau:klo:es_deg:uniform. k(|e|) = klo + (khi-klo) min(1, |e|/es)."""
import sys, time, math, torch, numpy as np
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
    khi, tau, klo, es, uni = (float(x) for x in arg.split(':'))
    es = math.radians(es)
    env.hold_starts(q, v)
    obs, _ = env.reset(); s = env.state
    ended = torch.zeros(m, dtype=torch.bool); reason = torch.full((m,), -1)
    for t in range(env.max_episode_length):
        e = attitude_error_vector(relative_orientation(s))
        k = klo + (khi - klo) * (e.norm(dim=1, keepdim=True) / es).clamp(max=1.0)
        a = -k * (e + tau * s.base_ang_vel) @ Jp.T
        if uni:
            a = a / a.abs().amax(1, keepdim=True).clamp(min=1.0)
        obs, _, dones, _ = env.step(a.clamp(-1, 1))
        new = dones & ~ended; reason[new] = env.reason[new]; ended |= dones
        if bool(ended.all()): break
    print(f"{sys.argv[1].split('/')[-1]} {arg}: won {(reason == 0).float().mean():.3f}; reasons {[int((reason==i).sum()) for i in range(7)]} {time.time()-t0:.0f}s", flush=True)
