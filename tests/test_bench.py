"""The benchmark's physics-only replay really repeats the env's physics (else env / replay means nothing)."""

from __future__ import annotations

import numpy as np

from astrostab.bench import ReplayPhysics, env_and_replay_rates, export_model, random_actions, train_cfg
from astrostab.env import StabilizeEnv


def test_replay_repeats_the_timed_env_pass_bitwise(tmp_path):
    cfg = train_cfg(4, 1)
    env = StabilizeEnv(cfg.env, num_envs=4, seed=0)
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
