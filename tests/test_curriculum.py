"""Tables 5-7 curriculum: level parameters, clipping, Algorithm 1 line 12 on synthetic rewards, resume."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from astrostab.config import ConfigError, validate
from astrostab.envs.config import CurriculumCfg
from astrostab.envs.curriculum import Curriculum, LevelParams, SuccessCohort, final_level, level_params

SCALES = (1.6 * 0.01, 2.3 * 0.01)  # Table 2 mu of lin-vel / orientation times the 0.01 s policy dt
# eta * mu = (0.6 * 0.016, 0.6 * 0.023) = (0.0096, 0.0138)
ABOVE = np.array([0.0100, 0.0140])
LIN_BELOW = np.array([0.0095, 0.0140])
ORI_BELOW = np.array([0.0100, 0.0137])


def _rows(per_step, k: int) -> np.ndarray:
    return np.tile(np.asarray(per_step, dtype=float), (k, 1))


def _window(c: Curriculum, per_step=ABOVE, episodes: int | None = None) -> list[bool]:
    """One check window: record `episodes` finished episodes, then step check_interval_steps times."""
    c.record(_rows(per_step, c.cfg.min_episodes if episodes is None else episodes))
    return [c.maybe_advance() for _ in range(c.cfg.check_interval_steps)]


# ---------------------------------------------------------------- level parameters (Tables 5, 6)


def test_defaults_are_tables_5_6_7():
    c = CurriculumCfg()
    assert c.lin_vel_range_init_mps == (0.0, 0.02, 0.02)
    assert c.lin_vel_range_max_mps == (0.05, 0.2, 0.2)
    assert c.lin_vel_range_step_mps == 0.015
    assert (c.euler_range_init_deg, c.euler_range_max_deg, c.euler_range_step_deg) == ((5.0,) * 3, (25.0,) * 3, 3.0)
    assert c.lin_vel_threshold_init_mps == (0.25, 5.0)
    assert c.lin_vel_threshold_min_mps == (0.01, 1.0)
    assert c.lin_vel_threshold_step_mps == (0.03, 0.2)
    assert c.attitude_threshold_init_deg == (12.0, 60.0)
    assert c.attitude_threshold_min_deg == (5.0, 30.0)
    assert c.attitude_threshold_step_deg == (0.5, 2.0)
    assert c.eta == (0.6, 0.6)


def test_final_level_is_21():
    # steps to the limit: lin x 4 (0.05/0.015), lin y/z 12 (0.18/0.015), euler 7 (20/3), v_min 8 (0.24/0.03),
    # v_max 20 (4/0.2), theta_min 14 (7/0.5), theta_max 15 (30/2) -> C = 1 + 20 = 21
    assert final_level(CurriculumCfg()) == 21


def test_final_level_follows_slowest_schedule():
    # with v_max only 2 steps from its min, the slowest is theta_max (15) -> 16
    # (our w_min schedule is shortened to 10 steps, 0.3 -> 0.1 by 0.02, so it is not the slowest)
    cfg = CurriculumCfg(lin_vel_threshold_init_mps=(0.25, 1.4), ang_vel_threshold_init_radps=0.3)
    assert final_level(cfg) == 16
    # w_min is ours: 0.5 -> 0.1 by 0.02 is 20 steps, as slow as v_max
    assert final_level(CurriculumCfg(lin_vel_threshold_init_mps=(0.25, 1.4))) == 21
    # nothing to move at all -> level 1 is final
    flat = CurriculumCfg(
        lin_vel_range_init_mps=(0.05, 0.2, 0.2),
        euler_range_init_deg=(25.0, 25.0, 25.0),
        lin_vel_threshold_init_mps=(0.01, 1.0),
        attitude_threshold_init_deg=(5.0, 30.0),
        ang_vel_threshold_init_radps=0.1,
    )
    assert final_level(flat) == 1


def test_level_1_is_initial_values():
    p = level_params(CurriculumCfg(), 1)
    assert p == LevelParams(
        level=1,
        lin_vel_range_mps=(0.0, 0.02, 0.02),
        euler_range_deg=(5.0, 5.0, 5.0),
        lin_vel_min_mps=0.25,
        lin_vel_max_mps=5.0,
        attitude_min_deg=12.0,
        attitude_max_deg=60.0,
        ang_vel_min_radps=0.5,
    )
    assert p.attitude_min_rad == pytest.approx(np.radians(12.0))
    assert p.attitude_max_rad == pytest.approx(np.radians(60.0))


def test_level_2_is_one_increment():
    p = level_params(CurriculumCfg(), 2)
    assert p.lin_vel_range_mps == (0.015, 0.035, 0.035)  # + 0.015
    assert p.euler_range_deg == (8.0, 8.0, 8.0)  # + 3
    assert (p.lin_vel_min_mps, p.lin_vel_max_mps) == (0.22, 4.8)  # - (0.03, 0.2)
    assert (p.attitude_min_deg, p.attitude_max_deg) == (11.5, 58.0)  # - (0.5, 2)
    assert p.ang_vel_min_radps == 0.48  # ours: 0.5 - 0.02


def test_ang_vel_threshold_reaches_its_final_value_at_the_final_level():
    # ours: 0.5 rad/s at level 1, -0.02 per level, clipped at terminations.ang_vel_min_radps = 0.1
    cfg = CurriculumCfg()
    assert level_params(cfg, 20).ang_vel_min_radps == pytest.approx(0.12)
    assert level_params(cfg, 21).ang_vel_min_radps == pytest.approx(0.1)
    assert level_params(cfg, 30).ang_vel_min_radps == pytest.approx(0.1)


def test_lin_vel_x_range_clips_at_max():
    cfg = CurriculumCfg()
    # 0 + 3 * 0.015 = 0.045 at level 4 ; 0.06 clipped to 0.05 at level 5 and after
    assert level_params(cfg, 4).lin_vel_range_mps[0] == 0.045
    for level in (5, 6, 13, 21, 40):
        assert level_params(cfg, level).lin_vel_range_mps[0] == 0.05, level
    # y/z: 0.02 + 11 * 0.015 = 0.185 at level 12, 0.2 from level 13
    assert level_params(cfg, 12).lin_vel_range_mps[1:] == (0.185, 0.185)
    assert level_params(cfg, 13).lin_vel_range_mps[1:] == (0.2, 0.2)
    assert level_params(cfg, 21).lin_vel_range_mps[1:] == (0.2, 0.2)


def test_euler_range_clips_at_max():
    cfg = CurriculumCfg()
    assert level_params(cfg, 7).euler_range_deg == (23.0, 23.0, 23.0)  # 5 + 6 * 3
    assert level_params(cfg, 8).euler_range_deg == (25.0, 25.0, 25.0)  # 5 + 7 * 3 = 26 -> 25
    assert level_params(cfg, 21).euler_range_deg == (25.0, 25.0, 25.0)


def test_thresholds_clip_at_min():
    cfg = CurriculumCfg()
    assert level_params(cfg, 8).lin_vel_min_mps == 0.04  # 0.25 - 7 * 0.03
    for level in (9, 10, 21, 30):
        assert level_params(cfg, level).lin_vel_min_mps == 0.01, level  # 0.25 - 8 * 0.03 = 0.01, then held
    assert level_params(cfg, 20).lin_vel_max_mps == 1.2  # 5 - 19 * 0.2
    assert level_params(cfg, 21).lin_vel_max_mps == 1.0
    assert level_params(cfg, 22).lin_vel_max_mps == 1.0
    assert level_params(cfg, 15).attitude_min_deg == 5.0  # 12 - 14 * 0.5
    assert level_params(cfg, 14).attitude_min_deg == 5.5
    assert level_params(cfg, 16).attitude_max_deg == 30.0  # 60 - 15 * 2
    assert level_params(cfg, 15).attitude_max_deg == 32.0


def test_final_level_params_all_at_limits():
    p = level_params(CurriculumCfg(), 21)
    assert p.lin_vel_range_mps == (0.05, 0.2, 0.2)
    assert p.euler_range_deg == (25.0, 25.0, 25.0)
    assert (p.lin_vel_min_mps, p.lin_vel_max_mps) == (0.01, 1.0)
    assert (p.attitude_min_deg, p.attitude_max_deg) == (5.0, 30.0)
    # and level 20 is not yet final (v_max still 1.2)
    assert level_params(CurriculumCfg(), 20) != dataclasses.replace(p, level=20)


def test_levels_monotone():
    cfg = CurriculumCfg()
    prev = level_params(cfg, 1)
    for level in range(2, 25):
        p = level_params(cfg, level)
        assert all(a >= b for a, b in zip(p.lin_vel_range_mps, prev.lin_vel_range_mps, strict=True))
        assert all(a >= b for a, b in zip(p.euler_range_deg, prev.euler_range_deg, strict=True))
        assert p.lin_vel_min_mps <= prev.lin_vel_min_mps and p.lin_vel_max_mps <= prev.lin_vel_max_mps
        assert p.attitude_min_deg <= prev.attitude_min_deg and p.attitude_max_deg <= prev.attitude_max_deg
        prev = p


# ---------------------------------------------------------------- Algorithm 1 line 12


def test_thresholds_are_eta_times_mu():
    c = Curriculum(CurriculumCfg(), SCALES)
    np.testing.assert_allclose(c.thresholds, [0.0096, 0.0138])


def test_starts_at_level_1():
    c = Curriculum(CurriculumCfg(), SCALES)
    assert (c.level, c.max_level, c.max_level_reached, c.pinned) == (1, 21, 1, False)
    assert c.params == level_params(CurriculumCfg(), 1)


def test_advances_exactly_one_level_after_interval():
    c = Curriculum(CurriculumCfg(), SCALES)
    results = _window(c)
    # 60 steps: the first 59 only count, the 60th checks and advances
    assert results == [False] * 59 + [True]
    assert c.level == 2
    assert c.max_level_reached == 2
    assert c.params == level_params(c.cfg, 2)
    np.testing.assert_allclose(c.last_statistic, ABOVE)


def test_no_advance_before_interval():
    c = Curriculum(CurriculumCfg(), SCALES)
    c.record(_rows(ABOVE, 100))
    assert not any(c.maybe_advance() for _ in range(59))
    assert c.level == 1


@pytest.mark.parametrize("per_step", [LIN_BELOW, ORI_BELOW, np.array([0.0, 0.0])], ids=["lin", "ori", "both"])
def test_below_threshold_on_either_term_does_not_advance(per_step):
    c = Curriculum(CurriculumCfg(), SCALES)
    assert not any(_window(c, per_step))
    assert c.level == 1
    # the failed check consumed its window: a good window after it advances
    assert _window(c)[-1]
    assert c.level == 2


def test_mean_over_episodes_decides():
    c = Curriculum(CurriculumCfg(), SCALES)
    # 8 episodes at 0.0200 and 8 at 0.0000 on lin-vel -> mean 0.0100 >= 0.0096
    good = _rows([0.0200, 0.0140], 8)
    bad = _rows([0.0, 0.0140], 8)
    c.record(good)
    c.record(bad)
    assert [c.maybe_advance() for _ in range(60)][-1]
    np.testing.assert_allclose(c.last_statistic, [0.0100, 0.0140])
    # 8 at 0.0180 and 8 at 0.0 -> mean 0.0090 < 0.0096
    c.record(_rows([0.0180, 0.0140], 8))
    c.record(_rows([0.0, 0.0140], 8))
    assert not any(c.maybe_advance() for _ in range(60))
    assert c.level == 2


def test_exactly_at_threshold_advances():
    cfg = CurriculumCfg(min_episodes=1)
    c = Curriculum(cfg, SCALES)
    c.record(c.thresholds.reshape(1, 2).copy())  # mean == eta * mu: ">=" of line 12
    assert [c.maybe_advance() for _ in range(60)][-1]
    assert c.level == 2


def test_fewer_than_min_episodes_does_not_advance():
    c = Curriculum(CurriculumCfg(), SCALES)
    assert c.cfg.min_episodes == 16
    assert not any(_window(c, ABOVE, episodes=15))
    assert c.level == 1
    # the 16th episode completes the window; the next step checks
    c.record(_rows(ABOVE, 1))
    assert c.maybe_advance()
    assert c.level == 2


def test_level_never_exceeds_final():
    c = Curriculum(CurriculumCfg(), SCALES)
    rises = sum(any(_window(c)) for _ in range(30))
    assert rises == 20  # 1 -> 21
    assert c.level == c.max_level == 21
    assert c.max_level_reached == 21
    assert c.params == level_params(c.cfg, 21)
    assert not any(_window(c))
    assert c.level == 21


def test_set_level_clips():
    c = Curriculum(CurriculumCfg(), SCALES)
    c.set_level(100)
    assert c.level == 21
    c.set_level(0)
    assert c.level == 1
    assert c.max_level_reached == 21


def test_start_level_clipped_to_final():
    c = Curriculum(CurriculumCfg(start_level=50), SCALES)
    assert c.level == 21
    assert c.params == level_params(c.cfg, 21)


def test_disabled_curriculum_is_pinned():
    c = Curriculum(CurriculumCfg(enabled=False, start_level=4), SCALES)
    assert c.pinned
    assert not any(_window(c))
    assert c.level == 4


def test_pin_final_fixes_21_and_stops_advancing():
    c = Curriculum(CurriculumCfg(), SCALES)
    c.pin("final")
    assert (c.level, c.pinned) == (21, True)
    assert c.params == level_params(c.cfg, 21)
    assert not any(_window(c))
    assert c.level == 21


def test_pin_int_stops_advancing():
    c = Curriculum(CurriculumCfg(), SCALES)
    c.pin(3)
    assert not any(_window(c))
    assert not any(_window(c))
    assert c.level == 3


def test_pin_max_reached():
    c = Curriculum(CurriculumCfg(), SCALES)
    for _ in range(4):
        _window(c)
    assert c.level == 5
    c.set_level(2)
    c.pin("max-reached")
    assert c.level == 5
    with pytest.raises(ValueError, match="curriculum level"):
        c.pin("best")


# ---------------------------------------------------------------- resume


def test_state_dict_round_trip():
    cfg = CurriculumCfg()
    a = Curriculum(cfg, SCALES)
    for _ in range(3):
        _window(a)
    assert a.level == 4
    a.set_level(3)  # e.g. a manual step back; best level stays 4
    a.record(_rows(ABOVE, 10))  # a partial window: 10 episodes, 25 steps
    for _ in range(25):
        a.maybe_advance()
    state = json.loads(json.dumps(a.state_dict()))  # must survive a JSON checkpoint
    b = Curriculum(cfg, SCALES)
    b.load_state_dict(state)
    assert (b.level, b.max_level_reached, b.pinned) == (3, 4, False)
    assert b.params == level_params(cfg, 3)
    assert b.state_dict() == a.state_dict()
    # both continue identically: 6 more episodes complete the window, 35 more steps reach 60
    for c in (a, b):
        c.record(_rows(ABOVE, 6))
        assert [c.maybe_advance() for _ in range(35)] == [False] * 34 + [True]
        assert c.level == 4


def test_state_dict_restores_statistics_not_just_level():
    cfg = CurriculumCfg()
    a = Curriculum(cfg, SCALES)
    a.record(_rows(LIN_BELOW, 16))  # a window that must fail
    for _ in range(30):
        a.maybe_advance()
    b = Curriculum(cfg, SCALES)
    b.load_state_dict(a.state_dict())
    b.record(_rows(ABOVE, 16))
    # the restored bad half drags the mean to (0.00975, 0.0140) >= (0.0096, 0.0138): still advances...
    assert [b.maybe_advance() for _ in range(30)][-1]
    np.testing.assert_allclose(b.last_statistic, [(0.0095 + 0.0100) / 2, 0.0140])
    # ...and a fresh curriculum without the restored window would have needed 60 steps, not 30
    fresh = Curriculum(cfg, SCALES)
    fresh.record(_rows(ABOVE, 16))
    assert not any(fresh.maybe_advance() for _ in range(30))


def test_load_pinned_state():
    a = Curriculum(CurriculumCfg(), SCALES)
    a.pin(7)
    b = Curriculum(CurriculumCfg(), SCALES)
    b.load_state_dict(a.state_dict())
    assert (b.level, b.pinned) == (7, True)
    assert not any(_window(b))


def test_optional_success_gate_holds_the_level_until_the_rate_is_reached():
    # ours: with min_success_rate 0.5 the reward statistic alone no longer advances the level
    cfg = CurriculumCfg(min_success_rate=0.5, check_interval_steps=1, min_episodes=1)
    cur = Curriculum(cfg, reward_scales=(0.016, 0.023))
    good = np.array([[0.016, 0.023]])  # per-step rewards at the full scale, above eta * mu
    cur.record(good)
    assert not cur.maybe_advance(0.4) and cur.level == 1
    cur.record(good)
    assert not cur.maybe_advance(float("nan")) and cur.level == 1
    cur.record(good)
    assert cur.maybe_advance(0.5) and cur.level == 2
    # the paper's rule (gate 0) ignores the success rate
    plain = Curriculum(CurriculumCfg(check_interval_steps=1, min_episodes=1), reward_scales=(0.016, 0.023))
    plain.record(good)
    assert plain.maybe_advance(0.0) and plain.level == 2


def test_reward_gate_off_advances_on_the_success_rate_alone():
    # ours: a braced policy succeeds while its mean orientation reward stays below eta * mu (exp08)
    cfg = CurriculumCfg(min_success_rate=0.5, reward_gate=False, check_interval_steps=1, min_episodes=1)
    cur = Curriculum(cfg, reward_scales=(0.016, 0.023))
    poor = np.array([[0.016, 0.2 * 0.023]])  # orientation reward far below eta * mu
    cur.record(poor)
    assert not cur.maybe_advance(0.4) and cur.level == 1
    cur.record(poor)
    assert cur.maybe_advance(0.5) and cur.level == 2
    # with the reward gate on (Algorithm 1), the same statistic holds the level
    held = Curriculum(CurriculumCfg(min_success_rate=0.5, check_interval_steps=1, min_episodes=1), (0.016, 0.023))
    held.record(poor)
    assert not held.maybe_advance(1.0) and held.level == 1


def test_reward_gate_off_needs_a_success_rate():
    with pytest.raises(ConfigError, match=r"reward_gate' is false, so 'env.curriculum.min_success_rate' must be"):
        validate(CurriculumCfg(reward_gate=False), "env.curriculum")


# ---------------------------------------------------------------- success cohort (the gate's statistic)


def test_cohort_counts_each_envs_first_episode_once_and_reports_when_all_ended():
    cohort = SuccessCohort(3)
    cohort.started(torch.tensor([0, 1, 2]))
    # env 0 ends quickly in success and starts again: its second episode is not a member
    assert cohort.ended(torch.tensor([0]), torch.tensor([True])) is None
    cohort.started(torch.tensor([0]))
    assert cohort.ended(torch.tensor([0]), torch.tensor([True])) is None
    cohort.started(torch.tensor([0]))
    assert math.isnan(cohort.rate)
    assert cohort.ended(torch.tensor([1]), torch.tensor([False])) is None
    assert cohort.ended(torch.tensor([2]), torch.tensor([False])) == pytest.approx(1 / 3)
    assert cohort.rate == pytest.approx(1 / 3)
    # the next cohort opened at once: env 0's running episode began before it, so it does not count
    assert cohort.ended(torch.tensor([0]), torch.tensor([True])) is None
    cohort.started(torch.tensor([0, 1, 2]))
    assert cohort.ended(torch.tensor([0, 1, 2]), torch.tensor([True, True, False])) == pytest.approx(2 / 3)


def test_cohort_is_unbiased_where_the_last_50_window_is_not():
    # successes end at step 5, failures time out at step 100; 40 % of envs succeed per episode
    gen = torch.Generator().manual_seed(0)
    n = 200
    cohort, window = SuccessCohort(n), []
    cohort.started(torch.arange(n))
    left = torch.zeros(n, dtype=torch.long)
    win = torch.rand(n, generator=gen) < 0.4
    left[:] = torch.where(win, 5, 100)
    rates = []
    for _ in range(400):
        left -= 1
        ids = (left == 0).nonzero().squeeze(-1)
        if len(ids):
            window.extend(win[ids].tolist())
            rate = cohort.ended(ids, win[ids])
            if rate is not None:
                rates.append(rate)
            new = torch.rand(len(ids), generator=gen) < 0.4
            win[ids] = new
            left[ids] = torch.where(new, 5, 100)
            cohort.started(ids)
    assert len(rates) >= 2 and all(abs(r - 0.4) < 0.12 for r in rates), rates
    biased = np.mean(window[:50])  # the first 50 episodes to end are nearly all quick successes
    assert biased > 0.9


def test_cohort_restart_forgets_the_rate_and_resumes_from_its_state():
    cohort = SuccessCohort(2)
    cohort.started(torch.tensor([0, 1]))
    cohort.ended(torch.tensor([0, 1]), torch.tensor([True, True]))
    assert cohort.rate == 1.0
    cohort.started(torch.tensor([1]))
    saved = cohort.state_dict()
    other = SuccessCohort(2)
    other.load_state_dict(saved)
    assert other.rate == 1.0
    assert other.ended(torch.tensor([1]), torch.tensor([False])) is None
    other.started(torch.tensor([0]))
    assert other.ended(torch.tensor([0]), torch.tensor([True])) == 0.5
    cohort.restart()
    assert math.isnan(cohort.rate)
