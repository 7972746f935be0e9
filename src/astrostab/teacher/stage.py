"""The teacher stage after PPO: what it will run (a plan with a time estimate), its sizes, and the run itself.

A task opts in with `Task.teacher` (astrostab.tasks.base). With the feedback on (`teacher.feedback_gain`), it is
identified under the brace first, then postures per bin of the start attitude are searched with it in the loop
(else open loop); DAgger then distils the teacher into the paper's actor. `teacher.scale` shrinks every size of
the stage (`astrostab train` sets it for a run smaller than its preset), so that a smoke run gets a smoke stage.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from astrostab.envs.observations import frame_dims
from astrostab.robot import NUM_JOINTS
from astrostab.tasks import make_env
from astrostab.teacher.dagger import distill
from astrostab.teacher.identify import FEEDBACK_FILE, PROBE_STEPS, PROBES, identify_feedback
from astrostab.teacher.rollouts import METER
from astrostab.teacher.search import TABLE_FILE, search_table, table_done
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
    share: float = 1.0
    """Expected share of the batches that run (a refinement runs only for the weak bins)."""
    length: float = 1.0
    """Expected steps a world runs per batch, as a share of `steps`: streamed rollouts cost their episodes'
    lengths, not the longest one's."""
    runs_for: str = ""
    """Where `share` < 1: the bins the part runs for."""


def plan(cfg: TrainCfg) -> list[Part]:
    """What the stage of `cfg` (after `scaled`) will run, part by part; refinements counted for every bin (their
    upper bound: a bin is refined only where its offset wins too few held-out starts)."""
    tc, ep = cfg.teacher, cfg.env.terminations.episode_length_steps
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = bins_per_axis(tc, max_deg)
    bins = len(tc.axes) * nb
    worlds = tc.population * tc.starts_per_candidate
    held = min(tc.validation_starts, worlds // 2)  # a bin's held-out starts (fewer where its pool is small)
    parts: list[Part] = []
    if tc.feedback_gain > 0.0:
        parts.append(Part("identify", f"attitude feedback J on {tc.feedback_starts} starts x {PROBES + 1} probes",
                          1, tc.feedback_starts * (PROBES + 1), PROBE_STEPS))
    if bins:
        loop = " with the feedback in the loop" if tc.feedback_gain > 0.0 else " open loop"
        brace = bins * held  # the brace on every bin's held-out starts, then CEM rounds and the offset's check
        pairs = brace + bins * (tc.rounds * worlds + held)
        parts.append(Part("search", f"{bins} bins of {tc.bin_deg:g} deg x {tc.rounds} CEM rounds of {tc.population} "
                          f"candidates x {tc.starts_per_candidate} starts{loop}", math.ceil(pairs / worlds), worlds,
                          ep, (brace + SEARCH_SHARE * (pairs - brace)) / pairs, EPISODE_SHARE,
                          "the bins the brace does not already win"))
        if tc.refine_below > 0.0:
            pairs = bins * (tc.refine_rounds * tc.population * tc.refine_starts + held)
            parts.append(Part("refine", f"weak bins: {tc.refine_rounds} rounds x {tc.refine_starts} starts",
                              math.ceil(pairs / worlds), worlds, ep, REFINE_SHARE, EPISODE_SHARE, "the weak bins"))
        mirrored = sum(1 for b in range(3 * nb) if b // nb in tc.axes and mirror_partner(b, nb) is not None)
        if tc.mirror and mirrored:
            parts.append(Part("mirror", f"{mirrored} roll/yaw bins try their partner's mirror image",
                              math.ceil(mirrored * 2 * held / worlds), worlds, ep, length=EPISODE_SHARE))
    lo, hi = tc.dagger_delay_steps
    draws = f", {lo}-{hi} steps of action delay" if hi > 0 else ""
    if tc.dagger_friction_scale != (1.0, 1.0):
        draws += ", friction x{:g}-{:g}".format(*tc.dagger_friction_scale)
    parts.append(Part("dagger", f"{tc.dagger_rounds + 1} rollouts of {tc.dagger_envs} envs x {tc.dagger_steps} steps"
                      f"{draws}",
                      tc.dagger_rounds + 1, tc.dagger_envs, tc.dagger_steps))
    return parts


EPISODE_SHARE = 0.67
"""Mean episode of a searched pair as a share of the episode limit (the search streams its pairs): 0.67 in the
search of SP2R (`reorient`) and of SP2S and T37S (`stabilize`), 0.69 in SP2R's refinement (docs/experiments.md)."""

SEARCH_SHARE = 0.75
"""Share of the bins the CEM searches (the rest: the brace wins every held-out start): 12 and 13 of 20 for
`reorient` (SP2R, T37R), 9 of 10 for `stabilize` (SP2S, T37S) in docs/experiments.md."""

REFINE_SHARE = 0.3
"""Share of the bins a refinement searches again (below `refine_below`): 6 and 7 of 20 for `reorient` (SP2R,
T37R), 2 of 10 for `stabilize` (SP2S, T37S) in docs/experiments.md."""

CALIBRATION_WORLDS = 256
"""Largest env the estimate times: beyond it a step's cost grows in proportion to the worlds (2 cores busy)."""


def brace_seconds(cfg: TrainCfg, worlds: int, steps: int) -> list[float]:
    """Wall time after each of the first `steps` braced env steps of `worlds` worlds from a reset at the final
    level: a step's cost changes over an episode (free flight, the impact on the walls, the brace)."""
    env = make_env(cfg.task, cfg=cfg.env, num_envs=worlds, seed=0)
    try:
        env.curriculum.pin("final")
        env.reset()
        zero = torch.zeros(worlds, env.num_actions)
        out, t0 = [], time.perf_counter()
        for _ in range(steps):
            env.step(zero)
            out.append(time.perf_counter() - t0)
        return out
    finally:
        env.close()


def dagger_learner_seconds(cfg: TrainCfg, repeats: int = 10) -> float:
    """What DAgger adds to its env steps: the student's forward pass in every step of its rollouts and the
    regression after every round (epochs over all samples so far), from timed passes of the actor."""
    from astrostab.train.policy import build_actor

    tc = cfg.teacher
    actor = build_actor(cfg)
    obs_dim = cfg.env.observations.actor_frames * frame_dims(cfg.env.observations.goal)[0]
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=tc.learning_rate)
    x, y = torch.randn(tc.batch_size, obs_dim), torch.zeros(tc.batch_size, NUM_JOINTS)
    with torch.no_grad():
        batch = torch.randn(tc.dagger_envs, obs_dim)
        actor.mlp(batch)
        t0 = time.perf_counter()
        for _ in range(repeats):
            actor.mlp(batch)
        forward = (time.perf_counter() - t0) / repeats

    def update_once() -> None:
        loss = torch.nn.functional.mse_loss(actor.mlp(actor.obs_normalizer(x)), y)
        opt.zero_grad()
        loss.backward()
        opt.step()

    update_once()  # the first step allocates Adam's state and warms the autograd graph
    t0 = time.perf_counter()
    for _ in range(repeats):
        update_once()
    update = (time.perf_counter() - t0) / repeats
    rounds = tc.dagger_rounds + 1
    per_round = tc.dagger_envs * math.ceil(tc.dagger_steps / tc.sample_every)
    samples = tc.epochs * per_round * rounds * (rounds + 1) // 2  # round r trains on (r + 1) rounds' samples
    return (rounds - 1) * tc.dagger_steps * forward + math.ceil(samples / tc.batch_size) * update


def estimate(cfg: TrainCfg, parts: list[Part], log: Callable[[str], None] | None = None) -> dict[str, float]:
    """Seconds each part is expected to take: its env steps (times its expected shares) at the mean braced step
    time over the steps a world runs per batch (`Part.length`), timed on at most CALIBRATION_WORLDS worlds (once
    per world count) and scaled in proportion beyond that; DAgger adds its learner's passes."""
    def timed(p: Part) -> tuple[int, int]:
        return min(p.worlds, CALIBRATION_WORLDS), max(1, round(p.steps * p.length))

    longest: dict[int, int] = {}
    for p in parts:
        n, k = timed(p)
        longest[n] = max(longest.get(n, 0), k)
    if log is not None:
        log(f"teacher: timing {sum(n * k for n, k in longest.items()):,} braced world-steps for the estimate")
    clock = {n: brace_seconds(cfg, n, k) for n, k in sorted(longest.items())}
    out = {}
    for p in parts:
        n, k = timed(p)
        out[p.name] = p.batches * p.share * clock[n][k - 1] * p.worlds / n
    if "dagger" in out:
        out["dagger"] += dagger_learner_seconds(cfg)
    return out


def describe_plan(cfg: TrainCfg, parts: list[Part], seconds: dict[str, float]) -> str:
    """The plan as printed before the stage starts."""
    tc = cfg.teacher
    scale = "" if tc.scale >= 1.0 else f" at {tc.scale:.3g} of the recipe's size (teacher.scale)"
    lines = [f"teacher stage{scale}:"]
    for p in parts:
        share = "" if p.share >= 1.0 else (f" (expected for {p.runs_for}, {p.share:.0%} of it; "
                                           f"<= {_hms(seconds[p.name] / p.share)} for every bin)")
        size = (f"{p.batches} rollouts of {p.worlds} worlds x <= {p.steps} steps" if p.length >= 1.0 else
                f"~{p.batches * p.worlds:,} episodes of <= {p.steps} steps streamed through {p.worlds} worlds")
        lines.append(f"  {p.name:<12} {p.what}: {size}, ~{_hms(seconds[p.name])}{share}")
    bound = sum(seconds[p.name] / (p.share * p.length) for p in parts)
    lines.append(f"  total        ~{_hms(sum(seconds.values()))} expected (<= {_hms(bound)} if every episode ran "
                 f"to its limit; they end on success or failure, ~{EPISODE_SHARE:.0%} of it on average)")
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
    on_disk = {"identify"} if (run_dir / FEEDBACK_FILE).is_file() else set()
    if table_done(cfg, run_dir / TABLE_FILE):
        on_disk |= {"search", "refine", "mirror"}
    parts = [p for p in parts if p.name not in on_disk]
    if on_disk:
        log(f"teacher: {', '.join(sorted(on_disk))} on disk in {run_dir} (read, not run again)")
    log(describe_plan(cfg, parts, estimate(cfg, parts, log)))
    t0 = time.time()
    seed, tc = cfg.runner.seed, cfg.teacher
    METER.reset()
    feedback = None
    if tc.feedback_gain > 0.0:  # the feedback first, under the brace, so that postures are searched with it
        brace = TiltTable(torch.zeros(3, NUM_JOINTS), tc.bin_deg, tc.bin_deg / 2)  # one bin per axis, all zero
        feedback = _measured("identify", log, identify_feedback, cfg, brace, run_dir / FEEDBACK_FILE, seed + 3, log)
    loop = None if feedback is None else (feedback, tc.feedback_damping_s)
    table = _measured("search", log, search_table, cfg, run_dir / TABLE_FILE, seed + 1, log, loop=loop)
    table.feedback, table.damping = feedback, tc.feedback_damping_s if feedback is not None else 0.0
    table.teach_delays(tc)  # a delayed world's feedback, scaled once here (privileged: DAgger reads the delay)
    table.by_start = True  # the bin of the start's attitude: a target that is the start has the same one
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
