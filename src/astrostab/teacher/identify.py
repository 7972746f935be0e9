"""The teacher's attitude feedback: the braced attitude's response J to the offset, by paired probes."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from astrostab.envs import AstroEnv
from astrostab.envs.observations import relative_orientation
from astrostab.robot import NUM_JOINTS
from astrostab.teacher.rollouts import METER, draw_pool
from astrostab.teacher.table import TiltTable, attitude_error_vector
from astrostab.train.checkpoint import atomic_write
from astrostab.train.config import TrainCfg

FEEDBACK_FILE = "teacher_feedback.npz"

PROBES = 3  # perturbed copies of each identification start, beside its unperturbed one

PROBE_STEPS = 300  # steps of an identification rollout: braced by then (first contacts at 20-40 steps)

PROBE_WINDOW = 50  # its last steps, over which the attitude error is averaged

@torch.no_grad()
def _braced_error(env: AstroEnv, table: TiltTable, delta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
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
        env = METER.make_env("stabilize", cfg.env, num_envs=n * (PROBES + 1), seed=seed)
        env.curriculum.pin("final")
        q, v = draw_pool(env, n)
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
        jac = torch.linalg.lstsq(dd, de, driver="gelsd").solution.T.contiguous()  # gelsy is not repeatable
        resid = de - dd @ jac.T
        r2 = 1.0 - resid.pow(2).sum(0) / (de - de.mean(0)).pow(2).sum(0).clamp_min(1e-12)
        atomic_write(path, lambda f: np.savez(f, jacobian=jac.numpy(), starts=int(ok.sum()), r2=r2.numpy()))
        log(f"teacher: feedback identified on {int(ok.sum())} of {n} starts, R^2 per axis "
            + " ".join(f"{x:.2f}" for x in r2.tolist()))
    return -tc.feedback_gain * torch.linalg.pinv(jac)
