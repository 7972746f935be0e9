"""CEM over one brace offset used while the attitude is in bins B (by current attitude), feedback kx,ky,kz:tau on top.
argv: J.npz bins(comma) seed out.npz"""
import sys, time, torch, numpy as np
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.teacher import _draw_pool, attitude_error_vector, attitude_bin
from astrostab.env.observations import relative_orientation
torch.set_num_threads(1); torch.set_grad_enabled(False)
_, cfg, _ = load_policy("src/astrostab/assets/policies/reorient.pt")
J = torch.from_numpy(np.load(sys.argv[1])["jacobian"]).float(); Jp = torch.linalg.pinv(J)
bins = torch.tensor([int(b) for b in sys.argv[2].split(",")]); seed = int(sys.argv[3]); out = sys.argv[4]
kv, tau = torch.tensor([7.0, 14.0, 8.0]), 0.3
POP, PER, ROUNDS, ELITE = 16, 16, 8, 4
env = StabilizeEnv(cfg.env, num_envs=POP * PER, seed=seed, task=cfg.task); env.curriculum.pin("final")
q, v = _draw_pool(env, 4096)
b0 = attitude_bin(q[:, 3:7].float(), 5.0, 25.0, 10)
idx = torch.isin(b0, bins).nonzero().squeeze(-1)
gen = torch.Generator().manual_seed(seed)
idx = idx[torch.randperm(len(idx), generator=gen)]
held, train = idx[:128], idx[128:]
print(f"{len(idx)} starts in bins {bins.tolist()}: {len(held)} held, {len(train)} search", flush=True)

def run(qs, vs, offs):
    n = len(qs); env.hold_starts(qs, vs); obs, _ = env.reset(); s = env.state
    ended = torch.zeros(n, dtype=torch.bool); won = torch.zeros(n, dtype=torch.bool)
    best = torch.full((n,), float("inf")); p = env.curriculum.params
    import math
    for t in range(env.max_episode_length):
        e = attitude_error_vector(relative_orientation(s))
        inb = torch.isin(attitude_bin(s.base_quat, 5.0, 25.0, 10), bins)[:, None]
        a = torch.where(inb, offs, 0.0) - ((e + tau * s.base_ang_vel) * kv) @ Jp.T
        obs, _, dones, _ = env.step(a.clamp(-1, 1))
        live = ~ended
        now = torch.stack([s.lin_speed / p.lin_vel_min_mps, s.attitude_error / math.radians(p.attitude_min_deg), s.ang_speed / p.ang_vel_min_radps], -1).amax(-1)
        best = torch.where(live, torch.minimum(best, now), best)
        won |= dones & live & (env.reason == 0); ended |= dones
        if bool(ended.all()): break
    return won, torch.where(won, 10.0, -torch.log(best))

def held_wins(off):
    w = []
    for s0 in range(0, len(held), POP * PER):
        h = held[s0:s0 + POP * PER]; pad = POP * PER - len(h)
        hh = torch.cat([h, h[:1].expand(pad)])
        w.append(run(q[hh], v[hh], off.expand(len(hh), -1))[0][:len(h)])
    return int(torch.cat(w).sum())

t0 = time.time()
print(f"brace+feedback held: {held_wins(torch.zeros(26))}/{len(held)} {time.time()-t0:.0f}s", flush=True)
mean, std = torch.zeros(26), torch.full((26,), 0.3)
for r in range(ROUNDS):
    cand = (mean + std * torch.randn(POP, 26, generator=gen)).clamp(-1, 1); cand[0] = mean
    st = train[torch.randint(len(train), (PER,), generator=gen)]
    won, fit = run(q[st].repeat(POP, 1), v[st].repeat(POP, 1), cand.repeat_interleave(PER, 0))
    f = fit.view(POP, PER).mean(1); order = f.argsort(descending=True)
    elite = cand[order[:ELITE]]; mean, std = elite.mean(0), elite.std(0).clamp_min(0.05)
    print(f"round {r}: best {won.view(POP, PER).sum(1).max()}/{PER}, mean-cand {int(won.view(POP, PER)[0].sum())}/{PER} {time.time()-t0:.0f}s", flush=True)
print(f"searched held: {held_wins(mean)}/{len(held)} {time.time()-t0:.0f}s", flush=True)
np.savez(out, offset=mean.numpy(), bins=bins.numpy())
