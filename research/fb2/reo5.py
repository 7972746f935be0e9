"""Reorient teacher: per-start-axis wins for gains spec kx,ky,kz:tau:r_deg (r 0 = no saturation)."""
import sys, time, math, torch, numpy as np
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.teacher import _draw_pool, attitude_error_vector, attitude_bin
from astrostab.env.observations import relative_orientation
torch.set_num_threads(1); torch.set_grad_enabled(False)
_, cfg, _ = load_policy("src/astrostab/assets/policies/reorient.pt")
J = torch.from_numpy(np.load(sys.argv[1])["jacobian"]).float(); Jp = torch.linalg.pinv(J)
m = int(sys.argv[2]); seed = int(sys.argv[3])
env = StabilizeEnv(cfg.env, num_envs=m, seed=seed, task=cfg.task); env.curriculum.pin("final")
q, v = _draw_pool(env, m)
t0 = time.time()
for arg in sys.argv[4:]:
    ks, tau, r = arg.split(":"); kv = torch.tensor([float(x) for x in ks.split(",")]); tau = float(tau); r = math.radians(float(r))
    if len(kv) == 1: kv = kv.repeat(3)
    env.hold_starts(q, v)
    obs, _ = env.reset(); s = env.state
    ax = attitude_bin(s.base_quat, 5.0, 25.0, 10) // 10
    ended = torch.zeros(m, dtype=torch.bool); reason = torch.full((m,), -1)
    for t in range(env.max_episode_length):
        e = attitude_error_vector(relative_orientation(s))
        if r > 0: e = e * (r / e.norm(dim=1, keepdim=True).clamp(min=1e-9)).clamp(max=1.0)
        a = -((e + tau * s.base_ang_vel) * kv) @ Jp.T
        obs, _, dones, _ = env.step(a.clamp(-1, 1))
        new = dones & ~ended; reason[new] = env.reason[new]; ended |= dones
        if bool(ended.all()): break
    won = reason == 0
    per = " ".join(f"{int(won[ax == i].sum())}/{int((ax == i).sum())}" for i in range(3))
    print(f"{arg}: won {won.float().mean():.3f} per axis {per}; reasons {[int((reason==i).sum()) for i in range(7)]} {time.time()-t0:.0f}s", flush=True)
