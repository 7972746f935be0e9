"""The teacher stage scales with the run, says what it will run and how long it may take, and runs alone."""

from __future__ import annotations

import itertools
import re

import pytest

from astrostab import teacher
from astrostab.cli import main
from astrostab.config import apply_overrides
from astrostab.tasks import cpu


def test_scale_one_is_the_recipe_and_a_small_scale_shrinks_every_size_but_keeps_the_bins_symmetric():
    cfg = cpu()
    assert teacher.scaled(cfg) is cfg
    tiny = teacher.scaled(apply_overrides(cpu(), ["teacher.scale=0.001"])).teacher
    full = cfg.teacher
    assert tiny.population == 2 and tiny.rounds == 1 and tiny.dagger_rounds == 1 < full.dagger_rounds
    assert tiny.pool < full.pool and tiny.feedback_starts < full.feedback_starts and tiny.dagger_steps < 600
    max_deg = max(cfg.env.curriculum.euler_range_max_deg)
    assert tiny.bin_deg * 2 == pytest.approx(2 * max_deg), "two bins per axis, mirror images of each other"
    half = teacher.scaled(apply_overrides(cpu(), ["teacher.scale=0.5"])).teacher
    assert half.population == 8 and half.rounds == round(full.rounds / 2) and half.dagger_rounds == 4
    assert half.bin_deg == pytest.approx(2 * max_deg / round(2 * max_deg / full.bin_deg / 2))


@pytest.mark.parametrize(("task", "parts"), [
    ("stabilize", ["identify", "search", "refine", "mirror", "dagger"]),
    ("reorient", ["identify", "search", "refine", "mirror", "dagger"]),
])
def test_the_plan_lists_the_parts_the_task_runs_in_order_with_an_estimate(task, parts):
    cfg = teacher.scaled(apply_overrides(cpu(task), ["teacher.scale=0.001"]))
    plan = teacher.plan(cfg)
    assert [p.name for p in plan] == parts
    search = next(p for p in plan if p.name == "search")
    # 2 axes x 2 bins, each 1 CEM round of 2 worlds' pairs plus its held-out check (1 start of the brace, 1 of
    # the offset): 16 episodes, 8 env-fulls
    assert (search.batches, search.worlds, search.steps) == (4 * 2, 2, 600)
    assert "~16 episodes of <= 600 steps streamed through 2 worlds" in teacher.describe_plan(
        cfg, plan, {p.name: 1.0 for p in plan})
    seconds = {p.name: 1.0 for p in plan}
    text = teacher.describe_plan(cfg, plan, seconds)
    assert f"total        ~0:{len(parts):02d} expected" in text and "teacher.scale" in text
    refine = next(p for p in plan if p.name == "refine")
    assert f"(expected for the weak bins, 30% of it; <= 0:{round(1 / refine.share):02d} for every bin)" in text
    assert "(expected for the bins the brace does not already win" in text


def test_the_estimate_costs_each_part_over_the_steps_its_worlds_run_timed_once_per_world_count(monkeypatch):
    cfg = teacher.scaled(apply_overrides(cpu(), ["teacher.scale=0.001"]))
    plan = teacher.plan(cfg)
    calls = []

    def clock(cfg, worlds, steps):  # a step costs 1 ms per world in the first 10 steps, then 2 ms
        calls.append((worlds, steps))
        return list(itertools.accumulate(1e-3 * worlds * (1 if i < 10 else 2) for i in range(steps)))

    monkeypatch.setattr("astrostab.teacher.stage.brace_seconds", clock)
    monkeypatch.setattr("astrostab.teacher.stage.dagger_learner_seconds", lambda cfg: 0.0)
    est = teacher.estimate(cfg, plan)
    spans = {}
    for p in plan:
        n = min(p.worlds, teacher.stage.CALIBRATION_WORLDS)
        spans[n] = max(spans.get(n, 0), round(p.steps * p.length))
    assert sorted(calls) == sorted(spans.items()), "one timed rollout per world count, as long as its longest part"
    refine = next(p for p in plan if p.name == "refine")
    assert refine.length == teacher.stage.EPISODE_SHARE < 1.0, "searched pairs are streamed"
    k = round(refine.steps * refine.length)
    assert est["refine"] == pytest.approx(refine.batches * refine.share * 1e-3 * refine.worlds * (10 + 2 * (k - 10)))
    ident = next(p for p in plan if p.name == "identify")
    assert ident.length == 1.0 and est["identify"] == pytest.approx(
        ident.batches * 1e-3 * ident.worlds * (10 + 2 * (ident.steps - 10)))  # timed on fewer worlds, scaled


def test_the_estimate_scales_worlds_beyond_the_timed_ones_in_proportion(monkeypatch):
    cfg = cpu()
    calls = []
    monkeypatch.setattr("astrostab.teacher.stage.brace_seconds",
                        lambda cfg, n, k: calls.append((n, k)) or [1e-3 * n * (i + 1) for i in range(k)])
    part = teacher.stage.Part("identify", "probes", 1, 4 * teacher.stage.CALIBRATION_WORLDS, 300)
    est = teacher.estimate(cfg, [part])
    assert calls == [(teacher.stage.CALIBRATION_WORLDS, 300)]
    assert est["identify"] == pytest.approx(300 * 1e-3 * part.worlds)


@pytest.mark.teacher_stage
def test_a_smoke_run_gets_a_smoke_stage_and_stage_ppo_then_stage_teacher_split_the_run(tmp_path, capsys):
    run = tmp_path / "r"
    assert main(["train", "--num-envs", "8", "--iterations", "2", "--run-dir", str(run), "--stage", "ppo"]) == 0
    out = capsys.readouterr().out
    assert "teacher.scale=0.000833" in out and not re.search("^teacher stage", out, re.M), "PPO alone: no stage yet"
    assert not (run / teacher.STUDENT_FILE).exists()
    assert main(["train", "--resume", str(run), "--stage", "teacher"]) == 0
    out = capsys.readouterr().out
    assert not re.search(r"^it +\d+/", out, re.M), "no PPO iteration ran"
    assert "teacher stage at 0.000833" in out and "total        ~" in out
    assert out.index("total") < out.index("teacher: bin 0"), "the plan comes before the work"
    assert re.search(r"teacher: search took [\d:]+: [\d,]+ world-steps", out), "each part reports its throughput"
    assert (run / teacher.STUDENT_FILE).is_file() and (run / teacher.FEEDBACK_FILE).is_file()


def test_stage_teacher_needs_a_run_to_resume(capsys):
    assert main(["train", "--num-envs", "8", "--iterations", "1", "--stage", "teacher"]) == 2
    assert "--resume RUN_DIR" in capsys.readouterr().err


@pytest.mark.teacher_stage
def test_a_run_killed_inside_the_stage_resumes_to_the_student_of_an_uninterrupted_run(tmp_path, monkeypatch, capsys):
    import shutil

    import torch

    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert main(["train", "--num-envs", "8", "--iterations", "2", "--run-dir", str(whole), "--stage", "ppo"]) == 0
    shutil.copytree(whole, killed)
    assert main(["train", "--resume", str(whole)]) == 0
    real_save = teacher.search.save_checkpoint

    def kill_after_first_round(*args, **kwargs):
        real_save(*args, **kwargs)
        raise KeyboardInterrupt  # Ctrl-C as the search's first CEM round is on disk

    monkeypatch.setattr("astrostab.teacher.search.save_checkpoint", kill_after_first_round)
    capsys.readouterr()
    assert main(["train", "--resume", str(killed)]) == 130
    assert "--resume" in capsys.readouterr().err
    assert (killed / teacher.search.STATE_FILE).is_file() and not (killed / teacher.TABLE_FILE).exists()
    assert not (killed / teacher.STUDENT_FILE).exists()
    monkeypatch.setattr("astrostab.teacher.search.save_checkpoint", real_save)
    assert main(["train", "--resume", str(killed)]) == 0
    out = capsys.readouterr().out
    assert "teacher: search round 1/" not in out and "teacher: bin 0 (" in out, "the stage goes on from its round"
    assert "teacher: identify on disk in" in out and "  identify " not in out, "the plan leaves out what is done"
    a, b = (torch.load(r / teacher.STUDENT_FILE, weights_only=True) for r in (whole, killed))
    assert torch.equal(a["teacher_table"], b["teacher_table"])
    assert all(torch.equal(a["actor_state_dict"][k], b["actor_state_dict"][k]) for k in a["actor_state_dict"])
