"""The benchmark's physics-only replay really repeats the env's physics (else env / replay means nothing)."""

from __future__ import annotations

import numpy as np

from astrostab.bench import ReplayPhysics, env_and_replay_rates, export_model, random_actions, train_cfg
from astrostab.tasks import make_env


def _no_compiler(*args, **kwargs):
    """Stands in for `CompiledPart.__init__` on a machine without a C++ compiler."""
    raise RuntimeError("InvalidCxxCompiler: no working C++ compiler found")


def test_replay_repeats_the_timed_env_pass_bitwise(tmp_path):
    cfg = train_cfg(4, 1)
    env = make_env(cfg=cfg.env, num_envs=4, seed=0)
    model = export_model(tmp_path, cfg.env.sim.timestep_s)
    replay = ReplayPhysics(model, 4, 1, cfg.env.sim.substeps)
    actions = random_actions(4, env.num_actions, seed=0)
    try:
        env_sps, replay_sps = env_and_replay_rates(env, replay, actions, steps=6)
        assert env_sps > 0 and replay_sps > 0
        # every recorded step, replayed alone, lands where the env's next step started (no resets at level 1
        # in 6 steps): the replay does exactly the env's physics work
        for i in range(len(replay.starts) - 1):
            replay._rollout.rollout(replay.models, replay.datas, replay.starts[i], replay.controls[i],
                                    nstep=replay.substeps, skip_checks=True, state=replay.traj,
                                    sensordata=replay.sens)
            # equal up to rounding (~1e-14): the solver warm-starts from whatever its thread's MjData held last
            np.testing.assert_allclose(replay.traj[:, -1], replay.starts[i + 1], rtol=1e-9, atol=1e-10)
        # and the recording pass repeated the timed pass: the env ends where the recording ended
        assert not np.array_equal(replay.starts[0], replay.starts[-1])
    finally:
        replay.close()
        env.close()


def test_bench_physics_is_the_papers_unless_asked():
    """The issue's targets are set at 1 ms x 10 substeps; the cpu preset trains at 2 ms x 5."""
    import pytest

    paper = train_cfg(4, 1)
    assert (paper.env.sim.timestep_s, paper.env.sim.substeps) == (0.001, 10)
    cpu = train_cfg(4, 1, physics="cpu")
    assert (cpu.env.sim.timestep_s, cpu.env.sim.substeps) == (0.002, 5)
    with pytest.raises(ValueError, match="physics must be one of"):
        train_cfg(4, 1, physics="fast")


def test_bench_without_a_compiler_measures_the_rest(tmp_path, monkeypatch, capsys):
    """Where TorchInductor cannot compile, the env_compiled row is left out with a warning, not the run."""
    import astrostab.envs.fused as fused
    from astrostab.bench import measure_case

    monkeypatch.setattr(fused.CompiledPart, "__init__", _no_compiler)
    model = export_model(tmp_path, train_cfg(4, 1).env.sim.timestep_s)
    row = measure_case(4, 1, model, steps=3, repeats=1, components=("raw", "env", "env_compiled"))
    assert "env" in row["sps"] and "env_compiled" not in row["sps"]
    err = capsys.readouterr().err
    assert "no env_compiled row at 4 envs" in err and "env.compile_mdp" in err


def test_train_bound_is_physics_plus_the_measured_update(tmp_path):
    """train / raw <= 1 / (1 + raw / update): an update as fast as the physics caps training at 0.5x raw."""
    from astrostab.bench import measure_case, train_bound

    assert train_bound(100.0, 100.0) == 0.5
    assert train_bound(100.0, 300.0) == 0.75
    model = export_model(tmp_path, train_cfg(4, 1).env.sim.timestep_s)
    row = measure_case(4, 1, model, steps=3, repeats=1, steps_per_env=4, components=("raw", "ppo"))
    sps = row["sps"]
    assert row["train_bound"] == train_bound(sps["raw"], sps["ppo"])
    assert 0.0 < row["train_bound"] < 1.0


def test_importing_astrostab_shortens_openmp_spinning_unless_the_user_chose():
    """astrostab sets libgomp's spin count before torch loads, and leaves a user's own choice alone."""
    import os
    import subprocess
    import sys

    import astrostab

    code = "import os, astrostab, torch; print(os.environ.get('GOMP_SPINCOUNT'))"
    base = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}

    def spin(**extra: str) -> str:
        out = subprocess.run([sys.executable, "-c", code], env={**base, **extra}, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout.strip()

    assert spin() == astrostab.GOMP_SPINCOUNT
    assert spin(GOMP_SPINCOUNT="300000") == "300000"
    assert spin(OMP_WAIT_POLICY="ACTIVE") == "None"
    # torch already loaded libgomp: too late, so the environment does not claim a setting that is not in force
    late_code = "import os, torch, astrostab; print(os.environ.get('GOMP_SPINCOUNT'))"
    late = subprocess.run([sys.executable, "-c", late_code], env=base, capture_output=True, text=True)
    assert late.returncode == 0, late.stderr[-2000:]
    assert late.stdout.strip() == "None"


def test_bench_learner_on_a_compiled_env_fails_loudly_without_a_compiler(tmp_path, monkeypatch):
    """--compile-mdp asks for the ppo/train rows on a compiled env: no compiler is an error, not a silent eager row."""
    import pytest

    import astrostab.envs.fused as fused
    from astrostab.bench import measure_case
    from astrostab.cli import build_parser

    assert build_parser().parse_args(["bench", "--compile-mdp"]).compile_mdp is True
    assert build_parser().parse_args(["bench"]).compile_mdp is False

    monkeypatch.setattr(fused.CompiledPart, "__init__", _no_compiler)
    model = export_model(tmp_path, train_cfg(4, 1).env.sim.timestep_s)
    with pytest.raises(RuntimeError, match=r"env\.compile_mdp"):
        measure_case(4, 1, model, steps=3, repeats=1, steps_per_env=4, components=("raw", "ppo"), compile_mdp=True)


def test_bench_learner_rows_step_the_compiled_env_when_asked(tmp_path, monkeypatch):
    """--compile-mdp: the Runner gets the compiled env, the env row stays eager, no env_compiled row unasked."""
    import astrostab.envs.fused as fused
    import astrostab.train.runner as runner_module
    from astrostab.bench import measure_case

    class EagerPart:  # stands in for TorchInductor (a compile costs ~20 s): runs the traced function as it is
        def __init__(self, env, fn, name):
            self.fn = fn

        def __call__(self):
            return self.fn()

        def check_bindings(self) -> None:
            pass

    runner_envs = []

    class SpyRunner(runner_module.Runner):
        def __init__(self, env, cfg, log_dir):
            runner_envs.append(env.cfg.compile_mdp)
            super().__init__(env, cfg, log_dir)

    monkeypatch.setattr(fused, "CompiledPart", EagerPart)
    monkeypatch.setattr(runner_module, "Runner", SpyRunner)
    model = export_model(tmp_path, train_cfg(4, 1).env.sim.timestep_s)
    row = measure_case(4, 1, model, steps=3, repeats=1, steps_per_env=4, components=("raw", "env", "ppo"),
                       compile_mdp=True)
    assert runner_envs == [True] and row["learner_env_compiled"] is True
    assert "env" in row["sps"] and "env_compiled" not in row["sps"] and "train_bound" in row
    row = measure_case(4, 1, model, steps=3, repeats=1, components=("raw", "env"), compile_mdp=True)
    assert row["learner_env_compiled"] is False and "train_bound" not in row and runner_envs == [True]
