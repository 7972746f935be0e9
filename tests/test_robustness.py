"""The perturbation suite: named conditions, the do-nothing policy beside, Wilson intervals, re-judgeable records."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from astrostab.cli import main
from astrostab.envs.math import quat_angle_diff
from astrostab.eval import robustness as rb
from astrostab.tasks import make_env

POLICY = "src/astrostab/assets/policies/reorient.pt"


def test_wilson_interval_matches_known_values():
    lo, hi = rb.wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert rb.wilson(0, 10)[0] == 0.0 and rb.wilson(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert rb.wilson(50, 50)[1] == 1.0 and rb.wilson(50, 50)[0] == pytest.approx(0.9287, abs=1e-4)


def test_every_named_condition_is_a_valid_config_and_the_delays_are_whole_policy_steps():
    from astrostab.tasks import cpu

    cfg = cpu("reorient")
    suite = {c.name: c for c in rb.SUITE}
    for c in rb.sweep_conditions():  # a sweep point named like a suite condition is that condition
        assert c.name not in suite or suite[c.name].overrides == c.overrides
    for c in rb.SUITE:
        rb.condition_cfg(cfg, c, 0.01)
    assert rb.condition_cfg(cfg, rb.SUITE[9], 0.01).env.domain.action_delay_steps == (2, 2)
    with pytest.raises(ValueError, match="whole number"):
        rb.Condition("odd", delay_ms=15.0).env_overrides(0.01)


def test_the_suite_writes_json_and_records_that_judge_again(tmp_path, capsys):
    out, rec = tmp_path / "r.json", tmp_path / "rec"
    assert main(["robustness", "--checkpoint", POLICY, "--episodes", "3", "--seeds", "1", "--conditions", "nominal",
                 "mass x1.15", "--json", str(out), "--record", str(rec)]) == 0
    text = capsys.readouterr().out
    assert "2 conditions x 2 policies" in text and "<=" in text.splitlines()[0], "the plan and its bound first"
    result = json.loads(out.read_text())
    assert list(result["conditions"]) == ["nominal", "mass x1.15"]
    mass = result["conditions"]["mass x1.15"]
    assert mass["overrides"] == ["env.domain.mass_scale=1.15,1.15"]
    for policy in ("trained", "zero"):
        e = mass[policy]
        assert e["episodes"] == 3 and sum(e["seeds"]["1"]["reasons"].values()) == 3
        assert e["ci95"] == list(rb.wilson(e["successes"], 3))
    env = make_env("reorient", num_envs=1)
    env.curriculum.pin("final")
    p = env.curriculum.params
    env.close()
    files = sorted((rec / "nominal" / "trained" / "seed_1").glob("episode_*.npz"))
    assert len(files) == 3
    wins = 0
    for f in files:
        ep = np.load(f)
        assert ep["base_quat"].shape == (ep["t"].shape[0], 4)
        import torch

        last = {k: torch.from_numpy(ep[k][-1]) for k in ("base_lin_vel", "base_quat")}
        err = float(quat_angle_diff(last["base_quat"], torch.from_numpy(ep["target_quat"])))
        calm = float(last["base_lin_vel"].norm()) <= p.lin_vel_min_mps and err <= math.radians(p.attitude_min_deg)
        if bool(ep["success"]):
            assert calm, f"{f.name}: recorded a success whose last state fails eq. (1)"
            wins += 1
    assert wins == result["conditions"]["nominal"]["trained"]["successes"]


def test_an_unknown_condition_is_a_one_line_error(capsys):
    assert main(["robustness", "--checkpoint", POLICY, "--conditions", "gravity x2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "gravity x2" in err


def test_evaluation_drops_the_runs_training_randomization():
    """A policy trained under env.domain is judged on the nominal model; the suite adds model error by name only."""
    from astrostab.envs.config import DomainCfg
    from astrostab.eval.protocol import eval_env_cfg
    from astrostab.eval.robustness import SUITE, condition_cfg
    from astrostab.tasks import cpu

    cfg = cpu("stabilize")
    cfg.env.domain.friction_scale, cfg.env.domain.push_mps = (0.4, 1.6), (0.0, 0.25)
    cfg.env.randomization.tilt_axis = "random"
    nominal = eval_env_cfg(cfg.env)
    assert nominal.domain == DomainCfg() and nominal.randomization.tilt_axis == "euler"
    assert cfg.env.domain.friction_scale == (0.4, 1.6)  # the run's own config is untouched
    mass = next(c for c in SUITE if c.name == "mass x1.15")
    judged = condition_cfg(cfg, mass, 0.01).env
    assert judged.domain.mass_scale == (1.15, 1.15) and judged.domain.friction_scale == (1.0, 1.0)
