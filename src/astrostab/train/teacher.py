"""A privileged teacher distilled into the paper's actor (ours, issue 20; docs/experiments.md C4, D1).

The open-loop brace loses the starts rotated in roll or pitched forward: bracing pulls the body toward the
capsule's axes, away from the attitude it must hold. One brace offset per bin of the start attitude (a start is
rotated about one axis by a uniform angle, Section 3.5) wins most of them. The teacher finds that table by CEM
over batched rollouts from given final-level starts (privileged: it reads the start attitude and replays starts),
and DAgger regresses the paper's actor (15 frames of Table 1, which give the start attitude through the Euler
angles and q_diff) on the teacher's action in the states the student itself visits. A posture held open loop
still settles a few degrees off the target on the steep starts (FB1), so the teacher also corrects the attitude
error the actor observes, through the identified response of the braced attitude to the posture; the bins that
teacher still loses most are then searched again with the feedback in the loop (D9). With a fixed target (task
reorient) the feedback comes first and the postures, read from the start attitude, are searched with it in the
loop from the start (R4).
"""

from __future__ import annotations

import copy
import math
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from rsl_rl.models import MLPModel

from astrostab.env import StabilizeEnv
from astrostab.env.observations import relative_orientation
from astrostab.env.state import MdpState
from astrostab.env.terminations import REASONS
from astrostab.robot import MIRROR_PERM, MIRROR_SIGN, NUM_JOINTS
from astrostab.train.checkpoint import atomic_write, load_checkpoint, save_checkpoint
from astrostab.train.config import TeacherCfg, TrainCfg

SUCCESS = REASONS.index("success")
TABLE_FILE = "teacher_table.npz"
FEEDBACK_FILE = "teacher_feedback.npz"
LOOP_FILE = "teacher_table_loop.npz"
STUDENT_FILE = "model_student.pt"
PROBES = 3  # perturbed copies of each identification start, beside its unperturbed one
PROBE_STEPS = 300  # steps of an identification rollout: braced by then (first contacts at 20-40 steps)
PROBE_WINDOW = 50  # its last steps, over which the attitude error is averaged


def current_student(run_dir: Path, ppo_iter: int) -> Path | None:
    """The run's student if it was distilled from PPO's iteration `ppo_iter` or later, else None (PPO moved on)."""
    path = Path(run_dir) / STUDENT_FILE
    return path if path.is_file() and load_checkpoint(path, ("iter",))["iter"] >= ppo_iter else None


def bins_per_axis(tc: TeacherCfg, max_deg: float) -> int:
    return max(1, math.ceil(2.0 * max_deg / tc.bin_deg - 1e-9))


def attitude_bin(quat_wxyz: torch.Tensor, bin_deg: float, max_deg: float, nb: int) -> torch.Tensor:
    """Bin axis * nb + angle bin of each one-axis start rotation (the largest of x, y, z names the axis)."""
    quat_wxyz = quat_wxyz * torch.where(quat_wxyz[:, :1] < 0, -1.0, 1.0)  # q and -q are the same attitude
    xyz = quat_wxyz[:, 1:]
    axis = xyz.abs().argmax(dim=1)
    angle = 2.0 * torch.rad2deg(torch.atan2(xyz.gather(1, axis[:, None])[:, 0], quat_wxyz[:, 0]))
    return axis * nb + ((angle + max_deg) / bin_deg).floor().long().clamp(0, nb - 1)


def mirror_partner(b: int, nb: int) -> int | None:
    """The bin that the left-right mirror maps bin b onto: roll and yaw angles change sign; pitch bins have none."""
    axis, i = divmod(b, nb)
    return None if axis == 1 else axis * nb + nb - 1 - i


def attitude_error_vector(q_diff: torch.Tensor) -> torch.Tensor:
    """(N, 3) rad: the small-angle rotation vector 2 vec(q_diff) of the actor's q_diff = q_target^-1 q_base."""
    return 2.0 * q_diff[:, 1:] * torch.where(q_diff[:, :1] < 0, -1.0, 1.0)


def feedback_action(base: torch.Tensor, q_diff: torch.Tensor, feedback: torch.Tensor,
                    ang_vel: torch.Tensor | None = None, damping: float = 0.0) -> torch.Tensor:
    """`base` plus the linear correction of the observed attitude error and `damping` s of body rate, clamped."""
    e = attitude_error_vector(q_diff)
    if ang_vel is not None and damping:
        e = e + damping * ang_vel
    return (base + e @ feedback.T).clamp(-1.0, 1.0)


class TiltTable:
    """The teacher: a brace offset (action space) per attitude bin, read from the episode's target attitude (or,
    `by_start`, its start attitude), plus (where `feedback` is given, (26, 3)) a linear correction of what the actor
    observes: the attitude error in q_diff, with `damping` seconds of the body's angular velocity added so that the
    correction damps its turn."""

    def __init__(self, offsets: torch.Tensor, bin_deg: float, max_deg: float, feedback: torch.Tensor | None = None,
                 damping: float = 0.0, by_start: bool = False):
        self.offsets, self.bin_deg, self.max_deg = offsets, bin_deg, max_deg
        self.feedback, self.damping = feedback, damping
        self.by_start = by_start  # a fixed-target task: the bin is the start's attitude, not the target's
        self.nb = offsets.shape[0] // 3

    def __call__(self, target_quat: torch.Tensor, q_diff: torch.Tensor | None = None,
                 ang_vel: torch.Tensor | None = None) -> torch.Tensor:
        a = self.offsets[attitude_bin(target_quat, self.bin_deg, self.max_deg, self.nb)]
        if self.feedback is None or q_diff is None:
            return a
        return feedback_action(a, q_diff, self.feedback, ang_vel, self.damping)

    def act(self, s: MdpState, start_quat: torch.Tensor | None = None) -> torch.Tensor:
        key = start_quat if self.by_start else s.target_quat
        if self.feedback is None:
            return self(key)
        return self(key, relative_orientation(s), s.base_ang_vel)


Loop = tuple[torch.Tensor, float]
"""(feedback (26, 3), damping s): the teacher's attitude feedback, added to a search's constant actions."""


def _closed_loop(env: StabilizeEnv, actions: torch.Tensor, loop: Loop | None):
    """The constant `actions`, or (where `loop` is given) a policy: those actions plus the feedback of the state."""
    if loop is None:
        return actions
    feedback, damping = loop
    s = env.state
    return lambda obs: feedback_action(actions, relative_orientation(s), feedback, s.base_ang_vel, damping)


def first_episodes(env: StabilizeEnv, actions: torch.Tensor | Callable[[dict], torch.Tensor]
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(won, fitness) of each env's first episode from its held start under its constant action (or a policy of
    the observations). Fitness of a loss: -log of the smallest max(v / v_min, dtheta / theta_min, |w| / w_min) it
    reached, plus its longest calm run as a fraction of the dwell window; a win scores 10 and more (earlier is
    better)."""
    n = env.num_envs
    obs, _ = env.reset()
    p, s = env.curriculum.params, env.state
    v_min, th_min, w_min = p.lin_vel_min_mps, math.radians(p.attitude_min_deg), p.ang_vel_min_radps
    ended = torch.zeros(n, dtype=torch.bool)
    won = torch.zeros(n, dtype=torch.bool)
    end_step = torch.zeros(n)
    closest = torch.full((n,), math.inf)
    calm = torch.zeros(n, dtype=torch.long)
    for t in range(env.max_episode_length):
        obs, _, dones, _ = env.step(actions(obs) if callable(actions) else actions)
        live = ~ended
        now = torch.stack([s.lin_speed / v_min, s.attitude_error / th_min, s.ang_speed / w_min], -1).amax(-1)
        closest = torch.where(live, torch.minimum(closest, now), closest)
        calm = torch.where(live, torch.maximum(calm, env.stable_steps), calm)
        new = dones & live
        won |= new & (env.reason == SUCCESS)
        end_step[new] = t + 1
        ended |= dones
        if bool(ended.all()):
            break
    fit = -torch.log(closest) + calm.clamp_max(env.dwell_steps) / env.dwell_steps
    return won, torch.where(won, 11.0 - end_step / env.max_episode_length, fit)


def _draw_pool(env: StabilizeEnv, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    env.hold_starts(None)
    qs, vs = [], []
    while sum(len(q) for q in qs) < n:
        env.reset()
        qs.append(torch.as_tensor(env.sim.qpos, dtype=torch.float64).cpu().clone())
        vs.append(torch.as_tensor(env.sim.qvel, dtype=torch.float64).cpu().clone())
    return torch.cat(qs)[:n], torch.cat(vs)[:n]


def _hold(env: StabilizeEnv, q: torch.Tensor, v: torch.Tensor, actions: torch.Tensor, loop: Loop | None = None):
    env.hold_starts(q, v)
    return first_episodes(env, _closed_loop(env, actions, loop))


class SavedTable(NamedTuple):
    offsets: torch.Tensor  # what the teacher holds: the search's results, after the mirror pass if `mirrored`
    searched: torch.Tensor  # each bin's search result (kept offset or the brace), before any mirror pass
    done: list[int]
    bin_deg: float
    max_deg: float
    mirrored: bool
    refined: list[int]  # bins the refinement has looked at (refined or not)
    held_wins: torch.Tensor  # per bin: held-out starts its searched offset wins (-1: not recorded)


def load_table(path: Path) -> SavedTable:
    """A teacher_table.npz (one saved before the mirror pass existed: searched = offsets, not mirrored); a
    one-line ValueError for anything else."""
    try:
        with np.load(path) as saved:
            offsets, done = saved["offsets"], [int(b) for b in saved["done"]]
            bin_deg, max_deg = float(saved["bin_deg"]), float(saved["max_deg"])
            searched = saved.get("searched", offsets)
            mirrored = bool(saved.get("mirrored", False))
            refined = [int(b) for b in saved.get("refined", [])]
            held_wins = saved.get("held_wins", np.full(len(offsets), -1))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ValueError(f"teacher table {path}: not a teacher_table.npz ({type(e).__name__}: {e})") from None
    t = torch.from_numpy
    return SavedTable(t(offsets).float(), t(searched).float(), done, bin_deg, max_deg, mirrored, refined,
                      t(np.asarray(held_wins)).long())


def _split(pool_bin: torch.Tensor, b: int, seed: int, cap: int) -> tuple[torch.Generator, torch.Tensor, torch.Tensor]:
    """Bin b's own generator, its held-out validation starts and its search starts (pool indices)."""
    gen = torch.Generator().manual_seed(seed * 1009 + b)
    idx = (pool_bin == b).nonzero().squeeze(-1)
    idx = idx[torch.randperm(len(idx), generator=gen)]
    m = min(cap, len(idx) // 2)
    return gen, idx[:m], idx[m:]


def _run(env: StabilizeEnv, q: torch.Tensor, v: torch.Tensor, actions: torch.Tensor, loop: Loop | None = None
         ) -> tuple[torch.Tensor, torch.Tensor]:
    """(won, fitness) of any number of (start, constant action) pairs, in batches that fill the env."""
    k, won, fit = env.num_envs, [], []
    for s in range(0, len(q), k):
        qq, vv, aa = q[s : s + k], v[s : s + k], actions[s : s + k]
        pad = k - len(qq)
        w, f = _hold(env, torch.cat([qq, qq[:1].expand(pad, -1)]), torch.cat([vv, vv[:1].expand(pad, -1)]),
                     torch.cat([aa, aa[:1].expand(pad, -1)]), loop)
        won.append(w[: len(qq)])
        fit.append(f[: len(qq)])
    return torch.cat(won), torch.cat(fit)


def _wins(env: StabilizeEnv, q: torch.Tensor, v: torch.Tensor, actions: torch.Tensor,
          loop: Loop | None = None) -> torch.Tensor:
    return _run(env, q, v, actions, loop)[0]


def _cem(env: StabilizeEnv, pool: tuple[torch.Tensor, torch.Tensor], idx: torch.Tensor, mean: torch.Tensor,
         tc: TeacherCfg, rounds: int, per: int, gen: torch.Generator, loop: Loop | None = None) -> torch.Tensor:
    """CEM over one constant offset: each round holds `population` candidates on the same `per` starts of idx."""
    pop = tc.population
    std = torch.full_like(mean, tc.init_std)
    for _ in range(rounds):
        cand = (mean + std * torch.randn(pop, len(mean), generator=gen)).clamp(-1.0, 1.0)
        cand[0] = mean
        starts = idx[torch.randint(len(idx), (per,), generator=gen)]
        _, fit = _run(env, pool[0][starts].repeat(pop, 1), pool[1][starts].repeat(pop, 1),
                      cand.repeat_interleave(per, 0), loop)
        elite = cand[fit.view(pop, per).mean(1).argsort(descending=True)[: tc.elite]]
        spread = elite.std(0) if len(elite) > 1 else torch.zeros_like(mean)
        mean, std = elite.mean(0), spread.clamp_min(tc.min_std)
    return mean


class _Search(NamedTuple):
    env: StabilizeEnv
    pool: tuple[torch.Tensor, torch.Tensor]
    splits: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]]  # bin -> (generator, held out, search)


def _search_setup(cfg: TrainCfg, seed: int, max_deg: float, nb: int, bins: list[int]) -> _Search:
    """The search's env, its pool of final-level starts and each bin's split: the same for every pass of a seed."""
    tc = cfg.teacher
    env = StabilizeEnv(cfg.env, num_envs=tc.population * tc.starts_per_candidate, seed=seed, task=cfg.task)
    env.curriculum.pin("final")
    pool = _draw_pool(env, tc.pool)
    pool_bin = attitude_bin(pool[0][:, 3:7].float(), tc.bin_deg, max_deg, nb)
    cap = min(tc.validation_starts, env.num_envs // 2)
    return _Search(env, pool, {b: _split(pool_bin, b, seed, cap) for b in bins})


def _held_wins(sr: _Search, bins: list[int], offsets: torch.Tensor, loop: Loop | None = None) -> list[int]:
    """Held-out starts each bin's offset wins, all bins in one batched go."""
    held = [sr.splits[b][1] for b in bins]
    h = torch.cat(held)
    won = _wins(sr.env, sr.pool[0][h], sr.pool[1][h], torch.cat([offsets[b].expand(len(x), -1)
                                                               for b, x in zip(bins, held, strict=True)]), loop)
    return [int(w.sum()) for w in won.split([len(x) for x in held])]


def _refine(sr: _Search, b: int, offset: torch.Tensor, tc: TeacherCfg, gen: torch.Generator,
            loop: Loop | None = None) -> tuple[torch.Tensor, int]:
    """A second, larger CEM of bin b from `offset` on its search starts: (result, held-out starts it wins)."""
    _, held_out, idx = sr.splits[b]
    mean = _cem(sr.env, sr.pool, idx, offset.clone(), tc, tc.refine_rounds, tc.refine_starts, gen, loop)
    return mean, int(_wins(sr.env, sr.pool[0][held_out], sr.pool[1][held_out], mean.expand(len(held_out), -1),
                           loop).sum())


def _mirror_pass(env: StabilizeEnv, offsets: torch.Tensor, pool: tuple[torch.Tensor, torch.Tensor],
                 held: dict[int, torch.Tensor], nb: int, log: Callable[[str], None], loop: Loop | None = None
                 ) -> torch.Tensor:
    """Each roll or yaw bin also tries the mirror image of its partner bin's offset on its own held-out starts and
    keeps it if it wins more of them (a search is noisy; the robot and the capsule are mirror-symmetric)."""
    out = offsets.clone()
    perm, sign = list(MIRROR_PERM), torch.tensor(MIRROR_SIGN)
    for b in sorted(held):
        p = mirror_partner(b, nb)
        if p is None or p <= b or p not in held:
            continue
        for x, y in ((b, p), (p, b)):
            m = len(held[x])
            if m == 0:
                continue
            cand = torch.stack([offsets[x], offsets[y][perm] * sign]).repeat_interleave(m, 0)
            q, v = pool[0][held[x]].repeat(2, 1), pool[1][held[x]].repeat(2, 1)
            own, mirrored = _wins(env, q, v, cand, loop).view(2, m).sum(1).tolist()
            if mirrored > own:
                out[x] = cand[-1]
            log(f"teacher: bin {x} held-out starts: own offset {own}/{m}, mirror of bin {y} {mirrored}/{m}"
                + (" (kept)" if mirrored > own else ""))
    return out


def search_table(cfg: TrainCfg, path: Path, seed: int, log: Callable[[str], None] = print,
                 loop: Loop | None = None) -> TiltTable:
    """CEM per attitude bin of the start, each bin's result saved to `path` as it finishes, then the mirror pass (a
    rerun continues from the file and gives the table an uninterrupted run would: every bin draws from its own
    generator). With `loop`, every rollout runs the candidate offset with the teacher's feedback on top."""
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))  # the final level's range (Table 5)
    nb = bins_per_axis(tc, max_deg)
    todo = [a * nb + i for a in tc.axes for i in range(nb)]
    searched, done, saved = torch.zeros(3 * nb, NUM_JOINTS), [], None
    refined, held_wins = [], torch.full((3 * nb,), -1, dtype=torch.long)
    if path.is_file():
        saved = load_table(path)
        if saved.offsets.shape != searched.shape or saved.bin_deg != tc.bin_deg or saved.max_deg != max_deg:
            raise ValueError(f"teacher table {path}: bins of {saved.bin_deg} deg over +-{saved.max_deg} deg, the "
                             f"config asks for {tc.bin_deg} deg over +-{max_deg} deg (teacher.bin_deg)")
        searched, done, refined, held_wins = saved.searched.clone(), saved.done, saved.refined, saved.held_wins
    mirror = tc.mirror and abs(nb * tc.bin_deg - 2.0 * max_deg) < 1e-6  # bin i, bin nb - 1 - i mirror each other
    if tc.mirror and not mirror:
        log(f"teacher: no mirror pass: {nb} bins of {tc.bin_deg} deg are not symmetric about 0 over +-{max_deg} deg")
    refine = [b for b in todo if tc.refine_below > 0.0 and b not in refined]

    def save(offsets: torch.Tensor, mirrored: bool) -> None:
        _save_table(path, offsets, searched, done, tc.bin_deg, max_deg, mirrored, refined, held_wins)

    if all(b in done for b in todo) and not refine and saved is not None and saved.mirrored == mirror:
        return TiltTable(saved.offsets, tc.bin_deg, max_deg)
    if all(b in done for b in todo) and not refine and not mirror:
        save(searched, False)
        return TiltTable(searched, tc.bin_deg, max_deg)
    sr = _search_setup(cfg, seed, max_deg, nb, sorted(set(todo) | set(done)))  # a saved table may have more bins
    env, pool = sr.env, sr.pool
    pool_q, pool_v = pool
    t0 = time.time()
    for b in todo:
        if b in done:
            continue
        gen, held_out, idx = sr.splits[b]
        m = len(held_out)
        if len(idx) == 0:
            done.append(b)
            continue
        mean = _cem(env, pool, idx, torch.zeros(env.num_actions), tc, tc.rounds, tc.starts_per_candidate, gen, loop)
        kept, note = mean, ""
        if m:  # the offset must beat the brace on the held-out starts of the bin, else the brace
            acts = torch.cat([mean.expand(m, -1), torch.zeros(m, env.num_actions)])
            won = _wins(env, pool_q[held_out].repeat(2, 1), pool_v[held_out].repeat(2, 1), acts, loop)
            table_wins, brace_wins = int(won[:m].sum()), int(won[m:].sum())
            if table_wins <= brace_wins:
                kept = torch.zeros_like(mean)
            held_wins[b] = max(table_wins, brace_wins)
            note = f"; held-out starts: offset {table_wins}/{m}, brace {brace_wins}/{m}"
        searched[b] = kept
        done.append(b)
        save(searched, False)
        log(f"teacher: bin {b} ({len(idx)} pool starts){note}; {time.time() - t0:.0f} s")
    splits = sr.splits
    unknown = [b for b in refine if held_wins[b] < 0 and len(splits[b][1])]
    if unknown:  # a table searched before the wins were recorded: count them, all bins in one go
        held_wins[unknown] = torch.tensor(_held_wins(sr, unknown, searched, loop))
    for b in refine:  # a second, larger CEM where the searched offset wins too few held-out starts
        _, held_out, idx = splits[b]
        m = len(held_out)
        if m and len(idx) and held_wins[b] < tc.refine_below * m:
            gen = torch.Generator().manual_seed(seed * 1009 + b + 1_000_003)
            mean, wins = _refine(sr, b, searched[b], tc, gen, loop)
            log(f"teacher: bin {b} refined; held-out starts: refined {wins}/{m}, searched {int(held_wins[b])}/{m}"
                + (" (kept)" if wins > held_wins[b] else "") + f"; {time.time() - t0:.0f} s")
            if wins > held_wins[b]:
                searched[b], held_wins[b] = mean, wins
        refined.append(b)
        save(searched, False)
    offsets = searched
    if mirror:  # always from the searched offsets, so a rerun of the pass gives the same table
        held = {b: splits[b][1] for b in done}
        offsets = _mirror_pass(env, searched, pool, held, nb, log, loop)
        save(offsets, True)
    env.close()
    return TiltTable(offsets, tc.bin_deg, max_deg)


def refine_in_loop(cfg: TrainCfg, table: TiltTable, path: Path, seed: int, log: Callable[[str], None] = print
                   ) -> torch.Tensor:
    """The open-loop table's weak bins searched again with its feedback in every rollout, on the search's own pool
    and splits (`seed` is the search's), each bin saved to `path` as it finishes (a rerun continues from it)."""
    tc = cfg.teacher
    loop: Loop = (table.feedback, table.damping)
    nb = table.nb
    todo = [a * nb + i for a in tc.axes for i in range(nb)]
    offsets, done = table.offsets.clone(), []
    held_wins = torch.full((3 * nb,), -1, dtype=torch.long)
    if path.is_file():
        try:
            with np.load(path) as saved:
                offsets, done = torch.from_numpy(saved["offsets"]).float(), [int(b) for b in saved["done"]]
                held_wins = torch.from_numpy(saved["held_wins"]).long()
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(f"teacher table {path}: not a {LOOP_FILE} ({type(e).__name__}: {e})") from None
        if offsets.shape != table.offsets.shape:
            raise ValueError(f"teacher table {path}: offsets of shape {tuple(offsets.shape)}, the table has "
                             f"{tuple(table.offsets.shape)}")
    if all(b in done for b in todo):
        return offsets

    def save() -> None:
        atomic_write(path, lambda f: np.savez(f, offsets=offsets.numpy(), done=np.array(sorted(done), dtype=np.int64),
                                              held_wins=held_wins.numpy()))

    sr = _search_setup(cfg, seed, table.max_deg, nb, todo)
    done += [b for b in todo if b not in done and not (len(sr.splits[b][1]) and len(sr.splits[b][2]))]  # nothing
    todo = [b for b in todo if b not in done]
    if todo and bool((held_wins[todo] < 0).any()):  # the table's wins with the feedback on, all bins in one go
        held_wins[todo] = torch.tensor(_held_wins(sr, todo, offsets, loop))
        save()
    t0 = time.time()
    for b in todo:
        m = len(sr.splits[b][1])
        if held_wins[b] < tc.refine_below * m:
            gen = torch.Generator().manual_seed(seed * 1009 + b + 2_000_003)
            mean, wins = _refine(sr, b, offsets[b], tc, gen, loop)
            log(f"teacher: bin {b} refined in the loop; held-out starts: refined {wins}/{m}, table "
                f"{int(held_wins[b])}/{m}" + (" (kept)" if wins > held_wins[b] else "") + f"; {time.time() - t0:.0f} s")
            if wins > held_wins[b]:
                offsets[b], held_wins[b] = mean, wins
        done.append(b)
        save()
    sr.env.close()
    return offsets


@torch.no_grad()
def _braced_error(env: StabilizeEnv, table: TiltTable, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean attitude error vector over the last PROBE_WINDOW of PROBE_STEPS steps, still running then) of each
    env under its bin's offset plus its constant `delta`, from the env's held starts."""
    env.reset()
    s = env.state
    actions = (table(s.target_quat) + delta).clamp(-1.0, 1.0)  # a held start's target stays through its resets
    alive = torch.ones(env.num_envs, dtype=torch.bool)
    acc = torch.zeros(env.num_envs, 3)
    for t in range(PROBE_STEPS):
        _, _, dones, _ = env.step(actions)
        alive &= ~dones
        if t >= PROBE_STEPS - PROBE_WINDOW:
            acc += attitude_error_vector(relative_orientation(s))
    return acc / PROBE_WINDOW, alive


def identify_feedback(cfg: TrainCfg, table: TiltTable, path: Path, seed: int,
                      log: Callable[[str], None] = print) -> torch.Tensor:
    """J = d(braced attitude error)/d(offset), (3, 26), by least squares over paired probes (each start under
    its bin's offset and under PROBES perturbed copies of it: the start's own error cancels), saved to `path`
    (a rerun reads it). The teacher's feedback is then -feedback_gain * pinv(J): a proportional correction of
    the error through the posture directions that move the braced attitude. J is the braced robot's, not the
    task's: it is identified on `stabilize` starts (the error small, the response near linear) for every task."""
    tc = cfg.teacher
    if path.is_file():
        try:
            with np.load(path) as saved:
                jac = torch.from_numpy(saved["jacobian"]).float()
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(f"teacher feedback {path}: not a {FEEDBACK_FILE} ({type(e).__name__}: {e})") from None
        if jac.shape != (3, NUM_JOINTS):
            raise ValueError(f"teacher feedback {path}: jacobian of shape {tuple(jac.shape)}, need (3, {NUM_JOINTS})")
    else:
        n = tc.feedback_starts
        env = StabilizeEnv(cfg.env, num_envs=n * (PROBES + 1), seed=seed, task="stabilize")
        env.curriculum.pin("final")
        q, v = _draw_pool(env, n)
        gen = torch.Generator().manual_seed(seed)
        delta = tc.feedback_std * torch.randn(n, PROBES + 1, NUM_JOINTS, generator=gen)
        delta[:, 0] = 0.0
        env.hold_starts(q.repeat_interleave(PROBES + 1, 0), v.repeat_interleave(PROBES + 1, 0))
        err, alive = _braced_error(env, table, delta.view(-1, NUM_JOINTS))
        env.close()
        err, ok = err.view(n, PROBES + 1, 3), alive.view(n, PROBES + 1).all(1)
        if int(ok.sum()) * PROBES < 2 * NUM_JOINTS:
            raise ValueError(f"teacher feedback: only {int(ok.sum())} of {n} identification starts ran "
                             f"{PROBE_STEPS} steps under every probe; raise teacher.feedback_starts")
        de = (err[:, 1:] - err[:, :1])[ok].reshape(-1, 3)
        dd = delta[:, 1:][ok].reshape(-1, NUM_JOINTS)
        jac = torch.linalg.lstsq(dd, de).solution.T.contiguous()
        resid = de - dd @ jac.T
        r2 = 1.0 - resid.pow(2).sum(0) / (de - de.mean(0)).pow(2).sum(0).clamp_min(1e-12)
        atomic_write(path, lambda f: np.savez(f, jacobian=jac.numpy(), starts=int(ok.sum()), r2=r2.numpy()))
        log(f"teacher: feedback identified on {int(ok.sum())} of {n} starts, R^2 per axis "
            + " ".join(f"{x:.2f}" for x in r2.tolist()))
    return -tc.feedback_gain * torch.linalg.pinv(jac)


def _save_table(path: Path, offsets: torch.Tensor, searched: torch.Tensor, done: list[int], bin_deg: float,
                max_deg: float, mirrored: bool, refined: list[int], held_wins: torch.Tensor) -> None:
    atomic_write(path, lambda f: np.savez(f, offsets=offsets.numpy(), searched=searched.numpy(),
                                          done=np.array(sorted(done)), bin_deg=bin_deg, max_deg=max_deg,
                                          mirrored=mirrored, refined=np.array(sorted(refined), dtype=np.int64),
                                          held_wins=held_wins.numpy()))


@torch.no_grad()
def _collect(env: StabilizeEnv, actor: MLPModel, teacher: TiltTable, tc: TeacherCfg, use_teacher: bool,
             xs: torch.Tensor, ys: torch.Tensor) -> tuple[int, int]:
    """One rollout of the teacher or the student; every `sample_every`-th step's (actor obs, label) into xs, ys."""
    obs = env.get_observations()
    n, row, wins, ends = env.num_envs, 0, 0, 0
    for t in range(tc.dagger_steps):
        keep = t % tc.sample_every == 0
        label = teacher.act(env.state, env.start_quat) if keep or use_teacher else None
        if keep:
            xs[row : row + n], ys[row : row + n] = obs["actor"], label
            row += n
        obs, _, dones, _ = env.step(label if use_teacher else actor(obs))
        ends += int(dones.sum())
        wins += int((dones & (env.reason == SUCCESS)).sum())
    return wins, ends


def distill(cfg: TrainCfg, actor: MLPModel, teacher: TiltTable, seed: int,
            log: Callable[[str], None] = print) -> MLPModel:
    """DAgger: round 0 rolls out the teacher, later rounds the student; the actor's mean is regressed (MSE) on
    the teacher's action over all rounds so far. The observation normaliser stays as PPO left it."""
    tc = cfg.teacher
    env = StabilizeEnv(cfg.env, num_envs=tc.dagger_envs, seed=seed, task=cfg.task)
    env.curriculum.pin("final")
    env.reset()
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=tc.learning_rate)
    gen = torch.Generator().manual_seed(seed)
    per_round = tc.dagger_envs * math.ceil(tc.dagger_steps / tc.sample_every)
    rounds = tc.dagger_rounds + 1
    xs = torch.empty(rounds * per_round, env.get_observations()["actor"].shape[1])
    ys = torch.empty(rounds * per_round, env.num_actions)
    for r in range(rounds):
        actor.eval()
        sl = slice(r * per_round, (r + 1) * per_round)
        wins, ends = _collect(env, actor, teacher, tc, r == 0, xs[sl], ys[sl])
        log(f"teacher: DAgger round {r}, {'teacher' if r == 0 else 'student'} won {wins}/{ends} episodes")
        n = (r + 1) * per_round
        actor.train()
        for _ in range(tc.epochs):
            for idx in torch.randperm(n, generator=gen).split(tc.batch_size):
                pred = actor.mlp(actor.obs_normalizer(xs[idx]))
                loss = torch.nn.functional.mse_loss(pred, ys[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
    actor.eval()
    env.close()
    return actor


def run_stage(cfg: TrainCfg, run_dir: Path, payload: dict, log: Callable[[str], None] = print) -> Path:
    """Search the table (or continue run_dir's), distil it into the payload's actor, write model_student.pt:
    the payload with the student's weights and the teacher's table."""
    from astrostab.config import to_dict
    from astrostab.eval.policy import build_actor
    from astrostab.tasks import TASKS

    trained = to_dict(cfg)  # what the student's file records: the config as trained, before the switch below
    cfg = copy.deepcopy(cfg)  # the teacher's batched rollouts run on native MuJoCo threads, whatever PPO ran on
    cfg.env.sim.backend, cfg.runner.device = "rollout", "cpu"
    seed, tc = cfg.runner.seed, cfg.teacher
    if TASKS[cfg.task].target.mode != "start" and tc.axes:  # the feedback first, then postures searched with it
        brace = TiltTable(torch.zeros(3, NUM_JOINTS), tc.bin_deg, tc.bin_deg / 2)  # one bin per axis, all zero
        feedback = identify_feedback(cfg, brace, run_dir / FEEDBACK_FILE, seed + 3, log)
        table = search_table(cfg, run_dir / TABLE_FILE, seed + 1, log, loop=(feedback, tc.feedback_damping_s))
        table.feedback, table.damping, table.by_start = feedback, tc.feedback_damping_s, True
    else:
        table = search_table(cfg, run_dir / TABLE_FILE, seed + 1, log)
        if tc.feedback_gain > 0.0:
            table.feedback = identify_feedback(cfg, table, run_dir / FEEDBACK_FILE, seed + 3, log)
            table.damping = tc.feedback_damping_s
            if tc.loop_refine:
                table.offsets = refine_in_loop(cfg, table, run_dir / LOOP_FILE, seed + 1, log)
    actor = build_actor(cfg)
    actor.load_state_dict({k: v.cpu() for k, v in payload["actor_state_dict"].items()})
    distill(cfg, actor, table, seed + 2, log)
    out = run_dir / STUDENT_FILE
    student = {"actor_state_dict": actor.state_dict(), "teacher_table": table.offsets, "config": trained}
    if table.feedback is not None:
        student["teacher_feedback"] = table.feedback
    save_checkpoint({**payload, **student}, out)
    log(f"teacher: wrote {out}")
    return out
