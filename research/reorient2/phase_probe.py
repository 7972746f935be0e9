"""Whether a weak bin wins more with two postures in time (research): each weak bin of a policy file's table
searched by the refinement's CEM over a pair of offsets, the first held for `--switch` policy steps from the
start and the second after it (the feedback on top of both), from the bin's offset twice; kept where it wins more
of the bin's held-out starts; then the whole teacher with and without on fresh first episodes.

    PYTHONPATH=src python research/reorient2/phase_probe.py POLICY.pt [--switch 50] [--contacts K]
        [--below 0.85] [--episodes 1000]

--contacts K also ends the first posture (latched) once K limbs touch the walls at once (the state's limb_wall).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

import astrostab.teacher.rollouts as rollouts
from astrostab.envs.observations import relative_orientation
from astrostab.envs.terminations import REASONS
from astrostab.robot import NUM_JOINTS
from astrostab.teacher.search import _cem_all, _held_wins, _Job
from astrostab.teacher.table import attitude_bin, feedback_action

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import first_ends, search_inputs, weak_bins  # noqa: E402

SWITCH = [50]
CONTACTS = [0]
"""Where > 0: the first posture also ends (latched) once this many limbs touch the walls at once."""


def two_phase_loop(env, actions: torch.Tensor, loop):
    """run_held's policy for (N, 52) actions: the first 26 until SWITCH[0] steps into the episode, then the rest."""
    feedback, damping = loop
    s = env.state
    reached = torch.zeros(env.num_envs, dtype=torch.bool)

    def policy(obs):
        nonlocal reached
        early = env.episode_length_buf < SWITCH[0]
        if CONTACTS[0]:
            reached = (reached & (env.episode_length_buf > 0)) | (s.limb_wall.sum(1) >= CONTACTS[0])
            early = early & ~reached
        early = early[:, None]
        base = torch.where(early, actions[:, :NUM_JOINTS], actions[:, NUM_JOINTS:])
        return feedback_action(base, relative_orientation(s), feedback, s.base_ang_vel, damping)
    return policy


def phase_teacher_wins(cfg, pairs: torch.Tensor, loop, episodes: int, seed: int = 1) -> tuple[int, torch.Tensor,
                                                                                              torch.Tensor]:
    """First episodes won by the teacher holding pairs[b] (bins, 52) in its two phases, and each world's bin."""
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = pairs.shape[0] // 3
    policy = []

    def act(env, obs):
        if not policy:  # the first call sees the state at reset
            policy.append(two_phase_loop(env, pairs[attitude_bin(env.start_quat, tc.bin_deg, max_deg, nb)], loop))
        return policy[0](obs)

    reason, start = first_ends(cfg, act, 0, 1.0, episodes, seed)
    won = reason == REASONS.index("success")
    return int(won.sum()), won, attitude_bin(start, tc.bin_deg, max_deg, nb)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--switch", type=int, default=50, help="policy steps of the first posture")
    ap.add_argument("--contacts", type=int, default=0, help="end the first posture once this many limbs touch")
    ap.add_argument("--below", type=float, default=0.85)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--state", default="/tmp/phase_probe_state.pt")
    args = ap.parse_args()
    SWITCH[0], CONTACTS[0] = args.switch, args.contacts
    cfg, old, loop, max_deg, nb = search_inputs(args.policy)
    tc, seed = cfg.teacher, cfg.runner.seed + 1
    sr, own, weak = weak_bins(cfg, old, loop, max_deg, nb, args.below, seed)
    rollouts.closed_loop = two_phase_loop  # run_held's policy: two postures in time
    jobs, t0 = {}, time.time()
    for b in weak:
        g = torch.Generator().manual_seed(seed * 1009 + b + 6_000_013)
        jobs[b] = _Job(sr.splits[b][2], old[b].repeat(2), torch.full((2 * NUM_JOINTS,), tc.init_std), g)
    Path(args.state).unlink(missing_ok=True)
    means = _cem_all(sr, jobs, tc, tc.refine_rounds, tc.refine_starts, loop, Path(args.state), "phase",
                     lambda m: print(m, flush=True), t0)
    wins = _held_wins(sr, [(b, means[b]) for b in weak], loop)
    sr.env.close()
    pairs = old.repeat(1, 2)
    for b, w in zip(weak, wins, strict=True):
        print(f"bin {b}: one posture {own[b]}, two in time {w} of {len(sr.splits[b][1])} held-out"
              + (" (kept)" if w > own[b] else ""), flush=True)
        if w > own[b]:
            pairs[b] = means[b]
    print(f"{time.time() - t0:.0f} s", flush=True)
    what = f"switch at step {args.switch}" + (f" or at {args.contacts} limbs on the walls" if args.contacts else "")
    for name, p in (("file's table", old.repeat(1, 2)), (f"two postures, {what}", pairs)):
        n, won, b = phase_teacher_wins(cfg, p, loop, args.episodes)
        per = ", ".join(f"{k}: {int(won[b == k].sum())}/{int((b == k).sum())}" for k in weak)
        print(f"{name}: teacher {n}/{args.episodes} first episodes won; weak bins {per}", flush=True)


if __name__ == "__main__":
    main()
