"""DAgger from a policy file's actor with its own teacher (table plus feedback, as shipped) in worlds drawn under
a domain randomization: the student sees the states a slipperier capsule (or any `--set env.domain.*` draw) leads
to, labelled by the nominal teacher (research, session 37: FDA1, RDA1).

    PYTHONPATH=src python research/robust/dr_dagger.py POLICY.pt OUT.pt [--set KEY=VALUE ...] [--seed S]

--set applies to the DAgger config (e.g. env.domain.friction_scale=0.4,1.0 or teacher.dagger_rounds=16);
OUT.pt is the policy file with the distilled actor: `astrostab eval` and `astrostab robustness` read it.
"""

from __future__ import annotations

import argparse

import torch
from delay_probe import distill_file, file_teacher


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("policy")
    ap.add_argument("out")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seed", type=int, default=605)
    args = ap.parse_args()
    torch.set_num_threads(1)
    actor, cfg, teacher, _, _ = file_teacher(args.policy)
    teacher.teach_delays(cfg.teacher)
    distill_file(args.policy, args.out, cfg, actor, teacher, args.seed, args.set)


if __name__ == "__main__":
    main()
