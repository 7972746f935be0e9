"""A teacher that knows each world's action delay (privileged, as the critic's rows are): the policy file's table
and J, its own feedback gain and damping where the world has no delay and a lower, less damped one where it has,
distilled by DAgger into the file's actor under 0-2 policy steps of delay (research, CTX1).

    PYTHONPATH=src python research/robust/ctx_teacher.py POLICY.pt OUT.pt [--delayed-gain 0.7] [--delayed-damping 0.15]
        [--delayed-table TABLE.npz] [--delays 0 2] [--one-step G D] [--uniform] [--check 100] [--seed S]

--check N first scores the teacher itself on N first episodes of seed 1 at each delay (0, 1, 2 steps).
OUT.pt is the policy file with the distilled actor: `astrostab eval` and `astrostab robustness` read it.
"""

from __future__ import annotations

import argparse
import copy

import numpy as np
import torch
from delay_probe import file_teacher, run

from astrostab.teacher.dagger import distill
from astrostab.teacher.rollouts import METER
from astrostab.teacher.stage import scaled
from astrostab.teacher.table import TiltTable
from astrostab.train.checkpoint import save_checkpoint


class DelayAwareTeacher:
    """`nominal`'s action where the world's drawn delay is 0, `delayed`'s where it is 1 or more (`one_step`'s, where
    given, at exactly 1)."""

    def __init__(self, nominal: TiltTable, delayed: TiltTable, one_step: TiltTable | None = None):
        self.nominal, self.delayed, self.one_step, self.env = nominal, delayed, one_step, None

    def bind(self, env):
        self.env = env
        return env

    def act(self, s, start_quat):
        d = self.env.domain.delays[:, None]
        a = torch.where(d > 0, self.delayed.act(s, start_quat), self.nominal.act(s, start_quat))
        return a if self.one_step is None else torch.where(d == 1, self.one_step.act(s, start_quat), a)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("out")
    ap.add_argument("--delayed-gain", type=float, default=0.7, help="x the file's feedback where a world has a delay")
    ap.add_argument("--delayed-damping", type=float, default=0.15, help="s of body rate where a world has a delay")
    ap.add_argument("--delayed-table", default=None, help="teacher_table.npz for delayed worlds (default: the file's)")
    ap.add_argument("--delays", type=int, nargs=2, default=[0, 2])
    ap.add_argument("--one-step", type=float, nargs=2, default=None, metavar=("GAIN", "DAMPING"),
                    help="x the file's feedback and its damping where a world's delay is exactly 1 step")
    ap.add_argument("--uniform", action="store_true", help="the control: the delayed teacher in every world")
    ap.add_argument("--check", type=int, default=0)
    ap.add_argument("--seed", type=int, default=605)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, nominal, max_deg, _ = file_teacher(args.policy)
    offsets = nominal.offsets
    if args.delayed_table:
        with np.load(args.delayed_table) as saved:
            offsets = torch.from_numpy(saved["offsets"]).float()
    delayed = TiltTable(offsets, nominal.bin_deg, max_deg, args.delayed_gain * nominal.feedback,
                        args.delayed_damping, by_start=True)
    one = None if args.one_step is None else TiltTable(nominal.offsets, nominal.bin_deg, max_deg,
                                                       args.one_step[0] * nominal.feedback, args.one_step[1],
                                                       by_start=True)
    teacher = DelayAwareTeacher(delayed if args.uniform else nominal, delayed, one)
    for d in range(3) if args.check else []:
        for name, t in (("nominal", nominal), ("delayed", delayed)):
            ends = run(cfg, lambda env, obs, t=t: t.act(env.state, env.start_quat), d, 1.0, args.check)
            print(f"teacher {name}: delay {d} steps: {ends.get('success', 0)}/{args.check} success; {ends}",
                  flush=True)
    dcfg = scaled(copy.deepcopy(cfg))
    dcfg.env.sim.backend, dcfg.runner.device = "rollout", "cpu"
    dcfg.env.domain.action_delay_steps = tuple(args.delays)
    make = METER.make_env
    METER.make_env = lambda *a, **k: teacher.bind(make(*a, **k))
    distill(dcfg, actor, teacher, args.seed)
    payload = torch.load(args.policy, weights_only=True)
    save_checkpoint({**payload, "actor_state_dict": actor.state_dict()}, args.out)
    print(f"wrote {args.out}", flush=True)


if __name__ == "__main__":
    main()
