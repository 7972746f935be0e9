"""Can the paper's actor learn the tilt table? Behaviour cloning with DAgger from a privileged teacher (issue 20).

The teacher (`tilt_posture.py`) holds one brace offset per 5-degree bin of the episode's start attitude, which it
reads from the privileged target quaternion. The student is the paper's actor (Table 1, 15 frames, the shipped
network and normaliser), which must infer the start attitude from its Euler angles and q_diff. Round 0 rolls out
the teacher, later rounds the student (DAgger); every visited state is labelled with the teacher's action and the
actor is regressed on all rounds so far (MSE on its mean). Writes a policy checkpoint (the shipped payload with the
student's weights) that `astrostab eval` reads.

    python benchmarks/distill_tilt.py benchmarks/results/tilt_roll.npz benchmarks/results/tilt_pitch.npz \
        --out /work/abl/distill/student.pt
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from tilt_posture import EDGES, offsets_for

from astrostab.config import apply_overrides
from astrostab.env import StabilizeEnv
from astrostab.eval.policy import load_policy
from astrostab.train.checkpoint import save_checkpoint

CHECKPOINT = "src/astrostab/assets/policies/stabilize.pt"


def load_table(paths: list[str]) -> torch.Tensor:
    """(30, 26) offsets, bin = axis * 10 + angle bin; bins no study searched stay at the brace (0)."""
    table = np.zeros((3 * (len(EDGES) - 1), 26), np.float32)
    for p in paths:
        d = np.load(p)
        for b in d["done"]:
            table[b] = d["table"][b]
    return torch.from_numpy(table)


@torch.no_grad()
def collect(env: StabilizeEnv, actor, table: torch.Tensor, steps: int, use_teacher: bool, every: int,
            interp: bool):
    """`steps` env steps under the teacher or the student; every `every`-th step's (actor obs, label) kept."""
    obs = env.get_observations()
    xs, ys, wins, ends = [], [], 0, 0
    for t in range(steps):
        label = offsets_for(env.state.target_quat, table, interp)
        if t % every == 0:
            xs.append(obs["actor"].clone())
            ys.append(label.clone())
        act = label if use_teacher else actor(obs)
        obs, _, dones, _ = env.step(act)
        ends += int(dones.sum())
        wins += int((dones & (env.reason == 0)).sum())
    return torch.cat(xs), torch.cat(ys), wins, ends


def fit(actor, x: torch.Tensor, y: torch.Tensor, epochs: int, lr: float, batch: int) -> float:
    """Regress the actor's mean on the labels (the normaliser stays as shipped)."""
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=lr)
    actor.train()
    loss = torch.tensor(math.nan)
    for _ in range(epochs):
        for idx in torch.randperm(len(x)).split(batch):
            loss = torch.nn.functional.mse_loss(actor.mlp(actor.obs_normalizer(x[idx])), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    actor.eval()
    return loss.item()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("tables", nargs="+")
    ap.add_argument("--checkpoint", default=CHECKPOINT)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=600, help="env steps per round")
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--seed", type=int, default=41)
    ap.add_argument("--interp", action="store_true", help="teacher interpolates between bin centres")
    ap.add_argument("--out", default="/work/abl/distill/student.pt")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    actor, cfg, payload = load_policy(args.checkpoint)
    cfg = apply_overrides(cfg, ["env.compile_mdp=false"])
    table = load_table(args.tables)
    env = StabilizeEnv(cfg.env, num_envs=args.envs, seed=args.seed, task=cfg.task)
    env.curriculum.pin("final")
    env.reset()
    xs, ys = [], []
    t0 = time.time()
    for r in range(args.rounds + 1):
        x, y, wins, ends = collect(env, actor, table, args.steps, r == 0, args.every, args.interp)
        who = "teacher" if r == 0 else "student"
        print(f"round {r}: {who} won {wins}/{ends} episodes ({wins / max(ends, 1):.3f}); {time.time() - t0:.0f} s",
              flush=True)
        if r == args.rounds:
            break
        xs.append(x)
        ys.append(y)
        loss = fit(actor, torch.cat(xs), torch.cat(ys), args.epochs, args.lr, args.batch)
        print(f"  fit on {sum(len(a) for a in xs)} samples: mse {loss:.4f}; {time.time() - t0:.0f} s", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint({**payload, "actor_state_dict": actor.state_dict()}, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
