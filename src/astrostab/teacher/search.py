"""CEM over one brace offset per attitude bin, on batched rollouts from a pool of final-level starts."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import torch

from astrostab.envs import AstroEnv
from astrostab.robot import MIRROR_PERM, MIRROR_SIGN, NUM_JOINTS
from astrostab.teacher.rollouts import METER, draw_pool, run_held
from astrostab.teacher.table import Loop, TiltTable, attitude_bin, bins_per_axis, load_table, mirror_partner, save_table
from astrostab.train.checkpoint import load_checkpoint, save_checkpoint
from astrostab.train.config import TeacherCfg, TrainCfg

TABLE_FILE = "teacher_table.npz"
STATE_FILE = "teacher_search.pt"
"""The CEM's state after its last finished round, beside the table (removed when the passes are done)."""

def _split(pool_bin: torch.Tensor, b: int, seed: int, cap: int) -> tuple[torch.Generator, torch.Tensor, torch.Tensor]:
    """Bin b's own generator, its held-out validation starts and its search starts (pool indices)."""
    gen = torch.Generator().manual_seed(seed * 1009 + b)
    idx = (pool_bin == b).nonzero().squeeze(-1)
    idx = idx[torch.randperm(len(idx), generator=gen)]
    m = min(cap, len(idx) // 2)
    return gen, idx[:m], idx[m:]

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

class _Job(NamedTuple):
    """One bin's CEM: the starts it draws from, and its mean, std and generator after the rounds run so far."""

    idx: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor
    gen: torch.Generator


def _cem_round(sr: _Search, jobs: dict[int, _Job], tc: TeacherCfg, per: int, loop: Loop | None) -> dict[int, _Job]:
    """One CEM round of every job in one stream of rollouts: each job holds `population` candidates (candidate 0
    its mean) on the same `per` starts of its idx, drawn from its own generator, so a bin's draws do not depend on
    which other bins share the round."""
    pop, qs, vs, acts, cands = tc.population, [], [], [], {}
    for b, j in jobs.items():
        cand = (j.mean + j.std * torch.randn(pop, len(j.mean), generator=j.gen)).clamp(-1.0, 1.0)
        cand[0] = j.mean
        starts = j.idx[torch.randint(len(j.idx), (per,), generator=j.gen)]
        qs.append(sr.pool[0][starts].repeat(pop, 1))
        vs.append(sr.pool[1][starts].repeat(pop, 1))
        acts.append(cand.repeat_interleave(per, 0))
        cands[b] = cand
    _, fit = run_held(sr.env, torch.cat(qs), torch.cat(vs), torch.cat(acts), loop)
    out = {}
    for (b, j), f in zip(jobs.items(), fit.split(pop * per), strict=True):
        elite = cands[b][f.view(pop, per).mean(1).argsort(descending=True)[: tc.elite]]
        spread = elite.std(0) if len(elite) > 1 else torch.zeros_like(j.mean)
        out[b] = j._replace(mean=elite.mean(0), std=spread.clamp_min(tc.min_std))
    return out


def _cem_all(sr: _Search, jobs: dict[int, _Job], tc: TeacherCfg, rounds: int, per: int, loop: Loop | None,
             state: Path, what: str, log: Callable[[str], None], t0: float) -> dict[int, torch.Tensor]:
    """`rounds` CEM rounds of every job in lockstep, the jobs' state saved to `state` after each round (a rerun
    with the same jobs continues from it, with the generators where they were): each bin's resulting mean."""
    done = 0
    if not jobs:
        return {}
    if state.is_file():
        saved = load_checkpoint(state, ("what", "bins", "round", "mean", "std", "gen"))
        if saved["what"] == what and saved["bins"] == list(jobs):
            done = int(saved["round"])
            for i, b in enumerate(jobs):
                jobs[b].gen.set_state(saved["gen"][i])
                jobs[b] = jobs[b]._replace(mean=saved["mean"][i], std=saved["std"][i])
    for r in range(done, rounds):
        jobs = _cem_round(sr, jobs, tc, per, loop)
        save_checkpoint({"what": what, "bins": list(jobs), "round": r + 1,
                         "mean": torch.stack([j.mean for j in jobs.values()]),
                         "std": torch.stack([j.std for j in jobs.values()]),
                         "gen": [j.gen.get_state() for j in jobs.values()]}, state)
        log(f"teacher: {what} round {r + 1}/{rounds} of {len(jobs)} bins; {time.time() - t0:.0f} s")
    return {b: j.mean for b, j in jobs.items()}


def _held_wins(sr: _Search, cands: list[tuple[int, torch.Tensor]], loop: Loop | None = None) -> list[int]:
    """Held-out starts of bin b that each (b, offset) wins, every candidate in one stream of rollouts."""
    if not cands:
        return []
    held = [sr.splits[b][1] for b, _ in cands]
    h = torch.cat(held)
    acts = torch.cat([a.expand(len(x), -1) for (_, a), x in zip(cands, held, strict=True)])
    won = run_held(sr.env, sr.pool[0][h], sr.pool[1][h], acts, loop)[0]
    return [int(w.sum()) for w in won.split([len(x) for x in held])]


def _mirror_pass(sr: _Search, offsets: torch.Tensor, bins: list[int], nb: int, log: Callable[[str], None],
                 loop: Loop | None = None) -> torch.Tensor:
    """Each roll or yaw bin also tries the mirror image of its partner bin's offset on its own held-out starts and
    keeps it if it wins more of them (a search is noisy; the robot and the capsule are mirror-symmetric)."""
    out = offsets.clone()
    perm, sign = list(MIRROR_PERM), torch.tensor(MIRROR_SIGN)
    tries = []  # (bin, partner) in the order they are logged
    for b in sorted(bins):
        p = mirror_partner(b, nb)
        if p is not None and p > b and p in bins:
            tries += [(x, y) for x, y in ((b, p), (p, b)) if len(sr.splits[x][1])]
    cands = [c for x, y in tries for c in ((x, offsets[x]), (x, offsets[y][perm] * sign))]
    wins = _held_wins(sr, cands, loop)
    for i, (x, y) in enumerate(tries):
        own, mirrored, m = wins[2 * i], wins[2 * i + 1], len(sr.splits[x][1])
        if mirrored > own:
            out[x] = cands[2 * i + 1][1]
        log(f"teacher: bin {x} held-out starts: own offset {own}/{m}, mirror of bin {y} {mirrored}/{m}"
            + (" (kept)" if mirrored > own else ""))
    return out


def _mirrored(tc: TeacherCfg, nb: int, max_deg: float) -> bool:
    """Whether the config's table gets the mirror pass: bin i and bin nb - 1 - i must mirror each other."""
    return tc.mirror and abs(nb * tc.bin_deg - 2.0 * max_deg) < 1e-6


def table_done(cfg: TrainCfg, path: Path) -> bool:
    """Whether `path` holds a table with every pass the config asks for (a rerun of the stage only reads it)."""
    tc = cfg.teacher
    max_deg = float(max(cfg.env.curriculum.euler_range_max_deg))
    nb = bins_per_axis(tc, max_deg)
    if not path.is_file():
        return False
    saved = load_table(path)
    todo = [a * nb + i for a in tc.axes for i in range(nb)]
    return (saved.bin_deg == tc.bin_deg and saved.max_deg == max_deg and all(b in saved.done for b in todo)
            and (tc.refine_below <= 0.0 or all(b in saved.refined for b in todo))
            and saved.mirrored == _mirrored(tc, nb, max_deg))


def search_table(cfg: TrainCfg, path: Path, seed: int, log: Callable[[str], None] = print,
                 loop: Loop | None = None) -> TiltTable:
    """CEM per attitude bin of the start, all bins' rounds in lockstep, then the refinement of weak bins and the
    mirror pass; the table saved to `path` after each pass and the CEM's state after each round (a rerun
    continues from the files and gives the table an uninterrupted run would: every bin draws from its own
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
    mirror = _mirrored(tc, nb, max_deg)
    if tc.mirror and not mirror:
        log(f"teacher: no mirror pass: {nb} bins of {tc.bin_deg} deg are not symmetric about 0 over +-{max_deg} deg")
    refine = [b for b in todo if tc.refine_below > 0.0 and b not in refined]

    def save(offsets: torch.Tensor, mirrored: bool) -> None:
        save_table(path, offsets, searched, done, tc.bin_deg, max_deg, mirrored, refined, held_wins)

    if table_done(cfg, path):
        return TiltTable(saved.offsets, tc.bin_deg, max_deg)
    if all(b in done for b in todo) and not refine and not mirror:
        save(searched, False)
        return TiltTable(searched, tc.bin_deg, max_deg)
    sr = _search_setup(cfg, seed, max_deg, nb, sorted(set(todo) | set(done)))  # a saved table may have more bins
    splits, state, t0 = sr.splits, path.with_name(STATE_FILE), time.time()
    jobs = {b: _Job(splits[b][2], torch.zeros(NUM_JOINTS), torch.full((NUM_JOINTS,), tc.init_std), splits[b][0])
            for b in todo if b not in done and len(splits[b][2])}
    if jobs:
        checked = [b for b in jobs if len(splits[b][1])]  # the offset must beat the brace on held-out starts
        zero = torch.zeros(NUM_JOINTS)
        brace = dict(zip(checked, _held_wins(sr, [(b, zero) for b in checked], loop), strict=True))
        braced = [b for b in checked if brace[b] == len(splits[b][1])]  # an offset could at best tie: none is kept
        for b in braced:
            searched[b], held_wins[b] = zero, brace[b]
            log(f"teacher: bin {b} ({len(splits[b][2])} pool starts); held-out starts: brace {brace[b]}/{brace[b]}, "
                "not searched")
        jobs = {b: j for b, j in jobs.items() if b not in braced}
        if braced:
            log(f"teacher: the brace wins every held-out start of {len(braced)} bins; {len(jobs)} bins searched")
        means = _cem_all(sr, jobs, tc, tc.rounds, tc.starts_per_candidate, loop, state, "search", log, t0)
        checked = [b for b in checked if b in means]
        wins = dict(zip(checked, _held_wins(sr, [(b, means[b]) for b in checked], loop), strict=True))
        for b in means:
            note = ""
            searched[b] = means[b]
            if b in checked:
                m = len(splits[b][1])
                if wins[b] <= brace[b]:
                    searched[b] = zero
                held_wins[b] = max(wins[b], brace[b])
                note = f"; held-out starts: offset {wins[b]}/{m}, brace {brace[b]}/{m}"
            log(f"teacher: bin {b} ({len(splits[b][2])} pool starts){note}")
    done = sorted(set(done) | set(todo))
    save(searched, False)
    unknown = [b for b in refine if held_wins[b] < 0 and len(splits[b][1])]
    if unknown:  # a table searched before the wins were recorded: count them, all bins in one go
        held_wins[unknown] = torch.tensor(_held_wins(sr, [(b, searched[b]) for b in unknown], loop))
    weak = [b for b in refine if len(splits[b][1]) and len(splits[b][2])
            and held_wins[b] < tc.refine_below * len(splits[b][1])]
    if weak:  # a second, larger CEM from the searched offset where it wins too few held-out starts
        jobs = {b: _Job(splits[b][2], searched[b].clone(), torch.full((NUM_JOINTS,), tc.init_std),
                        torch.Generator().manual_seed(seed * 1009 + b + 1_000_003)) for b in weak}
        means = _cem_all(sr, jobs, tc, tc.refine_rounds, tc.refine_starts, loop, state, "refine", log, t0)
        wins = _held_wins(sr, [(b, means[b]) for b in weak], loop)
        for b, w in zip(weak, wins, strict=True):
            log(f"teacher: bin {b} refined; held-out starts: refined {w}/{len(splits[b][1])}, searched "
                f"{int(held_wins[b])}/{len(splits[b][1])}" + (" (kept)" if w > held_wins[b] else ""))
            if w > held_wins[b]:
                searched[b], held_wins[b] = means[b], w
    refined = sorted(set(refined) | set(refine))
    save(searched, False)
    state.unlink(missing_ok=True)
    offsets = searched
    if mirror:  # always from the searched offsets, so a rerun of the pass gives the same table
        offsets = _mirror_pass(sr, searched, done, nb, log, loop)
        save(offsets, True)
    sr.env.close()
    return TiltTable(offsets, tc.bin_deg, max_deg)
