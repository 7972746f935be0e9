"""Trace a few reorient starts of pitch bins 17-19 under the per-axis teacher: pitch error, walls touched, speeds."""
import sys, torch, numpy as np
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.teacher import _draw_pool, attitude_error_vector, attitude_bin
from astrostab.env.observations import relative_orientation
torch.set_num_threads(1); torch.set_grad_enabled(False)
_, cfg, _ = load_policy("src/astrostab/assets/policies/reorient.pt")
J = torch.from_numpy(np.load("/work/abl/fb2/J_table_d3.npz")["jacobian"]).float(); Jp = torch.linalg.pinv(J)
kv, tau = torch.tensor([7.0, 14.0, 8.0]), 0.3
env = StabilizeEnv(cfg.env, num_envs=64, seed=82, task=cfg.task); env.curriculum.pin("final")
q, v = _draw_pool(env, 512)
b = attitude_bin(q[:, 3:7].float(), 5.0, 25.0, 10)
sel = torch.cat([(b == 18).nonzero().squeeze(-1)[:3], (b == 12).nonzero().squeeze(-1)[:1], (b == 8).nonzero().squeeze(-1)[:2]])
m = len(sel); env.close(); env = StabilizeEnv(cfg.env, num_envs=m, seed=82, task=cfg.task); env.curriculum.pin("final")
env.hold_starts(q[sel], v[sel]); env.reset(); s = env.state
ended = torch.zeros(m, dtype=torch.bool)
print("bins", b[sel].tolist())
for t in range(600):
    e = attitude_error_vector(relative_orientation(s))
    a = -((e + tau * s.base_ang_vel) * kv) @ Jp.T
    if t % 40 == 0:
        for i in range(m):
            if not ended[i]:
                print(f"t{t} env{i} e_deg {np.degrees(e[i].numpy()).round(1).tolist()} walls {s.limb_wall[i].int().tolist()} F {s.limb_force[i].numpy().round(0).tolist()} v {s.lin_speed[i]:.3f} w {s.ang_speed[i]:.2f} sat {(a[i].abs() > 1).sum().item()}")
    _, _, d, _ = env.step(a.clamp(-1, 1))
    for i in d.nonzero().squeeze(-1).tolist():
        if not ended[i]: print(f"t{t} env{i} END reason {int(env.reason[i])}")
    ended |= d
    if bool(ended.all()): break
