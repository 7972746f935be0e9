"""CEM over one brace offset per attitude bin, on batched rollouts from a pool of final-level starts."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import torch

from astrostab.envs import AstroEnv
from astrostab.robot import MIRROR_PERM, MIRROR_SIGN, NUM_JOINTS
from astrostab.teacher.rollouts import METER, draw_pool, run_held, wins_of
from astrostab.teacher.table import Loop, TiltTable, attitude_bin, bins_per_axis, load_table, mirror_partner, save_table
from astrostab.train.config import TeacherCfg, TrainCfg

TABLE_FILE = "teacher_table.npz"

def _split(pool_bin: torch.Tensor, b: int, seed: int, cap: int) -> tuple[torch.Generator, torch.Tensor, torch.Tensor]:
    """Bin b's own generator, its held-out validation starts and its search starts (pool indices)."""
    gen = torch.Generator().manual_seed(seed * 1009 + b)
    idx = (pool_bin == b).nonzero().squeeze(-1)
    idx = idx[torch.randperm(len(idx), generator=gen)]
    m = min(cap, len(idx) // 2)
    return gen, idx[:m], idx[m:]

def _cem(env: AstroEnv, pool: tuple[torch.Tensor, torch.Tensor], idx: torch.Tensor, mean: torch.Tensor,
         tc: TeacherCfg, rounds: int, per: int, gen: torch.Generator, loop: Loop | None = None) -> torch.Tensor:
    """CEM over one constant offset: each round holds `population` candidates on the same `per` starts of idx."""
    pop = tc.population
    std = torch.full_like(mean, tc.init_std)
    for _ in range(rounds):
        cand = (mean + std * torch.randn(pop, len(mean), generator=gen)).clamp(-1.0, 1.0)
        cand[0] = mean
        starts = idx[torch.randint(len(idx), (per,), generator=gen)]
        _, fit = run_held(env, pool[0][starts].repeat(pop, 1), pool[1][starts].repeat(pop, 1),
                      cand.repeat_interleave(per, 0), loop)
        elite = cand[fit.view(pop, per).mean(1).argsort(descending=True)[: tc.elite]]
        spread = elite.std(0) if len(elite) > 1 else torch.zeros_like(mean)
        mean, std = elite.mean(0), spread.clamp_min(tc.min_std)
    return mean

class _Search(NamedTuple):
    env: AstroEnv
    pool: tuple[torch.Tensor, torch.Tensor]
    splits: dict[int, tuple[torch.Tensor, torch.Tensor, torch.Tensor]]  # bin -> (generator, held out, search)

def _search_setup(cfg: TrainCfg, seed: int, max_deg: float, nb: int, bins: list[int]) -> _Search:
    """The search's env, its pool of final-level starts and each bin's split: the same for every pass of a seed."""
    tc = cfg.teacher
    env = METER.make_env(cfg.task, cfg.env, num_envs=tc.population * tc.starts_per_candidate, seed=seed)
    env.curriculum.pin("final")
    pool = draw_pool(env, tc.pool)
    pool_bin = attitude_bin(pool[0][:, 3:7].float(), tc.bin_deg, max_deg, nb)
    cap = min(tc.validation_starts, env.num_envs // 2)
    return _Search(env, pool, {b: _split(pool_bin, b, seed, cap) for b in bins})

def _held_wins(sr: _Search, bins: list[int], offsets: torch.Tensor, loop: Loop | None = None) -> list[int]:
    """Held-out starts each bin's offset wins, all bins in one batched go."""
    held = [sr.splits[b][1] for b in bins]
    h = torch.cat(held)
    won = wins_of(sr.env, sr.pool[0][h], sr.pool[1][h], torch.cat([offsets[b].expand(len(x), -1)
                                                               for b, x in zip(bins, held, strict=True)]), loop)
    return [int(w.sum()) for w in won.split([len(x) for x in held])]

def _refine(sr: _Search, b: int, offset: torch.Tensor, tc: TeacherCfg, gen: torch.Generator,
            loop: Loop | None = None) -> tuple[torch.Tensor, int]:
    """A second, larger CEM of bin b from `offset` on its search starts: (result, held-out starts it wins)."""
    _, held_out, idx = sr.splits[b]
    mean = _cem(sr.env, sr.pool, idx, offset.clone(), tc, tc.refine_rounds, tc.refine_starts, gen, loop)
    return mean, int(wins_of(sr.env, sr.pool[0][held_out], sr.pool[1][held_out], mean.expand(len(held_out), -1),
                           loop).sum())

def _mirror_pass(env: AstroEnv, offsets: torch.Tensor, pool: tuple[torch.Tensor, torch.Tensor],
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
            own, mirrored = wins_of(env, q, v, cand, loop).view(2, m).sum(1).tolist()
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
        save_table(path, offsets, searched, done, tc.bin_deg, max_deg, mirrored, refined, held_wins)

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
            won = wins_of(env, pool_q[held_out].repeat(2, 1), pool_v[held_out].repeat(2, 1), acts, loop)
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
