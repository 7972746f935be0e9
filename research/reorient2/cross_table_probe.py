"""Whether another run's table holds a run's weak bins better (research): every bin's held-out starts of run A's
split (A's config and seed) under A's offset and under B's, each with A's feedback (or, with --b-feedback, B's
offsets with B's feedback).

    PYTHONPATH=src python research/reorient2/cross_table_probe.py A_POLICY.pt B_POLICY.pt [--b-feedback]
"""

from __future__ import annotations

import sys
from pathlib import Path

from astrostab.teacher.search import _held_wins, _search_setup

sys.path.insert(0, str(Path(__file__).parents[1] / "robust"))
from delay_probe import search_inputs  # noqa: E402


def main() -> None:
    cfg, a, loop, max_deg, nb = search_inputs(sys.argv[1])
    _, b, b_loop, _, _ = search_inputs(sys.argv[2])
    tc = cfg.teacher
    bins = [x * nb + i for x in tc.axes for i in range(nb)]
    sr = _search_setup(cfg, cfg.runner.seed + 1, max_deg, nb, bins)
    if "--b-feedback" in sys.argv:
        wins = [w for pair in zip(_held_wins(sr, [(k, a[k]) for k in bins], loop),
                                  _held_wins(sr, [(k, b[k]) for k in bins], b_loop), strict=True) for w in pair]
    else:
        wins = _held_wins(sr, [(k, t[k]) for k in bins for t in (a, b)], loop)
    sr.env.close()
    for i, k in enumerate(bins):
        print(f"bin {k}: A's offset {wins[2 * i]}/{len(sr.splits[k][1])}, B's {wins[2 * i + 1]}", flush=True)
    print(f"all bins: A's {sum(wins[0::2])}, B's {sum(wins[1::2])}", flush=True)


if __name__ == "__main__":
    main()
