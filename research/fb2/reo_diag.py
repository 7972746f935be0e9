"""Reorient teacher k:tau with J: where it loses. Time-outs: final |err|, lin speed, ang speed; deviations: step."""
import sys, torch, numpy as np
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.teacher import _draw_pool, attitude_error_vector
from astrostab.env.observations import relative_orientation
torch.set_num_threads(1); torch.set_grad_enabled(False)
_, cfg, _ = load_policy("src/astrostab/assets/policies/reorient.pt")
J = torch.from_numpy(np.load(sys.argv[1])["jacobian"]).float(); Jp = torch.linalg.pinv(J)
k, tau = float(sys.argv[2]), float(sys.argv[3]); m = 256
env = StabilizeEnv(cfg.env, num_envs=m, seed=81, task=cfg.task); env.curriculum.pin("final")
q, v = _draw_pool(env, m)
env.hold_starts(q, v); obs, _ = env.reset(); s = env.state
e0 = attitude_error_vector(relative_orientation(s)).norm(dim=1).clone()
ended = torch.zeros(m, dtype=torch.bool); reason = torch.full((m,), -1); when = torch.zeros(m, dtype=torch.long)
last = torch.zeros(m, 3); sat = torch.zeros(m)
for t in range(env.max_episode_length):
    e = attitude_error_vector(relative_orientation(s))
    a = -k * (e + tau * s.base_ang_vel) @ Jp.T
    sat += (a.abs() > 1).float().mean(1) * (~ended)
    live = ~ended
    last[live, 0] = s.attitude_error[live]; last[live, 1] = s.lin_speed[live]; last[live, 2] = s.ang_speed[live]
    obs, _, dones, _ = env.step(a.clamp(-1, 1))
    new = dones & ~ended; reason[new] = env.reason[new]; when[new] = t; ended |= dones
    if bool(ended.all()): break
th = env.cfg.terminations
print("won", (reason == 0).float().mean().item(), "max ep", env.max_episode_length)
for r, name in ((0, "success"), (4, "deviation"), (5, "time_out")):
    i = reason == r
    if i.any():
        print(f"{name}: n={int(i.sum())} start err deg {np.degrees(e0[i].numpy()).round(0).tolist()[:40]}")
        print(f"   step {when[i].tolist()[:40]}")
        print(f"   last att deg {np.degrees(last[i,0].numpy()).round(1).tolist()[:40]}")
        print(f"   last lin {last[i,1].numpy().round(3).tolist()[:40]}")
        print(f"   last ang {last[i,2].numpy().round(3).tolist()[:40]}")
        print(f"   sat frac {(sat[i]/(when[i]+1)).numpy().round(2).tolist()[:40]}")
