"""What separates the starts a policy file's teacher wins at friction x0.5 from those it loses (research, session 38,
HZ1): standardized differences of the start state, overall and in the weak bins, 400 starts of seed 1 (x0.5 and x1).

    PYTHONPATH=src python research/robust/start_features.py
"""
import torch
from delay_probe import file_teacher
from oracle_probe import held_env
from astrostab.teacher.rollouts import draw_pool, run_held
from astrostab.teacher.table import attitude_bin
torch.set_num_threads(1)
_, cfg, teacher, _, _ = file_teacher('/work/main/src/astrostab/assets/policies/stabilize.pt')
loop = (teacher.feedback, teacher.damping)
res = {}
for f in (0.5, 1.0):
    env = held_env(cfg, f, 400)
    q, v = draw_pool(env, 400)
    bins = attitude_bin(q[:, 3:7].float(), teacher.bin_deg, teacher.max_deg, teacher.nb)
    won, _ = run_held(env, q, v, teacher.offsets[bins], loop)
    res[f] = won
    env.close()
print('won x0.5', int(res[0.5].sum()), 'x1', int(res[1.0].sum()), 'both lost', int((~res[0.5] & ~res[1.0]).sum()), 'lost only at 0.5', int((~res[0.5] & res[1.0]).sum()))
won = res[0.5]
names = ['x','y','z'] + ['qw','qx','qy','qz'] + ['vx','vy','vz','wx','wy','wz']
X = torch.cat([q[:, :7], v[:, :6]], 1).double()
for i, n in enumerate(names):
    a, b = X[won, i], X[~won, i]
    d = (b.mean() - a.mean()) / X[:, i].std().clamp_min(1e-9)
    print(f'{n}: won {a.mean():+.4f} lost {b.mean():+.4f} (std {X[:, i].std():.4f}) d={d:+.2f}')
# joint start
jq = q[:, 7:]
d = ((jq[~won].mean(0) - jq[won].mean(0)) / jq.std(0).clamp_min(1e-9)).abs()
print('joint pos max |d|', d.max().item(), 'start joint std', jq.std(0).max().item())
# within pitch bins 8,9: features
for b in (8, 9, 0, 4):
    m = bins == b
    print('bin', b, 'n', int(m.sum()), 'won', int((won & m).sum()))
    for i, n in enumerate(names):
        if n in ('qw',): continue
        a, c = X[won & m, i], X[~won & m, i]
        if len(a) > 1 and len(c) > 1:
            d = (c.mean() - a.mean()) / X[m, i].std().clamp_min(1e-9)
            if abs(d) > 0.5: print(f'   {n}: d={d:+.2f} won {a.mean():+.3f} lost {c.mean():+.3f}')
