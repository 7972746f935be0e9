"""Whether the actor could tell, from what it observes, that its teacher is losing a start (research, session 39):
the teacher's first episodes at the final level, the newest actor frame (Table 1's 88 rows) recorded at a few
times, and how well lost episodes separate from won ones there: the best single row's AUC, and a ridge-logistic
fit on all rows scored by 2-fold cross-fitting (train on one seed's starts, score the other's).

    PYTHONPATH=src python research/reorient2/onset_probe.py POLICY.pt [--times 0 0.5 1 1.5] [--episodes 400]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import file_teacher  # noqa: E402

from astrostab.envs.terminations import REASONS  # noqa: E402
from astrostab.eval.protocol import eval_env_cfg  # noqa: E402
from astrostab.tasks import make_env  # noqa: E402

SUCCESS = REASONS.index("success")
FRAME = 88


@torch.no_grad()
def frames_at(path: str, seed: int, n: int, steps: list[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(won (n,), alive at each step (len(steps), n), newest actor frame at each step (len(steps), n, 88))."""
    _, cfg, table, _, _ = file_teacher(path)
    env = make_env(cfg.task, cfg=eval_env_cfg(cfg.env), num_envs=n, seed=seed)
    env.curriculum.pin("final")
    obs, _ = env.reset()
    ended, won = torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)
    alive, frames = torch.zeros(len(steps), n, dtype=torch.bool), torch.zeros(len(steps), n, FRAME)
    for t in range(env.max_episode_length):
        if t in steps:
            k = steps.index(t)
            alive[k], frames[k] = ~ended, obs["actor"][:, -FRAME:]
        obs, _, dones, _ = env.step(table.act(env.state, env.start_quat))
        won |= dones & ~ended & (env.reason == SUCCESS)
        ended |= dones
        if bool(ended.all()):
            break
    env.close()
    return won, alive, frames


def auc(score: torch.Tensor, lost: torch.Tensor) -> float:
    """P(a lost episode scores above a won one), ties half."""
    a, b = score[lost], score[~lost]
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    d = a[:, None] - b[None, :]
    return float(((d > 0).float() + 0.5 * (d == 0).float()).mean())


def ridge_logistic(x: torch.Tensor, y: torch.Tensor, l2: float = 1.0, iters: int = 300) -> torch.Tensor:
    w = torch.zeros(x.shape[1] + 1, requires_grad=True)
    xb = torch.cat([x, torch.ones(len(x), 1)], 1)
    opt = torch.optim.LBFGS([w], max_iter=iters)

    def closure():
        opt.zero_grad()
        fit = torch.nn.functional.binary_cross_entropy_with_logits(xb @ w, y.float())
        loss = fit + l2 * w[:-1].pow(2).sum() / len(x)
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--times", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5])
    ap.add_argument("--episodes", type=int, default=400)
    a = ap.parse_args()
    torch.set_num_threads(1)
    cfg = file_teacher(a.policy)[1]
    steps = [round(t / (cfg.env.sim.timestep_s * cfg.env.sim.substeps)) for t in a.times]
    runs = [frames_at(a.policy, seed, a.episodes, steps) for seed in (1, 2)]
    for s, (won, _, _) in zip((1, 2), runs, strict=True):
        print(f"seed {s}: the teacher wins {int(won.sum())} of {a.episodes}")
    for k, (t, st) in enumerate(zip(a.times, steps, strict=True)):
        lost = torch.cat([~won[alive[k]] for won, alive, _ in runs])
        x = torch.cat([f[k][alive[k]] for _, alive, f in runs])
        mu, sd = x.mean(0), x.std(0).clamp_min(1e-6)
        z = (x - mu) / sd
        single = [max(auc(z[:, i], lost), 1 - auc(z[:, i], lost)) for i in range(FRAME)]
        best = max(range(FRAME), key=lambda i: single[i])
        scores = []
        for tr, te in ((0, 1), (1, 0)):
            won_tr, alive_tr, f_tr = runs[tr]
            won_te, alive_te, f_te = runs[te]
            xtr, ytr = (f_tr[k][alive_tr[k]] - mu) / sd, ~won_tr[alive_tr[k]]
            xte, yte = (f_te[k][alive_te[k]] - mu) / sd, ~won_te[alive_te[k]]
            w = ridge_logistic(xtr, ytr)
            scores.append(auc(torch.cat([xte, torch.ones(len(xte), 1)], 1) @ w, yte))
        print(f"t {t:.2f} s (step {st}): {int(lost.sum())} lost of {len(lost)} still running; best single row "
              f"{best} AUC {single[best]:.2f}; all 88 rows, ridge-logistic cross-fitted AUC "
              f"{scores[0]:.2f} / {scores[1]:.2f}", flush=True)


if __name__ == "__main__":
    main()
