"""The teacher stage after PPO: what it will run (a plan with a time estimate), its sizes, and the run itself.

A task opts in with `Task.teacher` (astrostab.tasks.base): `table_first` searches a posture table open loop,
then identifies the attitude feedback on it (and searches the weak bins again with it in the loop);
`feedback_first` identifies the feedback toward a fixed target, then searches postures with it in the loop.
DAgger then distils the teacher into the paper's actor. `teacher.scale` shrinks every size of the stage
(`astrostab train` sets it for a run smaller than its preset), so that a smoke run gets a smoke stage.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from astrostab.robot import NUM_JOINTS
from astrostab.tasks import get_task, make_env
from astrostab.teacher.dagger import distill
from astrostab.teacher.identify import FEEDBACK_FILE, PROBE_STEPS, PROBES, identify_feedback
from astrostab.teacher.rollouts import METER
from astrostab.teacher.search import LOOP_FILE, TABLE_FILE, refine_in_loop, search_table
from astrostab.teacher.table import TiltTable, bins_per_axis, mirror_partner
from astrostab.train.checkpoint import load_checkpoint, save_checkpoint
from astrostab.train.config import TrainCfg

STUDENT_FILE = "model_student.pt"
MIN_FEEDBACK_STARTS = 96
"""Fewest identification starts a scaled stage keeps: J has 3 x 26 unknowns, fitted on PROBES per start that
runs PROBE_STEPS steps without ending (about a third of them at the final level)."""


def current_student(run_dir: Path, ppo_iter: int) -> Path | None:
    """The run's student if it was distilled from PPO's iteration `ppo_iter` or later, else None (PPO moved on)."""
    path = Path(run_dir) / STUDENT_FILE
    return path if path.is_file() and load_checkpoint(path, ("iter",))["iter"] >= ppo_iter else None


def scaled(cfg: TrainCfg) -> TrainCfg:
    """`cfg` with the stage's sizes times `teacher.scale` (a copy; `cfg` itself where the scale is 1): fewer and
    wider bins, fewer starts, candidates and rounds, shorter DAgger. Each size keeps the least that still runs."""
    t0 = cfg.teacher
    s = t0.scale
    if s >= 1.0:
        return cfg
    cfg = copy.deepcopy(cfg)
    t = cfg.teacher

    def n(x: int, least: int) -> int:
        return max(least, round(x * s))

    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = n(bins_per_axis(t0, max_deg), 2)
    t.bin_deg = 2.0 * max_deg / nb  # still symmetric about 0, so the mirror pass keeps its pairs
    t.pool = n(t0.pool, 8 * 3 * nb)
    t.population, t.starts_per_candidate, t.rounds = n(t0.population, 2), n(t0.starts_per_candidate, 1), n(t0.rounds, 1)
    t.elite = min(t.population, n(t0.elite, 1))
    t.validation_starts = n(t0.validation_starts, 1)
    t.refine_rounds, t.refine_starts = n(t0.refine_rounds, 1), n(t0.refine_starts, 1)
    t.feedback_starts = n(t0.feedback_starts, MIN_FEEDBACK_STARTS)
    t.dagger_rounds, t.dagger_envs = n(t0.dagger_rounds, 1), n(t0.dagger_envs, 2)
    t.dagger_steps = n(t0.dagger_steps, 20)
    return cfg


@dataclass(frozen=True)
class Part:
    """One part of the stage: `batches` rollouts of `worlds` worlds for at most `steps` steps each."""

    name: str
    what: str
    batches: int
    worlds: int
    steps: int


def plan(cfg: TrainCfg) -> list[Part]:
    """What the stage of `cfg` (after `scaled`) will run, part by part; refinements counted for every bin (their
    upper bound: a bin is refined only where its offset wins too few held-out starts)."""
    tc, ep = cfg.teacher, cfg.env.terminations.episode_length_steps
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = bins_per_axis(tc, max_deg)
    bins = len(tc.axes) * nb
    worlds = tc.population * tc.starts_per_candidate
    held = min(tc.validation_starts, worlds // 2)  # a bin's held-out starts (fewer where its pool is small)
    feedback_first = get_task(cfg.task).teacher_order(cfg) == "feedback_first"
    parts: list[Part] = []
    identify = Part("identify", f"attitude feedback J on {tc.feedback_starts} starts x {PROBES + 1} probes",
                    1, tc.feedback_starts * (PROBES + 1), PROBE_STEPS)
    if feedback_first and tc.axes:
        parts.append(identify)
    if bins:
        per_bin = tc.rounds + math.ceil(2 * held / worlds)
        loop = " with the feedback in the loop" if feedback_first else " open loop"
        parts.append(Part("search", f"{bins} bins of {tc.bin_deg:g} deg x {tc.rounds} CEM rounds of {tc.population} "
                          f"candidates x {tc.starts_per_candidate} starts{loop}", bins * per_bin, worlds, ep))
        refine = tc.refine_rounds * math.ceil(tc.population * tc.refine_starts / worlds) + math.ceil(held / worlds)
        if tc.refine_below > 0.0:
            parts.append(Part("refine", f"weak bins: {tc.refine_rounds} rounds x {tc.refine_starts} starts",
                              bins * refine, worlds, ep))
        pairs = sum(1 for b in range(3 * nb) if b // nb in tc.axes and mirror_partner(b, nb) is not None)
        if tc.mirror and pairs:
            parts.append(Part("mirror", f"{pairs} roll/yaw bins try their partner's mirror image",
                              pairs * math.ceil(2 * held / worlds), worlds, ep))
    if not feedback_first and tc.feedback_gain > 0.0:
        parts.append(identify)
        if tc.loop_refine and bins:
            parts.append(Part("loop refine", "weak bins searched again with the feedback in the loop",
                              bins * refine + math.ceil(bins * held / worlds), worlds, ep))
    parts.append(Part("dagger", f"{tc.dagger_rounds + 1} rollouts of {tc.dagger_envs} envs x {tc.dagger_steps} steps",
                      tc.dagger_rounds + 1, tc.dagger_envs, tc.dagger_steps))
    return parts


CALIBRATION_WORLDS = 256
"""Largest env the estimate times: beyond it a step's cost grows in proportion to the worlds (2 cores busy)."""


def step_seconds(cfg: TrainCfg, worlds: int, steps: int = 10) -> float:
    """Wall time of one env step of `worlds` worlds of the stage's env, measured on at most CALIBRATION_WORLDS
    worlds (after one warm-up step) and scaled in proportion beyond that."""
    n = min(worlds, CALIBRATION_WORLDS)
    env = make_env(cfg.task, cfg=cfg.env, num_envs=n, seed=0)
    try:
        zero = torch.zeros(n, env.num_actions)
        env.step(zero)
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(zero)
        return (time.perf_counter() - t0) / steps * worlds / n
    finally:
        env.close()


def estimate(cfg: TrainCfg, parts: list[Part]) -> dict[str, float]:
    """Seconds each part takes at most: its env steps at the step time measured for its world count."""
    cost = {w: step_seconds(cfg, w) for w in sorted({p.worlds for p in parts})}
    return {p.name: p.batches * p.steps * cost[p.worlds] for p in parts}


def describe_plan(cfg: TrainCfg, parts: list[Part], seconds: dict[str, float]) -> str:
    """The plan as printed before the stage starts."""
    tc = cfg.teacher
    scale = "" if tc.scale >= 1.0 else f", at {tc.scale:.3g} of the recipe's size (teacher.scale)"
    lines = [f"teacher stage ({get_task(cfg.task).teacher_order(cfg)}{scale}):"]
    for p in parts:
        lines.append(f"  {p.name:<12} {p.what}: {p.batches} rollouts of {p.worlds} worlds x <= {p.steps} steps, "
                     f"<= {_hms(seconds[p.name])}")
    lines.append(f"  total        <= {_hms(sum(seconds.values()))} (rollouts end early when every world has ended)")
    return "\n".join(lines)


def _hms(s: float) -> str:
    s = round(s)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def _measured(part: str, log: Callable[[str], None], fn: Callable, *args, **kwargs):
    """`fn(*args, **kwargs)`, then one log line: its wall time, world-steps and steps per second."""
    steps0, t0 = METER.world_steps(), time.perf_counter()
    out = fn(*args, **kwargs)
    steps, dt = METER.world_steps() - steps0, time.perf_counter() - t0
    log(f"teacher: {part} took {_hms(dt)}: {steps:,} world-steps, {steps / max(dt, 1e-9):,.0f} steps/s")
    return out


def run_stage(cfg: TrainCfg, run_dir: Path, payload: dict, log: Callable[[str], None] = print) -> Path:
    """Search the table (or continue run_dir's), distil it into the payload's actor, write model_student.pt:
    the payload with the student's weights and the teacher's table."""
    from astrostab.config import to_dict
    from astrostab.train.policy import build_actor

    trained = to_dict(cfg)  # what the student's file records: the config as trained, before the switch below
    cfg = scaled(copy.deepcopy(cfg))  # the teacher's batched rollouts run on native MuJoCo threads
    cfg.env.sim.backend, cfg.runner.device = "rollout", "cpu"
    parts = plan(cfg)
    log(describe_plan(cfg, parts, estimate(cfg, parts)))
    t0 = time.time()
    seed, tc = cfg.runner.seed, cfg.teacher
    METER.reset()
    if get_task(cfg.task).teacher_order(cfg) == "feedback_first" and tc.axes:  # the feedback, then postures
        brace = TiltTable(torch.zeros(3, NUM_JOINTS), tc.bin_deg, tc.bin_deg / 2)  # one bin per axis, all zero
        feedback = _measured("identify", log, identify_feedback, cfg, brace, run_dir / FEEDBACK_FILE, seed + 3, log)
        table = _measured("search", log, search_table, cfg, run_dir / TABLE_FILE, seed + 1, log,
                          loop=(feedback, tc.feedback_damping_s))
        table.feedback, table.damping, table.by_start = feedback, tc.feedback_damping_s, True
    else:
        table = _measured("search", log, search_table, cfg, run_dir / TABLE_FILE, seed + 1, log)
        if tc.feedback_gain > 0.0:
            table.feedback = _measured("identify", log, identify_feedback, cfg, table, run_dir / FEEDBACK_FILE,
                                       seed + 3, log)
            table.damping = tc.feedback_damping_s
            if tc.loop_refine:
                table.offsets = _measured("loop refine", log, refine_in_loop, cfg, table, run_dir / LOOP_FILE,
                                          seed + 1, log)
    actor = build_actor(cfg)
    actor.load_state_dict({k: v.cpu() for k, v in payload["actor_state_dict"].items()})
    _measured("dagger", log, distill, cfg, actor, table, seed + 2, log)
    out = run_dir / STUDENT_FILE
    student = {"actor_state_dict": actor.state_dict(), "teacher_table": table.offsets, "config": trained}
    if table.feedback is not None:
        student["teacher_feedback"] = table.feedback
    save_checkpoint({**payload, **student}, out)
    log(f"teacher: wrote {out} after {_hms(time.time() - t0)}")
    return out
