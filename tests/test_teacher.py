"""The teacher stage: attitude bins, held starts, the CEM table search and DAgger into the paper's actor."""

from __future__ import annotations

import math

import pytest
import torch

from astrostab import tasks, teacher
from astrostab.cli import main
from astrostab.config import ConfigError, apply_overrides
from astrostab.robot import MIRROR_PERM, MIRROR_SIGN
from astrostab.tasks import cpu, make_env
from astrostab.train.policy import build_actor, load_policy

TINY_STAGE = ["--set", "teacher.pool=32", "--set", "teacher.population=2", "--set", "teacher.starts_per_candidate=2",
              "--set", "teacher.elite=1", "--set", "teacher.rounds=1", "--set", "teacher.axes=0,",
              "--set", "teacher.bin_deg=25", "--set", "teacher.validation_starts=2", "--set", "teacher.dagger_rounds=1",
              "--set", "teacher.dagger_envs=2", "--set", "teacher.dagger_steps=8", "--set", "teacher.refine_rounds=1",
              "--set", "teacher.refine_starts=2", "--set", "teacher.refine_below=0", "--set", "teacher.mirror=false",
              "--set", "teacher.feedback_gain=0"]  # the preset's: minutes


def _quat(axis: int, deg: float) -> torch.Tensor:
    q = torch.zeros(4)
    q[0], q[1 + axis] = math.cos(math.radians(deg) / 2), math.sin(math.radians(deg) / 2)
    return q


def test_attitude_bin_reads_the_axis_and_signed_angle_of_a_one_axis_rotation():
    quats = torch.stack([_quat(0, -22.0), _quat(0, 22.0), _quat(1, 7.0), _quat(1, -0.5), _quat(2, 24.9),
                         _quat(2, 40.0)])
    bins = teacher.attitude_bin(quats, 5.0, 25.0, 10)
    assert bins.tolist() == [0, 9, 16, 14, 29, 29], "beyond the range clamps to the last bin"


def test_hold_starts_restarts_every_episode_from_the_given_start():
    cfg = cpu()
    env = make_env(cfg=cfg.env, num_envs=3, seed=4)
    try:
        env.curriculum.pin("final")
        env.reset()
        q, v = env.sim.qpos.clone().to(torch.float64), env.sim.qvel.clone().to(torch.float64)
        env.reset()
        assert not torch.allclose(env.sim.qpos, q.to(env.sim.qpos.dtype)), "a plain reset draws new starts"
        env.hold_starts(q, v)
        env.reset()
        assert torch.equal(env.sim.qpos.to(torch.float64), q)
        assert torch.allclose(env.state.target_quat, (q[:, 3:7] / q[:, 3:7].norm(dim=1, keepdim=True)).float())
        env.reset_envs(torch.tensor([1]))
        assert torch.equal(env.sim.qpos.to(torch.float64)[1], q[1]), "an auto-reset also restarts from it"
        with pytest.raises(ValueError, match="hold_starts: need qpos"):
            env.hold_starts(q[:2], v[:2])
        env.hold_starts(None)
        env.reset()
        assert not torch.allclose(env.sim.qpos.to(torch.float64), q)
    finally:
        env.close()


def test_first_episodes_is_deterministic_per_start_and_ranks_wins_first():
    cfg = cpu()
    env = make_env(cfg=cfg.env, num_envs=4, seed=0)
    try:
        env.curriculum.pin("final")
        env.reset()
        q = env.sim.qpos[:2].to(torch.float64).repeat(2, 1)  # starts a, b, a, b
        v = env.sim.qvel[:2].to(torch.float64).repeat(2, 1)
        env.hold_starts(q, v)
        won, fit = teacher.first_episodes(env, torch.zeros(4, env.num_actions))
        assert torch.equal(won[:2], won[2:]) and torch.allclose(fit[:2], fit[2:]), "MuJoCo is deterministic"
        assert bool(((fit >= 10.0) == won).all()), "a win outscores every loss"
        seen = []

        def policy(obs):  # closed loop: called on each step's observations
            seen.append(obs["actor"].shape[0])
            return torch.zeros(4, env.num_actions)

        won2, fit2 = teacher.first_episodes(env, policy)
        assert torch.equal(won, won2) and torch.allclose(fit, fit2), "a policy is held on the same starts"
        assert seen and set(seen) == {4}
    finally:
        env.close()


def test_distill_moves_the_actor_onto_the_teachers_actions():
    cfg = apply_overrides(cpu(), ["teacher.dagger_rounds=2", "teacher.dagger_envs=4", "teacher.dagger_steps=30",
                                  "teacher.sample_every=1", "teacher.epochs=30", "teacher.learning_rate=1e-3",
                                  "teacher.batch_size=16"])
    torch.manual_seed(0)
    actor = build_actor(cfg)
    offsets = torch.zeros(30, 26)
    offsets[:, 3] = 0.2  # one joint's offset, whatever the bin
    table = teacher.TiltTable(offsets, 5.0, 25.0)
    env = make_env(cfg=cfg.env, num_envs=4, seed=9)
    env.curriculum.pin("final")
    obs = env.get_observations()
    with torch.no_grad():
        before = (actor(obs) - table(env.state.target_quat)).abs()
    teacher.distill(cfg, actor, table, seed=1, log=lambda m: None)
    with torch.no_grad():
        after = (actor(obs) - table(env.state.target_quat)).abs()
    env.close()
    assert after[:, 3].mean() < 0.25 * before[:, 3].mean(), (before[:, 3], after[:, 3])
    assert after.mean() < 0.7 * before.mean(), "and the other joints toward 0"


def test_teacher_config_rejects_an_elite_larger_than_the_population():
    with pytest.raises(ConfigError, match=r"teacher\.elite"):
        apply_overrides(cpu(), ["teacher.elite=20", "teacher.population=4"])


@pytest.mark.teacher_stage
def test_distill_command_writes_a_table_and_a_student_the_cli_picks(tmp_path, capsys):
    run = tmp_path / "d"
    assert main(["distill", "--run-dir", str(run), *TINY_STAGE]) == 0
    out = capsys.readouterr().out
    assert out.count("teacher: bin") == 2 and "DAgger round 1" in out
    table = run / teacher.TABLE_FILE
    assert table.is_file() and (run / teacher.STUDENT_FILE).is_file()
    _, _, payload = load_policy(run / teacher.STUDENT_FILE)
    assert payload["teacher_table"].shape == (6, 26), "3 axes x 2 bins of 25 degrees"
    assert payload["config"]["teacher"]["bin_deg"] == 25.0
    assert main(["eval", "--checkpoint", str(run), "--seeds", "1", "--episodes", "1", "--level", "final"]) == 0
    assert "level 21" in capsys.readouterr().out
    again = tmp_path / "again"
    assert main(["distill", "--run-dir", str(again), "--table", str(table), *TINY_STAGE]) == 0
    assert "teacher: bin" not in capsys.readouterr().out, "a saved table's bins are not searched again"


@pytest.mark.teacher_stage
def test_train_runs_the_teacher_stage_after_ppo(tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--seed", "3", "--iterations", "1", "--run-dir", str(run), "--num-envs", "4",
                 "--set", "runner.num_steps_per_env=8", *TINY_STAGE]) == 0
    assert (run / teacher.STUDENT_FILE).is_file() and (run / "model_0.pt").is_file()
    student = torch.load(run / teacher.STUDENT_FILE, weights_only=True)
    ppo = torch.load(run / "model_0.pt", weights_only=True)
    moved = [k for k in ppo["actor_state_dict"] if k.startswith("mlp.")
             and not torch.equal(ppo["actor_state_dict"][k], student["actor_state_dict"][k])]
    assert moved, "DAgger changed the actor's weights"


def _synthetic_search(monkeypatch, tmp_path, stop_after: int | None = None, mirror_target: bool = False):
    """search_table on a made-up pool (20 starts rolled -10 deg, 20 rolled +10 deg) and a made-up rollout whose
    fitness is -|a - target of the start's bin|^2: CEM must find bin 0's target; bin 1's target is the brace, or
    with mirror_target the mirror image of bin 0's. With stop_after, the run is killed at that log line."""
    cfg = apply_overrides(cpu(), ["teacher.axes=0,", "teacher.bin_deg=25", "teacher.population=32",
                                  "teacher.starts_per_candidate=1", "teacher.rounds=40", "teacher.elite=6",
                                  "teacher.init_std=0.3", "teacher.validation_starts=4", "teacher.refine_below=0"])
    quats = torch.stack([_quat(0, -10.0)] * 20 + [_quat(0, 10.0)] * 20).double()
    pool_q = torch.zeros(40, 33, dtype=torch.float64)
    pool_q[:, 3:7] = quats
    target = torch.zeros(6, 26)
    target[0] = 0.3  # every joint: the brace is far from it
    if mirror_target:
        target[1] = target[0][list(MIRROR_PERM)] * torch.tensor(MIRROR_SIGN)

    def run_held(env, q, v, actions, loop=None):
        assert loop is None, "stabilize searches open loop"
        assert env.num_envs == 32 and len(q) == len(actions), "any number of pairs through the search env"
        b = teacher.attitude_bin(q[:, 3:7].float(), 25.0, 25.0, 2)
        fit = -((actions - target[b]) ** 2).sum(1)
        return fit > -0.5, fit

    monkeypatch.setattr("astrostab.teacher.search.draw_pool",
                        lambda env, n: (pool_q, torch.zeros(40, 32, dtype=torch.float64)))
    monkeypatch.setattr("astrostab.teacher.search.run_held", run_held)
    path = tmp_path / teacher.TABLE_FILE
    seen = []

    def log(msg):
        seen.append(msg)
        if stop_after is not None and len(seen) == stop_after:
            raise KeyboardInterrupt  # a kill after this line's work is saved

    return cfg, path, log, seen


_plain_held_wins = teacher.search._held_wins


def _refuse_bin_1_once(monkeypatch):
    """Make bin 1's first validation refuse its own CEM result (the brace is kept), as a bad search would."""
    calls = []

    def patched(sr, cands, loop=None):
        wins = _plain_held_wins(sr, cands, loop)
        if not calls and any(b == 1 and bool(a.any()) for b, a in cands):  # the search's validation: it loses
            calls.append(1)
            wins = [0 if b == 1 and bool(a.any()) else w for (b, a), w in zip(cands, wins, strict=True)]
        return wins

    monkeypatch.setattr("astrostab.teacher.search._held_wins", patched)


def _rounds(seen):
    return [m for m in seen if " round " in m]


def test_search_table_finds_each_bins_offset_skips_a_bin_the_brace_wins_and_resumes_exactly(monkeypatch, tmp_path):
    cfg, path, log, seen = _synthetic_search(monkeypatch, tmp_path)
    table = teacher.search_table(cfg, path, seed=3, log=log).offsets
    rounds = _rounds(seen)
    assert seen[0] == "teacher: bin 1 (16 pool starts); held-out starts: brace 4/4, not searched", seen[0]
    assert "brace wins every held-out start of 1 bins; 1 bins searched" in seen[1]
    assert len(rounds) == 40 and "search round 40/40 of 1 bins" in rounds[-1], "bin 1 is not searched"
    rest = [m for m in seen[2:] if m not in rounds]
    assert len(rest) == 3 and "bin 0 (16 pool starts); held-out starts: offset 4/4, brace 0/4" in rest[0]
    assert "own offset 4/4, mirror of bin 1 0/4" in rest[1] and "(kept)" not in rest[1] + rest[2], seen
    assert float((table[0] - 0.3).abs().max()) < 0.15, table[0]
    assert torch.equal(table[1], torch.zeros(26)), "bin 1 keeps the brace"
    assert torch.equal(table[2:], torch.zeros(4, 26)), "axes not searched keep the brace"
    assert teacher.load_table(path).held_wins[:2].tolist() == [4, 4]
    assert not (tmp_path / teacher.search.STATE_FILE).exists(), "the CEM's state goes once the table is done"
    assert teacher.search.table_done(cfg, path), "the stage's plan leaves a finished table's passes out"
    assert not teacher.search.table_done(apply_overrides(cfg, ["teacher.mirror=false"]), path)
    assert not teacher.search.table_done(apply_overrides(cfg, ["teacher.refine_below=0.5"]), path)

    killed = tmp_path / "killed"
    killed.mkdir()
    cfg, path2, log2, _ = _synthetic_search(monkeypatch, killed, stop_after=7)
    with pytest.raises(KeyboardInterrupt):
        teacher.search_table(cfg, path2, seed=3, log=log2)
    assert not path2.exists() and (killed / teacher.search.STATE_FILE).is_file(), "round 5's state was saved"
    seen2 = []
    resumed = teacher.search_table(cfg, path2, seed=3, log=seen2.append).offsets
    assert "search round 6/40" in _rounds(seen2)[0], "the search goes on from its saved round"
    assert torch.equal(resumed, table), "a resumed search gives the uninterrupted table"
    assert teacher.load_table(path2).mirrored, "the mirror pass is recorded"

    unmirrored = tmp_path / "unmirrored"
    unmirrored.mkdir()
    cfg, path3, log3, seen3 = _synthetic_search(monkeypatch, unmirrored)
    teacher.search_table(apply_overrides(cfg, ["teacher.mirror=false"]), path3, seed=3, log=log3)
    assert not teacher.load_table(path3).mirrored and len(seen3) == 43
    seen3.clear()
    assert torch.equal(teacher.search_table(cfg, path3, seed=3, log=log3).offsets, table)
    assert len(seen3) == 2 and all("mirror of bin" in m for m in seen3), "a searched table gets the pass alone"


def test_a_bin_the_brace_wins_is_left_out_of_the_rounds_without_changing_the_others(monkeypatch, tmp_path):
    """Bin 1's brace is made to lose one held-out start before the search: both bins then search in lockstep, and
    bin 0 comes out as it does when bin 1 is left out (each bin draws from its own generator)."""
    cfg, path, log, _ = _synthetic_search(monkeypatch, tmp_path)
    skipped = teacher.search_table(apply_overrides(cfg, ["teacher.mirror=false"]), path, seed=3, log=log).offsets
    both = tmp_path / "both"
    both.mkdir()
    cfg, path2, log2, seen2 = _synthetic_search(monkeypatch, both)
    first = []

    def brace_loses_one(sr, cands, loop=None):
        wins = _plain_held_wins(sr, cands, loop)
        if not first:
            first.append(1)
            wins = [w - 1 if b == 1 else w for (b, _), w in zip(cands, wins, strict=True)]
        return wins

    monkeypatch.setattr("astrostab.teacher.search._held_wins", brace_loses_one)
    searched = teacher.search_table(apply_overrides(cfg, ["teacher.mirror=false"]), path2, seed=3, log=log2).offsets
    assert "search round 40/40 of 2 bins" in _rounds(seen2)[-1], "both bins' rounds in lockstep"
    assert "bin 1 (16 pool starts); held-out starts: offset 4/4, brace 3/4" in seen2[-1], seen2[-2:]
    assert torch.equal(searched[0], skipped[0]) and not torch.equal(searched[1], skipped[1])


def test_the_mirror_pass_gives_a_bin_its_partners_mirrored_offset_where_that_wins_more(monkeypatch, tmp_path):
    """Bin 1's own search result is refused (as a bad search's would be); the mirror of bin 0's offset wins."""
    cfg, path, log, seen = _synthetic_search(monkeypatch, tmp_path, mirror_target=True)
    _refuse_bin_1_once(monkeypatch)
    table = teacher.search_table(cfg, path, seed=3, log=log).offsets
    want = table[0][list(MIRROR_PERM)] * torch.tensor(MIRROR_SIGN)
    assert "(kept)" in seen[-1] and torch.equal(table[1], want) and not torch.equal(want, torch.zeros(26)), seen
    assert torch.equal(teacher.load_table(path).searched[1], torch.zeros(26)), "the search's own result is kept too"
    seen.clear()
    assert torch.equal(teacher.search_table(cfg, path, seed=3, log=log).offsets, table) and not seen, \
        "a finished, mirrored table is not searched or mirrored again"


def test_refinement_searches_a_weak_bin_again_from_its_offset_and_resumes_exactly(monkeypatch, tmp_path):
    """Bin 1's search result is refused, so it holds the brace, which wins none of its held-out starts: the
    refinement (a second CEM from the brace) finds bin 1's target; a kill during it gives the same table."""
    def run(tmp, stop_after=None):
        cfg, path, log, seen = _synthetic_search(monkeypatch, tmp, stop_after=stop_after, mirror_target=True)
        cfg = apply_overrides(cfg, ["teacher.refine_below=0.9", "teacher.refine_rounds=40",
                                    "teacher.refine_starts=1", "teacher.mirror=false"])
        _refuse_bin_1_once(monkeypatch)
        return cfg, path, log, seen

    cfg, path, log, seen = run(tmp_path)
    table = teacher.search_table(cfg, path, seed=3, log=log).offsets
    refines = [m for m in seen if "refine round" in m]
    assert len(refines) == 40 and "of 1 bins" in refines[0], "bin 0 wins all its held-out starts: not refined"
    assert "bin 1 refined; held-out starts: refined 4/4, searched 0/4 (kept)" in seen[-1], seen
    target = torch.full((26,), 0.3)[list(MIRROR_PERM)] * torch.tensor(MIRROR_SIGN)
    assert float((table[1] - target).abs().max()) < 0.15, table[1]
    saved = teacher.load_table(path)
    assert saved.refined == [0, 1] and saved.held_wins[:2].tolist() == [4, 4]

    killed = tmp_path / "killed"
    killed.mkdir()
    cfg, path2, log2, _ = run(killed, stop_after=40 + 2 + 10)  # the search, its two bins, 10 refinement rounds
    with pytest.raises(KeyboardInterrupt):
        teacher.search_table(cfg, path2, seed=3, log=log2)
    assert teacher.load_table(path2).refined == [], "killed during bin 1's refinement, before it was saved"
    monkeypatch.setattr("astrostab.teacher.search._held_wins", _plain_held_wins)  # bin 1's search is on file
    seen2 = []
    assert torch.equal(teacher.search_table(cfg, path2, seed=3, log=seen2.append).offsets, table)
    assert "refine round 11/40 of 1 bins" in seen2[0], "the refinement goes on from its saved round"


def test_streamed_rollouts_score_every_pair_as_one_batch_of_first_episodes_does():
    """More pairs than worlds, streamed (a world takes the next pair when its episode ends), give each pair the
    won and fitness bits that a batch holding every pair at once gives, open loop and with the feedback."""
    from astrostab.tasks import make_env

    cfg = cpu()
    one = make_env("stabilize", cfg=cfg.env, num_envs=6, seed=4)
    few = make_env("stabilize", cfg=cfg.env, num_envs=2, seed=4)
    try:
        for e in (one, few):
            e.curriculum.pin("final")
        q, v = teacher.rollouts.draw_pool(one, 6)
        a = 0.3 * torch.randn(6, one.num_actions, generator=torch.Generator().manual_seed(0))
        loop = (0.2 * torch.randn(26, 3, generator=torch.Generator().manual_seed(1)), 0.3)
        for lp in (None, loop):
            one.hold_starts(q, v)
            want = teacher.first_episodes(one, teacher.closed_loop(one, a, lp))
            got = teacher.run_held(few, q, v, a, lp)
            assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1]), (got, want)
    finally:
        one.close()
        few.close()


def test_mirror_negates_exactly_the_joints_whose_axis_a_reflection_y_to_minus_y_reverses():
    """A hinge about x or z turns the other way in the mirror image (about y it does not); sides are swapped,
    and the joint ranges, the brace and the bodies' positions are mirror images."""
    from astrostab.robot import JOINT_NAMES, load_model, posture_targets, resolve_index

    model = load_model()
    idx = resolve_index(model)
    perm, sign = list(MIRROR_PERM), torch.tensor(MIRROR_SIGN, dtype=torch.float64)
    for i, name in enumerate(JOINT_NAMES):
        j, mj = model.joint(name), model.joint(JOINT_NAMES[perm[i]])
        axis = torch.from_numpy(j.jnt_axis if hasattr(j, "jnt_axis") else model.jnt_axis[j.id])
        assert sign[i] == (1.0 if abs(float(axis[1])) == 1.0 else -1.0), name
        assert ("left" in name) != ("left" in JOINT_NAMES[perm[i]]), name
        pos, mpos = model.body_pos[model.jnt_bodyid[j.id]], model.body_pos[model.jnt_bodyid[mj.id]]
        assert abs(pos[0] - mpos[0]) < 1e-9 and abs(pos[1] + mpos[1]) < 1e-9 and abs(pos[2] - mpos[2]) < 1e-9, name
    x = torch.randn(26, dtype=torch.float64)
    assert torch.equal((x[perm] * sign)[perm] * sign, x)
    lo, hi = torch.from_numpy(idx.joint_lower), torch.from_numpy(idx.joint_upper)
    assert torch.allclose(torch.where(sign > 0, lo[perm], -hi[perm]), lo)
    brace = torch.from_numpy(posture_targets(idx, "brace"))
    assert torch.allclose(brace[perm] * sign, brace)
    assert [teacher.mirror_partner(b, 10) for b in (0, 4, 9, 10, 19, 20, 29)] == [9, 5, 0, None, None, 29, 20]


def test_a_table_file_that_is_not_one_is_a_one_line_error(tmp_path):
    bad = tmp_path / "t.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"not a teacher_table\.npz"):
        teacher.load_table(bad)


def test_a_fixed_target_task_takes_a_teacher_only_with_its_feedback_with_or_without_postures():
    for axes in ("teacher.axes=0,", "teacher.axes=,"):
        with pytest.raises(ConfigError, match=r"teacher\.enabled.*feedback_gain must be > 0"):
            tasks.check(apply_overrides(cpu("reorient"), ["teacher.enabled=true", axes, "teacher.feedback_gain=0"]))
    cfg = apply_overrides(cpu("reorient"), ["teacher.enabled=true", "teacher.axes=,", "teacher.feedback_gain=1"])
    assert cfg.teacher.axes == ()
    cfg = apply_overrides(cpu("reorient"), ["teacher.enabled=true", "teacher.axes=0,1", "teacher.feedback_gain=1"])
    assert cfg.teacher.axes == (0, 1)


def test_the_env_keeps_each_episodes_start_attitude_and_a_start_table_reads_it():
    for task in ("stabilize", "reorient"):
        env = make_env(task, cfg=cpu(task).env, num_envs=3, seed=2)
        try:
            env.curriculum.pin("final")
            env.reset()
            q = torch.as_tensor(env.sim.qpos[:, 3:7], dtype=torch.float32)
            assert torch.allclose(env.start_quat, q / q.norm(dim=1, keepdim=True), atol=1e-6), task
            for _ in range(5):
                env.step(torch.zeros(3, 26))
            assert torch.allclose(env.start_quat, q / q.norm(dim=1, keepdim=True), atol=1e-6), "held, not tracked"
            s = env.state
            if task == "reorient":  # the target is upright: only start_quat tells the bins apart
                assert torch.allclose(s.target_quat, torch.tensor([1.0, 0, 0, 0]).expand(3, 4))
            offsets = torch.arange(30.0)[:, None].expand(30, 26)
            table = teacher.TiltTable(offsets, 5.0, 25.0, by_start=True)
            bins = teacher.attitude_bin(env.start_quat, 5.0, 25.0, 10)
            assert torch.equal(table.act(s, env.start_quat)[:, 0], bins.float())
        finally:
            env.close()


def test_a_closed_loop_search_rolls_out_its_offsets_with_the_feedback_of_the_state():
    cfg = cpu("reorient")
    env = make_env("reorient", cfg=cfg.env, num_envs=2, seed=4)
    try:
        env.curriculum.pin("final")
        env.reset()
        from astrostab.envs.observations import relative_orientation

        a = torch.full((2, 26), 0.2)
        assert teacher.closed_loop(env, a, None) is a, "no loop: the constant actions themselves"
        gain = torch.zeros(26, 3)
        gain[3, 1] = 4.0
        policy = teacher.closed_loop(env, a, (gain, 0.5))
        s = env.state
        want = (a + (teacher.attitude_error_vector(relative_orientation(s)) + 0.5 * s.base_ang_vel) @ gain.T)
        assert torch.equal(policy(None), want.clamp(-1.0, 1.0)) and not torch.equal(policy(None), a)
        q, v = torch.as_tensor(env.sim.qpos).clone(), torch.as_tensor(env.sim.qvel).clone()
        open_loop = teacher.run_held(env, q, v, a)
        closed = teacher.run_held(env, q, v, a, (gain, 0.5))
        assert torch.equal(teacher.run_held(env, q, v, a, (torch.zeros(26, 3), 0.5))[1], open_loop[1]), "zero gain"
        assert not torch.equal(closed[1], open_loop[1]), "the feedback changes the rollouts a candidate is judged by"
    finally:
        env.close()


@pytest.mark.teacher_stage
@pytest.mark.parametrize("task", ["stabilize", "reorient"])
def test_the_stage_identifies_the_feedback_first_and_searches_start_postures_under_it(task, tmp_path, monkeypatch):
    gain, order, taught = torch.full((26, 3), 0.01), [], []

    def identified(cfg, table, path, seed, log=print):
        order.append("identify")
        assert torch.equal(table.offsets, torch.zeros_like(table.offsets)), "identified under the brace"
        return gain

    real_search = teacher.search_table

    def searched(cfg, path, seed, log=print, loop=None):
        order.append("search")
        assert loop is not None and loop[0] is gain and loop[1] == 0.4
        return real_search(cfg, path, seed, log, loop)

    monkeypatch.setattr("astrostab.teacher.stage.identify_feedback", identified)
    monkeypatch.setattr("astrostab.teacher.stage.search_table", searched)
    real_distill = teacher.distill
    monkeypatch.setattr("astrostab.teacher.stage.distill", lambda cfg, actor, table, seed, log=print: (
        taught.append(table), real_distill(cfg, actor, table, seed, log))[1])
    run = tmp_path / task
    assert main(["distill", "--task", task, "--run-dir", str(run), *TINY_STAGE, "--set", "teacher.enabled=true",
                 "--set", "teacher.feedback_gain=2", "--set", "teacher.feedback_damping_s=0.4"]) == 0
    assert order == ["identify", "search"]
    assert taught[0].by_start and taught[0].feedback is gain, "DAgger labels: the start's posture plus the feedback"
    assert (run / teacher.TABLE_FILE).is_file()


@pytest.mark.teacher_stage
def test_a_run_trained_on_distils_again_and_a_run_dir_means_its_latest_student(tmp_path):
    from astrostab.cli import _checkpoint
    from astrostab.train.checkpoint import load_checkpoint

    run = tmp_path / "run"
    args = ["--seed", "3", "--num-envs", "4", "--set", "runner.num_steps_per_env=8", *TINY_STAGE]
    assert main(["train", "--iterations", "1", "--run-dir", str(run), *args]) == 0
    assert load_checkpoint(run / teacher.STUDENT_FILE, ("iter",))["iter"] == 1
    assert main(["train", "--resume", str(run), "--iterations", "2"]) == 0
    assert load_checkpoint(run / teacher.STUDENT_FILE, ("iter",))["iter"] == 2, "distilled from iteration 2's PPO"
    assert _checkpoint(str(run)) == run / teacher.STUDENT_FILE


def test_the_teachers_feedback_adds_a_linear_correction_of_the_attitude_error_the_actor_reads():
    offsets = torch.full((30, 26), 0.1)
    gain = torch.zeros(26, 3)
    gain[5, 0], gain[7, 1] = -2.0, 3.0
    table = teacher.TiltTable(offsets, 5.0, 25.0, feedback=gain)
    target = _quat(0, 12.0)[None]
    q_diff = _quat(0, 4.0)[None]  # rolled 4 deg past the target
    a = table(target, q_diff)
    assert torch.allclose(a[0, 5], torch.tensor(0.1 - 2.0 * 2 * math.sin(math.radians(2.0))), atol=1e-6)
    assert torch.allclose(a[0, 7], torch.tensor(0.1)) and torch.allclose(a[0, :5], torch.full((5,), 0.1))
    assert torch.equal(table(target, -q_diff), a), "q and -q are the same error"
    assert torch.equal(table(target), offsets[:1]), "no error given: the bin's offset"
    assert table(target, _quat(0, 60.0)[None])[0, 5] == -1.0, "clamped to the action range"
    spin = torch.tensor([[0.1, 0.0, 0.0]])
    assert torch.equal(table(target, q_diff, spin), a), "no damping: the angular velocity is not read"
    table.damping = 0.5
    assert torch.allclose(table(target, q_diff, spin)[0, 5], a[0, 5] - 2.0 * 0.5 * 0.1, atol=1e-6)
    cfg = cpu()
    env = make_env(cfg=cfg.env, num_envs=2, seed=5)
    try:
        env.curriculum.pin("final")
        env.reset()
        from astrostab.envs.observations import relative_orientation

        s = env.state
        assert torch.equal(table.act(s), table(s.target_quat, relative_orientation(s), s.base_ang_vel))
        assert torch.equal(env.get_observations()["actor"][:, -4:], relative_orientation(s)), \
            "the actor observes the q_diff the feedback reads (its newest frame's last 4 entries)"
        assert torch.equal(env.get_observations()["actor"][:, -36:-33], s.base_ang_vel), "and the angular velocity"
    finally:
        env.close()


def test_identify_feedback_recovers_a_linear_response_from_paired_probes_and_reuses_its_file(monkeypatch, tmp_path):
    """A made-up braced attitude: each start's own error plus J delta. The paired probes cancel the start's
    error, so least squares recovers J exactly; the feedback is -k pinv(J); a rerun reads the saved J."""
    cfg = apply_overrides(cpu(), ["teacher.feedback_gain=0.5", "teacher.feedback_starts=40"])
    jac = torch.randn(3, 26, generator=torch.Generator().manual_seed(0))
    calls = []

    def braced(env, table, delta):
        n = env.num_envs // (teacher.PROBES + 1)
        calls.append(n)
        own = torch.randn(n, 3).repeat_interleave(teacher.PROBES + 1, 0)
        return own + delta @ jac.T, torch.ones(env.num_envs, dtype=torch.bool)

    monkeypatch.setattr("astrostab.teacher.identify._braced_error", braced)
    table = teacher.TiltTable(torch.zeros(30, 26), 5.0, 25.0)
    path, seen = tmp_path / teacher.FEEDBACK_FILE, []
    gain = teacher.identify_feedback(cfg, table, path, seed=1, log=seen.append)
    assert calls == [40] and path.is_file() and "R^2 per axis 1.00 1.00 1.00" in seen[0], seen
    assert torch.allclose(gain, -0.5 * torch.linalg.pinv(jac), atol=1e-4)
    assert torch.allclose(jac @ gain, -0.5 * torch.eye(3), atol=1e-4), "the loop gain is -k on each error axis"
    again = teacher.identify_feedback(apply_overrides(cfg, ["teacher.feedback_gain=1.0"]), table, path, seed=1,
                                      log=seen.append)
    assert calls == [40] and len(seen) == 1 and torch.allclose(again, 2.0 * gain, atol=1e-5), "J read, k applied"
    path.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"not a teacher_feedback\.npz"):
        teacher.identify_feedback(cfg, table, path, seed=1)
    dead = torch.zeros(160, dtype=torch.bool)  # no start runs PROBE_STEPS under every probe
    monkeypatch.setattr("astrostab.teacher.identify._braced_error",
                        lambda env, table, delta: (torch.zeros(160, 3), dead))
    with pytest.raises(ValueError, match=r"raise teacher\.feedback_starts"):
        teacher.identify_feedback(cfg, table, tmp_path / "none.npz", seed=1)


@pytest.mark.teacher_stage
def test_the_stage_teaches_with_the_identified_feedback_and_the_student_keeps_it(tmp_path, monkeypatch):
    gain = torch.full((26, 3), 0.01)
    seen = []

    def identified(cfg, table, path, seed, log=print):
        seen.append((path.name, cfg.teacher.feedback_gain))
        return gain

    monkeypatch.setattr("astrostab.teacher.stage.identify_feedback", identified)
    taught = []
    real_distill = teacher.distill
    monkeypatch.setattr("astrostab.teacher.stage.distill", lambda cfg, actor, table, seed, log=print: (
        taught.append((table.feedback, table.damping)), real_distill(cfg, actor, table, seed, log))[1])
    run = tmp_path / "fb"
    assert main(["distill", "--run-dir", str(run), *TINY_STAGE, "--set", "teacher.feedback_gain=2",
                 "--set", "teacher.feedback_damping_s=0.4"]) == 0
    assert seen == [(teacher.FEEDBACK_FILE, 2.0)]
    assert taught[0][0] is gain and taught[0][1] == 0.4, "DAgger's labels come from the table with its feedback"
    _, _, payload = load_policy(run / teacher.STUDENT_FILE)
    assert torch.equal(payload["teacher_feedback"], gain)


def test_a_world_with_an_action_delay_is_taught_with_that_delays_feedback():
    gain = torch.zeros(26, 3)
    gain[5, 0] = -2.0
    table = teacher.TiltTable(torch.full((30, 26), 0.1), 5.0, 25.0, feedback=gain, damping=0.3, by_start=True)
    cfg = cpu()
    env = make_env(cfg=cfg.env, num_envs=4, seed=5)
    try:
        env.curriculum.pin("final")
        env.reset()
        s, start = env.state, env.start_quat
        nominal = table.act(s, start)
        assert torch.equal(table.act(s, start, torch.tensor([0, 1, 2, 3])), nominal), "no schedule: delay ignored"
        table.delayed = [(1.0 * gain, 0.2), (0.5 * gain, 0.1)]
        a = table.act(s, start, torch.tensor([0, 1, 2, 3]))
        from astrostab.envs.observations import relative_orientation

        def at(scale: float, damping: float) -> torch.Tensor:
            return teacher.table.feedback_action(table(start), relative_orientation(s), scale * gain, s.base_ang_vel,
                                                 damping)

        assert torch.equal(a[0], nominal[0]), "no delay: the nominal feedback"
        assert torch.equal(a[1], at(1.0, 0.2)[1]), "1 step: the first entry"
        assert torch.equal(a[2], at(0.5, 0.1)[2]) and torch.equal(a[3], at(0.5, 0.1)[3]), "2 and more: the last"
        assert not torch.equal(a[2], nominal[2]), "and the entries change what the teacher does"
    finally:
        env.close()


def test_dagger_draws_its_own_action_delay_and_shows_the_teacher_each_worlds(monkeypatch):
    cfg = apply_overrides(cpu(), ["teacher.dagger_rounds=0", "teacher.dagger_envs=16", "teacher.dagger_steps=4",
                                  "teacher.dagger_delay_steps=1,2"])
    seen: list[torch.Tensor] = []

    class Spy(teacher.TiltTable):
        def act(self, s, start_quat=None, delays=None):
            seen.append(delays.clone())
            return super().act(s, start_quat, delays)

    teacher.distill(cfg, build_actor(cfg), Spy(torch.zeros(30, 26), 5.0, 25.0), seed=1, log=lambda m: None)
    assert seen and all(((d >= 1) & (d <= 2)).all() for d in seen), seen
    assert len(torch.unique(seen[0])) == 2, "both delays drawn across the worlds"
    assert cfg.env.domain.action_delay_steps == (0, 0), "the run's own env config is left as it was"
    with pytest.raises(ConfigError, match=r"delay_feedback_damping_s"):
        apply_overrides(cpu(), ["teacher.delay_feedback_scale=0.7,"])


def test_dagger_draws_its_own_friction_and_leaves_the_run_and_the_search_nominal(monkeypatch):
    from astrostab.envs.domain import FIELD_SCALES
    from astrostab.teacher import dagger

    cfg = apply_overrides(cpu(), ["teacher.dagger_rounds=0", "teacher.dagger_envs=16", "teacher.dagger_steps=4",
                                  "teacher.dagger_friction_scale=0.4,0.6"])
    made = []
    real = dagger.METER.make_env
    monkeypatch.setattr(dagger.METER, "make_env", lambda *a, **k: made.append(real(*a, **k)) or made[-1])
    teacher.distill(cfg, build_actor(cfg), teacher.TiltTable(torch.zeros(30, 26), 5.0, 25.0), seed=1,
                    log=lambda m: None)
    col = list(FIELD_SCALES).index("friction_scale")
    drawn = made[0].domain.scales[:, col]
    assert ((drawn >= 0.4) & (drawn <= 0.6)).all() and len(torch.unique(drawn)) == 16, drawn
    assert cfg.env.domain.friction_scale == (1.0, 1.0), "the run's own env config is left as it was"
    nominal = cpu()
    assert dagger.dagger_env_cfg(nominal) is nominal.env, "nothing drawn: DAgger runs the run's own env"
    with pytest.raises(ConfigError, match=r"dagger_friction_scale"):
        apply_overrides(cpu(), ["teacher.dagger_friction_scale=0.9,0.5"])
