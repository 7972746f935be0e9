"""Whether a policy file's teacher (its table plus its attitude feedback) or its student holds under an action
delay, and whether a weaker or more damped feedback does (research).

    PYTHONPATH=src python research/robust/delay_probe.py POLICY.pt [--mode teacher|student|zero]
        [--delays 0 1 2] [--fb-scales 1 0.5] [--dampings D ...] [--episodes 100] [--friction 1.0]

Delays are policy steps (10 ms each); --dampings replaces the file's feedback damping (seconds of body rate).
Episodes start at the final level on seed 1 (the suite's first seed), one batch per setting.
"""

from __future__ import annotations

import argparse
import copy

import torch

from astrostab.envs.terminations import REASONS
from astrostab.eval.protocol import eval_env_cfg
from astrostab.tasks import make_env
from astrostab.teacher.search import _held_wins, _search_setup
from astrostab.teacher.stage import scaled
from astrostab.teacher.table import TiltTable, bins_per_axis
from astrostab.train.policy import deterministic_actions, load_policy


def policy_act(mode: str, actor, teacher: TiltTable):
    """`first_ends`'s act for a policy file's teacher, its student (deterministic) or the zero action."""
    return {"teacher": lambda env, obs: teacher.act(env.state, env.start_quat),
            "student": lambda env, obs: deterministic_actions(actor, obs),
            "zero": lambda env, obs: torch.zeros(env.num_envs, env.num_actions)}[mode]


def file_teacher(path: str):
    """A policy file's actor, config, teacher (its table by start bin plus its feedback), final-level range and
    bins per axis."""
    actor, cfg, _ = load_policy(path)
    payload = torch.load(path, weights_only=True)
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    teacher = TiltTable(payload["teacher_table"], tc.bin_deg, max_deg, payload["teacher_feedback"],
                        tc.feedback_damping_s, by_start=True)
    return actor, cfg, teacher, max_deg, bins_per_axis(tc, max_deg)


def distill_file(policy: str, out: str, cfg, actor, teacher, seed: int, overrides: list[str] = ()) -> None:
    """DAgger from a policy file's actor with `teacher` (the stage's sizes, rollout backend, CPU, `overrides` on
    top), written to `out` as the policy file with the distilled actor."""
    from astrostab.config import apply_overrides
    from astrostab.teacher.dagger import distill
    from astrostab.train.checkpoint import save_checkpoint

    dcfg = apply_overrides(scaled(copy.deepcopy(cfg)), list(overrides))
    dcfg.env.sim.backend, dcfg.runner.device = "rollout", "cpu"
    print(f"DAgger: {dcfg.teacher.dagger_rounds} rounds of {dcfg.teacher.dagger_envs} worlds; domain "
          f"{dcfg.env.domain}; delay {dcfg.teacher.dagger_delay_steps}", flush=True)
    distill(dcfg, actor, teacher, seed)
    payload = torch.load(policy, weights_only=True)
    save_checkpoint({**payload, "actor_state_dict": actor.state_dict()}, out)
    print(f"wrote {out}", flush=True)


def weak_bins(cfg, table: torch.Tensor, loop, max_deg: float, nb: int, below: float, seed: int):
    """The stage's search setup for `seed` (its pool and each bin's held-out split), each searched bin's held-out
    wins under `table` and `loop`, and the bins below `below` of their held-out starts (printed)."""
    bins = [a * nb + i for a in cfg.teacher.axes for i in range(nb)]
    sr = _search_setup(cfg, seed, max_deg, nb, bins)
    own = dict(zip(bins, _held_wins(sr, [(b, table[b]) for b in bins], loop), strict=True))
    weak = [b for b in bins if own[b] < below * len(sr.splits[b][1])]
    print(f"weak bins: {', '.join(f'{b} ({own[b]}/{len(sr.splits[b][1])})' for b in weak)}", flush=True)
    return sr, own, weak


def search_inputs(path: str):
    """What the stage's search needs from a policy file: its config as the stage runs it (scaled, rollout backend,
    CPU), its table, its feedback loop, the final level's range and the bins per axis."""
    _, cfg, _ = load_policy(path)
    payload = torch.load(path, weights_only=True)
    cfg = scaled(copy.deepcopy(cfg))
    cfg.env.sim.backend, cfg.runner.device = "rollout", "cpu"
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    loop = (payload["teacher_feedback"].float(), tc.feedback_damping_s)
    return cfg, payload["teacher_table"].float(), loop, max_deg, bins_per_axis(tc, max_deg)


@torch.no_grad()
def first_ends(cfg, act, delay: int, friction: float, episodes: int,
               seed: int = 1, edit=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Each world's first end reason at the final level under `delay` policy steps of action delay and a friction
    scale (and whatever `edit(env_cfg)` changes besides), and its start attitude."""
    env_cfg = eval_env_cfg(cfg.env)
    env_cfg.domain.action_delay_steps = (delay, delay)
    env_cfg.domain.friction_scale = (friction, friction)
    if edit is not None:
        edit(env_cfg)
    env = make_env(cfg.task, cfg=env_cfg, num_envs=episodes, seed=seed)
    try:
        env.curriculum.pin("final")
        obs, _ = env.reset()
        start = env.start_quat.clone()
        ended = torch.zeros(episodes, dtype=torch.bool)
        reason = torch.full((episodes,), -1)
        for _ in range(env.max_episode_length):
            obs, _, dones, _ = env.step(act(env, obs))
            first = dones & ~ended
            reason[first] = env.reason[first]
            ended |= dones
            if bool(ended.all()):
                break
        return reason, start
    finally:
        env.close()


def teacher_wins(cfg, table: torch.Tensor, feedback: torch.Tensor, episodes: int, friction: float = 1.0) -> int:
    """First episodes of seed 1 that a teacher (offsets by start bin plus its feedback) wins, final level, no delay."""
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    teacher = TiltTable(table, tc.bin_deg, max_deg, feedback, tc.feedback_damping_s, by_start=True)
    reason, _ = first_ends(cfg, lambda env, obs: teacher.act(env.state, env.start_quat), 0, friction, episodes)
    return int((reason == REASONS.index("success")).sum())


def run(cfg, act, delay: int, friction: float, episodes: int) -> dict[str, int]:
    """The count of each first end on seed 1."""
    reason, _ = first_ends(cfg, act, delay, friction, episodes)
    return {REASONS[i]: int((reason == i).sum()) for i in range(len(REASONS)) if int((reason == i).sum())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("--mode", choices=("teacher", "student", "zero"), default="teacher")
    ap.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--fb-scales", type=float, nargs="+", default=[1.0])
    ap.add_argument("--dampings", type=float, nargs="+", default=None)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--friction", type=float, default=1.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, _ = load_policy(args.policy)
    payload = torch.load(args.policy, weights_only=True)
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    for damping in args.dampings or [tc.feedback_damping_s]:
        for fb in args.fb_scales if args.mode == "teacher" else [1.0]:
            teacher = TiltTable(payload["teacher_table"], tc.bin_deg, max_deg, fb * payload["teacher_feedback"],
                                damping, by_start=True)
            act = policy_act(args.mode, actor, teacher)
            for delay in args.delays:
                ends = run(cfg, act, delay, args.friction, args.episodes)
                print(f"{cfg.task} {args.mode} fb x{fb:g} damping {damping:g} s, delay {delay} steps, friction "
                      f"x{args.friction:g}: {ends.get('success', 0)}/{args.episodes} success; ends {ends}", flush=True)


if __name__ == "__main__":
    main()
