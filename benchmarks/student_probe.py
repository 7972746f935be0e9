"""Can a student pick the winning posture from what it observes at the first step? (issue 20; not a test)

Reads the win matrix of `ceiling.py --library` (for each start: does the brace win, does each of the 64 library
postures win) and fits a small multi-label classifier from the start's features to those 65 outcomes. The
student's choice for a start is the posture with the highest predicted win probability; its success is read
from the measured matrix (no new rollouts). 5-fold cross-validation over starts, so every start is judged by a
model that never saw it. Feature sets:
  actor       the actor's first frame (Table 1: joint positions and velocities, turn rate, Euler angles)
  privileged  + the critic's rows (linear velocity, limb contact, target) and the start position in the capsule

    python benchmarks/student_probe.py benchmarks/results/ceiling_library.npz [more.npz ...]

Several files (studies with other seeds, the same library) are pooled.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def features(d: dict, kind: str, n: int) -> np.ndarray:
    actor = d["actor_frame0"][:n, :58]  # joint pos, joint vel, ang vel, Euler: the rest is 0 or identity here
    if kind == "actor":
        return actor
    critic = d["critic_frame0"][:n, 88:95]  # linear velocity, limb contact (target = start: no information)
    return np.concatenate([actor, critic, d["qpos"][:n, 0:3]], axis=1)


def fit_predict(x_tr, y_tr, x_te, epochs: int, seed: int) -> np.ndarray:
    """Win probabilities (n_te, 65) from an MLP trained with BCE on the training starts."""
    torch.manual_seed(seed)
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    xt = torch.tensor((x_tr - mu) / sd, dtype=torch.float32)
    yt = torch.tensor(y_tr, dtype=torch.float32)
    net = torch.nn.Sequential(torch.nn.Linear(xt.shape[1], 128), torch.nn.ELU(), torch.nn.Linear(128, 128),
                              torch.nn.ELU(), torch.nn.Linear(128, yt.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(epochs):
        for idx in torch.randperm(len(xt)).split(64):
            loss = torch.nn.functional.binary_cross_entropy_with_logits(net(xt[idx]), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        return torch.sigmoid(net(torch.tensor((x_te - mu) / sd, dtype=torch.float32))).numpy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("npz", nargs="+")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--epochs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    parts = [dict(np.load(p)) for p in args.npz]
    keys = ("actor_frame0", "critic_frame0", "qpos", "brace_reason", "wins")
    d = {k: np.concatenate([p[k][: int(p["done"])] for p in parts]) for k in keys}
    n = len(d["wins"])
    brace = d["brace_reason"][:n] == 0
    y = np.concatenate([brace[:, None], d["wins"][:n]], axis=1).astype(np.float32)  # column 0: the brace
    print(f"{n} starts: brace {brace.mean():.3f}; oracle (brace or some library posture) {y.any(1).mean():.3f}; "
          f"best single posture {y.mean(0).max():.3f} (column {int(y.mean(0).argmax())})")
    folds = np.array_split(np.random.default_rng(args.seed).permutation(n), args.folds)
    for kind in ("actor", "privileged"):
        x = features(d, kind, n)
        chosen = np.zeros(n, bool)
        picked = np.zeros(n, int)
        for k, te in enumerate(folds):
            tr = np.setdiff1d(np.arange(n), te)
            p = fit_predict(x[tr], y[tr], x[te], args.epochs, args.seed + k)
            picked[te] = p.argmax(1)
            chosen[te] = y[te, picked[te]] > 0
        print(f"  student on {kind} features ({x.shape[1]} dims), {args.folds}-fold: success {chosen.mean():.3f} "
              f"(brace picked for {(picked == 0).mean():.2f} of starts; on brace failures "
              f"{chosen[~brace].mean():.3f}, on brace wins {chosen[brace].mean():.3f})")


if __name__ == "__main__":
    main()
