"""DAgger from a policy file's actor with its own teacher (table plus feedback, as shipped) in worlds drawn under
a domain randomization: the student sees the states a slipperier capsule (or any `--set env.domain.*` draw) leads
to, labelled by the nominal teacher (research, session 37: FDA1, RDA1).

    PYTHONPATH=src python research/robust/dr_dagger.py POLICY.pt OUT.pt [--set KEY=VALUE ...] [--seed S]

--set applies to the DAgger config (e.g. env.domain.friction_scale=0.4,1.0 or teacher.dagger_rounds=16);
OUT.pt is the policy file with the distilled actor: `astrostab eval` and `astrostab robustness` read it.
"""

from __future__ import annotations

import argparse
import copy

import torch
from delay_probe import file_teacher

from astrostab.config import apply_overrides
from astrostab.teacher.dagger import distill
from astrostab.teacher.stage import scaled
from astrostab.train.checkpoint import save_checkpoint


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("out")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seed", type=int, default=605)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, teacher, _, _ = file_teacher(args.policy)
    tc = cfg.teacher
    teacher.delayed = [(s * teacher.feedback, d) for s, d in zip(tc.delay_feedback_scale,
                                                                tc.delay_feedback_damping_s, strict=True)]
    dcfg = apply_overrides(scaled(copy.deepcopy(cfg)), args.set)
    dcfg.env.sim.backend, dcfg.runner.device = "rollout", "cpu"
    print(f"DAgger: {dcfg.teacher.dagger_rounds} rounds of {dcfg.teacher.dagger_envs} worlds; domain "
          f"{dcfg.env.domain}; delay {dcfg.teacher.dagger_delay_steps}", flush=True)
    distill(dcfg, actor, teacher, args.seed)
    payload = torch.load(args.policy, weights_only=True)
    save_checkpoint({**payload, "actor_state_dict": actor.state_dict()}, args.out)
    print(f"wrote {args.out}", flush=True)


if __name__ == "__main__":
    main()
